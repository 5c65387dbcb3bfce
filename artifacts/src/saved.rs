//! A saved policy ready to run: the policy network of a checkpoint with the environment and
//! evaluation settings of the run that trained it (its `config.toml`), for everything that
//! drives a trained policy (`buoy eval`, `buoy collect`, the experiments).

use std::path::Path;
use std::sync::Arc;

use buoy_model::PolicyRunner;
use buoy_sim::EnvConfig;
use serde::Deserialize;

use crate::EvalConfig;
use crate::folder::{CheckpointError, PolicyFiles, load_policy};

/// A loaded policy.
pub struct SavedPolicy {
    /// What was read.
    pub files: PolicyFiles,
    /// The policy network.
    pub runner: PolicyRunner,
    /// The environment it was trained for (`[env]` of its run).
    pub env: Arc<EnvConfig>,
    /// The evaluation its learner ran (`[learner.eval]`).
    pub eval: EvalConfig,
}

/// The sections of a run's config that a saved policy needs; the rest is ignored.
#[derive(Deserialize)]
struct RunConfig {
    #[serde(default)]
    env: EnvConfig,
    #[serde(default)]
    learner: LearnerSection,
}

#[derive(Default, Deserialize)]
struct LearnerSection {
    #[serde(default)]
    eval: EvalConfig,
}

impl SavedPolicy {
    /// Loads the policy `path` names (a run folder, a checkpoint or a `best/` folder; see
    /// [`load_policy`]) and checks that the network fits its environment.
    pub fn load(path: &Path) -> Result<Self, CheckpointError> {
        let files = load_policy(path)?;
        let invalid = |reason: String| CheckpointError::Invalid {
            path: files.dir.clone(),
            reason,
        };
        let cfg: RunConfig =
            toml::from_str(&files.config_toml).map_err(|e| invalid(format!("config.toml: {e}")))?;
        cfg.env
            .validate()
            .map_err(|e| invalid(format!("config.toml: {e}")))?;
        let runner = PolicyRunner::from_bytes(&files.policy).map_err(|e| invalid(e.to_string()))?;
        let env = Arc::new(cfg.env);
        if runner.config().input != env.policy_obs_dim() {
            return Err(invalid(format!(
                "the policy takes {} inputs but its config's environment gives {}",
                runner.config().input,
                env.policy_obs_dim()
            )));
        }
        Ok(Self {
            files,
            runner,
            env,
            eval: cfg.learner.eval,
        })
    }
}
