//! The system's TOML config file: one section per component, every field defaulted.
//!
//! Layers, later ones winning: the preset (`--preset`), the config file, `BUOY_*` environment
//! variables bound to flags, and flags. The file is merged key by key over the preset, so a
//! file that sets only `[sac] lr` keeps the preset's other choices.

use std::path::{Path, PathBuf};

use buoy_actor::ActorConfig;
use buoy_learner::{LearnerConfig, SacConfig};
use buoy_replay::ReplayServerConfig;
use buoy_sim::EnvConfig;
use serde::{Deserialize, Serialize};

use crate::usage;

/// `[train]`: the embedded `buoy train` job.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    /// Actors started inside the process.
    pub actors: usize,
    /// Environment copies per actor.
    pub envs_per_actor: usize,
    /// Training budget: environment steps of all actors together.
    pub env_steps: u64,
    /// SAC updates per environment step (sets the replay's samples-per-insert to
    /// `updates_per_step × batch_size`).
    pub updates_per_step: f64,
    /// Random-action transitions collected before learning starts (the replay's `min_size`).
    pub learning_starts: u64,
    /// How far actors may run ahead of the update ratio, in transitions.
    pub ratio_slack: u64,
    /// Folder that run folders are created in.
    pub runs_dir: PathBuf,
    /// Base seed of the actors' environments.
    pub seed: u64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            actors: 2,
            envs_per_actor: 8,
            env_steps: 400_000,
            updates_per_step: 0.0625,
            learning_starts: 2000,
            ratio_slack: 4096,
            runs_dir: PathBuf::from("runs"),
            seed: 1,
        }
    }
}

impl TrainConfig {
    fn validate(&self) -> Result<(), String> {
        if self.actors == 0 || self.actors > 64 {
            return Err("train.actors must be in 1..=64".into());
        }
        if self.envs_per_actor == 0 {
            return Err("train.envs_per_actor must be at least 1".into());
        }
        if !(self.updates_per_step > 0.0 && self.updates_per_step.is_finite()) {
            return Err("train.updates_per_step must be positive".into());
        }
        if self.env_steps == 0 || self.ratio_slack == 0 {
            return Err("train.env_steps and train.ratio_slack must be at least 1".into());
        }
        Ok(())
    }
}

/// The whole config file.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// The environment (`shared/docs/environment.md`).
    pub env: EnvConfig,
    /// The replay server.
    pub replay: ReplayServerConfig,
    /// Discrete SAC.
    pub sac: SacConfig,
    /// The learner process.
    pub learner: LearnerConfig,
    /// An actor process.
    pub actor: ActorConfig,
    /// The embedded training job.
    pub train: TrainConfig,
    /// Distilling the winch transformer.
    pub distill: buoy_winch::DistillConfig,
}

/// Named starting points for the config.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Preset {
    /// The paper's reward (uncapped streak bonus, μ = 1) and hyperparameters (γ 0.99,
    /// lr 1e-4, batch 64).
    Paper,
    /// The fastest configuration found that meets the targets (see the README).
    Default,
}

impl Preset {
    /// The config this preset starts from.
    pub fn config(self) -> Config {
        let mut c = Config::default();
        match self {
            Preset::Paper => {
                c.sac.lr = 1e-4;
                c.sac.batch_size = 64;
                c.sac.gamma = 0.99;
            }
            Preset::Default => {
                c.sac.lr = 1e-3;
                c.sac.adam_eps = 1e-4;
                c.sac.batch_size = 64;
                c.sac.target_entropy_ratio = 0.5;
                c.env.bonus_cap = Some(10);
                c.learner.eval_every = 500;
            }
        }
        c
    }
}

/// Overlays `top` on `base`, table by table.
fn merge(base: &mut toml::Value, top: toml::Value) {
    match (base, top) {
        (toml::Value::Table(b), toml::Value::Table(t)) => {
            for (k, v) in t {
                match b.get_mut(&k) {
                    Some(slot) => merge(slot, v),
                    None => {
                        b.insert(k, v);
                    }
                }
            }
        }
        (slot, v) => *slot = v,
    }
}

impl Config {
    /// Loads `path` (or the defaults without one) and validates it; failures are usage errors.
    pub fn load(path: Option<&Path>) -> anyhow::Result<Self> {
        Self::load_over(Self::default(), path)
    }

    /// Loads `path` merged over `base` and validates the result.
    pub fn load_over(base: Self, path: Option<&Path>) -> anyhow::Result<Self> {
        let Some(path) = path else {
            base.validate()?;
            return Ok(base);
        };
        let text = std::fs::read_to_string(path)
            .map_err(|e| usage(format!("cannot read config {}: {e}", path.display())))?;
        let cfg = Self::from_toml_over(base, &text)
            .map_err(|e| usage(format!("config {}: {e}", path.display())))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Parses `text` merged over `base` (no validation).
    pub fn from_toml_over(base: Self, text: &str) -> Result<Self, String> {
        let top: toml::Value =
            toml::from_str(text).map_err(|e: toml::de::Error| e.message().to_string())?;
        let mut merged = toml::Value::try_from(&base).map_err(|e| e.to_string())?;
        merge(&mut merged, top);
        merged
            .try_into()
            .map_err(|e: toml::de::Error| e.message().to_string())
    }

    /// The config as TOML (what a run folder's `config.toml` holds).
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_default()
    }

    /// Checks every section.
    pub fn validate(&self) -> anyhow::Result<()> {
        self.env.validate().map_err(|e| usage(e.to_string()))?;
        self.replay.validate().map_err(|e| usage(e.to_string()))?;
        self.replay
            .table_config(self.env.policy_obs_dim(), buoy_sim::NUM_ACTIONS as u32)
            .validate()
            .map_err(|e| usage(e.to_string()))?;
        self.sac
            .validate()
            .map_err(|e| usage(format!("[sac] {e}")))?;
        self.learner.validate().map_err(usage)?;
        self.actor.validate().map_err(|e| usage(e.to_string()))?;
        self.train.validate().map_err(usage)?;
        self.distill.validate().map_err(|e| usage(e.to_string()))?;
        Ok(())
    }
}
