//! The system's TOML config file: one section per component, every field defaulted.

use std::path::Path;

use buoy_replay::ReplayServerConfig;
use buoy_sim::EnvConfig;
use serde::{Deserialize, Serialize};

use crate::usage;

/// The whole config file. Sections are added as components arrive.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// The environment (`shared/docs/environment.md`).
    pub env: EnvConfig,
    /// The replay server.
    pub replay: ReplayServerConfig,
}

impl Config {
    /// Loads `path` (or the defaults without one) and validates it; failures are usage errors.
    pub fn load(path: Option<&Path>) -> anyhow::Result<Self> {
        let Some(path) = path else {
            return Ok(Self::default());
        };
        let text = std::fs::read_to_string(path)
            .map_err(|e| usage(format!("cannot read config {}: {e}", path.display())))?;
        let cfg: Self = toml::from_str(&text)
            .map_err(|e| usage(format!("config {}: {}", path.display(), e.message())))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every section.
    pub fn validate(&self) -> anyhow::Result<()> {
        self.env.validate().map_err(|e| usage(e.to_string()))?;
        self.replay.validate().map_err(|e| usage(e.to_string()))?;
        self.replay
            .table_config(self.env.policy_obs_dim(), buoy_sim::NUM_ACTIONS as u32)
            .validate()
            .map_err(|e| usage(e.to_string()))
    }
}
