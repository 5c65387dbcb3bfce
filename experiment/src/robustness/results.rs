//! What `experiment robustness` measured: every score, the switching trade-off, the claims, and
//! the means the claims, figures and tables are read from; written as `results.json` and CSV.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use buoy_learner::eval::EvalReport;
use serde::Serialize;

use super::grid::{Condition, Factor, Group};
use crate::paper::results::Claim;
use crate::{ExperimentError, io, write};

/// One controller under one condition.
#[derive(Clone, Debug, Serialize)]
pub struct Score {
    /// The controller.
    pub controller: Group,
    /// The training seed (0 for the scripted controllers).
    pub seed: u64,
    /// The condition's factor.
    pub factor: Factor,
    /// Its level.
    pub level: f64,
    /// Its heading.
    pub heading: f64,
    /// path1 tracking error.
    pub path1: f64,
    /// path2 tracking error.
    pub path2: f64,
    /// Mean tracking error of the seeded Env2 episodes.
    pub env2: f64,
    /// Mean of the three: the figure the claims and figures use.
    pub error: f64,
    /// Mean action-switch rate over the three.
    pub switch_rate: f64,
}

impl Score {
    /// `controller`'s evaluation `r` under `c`.
    pub fn of(controller: Group, seed: u64, c: &Condition, r: &EvalReport) -> Self {
        let switch_rate =
            (r.path1.action_switch_rate + r.path2.action_switch_rate + r.env2.action_switch_rate)
                / 3.0;
        Score {
            controller,
            seed,
            factor: c.factor,
            level: c.level,
            heading: c.heading,
            path1: r.path1_error,
            path2: r.path2_error,
            env2: r.env2.tracking_error,
            error: (r.path1_error + r.path2_error + r.env2.tracking_error) / 3.0,
            switch_rate,
        }
    }
}

/// One point of the switching trade-off.
#[derive(Clone, Debug, Serialize)]
pub struct SwitchPoint {
    /// The controller (`π₂, cost c` or a scripted one).
    pub controller: String,
    /// Its switching cost (scripted: none).
    pub penalty: Option<f64>,
    /// Mean tracking error (path1, path2, Env2), mean over the seeds.
    pub error: f64,
    /// Mean action-switch rate, mean over the seeds.
    pub switch_rate: f64,
    /// Standard deviation of `error` over the seeds (0 for one).
    pub error_sd: f64,
    /// Standard deviation of `switch_rate` over the seeds.
    pub switch_rate_sd: f64,
    /// Seeds (learned policies; 1 for a scripted controller).
    pub seeds: usize,
}

impl SwitchPoint {
    /// π₂ trained with switching cost `penalty`, from its seeds' `(error, switch rate)`.
    pub fn learned(penalty: f64, runs: &[(f64, f64)]) -> Self {
        let e: Vec<f64> = runs.iter().map(|r| r.0).collect();
        let w: Vec<f64> = runs.iter().map(|r| r.1).collect();
        Self {
            controller: format!("π₂, cost {penalty}"),
            penalty: Some(penalty),
            error: buoy_base::stats::mean(&e),
            switch_rate: buoy_base::stats::mean(&w),
            error_sd: sd(&e),
            switch_rate_sd: sd(&w),
            seeds: runs.len(),
        }
    }

    /// A scripted controller's still-water score.
    pub fn scripted(group: Group, s: &Score) -> Self {
        Self {
            controller: group.label().into(),
            penalty: None,
            error: s.error,
            switch_rate: s.switch_rate,
            error_sd: 0.0,
            switch_rate_sd: 0.0,
            seeds: 1,
        }
    }
}

/// Sample standard deviation (0 for fewer than two values).
pub fn sd(v: &[f64]) -> f64 {
    if v.len() < 2 {
        return 0.0;
    }
    let m = buoy_base::stats::mean(v);
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
}

