//! What an experiment runs: the budget's settings (steps, seeds, dataset and distillation
//! sizes, the training config), saved as `experiment.json` so a rerun continues the same
//! experiment, and where each stage writes.

use std::path::{Path, PathBuf};

use buoy_config::{Config, Preset};
use serde::{Deserialize, Serialize};

use crate::ExperimentError;

/// How much an experiment runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Budget {
    /// Seconds: checks the pipeline end to end; its numbers mean nothing.
    Smoke,
    /// Under 30 minutes on a 2-core machine: 150k steps per run, 3 seeds, the paper's
    /// 160k-transition dataset, 12 short distillation epochs.
    Quick,
    /// Paper scale: 1M steps per run, 5 seeds, 800 + 800 episodes, 20 distillation epochs.
    Full,
}

impl Budget {
    /// Its name (`smoke`, `quick`, `full`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Smoke => "smoke",
            Self::Quick => "quick",
            Self::Full => "full",
        }
    }
}

/// The bonus weights of the paper's sweep.
pub const MUS: [f64; 4] = [1.0, 2.0, 3.0, 5.0];
/// The training environments.
pub const ENVS: [&str; 2] = ["env1", "env2"];
/// π₁: trained in Env1 with μ = 1 (the paper's choice).
pub const PI1: (&str, f64) = ("env1", 1.0);
/// π₂: trained in Env2 with μ = 5.
pub const PI2: (&str, f64) = ("env2", 5.0);

/// What an experiment runs; saved as `experiment.json` so a rerun continues the same one.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// Budget name.
    pub budget: String,
    /// Training seeds (the actors' base seed of each run).
    pub seeds: Vec<u64>,
    /// Environment steps per training run.
    pub steps: u64,
    /// Bonus weights.
    pub mus: Vec<f64>,
    /// Env1 and Env2 episodes each in the winch dataset.
    pub collect_episodes: usize,
    /// Distillation epochs at most.
    pub distill_epochs: usize,
    /// Training windows per distillation epoch at most.
    pub windows_per_epoch: Option<usize>,
    /// The full config every training run uses.
    pub config_toml: String,
    /// The preset the config starts from (`five`, `paper`, …).
    #[serde(default = "default_preset")]
    pub preset: String,
}

fn default_preset() -> String {
    Preset::Five.name().into()
}

impl Plan {
    /// The plan for `budget` with `opts`' overrides.
    pub fn new(opts: &PaperOptions) -> Result<Self, ExperimentError> {
        let mut cfg = Config::load_over(opts.preset.config(), opts.config.as_deref())?;
        // Episode statistics often enough that every training curve has many points.
        cfg.actor.report_every_ms = cfg.actor.report_every_ms.min(250);
        let (steps, seeds, collect_episodes, distill_epochs, windows_per_epoch) = match opts.budget
        {
            Budget::Smoke => {
                // Tiny networks and frequent logs so that every curve has points.
                cfg.sac.hidden = vec![16, 16];
                cfg.sac.batch_size = 16;
                cfg.train.envs_per_actor = 2;
                cfg.train.learning_starts = 100;
                cfg.train.updates_per_step = 0.5;
                cfg.train.ratio_slack = 500;
                cfg.learner.log_every = 20;
                cfg.learner.eval_every = 100;
                cfg.learner.checkpoint_every = 200;
                cfg.learner.eval.episodes = 1;
                cfg.actor.report_every_ms = 50;
                (4_000, 1, 3, 1, Some(200))
            }
            Budget::Quick => {
                cfg.learner.eval_every = 250;
                (150_000, 3, 800, 12, Some(50_000))
            }
            Budget::Full => (1_000_000, 5, 800, 20, None),
        };
        let steps = opts.steps.unwrap_or(steps);
        let seeds = opts.seeds.unwrap_or(seeds);
        cfg.learner.max_env_steps = Some(steps);
        cfg.validate()?;
        Ok(Self {
            budget: opts.budget.name().to_string(),
            seeds: (1..=seeds).collect(),
            steps,
            mus: MUS.to_vec(),
            collect_episodes,
            distill_epochs,
            windows_per_epoch,
            config_toml: cfg.to_toml(),
            preset: opts.preset.name().into(),
        })
    }

