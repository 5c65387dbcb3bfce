//! The experiment's results: every table the report states, the claims checked, the
//! figures drawn; `results.json` is this, serialised.

use std::collections::BTreeMap;

use buoy_winch::Scores;
use buoy_winch::collab::CollabPath;
use serde::{Deserialize, Serialize};

use super::plan::Plan;

/// Mean and sample standard deviation over seeds.
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct Stat {
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation (0 for one value).
    pub sd: f64,
    /// Values.
    pub n: usize,
}

impl Stat {
    /// `mean ± sd` with `digits` decimals (the mean alone for one value, – for none).
    pub fn pm(&self, digits: usize) -> String {
        if !self.mean.is_finite() {
            return "–".into();
        }
        if self.n > 1 {
            format!("{:.digits$} ± {:.digits$}", self.mean, self.sd)
        } else {
            format!("{:.digits$}", self.mean)
        }
    }

    /// Of `xs` (non-finite values dropped).
    pub fn of(xs: &[f64]) -> Self {
        let v: Vec<f64> = xs.iter().copied().filter(|x| x.is_finite()).collect();
        let n = v.len();
        if n == 0 {
            return Self {
                mean: f64::NAN,
                sd: f64::NAN,
                n,
            };
        }
        let mean = v.iter().sum::<f64>() / n as f64;
        let sd = if n > 1 {
            (v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
        } else {
            0.0
        };
        Self { mean, sd, n }
    }
}

/// One training run of the sweep.
#[derive(Clone, Debug, Serialize)]
pub struct RunRow {
    /// Training environment.
    pub env: String,
    /// Bonus weight.
    pub mu: f64,
    /// Seed.
    pub seed: u64,
    /// Mean episode Σ r_base over the first 10 % of the logged training windows.
    pub train_base_first10: f64,
    /// … over the last 10 %.
    pub train_base_last10: f64,
    /// Mean episode Σ r^B over the last 10 %.
    pub train_bonus_last10: f64,
    /// Mean episode Σ r_rope over the last 10 %.
    pub train_rope_last10: f64,
    /// Mean greedy-evaluation Σ r_base (seeded episodes of the training environment) over the
    /// last 30 % of the evaluations.
    pub eval_base_last30: f64,
    /// The best policy's path1 tracking error.
    pub path1: f64,
    /// The best policy's path2 tracking error.
    pub path2: f64,
    /// The last policy's path1 tracking error (no selection on the paths).
    pub final_path1: f64,
    /// The last policy's path2 tracking error.
    pub final_path2: f64,
    /// Environment steps trained.
    pub env_steps: u64,
    /// SAC updates.
    pub updates: u64,
    /// Wall time of the run.
    pub wall_s: f64,
}

/// One setting (env, μ) over its seeds.
#[derive(Clone, Debug, Serialize)]
pub struct SweepRow {
    /// Training environment.
    pub env: String,
    /// Bonus weight.
    pub mu: f64,
    /// See [`RunRow`].
    pub train_base_first10: Stat,
    /// See [`RunRow`].
    pub train_base_last10: Stat,
    /// See [`RunRow`].
    pub train_bonus_last10: Stat,
    /// See [`RunRow`].
    pub train_rope_last10: Stat,
    /// See [`RunRow`].
    pub eval_base_last30: Stat,
    /// See [`RunRow`].
    pub path1: Stat,
    /// See [`RunRow`].
    pub path2: Stat,
    /// See [`RunRow`].
    pub final_path1: Stat,
    /// See [`RunRow`].
    pub final_path2: Stat,
}

/// Interval statistics of one normalised reward component.
#[derive(Clone, Debug, Serialize)]
pub struct Component {
    /// r_base, r^B or r_rope.
    pub name: String,
    /// Interquartile range of the normalised values over the whole run (mean over seeds).
    pub iqr_whole: f64,
    /// … over the last 10 % of the run.
    pub iqr_last10: f64,
    /// Median of the normalised values over the whole run (mean over seeds).
    pub median_whole: f64,
    /// … over the first 10 % of the run.
    pub median_first10: f64,
    /// … over the last 10 %.
    pub median_last10: f64,
    /// Mean raw per-episode sum over the last 10 % (mean over seeds).
    pub raw_last10: f64,
}

/// The reward components of one policy's training runs.
#[derive(Clone, Debug, Serialize)]
pub struct Components {
    /// π₁ or π₂.
    pub policy: String,
    /// Training environment.
    pub env: String,
    /// Bonus weight.
    pub mu: f64,
    /// r_base, r^B, r_rope.
    pub parts: Vec<Component>,
}

/// Tracking errors of one controller on one path.
#[derive(Clone, Debug, Serialize)]
pub struct TrackingRow {
    /// path1 or path2.
    pub path: String,
    /// π₁, π₂, mpc or greedy.
    pub controller: String,
    /// Mean tracking error over the seeds' policies (one value for a scripted controller).
    pub error: Stat,
    /// Per seed.
    pub per_seed: Vec<f64>,
}

/// The distillation report as `buoy distill` writes it (the fields used here).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct DistillView {
    /// Epochs run.
    pub epochs: usize,
    /// The epoch kept.
    pub best_epoch: usize,
    /// (epoch, training loss, validation loss).
    pub curve: Vec<(usize, f64, f64)>,
    /// Training split.
    pub train: Scores,
    /// Validation split.
    pub val: Scores,
    /// Held-out paths.
    pub heldout: BTreeMap<String, Scores>,
    /// Training wall time.
    pub wall_s: f64,
}

