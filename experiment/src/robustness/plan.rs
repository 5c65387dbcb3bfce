//! What `experiment robustness` trains: π₂ in still water, with domain randomisation and with
//! three switching costs, and π₂ over continuous actions in still water and randomised, each as
//! a config file and one `buoy train` job per seed.

use std::path::{Path, PathBuf};

use buoy_config::Config;

use crate::ExperimentError;
use crate::paper::pipeline::train_job_at;
use crate::paper::plan::{PI2, Plan};
use crate::stages::Job;
use crate::write;

/// The switching costs of the trade-off (0 is the still-water run itself).
pub const PENALTIES: [f64; 3] = [0.5, 2.0, 8.0];
/// The randomised policy's budget, in the budget's steps per run: it learns a harder task
/// (every episode a different world) and must catch up with still water.
pub const RANDOMISED_STEPS: u64 = 3;

/// One trained variant of π₂.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Variant {
    /// Trained in still water (the switching cost 0 of the trade-off too).
    Still,
    /// Trained with `[env.randomize]` on.
    Randomised,
    /// Trained in still water with this switching cost.
    Switch(f64),
    /// Continuous actions (`buoy_config::with_continuous_actions`), trained in still water.
    ContinuousStill,
    /// Continuous actions, trained with `[env.randomize]` on.
    ContinuousRandomised,
}

impl Variant {
    /// Every variant, in training order.
    pub fn all() -> Vec<Variant> {
        let mut v = vec![Variant::Still, Variant::Randomised];
        v.extend(PENALTIES.map(Variant::Switch));
        v.extend([Variant::ContinuousStill, Variant::ContinuousRandomised]);
        v
    }

    /// The name of its config file and run folders (`still`, `randomised`, `switch-<cost>`,
    /// `continuous-still`, `continuous-randomised`).
    pub fn name(self) -> String {
        match self {
            Variant::Still => "still".into(),
            Variant::Randomised => "randomised".into(),
            Variant::Switch(p) => format!("switch-{p}"),
            Variant::ContinuousStill => "continuous-still".into(),
            Variant::ContinuousRandomised => "continuous-randomised".into(),
        }
    }

    /// Its training config: `base` with the variant's one change.
    pub fn config(self, base: &Config) -> Config {
        let mut c = base.clone();
        match self {
            Variant::Still => {}
            Variant::Randomised => c.env.randomize.enabled = true,
            Variant::Switch(p) => c.env.switch_penalty = p,
            Variant::ContinuousStill => buoy_config::with_continuous_actions(&mut c),
            Variant::ContinuousRandomised => {
                buoy_config::with_continuous_actions(&mut c);
                c.env.randomize.enabled = true;
            }
        }
        c
    }

    /// Environment steps per run.
    pub fn steps(self, plan: &Plan) -> u64 {
        match self {
            Variant::Randomised | Variant::ContinuousRandomised => RANDOMISED_STEPS * plan.steps,
            _ => plan.steps,
        }
    }

    /// The run folder of `seed` under the experiment folder `out`.
    pub fn run_dir(self, out: &Path, seed: u64) -> PathBuf {
        out.join("runs").join(format!("{}-s{seed}", self.name()))
    }
}

/// Writes every variant's config under `out` and returns one training job per variant and seed.
pub fn training_jobs(out: &Path, plan: &Plan, base: &Config) -> Result<Vec<Job>, ExperimentError> {
    let mut jobs = Vec::new();
    for v in Variant::all() {
        let name = v.name();
        let cfg_file = out.join(format!("train-{name}.toml"));
        write(&cfg_file, v.config(base).to_toml().as_bytes())?;
        for &seed in &plan.seeds {
            let log = out.join("logs").join(format!("train-{name}-s{seed}.log"));
            jobs.push(train_job_at(
                &v.run_dir(out, seed),
                format!("train π₂ {name} seed {seed}"),
                log,
                &cfg_file,
                v.steps(plan),
                PI2.0,
                PI2.1,
                seed,
            ));
        }
    }
    Ok(jobs)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_variant_changes_one_setting_and_names_its_folder() {
        let base = Config::default();
        let names: Vec<String> = Variant::all().into_iter().map(Variant::name).collect();
        assert_eq!(
            names,
            [
                "still",
                "randomised",
                "switch-0.5",
                "switch-2",
                "switch-8",
                "continuous-still",
                "continuous-randomised"
            ]
        );
        assert_eq!(Variant::Still.config(&base), base);
        let r = Variant::Randomised.config(&base);
        assert!(r.env.randomize.enabled && !base.env.randomize.enabled);
        assert_eq!(Variant::Switch(2.0).config(&base).env.switch_penalty, 2.0);
        let cs = Variant::ContinuousStill.config(&base);
        assert_eq!(cs.env.action_space, buoy_sim::ActionSpace::Continuous);
        assert!(!cs.env.randomize.enabled);
        let cr = Variant::ContinuousRandomised.config(&base);
        assert!(cr.env.randomize.enabled);
        assert_eq!(cr.env.action_space, buoy_sim::ActionSpace::Continuous);
        assert_eq!(cr.sac, cs.sac);
        assert_eq!(
            Variant::Switch(8.0).run_dir(Path::new("x"), 3),
            Path::new("x/runs/switch-8-s3")
        );
    }
}
