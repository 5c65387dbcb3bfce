//! Every controller scored under every condition of the grid: the learned policies from their
//! saved best checkpoints, the scripted ones on the environment's own observations; and the
//! switching trade-off in still water.

use std::path::Path;
use std::sync::Arc;

use buoy_learner::eval::{EvalConfig, EvalReport, evaluate_controller, evaluate_runner};
use buoy_learner::saved::SavedPolicy;
use buoy_sim::controllers::{ControllerKind, MpcController};
use buoy_sim::{ActionSpace, EnvConfig};

use super::grid::{Condition, Factor, Group, conditions};
use super::plan::{PENALTIES, Variant};
use super::results::{Score, SwitchPoint};
use crate::ExperimentError;

/// Scores controllers under conditions: the base environment, the evaluation and MPC's
/// horizon.
pub struct Scorer<'a> {
    /// The training environment (its disturbance replaced per condition).
    pub base: &'a EnvConfig,
    /// The episodes of each evaluation.
    pub eval: EvalConfig,
    /// MPC's look-ahead.
    pub horizon: usize,
}

impl Scorer<'_> {
    /// The base environment under `c`, acting with `actions`.
    fn env(&self, c: &Condition, actions: ActionSpace) -> Arc<EnvConfig> {
        let mut e = self.base.clone();
        e.disturbance = c.disturbance;
        e.action_space = actions;
        Arc::new(e)
    }

    fn failed(what: String, c: &Condition, e: &dyn std::error::Error) -> ExperimentError {
        ExperimentError::Evaluation {
            what: format!("{what} under {}", c.describe()),
            problem: buoy_base::Chain(e).to_string(),
        }
    }

    /// A saved policy under `c`, acting in its own action space.
    fn policy(
        &self,
        p: &SavedPolicy,
        what: &str,
        c: &Condition,
    ) -> Result<EvalReport, ExperimentError> {
        evaluate_runner(&self.env(c, p.env.action_space), &self.eval, &p.runner)
            .map_err(|e| Self::failed(what.into(), c, &e))
    }

    /// Every scripted controller under `c`, each in the action space it acts in.
    fn scripted(&self, c: &Condition) -> Result<Vec<Score>, ExperimentError> {
        let mut out = Vec::new();
        for group in [Group::Mpc, Group::MpcTold, Group::Greedy, Group::Cem] {
            let Some(kind) = group.kind() else { continue };
            let env = self.env(c, kind.config(self.base).action_space);
            let horizon = kind.plans().then_some(match kind {
                ControllerKind::Mpc => self.horizon,
                _ => kind.default_horizon(),
            });
            let failed = |e: &dyn std::error::Error| Self::failed(group.label().into(), c, e);
            let mut ctl = if group == Group::MpcTold {
                let current = c.disturbance.mean_current();
                Box::new(MpcController::with_current(&env, self.horizon, current))
            } else {
                kind.build(&env, 1, horizon).map_err(|e| failed(&e))?
            };
            let r = evaluate_controller(&env, &self.eval, ctl.as_mut()).map_err(|e| failed(&e))?;
            out.push(Score::of(group, 0, c, &r));
        }
        Ok(out)
    }

    /// Every controller × seed × condition of `grid`: the learned policies from the run folders
    /// under `out`, then the scripted controllers.
    pub fn grid(
        &self,
        out: &Path,
        seeds: &[u64],
        grid: &[Condition],
    ) -> Result<Vec<Score>, ExperimentError> {
        let mut scores = Vec::new();
        for (group, variant) in Group::LEARNED {
            for &seed in seeds {
                let p = SavedPolicy::load(&variant.run_dir(out, seed))?;
                let what = format!("{} seed {seed}", group.label());
                for c in grid {
                    scores.push(Score::of(group, seed, c, &self.policy(&p, &what, c)?));
                }
            }
        }
        for c in grid {
            scores.extend(self.scripted(c)?);
        }
        Ok(scores)
    }

    /// The switching trade-off in still water: the still-water π₂ (cost 0, from `scores`), π₂
    /// trained with each cost, and the scripted controllers.
    pub fn trade_off(
        &self,
        out: &Path,
        seeds: &[u64],
        scores: &[Score],
    ) -> Result<Vec<SwitchPoint>, ExperimentError> {
        let still = &conditions()[0];
        let mut points = Vec::new();
        let cost0: Vec<(f64, f64)> = scores
            .iter()
            .filter(|s| s.controller == Group::StillPi2 && s.factor == Factor::Still)
            .map(|s| (s.error, s.switch_rate))
            .collect();
        if !cost0.is_empty() {
            points.push(SwitchPoint::learned(0.0, &cost0));
        }
        for p in PENALTIES {
            let mut runs = Vec::new();
            for &seed in seeds {
                let policy = SavedPolicy::load(&Variant::Switch(p).run_dir(out, seed))?;
                let what = format!("π₂ with switching cost {p}, seed {seed}");
                let s = Score::of(
                    Group::StillPi2,
                    seed,
                    still,
                    &self.policy(&policy, &what, still)?,
                );
                runs.push((s.error, s.switch_rate));
            }
            points.push(SwitchPoint::learned(p, &runs));
        }
        for group in [Group::Mpc, Group::Greedy] {
            if let Some(s) = scores
                .iter()
                .find(|s| s.controller == group && s.factor == Factor::Still)
            {
                points.push(SwitchPoint::scripted(group, s));
            }
        }
        Ok(points)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scripted_controllers_are_scored_under_the_condition() {
        let base = EnvConfig::default();
        let scorer = Scorer {
            base: &base,
            eval: EvalConfig {
                episodes: 1,
                seed: 3,
                ..EvalConfig::default()
            },
            horizon: 1,
        };
        let g = conditions();
        let still = scorer.scripted(&g[0]).expect("still");
        let current = scorer.scripted(&g[16]).expect("current");
        let groups: Vec<Group> = still.iter().map(|s| s.controller).collect();
        assert_eq!(
            groups,
            [Group::Mpc, Group::MpcTold, Group::Greedy, Group::Cem]
        );
        // In still water MPC told the current (none) is MPC; in a current, they differ.
        assert_eq!(still[0].error, still[1].error);
        assert_ne!(current[0].error, current[1].error);
        assert!(current[2].error > still[2].error, "{current:?} {still:?}");
        // CEM acts on the disc and tracks better than greedy on the five actions.
        assert!(still[3].error < still[2].error, "{still:?}");
    }
}