/// The winch section.
#[derive(Clone, Debug, Serialize)]
pub struct Winch {
    /// Transitions in the dataset per source.
    pub rows: BTreeMap<String, u64>,
    /// The distillation.
    pub distill: DistillView,
    /// The collaborative run per path.
    pub collab: Vec<CollabPath>,
    /// The current (units/s, flowing east) of the second collaborative run.
    pub current_speed: f64,
    /// The collaborative run per path under that current.
    pub collab_current: Vec<CollabPath>,
}

/// Everything the report states.
#[derive(Clone, Debug, Serialize)]
pub struct Results {
    /// Budget, seeds and the training config.
    pub plan: Plan,
    /// The training settings the report states.
    pub training: Training,
    /// Every training run.
    pub runs: Vec<RunRow>,
    /// Per setting.
    pub sweep: Vec<SweepRow>,
    /// π₁ and π₂'s reward components.
    pub components: Vec<Components>,
    /// Path tracking.
    pub tracking: Vec<TrackingRow>,
    /// The winch.
    pub winch: Winch,
    /// The paper's claims against this run.
    pub claims: Vec<Claim>,
    /// Figure files, relative to the output folder.
    pub figures: Vec<String>,
    /// Wall seconds of every stage (including those an earlier, interrupted invocation ran).
    pub stage_seconds: BTreeMap<String, f64>,
}

/// The training settings the report states (read from the plan's config).
#[derive(Clone, Debug, Serialize)]
pub struct Training {
    /// Bonus cap of the training reward (None: the paper's uncapped streak).
    pub bonus_cap: Option<u32>,
    /// Learning rate.
    pub lr: f64,
    /// Hidden layers.
    pub hidden: Vec<usize>,
    /// Updates per environment step.
    pub updates_per_step: f64,
    /// Evaluations every this many updates.
    pub eval_every: u64,
}

impl Results {
    /// The sweep row of `env` and `mu`.
    pub fn sweep_row(&self, env: &str, mu: f64) -> Option<&SweepRow> {
        self.sweep.iter().find(|s| s.env == env && s.mu == mu)
    }

    /// The tracking row of `controller` on `path`.
    pub fn track(&self, path: &str, controller: &str) -> Option<&TrackingRow> {
        self.tracking
            .iter()
            .find(|t| t.path == path && t.controller == controller)
    }
}

/// What a run says about a claim.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// The measurement agrees.
    Held,
    /// It disagrees.
    NotHeld,
    /// The run has no data for it.
    NotMeasured,
}

impl Verdict {
    /// As the report prints it.
    pub fn label(self) -> &'static str {
        match self {
            Self::Held => "held",
            Self::NotHeld => "not held",
            Self::NotMeasured => "not measured",
        }
    }

    /// Held when `ok`, not held when not, not measured without a value.
    pub fn of(ok: Option<bool>) -> Self {
        match ok {
            Some(true) => Self::Held,
            Some(false) => Self::NotHeld,
            None => Self::NotMeasured,
        }
    }
}

/// One claim of the paper beside this run's numbers.
#[derive(Clone, Debug, Serialize)]
pub struct Claim {
    /// Short id.
    pub id: &'static str,
    /// The paper's section (or "this project" for a stricter check of our own).
    pub source: &'static str,
    /// The claim.
    pub claim: String,
    /// What was measured, with the numbers.
    pub measured: String,
    /// Held / not held / not measured.
    pub verdict: Verdict,
}
