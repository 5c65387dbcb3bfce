//! `buoy-replay`: the replay server. The table, in the manner of Reverb: storage (fixed
//! capacity, FIFO removal), a sampler (uniform or prioritized), and a rate limiter
//! ([`ReplayTable`]); its checkpoints ([`checkpoint`]); the `Replay` gRPC service over it
//! ([`service`]) and the server around that ([`server::serve`]). Clients are in
//! `buoy-replay-client`.
//!
//! The table is plain synchronous code and not thread-safe; the server serialises access to
//! it. Costs per operation are on each method of [`ReplayTable`].

pub mod accepted;
pub mod checkpoint;
mod config;
pub mod metrics;
mod rate_limiter;
pub mod server;
pub mod service;
mod sum_tree;
mod table;

pub use checkpoint::{CheckpointStats, write_streaming};
pub use config::ReplayServerConfig;
pub use rate_limiter::{RateLimiter, RateLimiterConfig, RateLimiterState};
pub use sum_tree::SumTree;
pub use table::{InsertOutcome, ReplayTable, SampledItems, SamplerConfig, TableConfig, TableInfo};

impl From<buoy_net::NetError> for ReplayError {
    fn from(e: buoy_net::NetError) -> Self {
        Self::Net(std::sync::Arc::new(e))
    }
}

/// Everything the replay crate can refuse.
#[derive(Debug, Clone, thiserror::Error)]
pub enum ReplayError {
    /// A malformed batch (shape, NaN, action range, size).
    #[error(transparent)]
    InvalidBatch(#[from] buoy_proto::ProtoError),
    /// Bad settings.
    #[error(transparent)]
    InvalidSetting(#[from] buoy_base::InvalidSetting),
    /// Priorities that are not finite and non-negative, or keys and priorities of different
    /// lengths.
    #[error("invalid priorities: {0}")]
    InvalidPriorities(String),
    /// A checkpoint file that cannot be loaded: corrupt, truncated, or for another table
    /// shape. Nothing is loaded from it.
    #[error("checkpoint {path}: {reason}")]
    Checkpoint {
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// A file-system failure while writing or reading a checkpoint.
    #[error("checkpoint {path}")]
    Io {
        /// The file.
        path: String,
        /// The I/O error (shared, so the error stays `Clone`).
        #[source]
        source: std::sync::Arc<std::io::Error>,
    },
    /// The network layer failed (TLS files, the gRPC server).
    #[error(transparent)]
    Net(std::sync::Arc<buoy_net::NetError>),
    /// A sample request the table cannot serve now (empty table, zero batch size).
    #[error("cannot sample: {0}")]
    CannotSample(String),
}
