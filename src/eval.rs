//! `buoy eval`: the learner's evaluation for any saved policy.

use std::sync::Arc;

use std::path::Path;

use buoy_learner::checkpoint::{PolicyFiles, load_policy};
use buoy_learner::eval::{EvalConfig, evaluate};
use buoy_model::PolicyRunner;
use buoy_sim::EnvConfig;

use crate::cli::EvalArgs;
use crate::config::Config;
use crate::usage;

/// A saved policy ready to run: its files, the run's config, the network and environment.
pub struct SavedPolicy {
    /// What was read.
    pub files: PolicyFiles,
    /// The run's config.
    pub cfg: Config,
    /// The policy network.
    pub runner: PolicyRunner,
    /// The environment it was trained for.
    pub env: Arc<EnvConfig>,
}

impl SavedPolicy {
    /// Loads the policy `path` names (see `load_policy`); every problem is a usage error.
    pub fn load(path: &Path) -> anyhow::Result<Self> {
        let files = load_policy(path).map_err(|e| usage(e.to_string()))?;
        let cfg = Config::from_toml_over(Config::default(), &files.config_toml)
            .map_err(|e| usage(format!("{}/config.toml: {e}", files.dir.display())))?;
        let runner = PolicyRunner::from_bytes(&files.policy)
            .map_err(|e| usage(format!("{}: {e}", files.dir.display())))?;
        let env = Arc::new(cfg.env.clone());
        if runner.config().input != env.policy_obs_dim() {
            return Err(usage(format!(
                "the policy takes {} inputs but its config's environment gives {}",
                runner.config().input,
                env.policy_obs_dim()
            )));
        }
        Ok(Self {
            files,
            cfg,
            runner,
            env,
        })
    }
}

/// Runs `buoy eval`.
pub fn run(args: &EvalArgs) -> anyhow::Result<()> {
    // Inference as the learner's evaluator runs it.
    buoy_model::flush_denormals_to_zero();
    let SavedPolicy {
        files,
        cfg,
        runner,
        env,
    } = SavedPolicy::load(&args.checkpoint)?;
    let mut eval = cfg.learner.eval.clone();
    if let Some(n) = args.episodes {
        eval.episodes = n;
    }
    let eval: EvalConfig = eval;
    let r = evaluate(&env, &eval, |obs, rows| runner.greedy(obs, rows))
        .map_err(|e| anyhow::anyhow!(e))?;
    if args.json {
        let mut v = serde_json::to_value(&r)?;
        if let Some(o) = v.as_object_mut() {
            o.insert("checkpoint".into(), files.dir.display().to_string().into());
            o.insert("policy_version".into(), runner.version().into());
            o.insert("episodes".into(), eval.episodes.into());
        }
        println!("{v}");
    } else {
        println!(
            "policy            {} (version {})",
            files.dir.display(),
            runner.version()
        );
        println!(
            "path1             tracking error {:.4}  settled {:.4}",
            r.path1_error, r.path1.settled_error
        );
        println!(
            "path2             tracking error {:.4}  settled {:.4}",
            r.path2_error, r.path2.settled_error
        );
        println!(
            "env1 ({} seeds)   settled error {:.4}  hit rate {:.3}",
            eval.episodes, r.env1_settled_error, r.env1.hit_rate
        );
        println!(
            "env2 ({} seeds)   settled error {:.4}  hit rate {:.3}",
            eval.episodes, r.env2_settled_error, r.env2_hit_rate
        );
    }
    Ok(())
}
