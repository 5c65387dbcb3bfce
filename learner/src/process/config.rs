//! `[learner]`: the learner process's settings and their validation.

use std::net::SocketAddr;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::eval::EvalConfig;
use buoy_base::InvalidSetting;

/// `[learner]`: the learner process's settings. Every field has a default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LearnerConfig {
    /// Policy service listen address.
    pub listen: SocketAddr,
    /// Prometheus `/metrics` listen address; none by default.
    pub metrics_listen: Option<SocketAddr>,
    /// Replay shards to sample from.
    pub replay: Vec<String>,
    /// File holding the shared auth token (first line), used as client and server.
    pub auth_token_file: Option<PathBuf>,
    /// Batches fetched ahead of the training thread, per shard.
    pub prefetch: usize,
    /// How long one sampled batch may wait for the replay's rate limiter (ms).
    pub sample_timeout_ms: u64,
    /// Publish the policy every this many updates.
    pub publish_every: u64,
    /// Log training scalars every this many updates.
    pub log_every: u64,
    /// Evaluate every this many updates.
    pub eval_every: u64,
    /// Checkpoint every this many updates (and always at the end and on SIGINT/SIGTERM).
    pub checkpoint_every: u64,
    /// Checkpoints kept.
    pub keep_checkpoints: usize,
    /// Stop after this many updates.
    pub max_updates: Option<u64>,
    /// Stop once actors have reported this many environment steps.
    pub max_env_steps: Option<u64>,
    /// Both path errors at or below this count as "target reached" (time to target).
    pub target_error: f64,
    /// Stop once both path errors are at or below this.
    pub stop_error: Option<f64>,
    /// Start of the importance-weight exponent β for batches from a prioritized shard,
    /// annealed linearly to 1 over the run (the larger of updates / `max_updates` and env
    /// steps / `max_env_steps`). The learner computes the weights itself from each batch's
    /// draw probabilities; the shard's own fixed-β weight column is not used.
    pub priority_beta: f64,
    /// Batches of new priorities queued for sending at most; past it they are dropped (and
    /// counted) rather than slowing training.
    pub priority_queue: usize,
    /// What the evaluator runs.
    pub eval: EvalConfig,
}

impl Default for LearnerConfig {
    fn default() -> Self {
        Self {
            listen: SocketAddr::from(([127, 0, 0, 1], 50061)),
            metrics_listen: None,
            replay: vec!["http://127.0.0.1:50051".into()],
            auth_token_file: None,
            prefetch: 16,
            sample_timeout_ms: 1000,
            publish_every: 20,
            log_every: 100,
            eval_every: 1000,
            checkpoint_every: 10_000,
            keep_checkpoints: 3,
            max_updates: None,
            max_env_steps: None,
            target_error: 0.05,
            stop_error: None,
            priority_beta: 0.4,
            priority_queue: 64,
            eval: EvalConfig::default(),
        }
    }
}

impl LearnerConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        if self.replay.is_empty() {
            return Err(InvalidSetting::new(
                "learner.replay",
                "needs at least one endpoint",
            ));
        }
        for (name, v) in [
            ("learner.publish_every", self.publish_every),
            ("learner.log_every", self.log_every),
            ("learner.eval_every", self.eval_every),
            ("learner.checkpoint_every", self.checkpoint_every),
            ("learner.sample_timeout_ms", self.sample_timeout_ms),
        ] {
            if v == 0 {
                return Err(InvalidSetting::new(name, "must be at least 1"));
            }
        }
        if self.prefetch == 0 || self.keep_checkpoints == 0 {
            return Err(InvalidSetting::new(
                "learner.prefetch",
                "and learner.keep_checkpoints must be at least 1",
            ));
        }
        if !(self.target_error > 0.0 && self.target_error.is_finite()) {
            return Err(InvalidSetting::new(
                "learner.target_error",
                "must be positive",
            ));
        }
        if self.stop_error.is_some_and(|e| !(e > 0.0 && e.is_finite())) {
            return Err(InvalidSetting::new(
                "learner.stop_error",
                "must be positive",
            ));
        }
        if !(0.0..=1.0).contains(&self.priority_beta) {
            return Err(InvalidSetting::new(
                "learner.priority_beta",
                format!("must be in [0, 1], got {}", self.priority_beta),
            ));
        }
        if self.priority_queue == 0 {
            return Err(InvalidSetting::new(
                "learner.priority_queue",
                "must be at least 1",
            ));
        }
        Ok(())
    }
}
