//! `buoy-replay`: the replay table behind the replay server, in the manner of Reverb: storage
//! (fixed capacity, FIFO removal), a sampler (uniform or prioritized), and a rate limiter.
//!
//! The table is plain synchronous code and not thread-safe; the server serialises access to
//! it. Costs per operation are on each method of [`ReplayTable`].

mod rate_limiter;
mod sum_tree;
mod table;

pub use rate_limiter::{RateLimiter, RateLimiterConfig, RateLimiterState};
pub use sum_tree::SumTree;
pub use table::{InsertOutcome, ReplayTable, SampledItems, SamplerConfig, TableConfig, TableInfo};

/// Everything the replay crate can refuse.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReplayError {
    /// A malformed batch (shape, NaN, action range, size).
    #[error(transparent)]
    InvalidBatch(#[from] buoy_proto::ProtoError),
    /// Bad settings.
    #[error("invalid replay config: {0}")]
    Config(String),
    /// Priorities that are not finite and non-negative, or keys and priorities of different
    /// lengths.
    #[error("invalid priorities: {0}")]
    InvalidPriorities(String),
    /// A sample request the table cannot serve now (empty table, zero batch size).
    #[error("cannot sample: {0}")]
    CannotSample(String),
}
