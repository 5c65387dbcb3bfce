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
    /// The run's budget, its one key: stop once actors have reported this many environment
    /// steps, all of them together (`buoy train --steps`, `buoy learner --max-env-steps`; an older
    /// file's `[train] env_steps` is read as this). Without it the learner runs until stopped.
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
    /// Actors the policy service follows at most (`Status` lists each); a new actor beyond it
    /// is refused (`RESOURCE_EXHAUSTED`) until one has been silent for `actor_timeout_s`.
    pub max_actors: usize,
    /// An actor silent this long (s) is forgotten by the policy service.
    pub actor_timeout_s: u64,
    /// The fastest one actor can step (environment steps per second): a report claiming more
    /// steps than this rate allows since the actor's previous report (plus 10 s of it, for a
    /// backlog) is refused.
    pub max_actor_steps_per_s: u64,
    /// `Watch` streams served at once at most (`RESOURCE_EXHAUSTED` beyond).
    pub max_watchers: usize,
    /// The longest a `Get` call waits for a version (ms), whatever it asks.
    pub max_get_wait_ms: u64,
    /// Bytes of policy per second the periodic publishes may send to all `Watch` streams
    /// together: with many actors the policy is published less often than `publish_every`
    /// (one 281 kB policy to 1,000 watchers is 281 MB), so that sending it leaves the
    /// learner its updates. Raise it on a fast network with cores to spare.
    pub max_fanout_bytes_per_s: u64,
    /// How the published weights are stored (`"f32"`, exact; `"f16"`, half the bytes to every
    /// watcher, the actors acting with each weight rounded to 11 significant bits). With
    /// hundreds of actors the fan-out is the learner's largest cost, and f16 halves it; the
    /// learner trains, evaluates and checkpoints its own f32 policy either way.
    pub publish_dtype: buoy_model::weights::WireDtype,
    /// What the evaluator runs.
    pub eval: EvalConfig,
}

impl LearnerConfig {
    /// The policy service's limits these settings give.
    pub fn service_limits(&self) -> crate::policy_service::ServiceLimits {
        use std::time::Duration;
        crate::policy_service::ServiceLimits {
            max_actors: self.max_actors,
            actor_timeout: Duration::from_secs(self.actor_timeout_s),
            max_steps_per_s: self.max_actor_steps_per_s,
            step_grace: Duration::from_secs(10),
            max_watchers: self.max_watchers,
            max_get_wait: Duration::from_millis(self.max_get_wait_ms),
            max_fanout_bytes_per_s: self.max_fanout_bytes_per_s,
        }
    }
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
            max_actors: 4096,
            actor_timeout_s: 600,
            max_actor_steps_per_s: 10_000_000,
            max_watchers: 4096,
            max_fanout_bytes_per_s: 100_000_000,
            publish_dtype: buoy_model::weights::WireDtype::F32,
            max_get_wait_ms: 60_000,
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
            ("learner.max_actors", self.max_actors as u64),
            ("learner.actor_timeout_s", self.actor_timeout_s),
            ("learner.max_actor_steps_per_s", self.max_actor_steps_per_s),
            ("learner.max_watchers", self.max_watchers as u64),
            (
                "learner.max_fanout_bytes_per_s",
                self.max_fanout_bytes_per_s,
            ),
            ("learner.max_get_wait_ms", self.max_get_wait_ms),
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
        if self.max_env_steps == Some(0) || self.max_updates == Some(0) {
            return Err(InvalidSetting::new(
                "learner.max_env_steps",
                "and learner.max_updates must be at least 1 when set",
            ));
        }
        Ok(())
    }
}