    /// The config the runs use.
    pub fn config(&self) -> Result<Config, ExperimentError> {
        Ok(Config::from_toml_over(
            Config::default(),
            &self.config_toml,
            "experiment.json",
        )?)
    }
}

/// The run folder of one training setting.
pub fn run_dir(out: &Path, env: &str, mu: f64, seed: u64) -> PathBuf {
    out.join("runs").join(format!("{env}-mu{mu}-s{seed}"))
}

/// The run folder of π₂ over continuous actions (Env2, μ = 5, the `continuous` preset's
/// changes over the plan's config), trained beside the sweep for the tracking section.
pub fn continuous_run_dir(out: &Path, seed: u64) -> PathBuf {
    out.join("runs")
        .join(format!("continuous-{}-mu{}-s{seed}", PI2.0, PI2.1))
}

/// The folder the winch stages write.
pub fn winch_dir(out: &Path) -> PathBuf {
    out.join("winch")
}

/// The current the closed loop is run under a second time (units/s, flowing east), with the
/// buoy's policy and the winch model both trained in still water.
pub const CLOSED_LOOP_CURRENT: f64 = 0.2;

/// The `[env]` override of that run (`buoy eval --config`).
pub fn closed_loop_current_toml() -> String {
    format!(
        "# The closed loop under a current (the policy and the winch model trained in still water).\n\
         [env.disturbance]\ncurrent_speed = {CLOSED_LOOP_CURRENT:?}\ncurrent_heading = 0.0\n"
    )
}

/// What `experiment paper` is asked to run.
#[derive(Clone, Debug)]
pub struct PaperOptions {
    /// The budget.
    pub budget: Budget,
    /// Training seeds per setting (overrides the budget's).
    pub seeds: Option<u64>,
    /// Environment steps per training run (overrides the budget's).
    pub steps: Option<u64>,
    /// Training runs at a time (default: the number of cores).
    pub jobs: Option<usize>,
    /// Output folder (default: `runs/experiment-paper-<budget>`).
    pub out: Option<PathBuf>,
    /// TOML config merged over the preset for every training run.
    pub config: Option<PathBuf>,
    /// The preset the training config starts from (`default`: the bonus capped at 10 steps;
    /// `paper`: the paper's uncapped reward and lr 1e-4).
    pub preset: Preset,
    /// The `buoy` binary the stages run.
    pub exe: PathBuf,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn opts(preset: Preset) -> PaperOptions {
        PaperOptions {
            budget: Budget::Quick,
            seeds: None,
            steps: None,
            jobs: None,
            out: None,
            config: None,
            preset,
            exe: PathBuf::from("buoy"),
        }
    }

    #[test]
    fn the_paper_preset_trains_on_the_uncapped_reward_and_the_plan_says_so() {
        let paper = Plan::new(&opts(Preset::Paper)).expect("plan");
        let cfg = paper.config().expect("config");
        assert_eq!(paper.preset, "paper");
        assert_eq!(cfg.env.bonus_cap, None);
        assert_eq!(cfg.sac.lr, 1e-4);
        let default = Plan::new(&opts(Preset::Five)).expect("plan");
        assert_eq!(default.preset, "five");
        assert_eq!(default.config().expect("config").env.bonus_cap, Some(10));
        // A different preset is a different experiment: the same --out refuses it.
        assert_ne!(paper, default);
        // Plans written before the preset was recorded read as the five-action one they ran.
        let mut v = serde_json::to_value(&default).expect("json");
        v.as_object_mut().expect("object").remove("preset");
        let old: Plan = serde_json::from_value(v).expect("old plan");
        assert_eq!(old, default);
    }
}
