//! `buoy-proto`: the `buoy.v1` gRPC protocol shared by actors, replay servers and the learner
//! (`Replay` in `replay.proto`, the learner's `Policy` in `policy.proto`).
//!
//! - [`wire`]: the prost/tonic code generated from `proto/buoy/v1/*.proto`. Only service edges
//!   touch it; everything else works with the domain types here.
//! - [`Transitions`]: a columnar batch of transitions, with validation and wire conversions.
//! - [`auth`]: bearer-token interceptors for servers and clients.
//! - [`MAX_MESSAGE_BYTES`]: the message-size limit both ends set.

pub mod auth;
mod transitions;

pub use transitions::{
    ActionSpec, BatchLimits, DISC_TOLERANCE, MAX_RETURN_STEPS, ProtoError, RowAction, Transitions,
};

/// Generated protocol code (package `buoy.v1`).
#[allow(missing_docs, unused_qualifications, clippy::all)]
pub mod wire {
    tonic::include_proto!("buoy.v1");
}

/// Encoded `FileDescriptorSet` of the protocol, for the gRPC reflection service.
pub const FILE_DESCRIPTOR_SET: &[u8] =
    include_bytes!(concat!(env!("OUT_DIR"), "/buoy_v1_descriptor.bin"));

/// Largest gRPC message either end sends or accepts: 16 MiB.
///
/// tonic's default receive limit is 4 MiB. A transition row of an 11-float observation is
/// 2 · 44 + 4 + 4 + 2 = 98 bytes plus framing, so 16 MiB carries batches far larger than any
/// actor sends (the replay server's own `max_batch_rows` refuses oversized batches with a clear
/// message first); messages above it are refused by tonic with `OUT_OF_RANGE`/`RESOURCE_EXHAUSTED`
/// before they are decoded. Servers and clients set it with `max_decoding_message_size` and
/// `max_encoding_message_size`.
pub const MAX_MESSAGE_BYTES: usize = 16 * 1024 * 1024;
