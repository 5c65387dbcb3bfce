//! `buoy-artifacts`: what a training run leaves on disk and what reads it back, for the
//! learner that writes it and everything downstream that only reads (collection, distillation,
//! evaluation, the experiments), so that those link no SAC, no gRPC and no replay client.
//!
//! - [`folder`]: folders written whole or not at all, with a manifest of sizes and CRCs
//!   (checkpoints, `checkpoints/best`), and [`folder::load_policy`];
//! - [`saved`]: [`saved::SavedPolicy`], a trained policy loaded from its run, ready to drive;
//! - [`metrics`]: the scalar log (`metrics.csv` and TensorBoard events), the Prometheus gauges,
//!   and the `metrics.csv` reader; [`tfevents`] the TensorBoard event files.

pub mod folder;
pub mod metrics;
pub mod saved;
pub mod tfevents;

use serde::{Deserialize, Serialize};

/// What the evaluator runs (`[learner.eval]`): the seeded episodes every evaluation of a
/// run scores, saved with it so that its policy is later scored on the same ones.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvalConfig {
    /// Seeded episodes of Env1 and of Env2 each.
    pub episodes: usize,
    /// Seed of episode k is `seed + k` (the same set every evaluation).
    pub seed: u64,
    /// Also score `episodes` seeded episodes of the turning world and choose on them too
    /// (set from `actor.env = "turns"`, so that validation draws from the family trained on).
    pub turns: bool,
}

impl Default for EvalConfig {
    fn default() -> Self {
        Self {
            episodes: 10,
            seed: 1_000_000,
            turns: false,
        }
    }
}
