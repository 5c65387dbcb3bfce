//! The replay server over real gRPC on 127.0.0.1:0, as one test binary: the gRPC client and
//! server code these tests instantiate is compiled once for all of them.
//!
//! - [`server`]: the full server with the `ReplayClient` (auth, TLS, limits, health, metrics,
//!   checkpoints, shutdown, hostile batches, retries, shards);
//! - [`service`]: the service itself (round trip, the limiter's timeout, refused batches);
//! - [`continuous`]: a table of continuous actions.

mod continuous;
mod server;
mod service;
