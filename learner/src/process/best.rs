//! What an evaluation leaves behind: its record (`eval/<n>.json`, written durably) and the
//! choice of the policy to keep (`checkpoints/best`), made on validation episodes, never on the
//! test paths it is reported on.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::checkpoint;
use crate::eval::EvalReport;

/// One evaluation, as `eval/<n>.json` and `checkpoints/best/eval.json` hold it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalRecord {
    /// Updates when it ran.
    pub updates: u64,
    /// Environment steps the actors had reported.
    pub env_steps: u64,
    /// Training wall time.
    pub wall_s: f64,
    /// The policy version evaluated (the newest published).
    pub policy_version: u64,
    /// What it measured.
    pub report: EvalReport,
}

impl EvalRecord {
    /// The record as JSON.
    pub fn to_json(&self) -> Vec<u8> {
        serde_json::to_vec_pretty(self).unwrap_or_default()
    }

    /// Writes `<run_dir>/eval/<checkpoint name of updates>.json`, replacing it whole (a crash
    /// leaves the old file or the new one). Cost: one small write and two fsyncs.
    pub fn write(&self, run_dir: &Path) -> Result<(), buoy_base::durable::WriteError> {
        let dir = run_dir.join("eval");
        std::fs::create_dir_all(&dir).map_err(|source| buoy_base::durable::WriteError {
            path: dir.clone(),
            source,
        })?;
        let file = dir.join(format!(
            "{}.json",
            checkpoint::checkpoint_name(self.updates)
        ));
        buoy_base::durable::write_file(&file, &self.to_json())
    }

    /// The evaluation's scalars for the metrics log.
    pub fn scalars(&self) -> [(&'static str, f64); 16] {
        let r = &self.report;
        [
            ("eval/path1_error", r.path1_error),
            ("eval/path2_error", r.path2_error),
            ("eval/env1_tracking_error", r.env1.tracking_error),
            ("eval/env2_tracking_error", r.env2.tracking_error),
            ("eval/env1_settled_error", r.env1_settled_error),
            ("eval/env2_settled_error", r.env2_settled_error),
            ("eval/env1_hit_rate", r.env1.hit_rate),
            ("eval/env2_hit_rate", r.env2_hit_rate),
            ("eval/env1_return_base", r.env1.return_base),
            ("eval/env2_return_base", r.env2.return_base),
            ("eval/env1_return_bonus", r.env1.return_bonus),
            ("eval/env2_return_bonus", r.env2.return_bonus),
            ("eval/env1_return_rope", r.env1.return_rope),
            ("eval/env2_return_rope", r.env2.return_rope),
            ("eval/path1_mean_action_change", r.path1.mean_action_change),
            ("eval/path2_mean_action_change", r.path2.mean_action_change),
        ]
    }
}

/// The best policy so far: the evaluation with the lowest validation error (the larger of the
/// seeded Env1 and Env2 episodes' mean tracking errors).
#[derive(Clone, Debug, Default)]
pub struct BestPolicy {
    score: Option<f64>,
    /// Its evaluation (this process's; `None` after a resume until one beats the score).
    pub eval: Option<EvalReport>,
    /// Updates at that evaluation.
    pub updates: Option<u64>,
}

impl BestPolicy {
    /// Starts from a resumed run's best score (`None`: a fresh run).
    pub fn resumed(score: Option<f64>) -> Self {
        Self {
            score,
            ..Self::default()
        }
    }

    /// The best validation error so far.
    pub fn score(&self) -> Option<f64> {
        self.score
    }

    /// Whether `record` beats the best so far (a tie does not); when it does, it becomes it.
    pub fn offer(&mut self, record: &EvalRecord) -> bool {
        let score = record.report.validation_error();
        if self.score.is_some_and(|b| score >= b) || score.is_nan() {
            return false;
        }
        self.score = Some(score);
        self.eval = Some(record.report.clone());
        self.updates = Some(record.updates);
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(updates: u64, env1: f64, env2: f64) -> EvalRecord {
        let mut report = EvalReport::default();
        report.env1.tracking_error = env1;
        report.env2.tracking_error = env2;
        report.path1_error = 0.5; // the test paths play no part in the choice
        EvalRecord {
            updates,
            env_steps: 10 * updates,
            wall_s: 1.0,
            policy_version: updates,
            report,
        }
    }

    #[test]
    fn the_best_is_the_lowest_validation_error_and_a_tie_keeps_the_first() {
        let mut best = BestPolicy::default();
        assert!(best.offer(&record(100, 0.05, 0.08)));
        assert!(
            !best.offer(&record(200, 0.09, 0.02)),
            "worse on its worse split"
        );
        assert!(best.offer(&record(300, 0.07, 0.06)));
        assert!(!best.offer(&record(400, 0.06, 0.07)), "a tie");
        assert!(!best.offer(&record(500, f64::NAN, f64::NAN)));
        assert_eq!((best.score(), best.updates), (Some(0.07), Some(300)));
        let mut resumed = BestPolicy::resumed(Some(0.01));
        assert!(!resumed.offer(&record(600, 0.02, 0.02)));
        assert_eq!(resumed.eval, None);
    }

    #[test]
    fn a_record_is_written_where_its_update_count_says_and_reads_back() {
        let dir = std::env::temp_dir().join(format!("buoy-eval-record-{}", std::process::id()));
        let r = record(1500, 0.03, 0.04);
        r.write(&dir).expect("write");
        let file = dir
            .join("eval")
            .join(format!("{}.json", checkpoint::checkpoint_name(1500)));
        let back: EvalRecord =
            serde_json::from_slice(&std::fs::read(&file).expect("read")).expect("parse");
        assert_eq!(back, r);
        assert_eq!(r.scalars()[3], ("eval/env2_tracking_error", 0.04));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
