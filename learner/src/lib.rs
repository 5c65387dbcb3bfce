//! `buoy-learner`: discrete soft actor-critic (Christodoulou 2019; the paper's Eq. 6–9).
//!
//! - [`losses`]: the losses as pure functions of tensors, each checked against hand-computed
//!   values.
//! - [`SacAgent`]: networks, optimisers and the update; [`SacConfig`] documents every
//!   hyperparameter.

pub mod adam;
pub mod losses;
pub mod sac;

pub use sac::{AgentState, SacAgent, SacBatch, SacConfig, UpdateStats};
