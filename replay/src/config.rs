//! `[replay]`: the replay server's section of the config file.

use buoy_base::InvalidSetting;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::{RateLimiterConfig, SamplerConfig, TableConfig};

/// Settings of a replay server process. Every field has a default; CLI flags override.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReplayServerConfig {
    /// gRPC listen address (loopback by default; use 0.0.0.0 in containers).
    pub listen: SocketAddr,
    /// Prometheus `/metrics` listen address; none by default.
    pub metrics_listen: Option<SocketAddr>,
    /// Items held at most (FIFO removal beyond).
    pub capacity: usize,
    /// Observation length of the stored transitions; unset, the environment's policy
    /// observation size (11, or 12 with the streak).
    pub obs_dim: Option<usize>,
    /// Most rows accepted in one inserted batch.
    pub max_batch_rows: usize,
    /// Sampler.
    pub sampler: SamplerConfig,
    /// Rate limiter.
    pub rate_limiter: RateLimiterConfig,
    /// Seed of the sampling RNG.
    pub seed: u64,
    /// How long a batch may wait for the rate limiter when a request does not say (ms).
    pub timeout_ms: u64,
    /// Directory of `replay.ckpt`; none disables checkpoints.
    pub checkpoint_dir: Option<PathBuf>,
    /// Seconds between periodic checkpoints (0 = only on request and at shutdown).
    pub checkpoint_every_s: u64,
    /// File holding the shared auth token (first line); none disables auth.
    pub auth_token_file: Option<PathBuf>,
    /// Server certificate chain (PEM) for TLS.
    pub tls_cert: Option<PathBuf>,
    /// Server key (PEM) for TLS.
    pub tls_key: Option<PathBuf>,
    /// CA (PEM) whose client certificates are required (mutual TLS).
    pub tls_client_ca: Option<PathBuf>,
    /// tokio worker threads.
    pub worker_threads: usize,
}

impl Default for ReplayServerConfig {
    fn default() -> Self {
        Self {
            listen: SocketAddr::from(([127, 0, 0, 1], 50051)),
            metrics_listen: None,
            capacity: 1_000_000,
            obs_dim: None,
            max_batch_rows: 65_536,
            sampler: SamplerConfig::Uniform,
            rate_limiter: RateLimiterConfig::default(),
            seed: 0,
            timeout_ms: 30_000,
            checkpoint_dir: None,
            checkpoint_every_s: 300,
            auth_token_file: None,
            tls_cert: None,
            tls_key: None,
            tls_client_ca: None,
            worker_threads: 2,
        }
    }
}

impl ReplayServerConfig {
    /// The table this server holds: observations of `self.obs_dim` or else `env_obs_dim`
    /// values, actions of `actions`' kind (the environment's action space).
    pub fn table_config(&self, env_obs_dim: usize, actions: buoy_proto::ActionSpec) -> TableConfig {
        let (num_actions, action_dim) = match actions {
            buoy_proto::ActionSpec::Discrete(n) => (n, 0),
            buoy_proto::ActionSpec::Continuous(d) => (TableConfig::default().num_actions, d),
        };
        TableConfig {
            capacity: self.capacity,
            obs_dim: self.obs_dim.unwrap_or(env_obs_dim),
            num_actions,
            action_dim,
            max_batch_rows: self.max_batch_rows,
            sampler: self.sampler,
            rate_limiter: self.rate_limiter,
            seed: self.seed,
        }
    }

    /// The checkpoint file, when checkpoints are on.
    pub fn checkpoint_path(&self) -> Option<PathBuf> {
        self.checkpoint_dir.as_ref().map(|d| d.join("replay.ckpt"))
    }

    /// Periodic checkpoint interval, when on.
    pub fn checkpoint_every(&self) -> Option<Duration> {
        (self.checkpoint_dir.is_some() && self.checkpoint_every_s > 0)
            .then(|| Duration::from_secs(self.checkpoint_every_s))
    }

    /// Checks the settings that do not depend on the table (see [`TableConfig::validate`]).
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        if self.timeout_ms == 0 {
            return InvalidSetting::err("timeout_ms", "must be at least 1");
        }
        if self.worker_threads == 0 || self.worker_threads > 256 {
            return InvalidSetting::err("worker_threads", "must be in 1..=256");
        }
        if self.tls_cert.is_some() != self.tls_key.is_some() {
            return InvalidSetting::err("tls_cert", "and tls_key go together");
        }
        if self.tls_client_ca.is_some() && self.tls_cert.is_none() {
            return InvalidSetting::err("tls_client_ca", "needs tls_cert and tls_key");
        }
        self.table_config(1, buoy_proto::ActionSpec::Discrete(1))
            .validate()
    }
}
