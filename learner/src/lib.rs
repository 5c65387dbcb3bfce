//! `buoy-learner`: discrete soft actor-critic (Christodoulou 2019; the paper's Eq. 6–9).
//!
//! - [`losses`]: the losses as pure functions of tensors, each checked against hand-computed
//!   values.
//! - [`Sac`]: networks, optimisers and the update; [`SacConfig`] documents every
//!   hyperparameter.
//! - [`process`]: the learner process (prefetch, training thread, publication, evaluation,
//!   metrics, checkpoints); [`policy_service`] is its gRPC face, [`checkpoint`] its files,
//!   [`eval`] the evaluator, [`priorities`] its prioritized-replay half (importance weights,
//!   priority updates sent back to the shards).
//! - What a run leaves on disk and what reads it back (the checkpoint folders' format, the
//!   scalar logs, [`saved::SavedPolicy`]) is `buoy-artifacts`', re-exported here as
//!   [`metrics`], [`tfevents`] and [`saved`].

pub mod adam;
pub mod bench;
pub mod checkpoint;
pub mod eval;
pub mod kernels;
pub mod losses;
pub mod policy_service;
pub mod priorities;
pub mod process;
pub mod sac;

pub use process::{LearnerConfig, LearnerError, LearnerRun, LearnerSummary, run};

pub use buoy_artifacts::{metrics, saved, tfevents};
pub use sac::{AgentState, Sac, SacBatch, SacConfig, UpdateEngine, UpdateStats};