/// Everything `experiment robustness` measured.
#[derive(Clone, Debug, Serialize)]
pub struct RobustnessResults {
    /// Budget name.
    pub budget: String,
    /// The preset the training config started from.
    pub preset: String,
    /// Training seeds.
    pub seeds: Vec<u64>,
    /// Environment steps per training run.
    pub steps: u64,
    /// What the learned policies see beside the observation (`[env.policy_input]`).
    pub policy_input: buoy_sim::PolicyInputConfig,
    /// Seeded Env2 episodes per evaluation.
    pub episodes: usize,
    /// The grid.
    pub conditions: Vec<Condition>,
    /// Every controller × seed × condition.
    pub scores: Vec<Score>,
    /// The switching trade-off.
    pub switching: Vec<SwitchPoint>,
    /// The claims.
    pub claims: Vec<Claim>,
    /// Wall seconds per stage.
    pub stage_seconds: BTreeMap<String, f64>,
}

/// Mean error of `group` under `factor` at `level` (every heading, every seed); `None` when
/// nothing was scored there.
pub fn mean_of(scores: &[Score], group: Group, factor: Factor, level: f64) -> Option<f64> {
    mean_where(scores, |s| {
        s.controller == group && s.factor == factor && s.level == level
    })
}

/// Mean error of the scores `keep` keeps (none: `None`).
fn mean_where(scores: &[Score], keep: impl Fn(&Score) -> bool) -> Option<f64> {
    let v: Vec<f64> = scores.iter().filter(|s| keep(s)).map(|s| s.error).collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// Mean error of `group` in a current of `speed` from `heading` (still water at speed 0).
pub fn current_mean(scores: &[Score], group: Group, speed: f64, heading: f64) -> Option<f64> {
    if speed == 0.0 {
        return mean_of(scores, group, Factor::Still, 0.0);
    }
    mean_where(scores, |s| {
        s.controller == group
            && s.factor == Factor::Current
            && s.level == speed
            && s.heading == heading
    })
}

/// `data/robustness.csv` (every score) and `data/switching.csv` (the trade-off).
pub fn write_data(r: &RobustnessResults, out: &Path) -> Result<(), ExperimentError> {
    let data = out.join("data");
    std::fs::create_dir_all(&data).map_err(io(&data))?;
    let mut csv =
        String::from("controller,seed,factor,level,heading,path1,path2,env2,error,switch_rate\n");
    for s in &r.scores {
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{}",
            s.controller.label(),
            s.seed,
            s.factor,
            s.level,
            s.heading,
            s.path1,
            s.path2,
            s.env2,
            s.error,
            s.switch_rate
        );
    }
    write(&data.join("robustness.csv"), csv.as_bytes())?;
    let mut csv =
        String::from("controller,penalty,seeds,error,error_sd,switch_rate,switch_rate_sd\n");
    for p in &r.switching {
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{}",
            p.controller,
            p.penalty.map_or(String::new(), |v| v.to_string()),
            p.seeds,
            p.error,
            p.error_sd,
            p.switch_rate,
            p.switch_rate_sd
        );
    }
    write(&data.join("switching.csv"), csv.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn score(controller: Group, factor: Factor, level: f64, heading: f64, error: f64) -> Score {
        Score {
            controller,
            seed: 1,
            factor,
            level,
            heading,
            path1: error,
            path2: error,
            env2: error,
            error,
            switch_rate: 0.5,
        }
    }

    #[test]
    fn means_pick_the_group_factor_level_and_heading() {
        let scores = [
            score(Group::StillPi2, Factor::Still, 0.0, 0.0, 0.02),
            score(Group::StillPi2, Factor::Current, 0.3, 0.0, 0.04),
            score(Group::StillPi2, Factor::Current, 0.3, 1.0, 0.08),
            score(Group::Mpc, Factor::Current, 0.3, 0.0, 1.0),
        ];
        assert_eq!(
            mean_of(&scores, Group::StillPi2, Factor::Current, 0.3),
            Some(0.06)
        );
        assert_eq!(current_mean(&scores, Group::StillPi2, 0.3, 1.0), Some(0.08));
        assert_eq!(current_mean(&scores, Group::StillPi2, 0.0, 1.0), Some(0.02));
        assert_eq!(mean_of(&scores, Group::Greedy, Factor::Still, 0.0), None);
        let p = SwitchPoint::learned(2.0, &[(0.1, 0.4), (0.3, 0.6)]);
        assert_eq!((p.error, p.switch_rate, p.seeds), (0.2, 0.5, 2));
        assert!((p.error_sd - 0.02f64.sqrt()).abs() < 1e-12, "{p:?}");
        assert_eq!(p.controller, "π₂, cost 2");
    }
}
