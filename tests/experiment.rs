//! `buoy experiment paper` end to end at the smoke budget: every stage runs as the user runs
//! it, every figure, data file and report section is written, and a rerun reuses what is
//! done and redoes only what was lost.

mod common;

use std::path::Path;
use std::time::Duration;

use common::{p, run_buoy, temp_dir};
use serde_json::Value;

/// Runs `buoy experiment paper --budget smoke --out out [extra…] --json`; (exit code, stdout,
/// stderr).
fn experiment(dir: &Path, out: &Path, extra: &[&str]) -> (Option<i32>, String, String) {
    let mut args = vec!["experiment", "paper", "--budget", "smoke", "--out", p(out)];
    args.extend(extra);
    args.push("--json");
    run_buoy(dir, &args, Duration::from_secs(300))
}

const FIGURES: [&str; 17] = [
    "sweep_env1_train.png",
    "sweep_env1_eval.png",
    "sweep_env2_train.png",
    "sweep_env2_eval.png",
    "components_pi1.png",
    "components_pi2.png",
    "components_box_pi1.png",
    "components_box_pi2.png",
    "tracking_path1_x.png",
    "tracking_path1_y.png",
    "tracking_path2_x.png",
    "tracking_path2_y.png",
    "winch_loss.png",
    "winch/path1_lengths.png",
    "winch/path2_lengths.png",
    "winch/path1_tracking.png",
    "winch/path2_tracking.png",
];

const SECTIONS: [&str; 7] = [
    "## Setup",
    "## The paper's claims at this budget",
    "## 1. Bonus sweep (5.1.2, Figs. 4–7)",
    "## 2. Reward components (5.1.3, Figs. 8–11)",
    "## 3. Tracking (5.1.4, Figs. 12–13)",
    "## 4. The winch (5.2, Fig. 14)",
    "## Files",
];

fn lines(path: &Path) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .lines()
        .map(str::to_string)
        .collect()
}

#[test]
fn the_smoke_budget_writes_every_figure_table_and_claim_and_a_rerun_redoes_only_what_was_lost() {
    let dir = temp_dir("experiment");
    let out = dir.join("exp");
    let (code, stdout, stderr) = experiment(&dir, &out, &[]);
    assert_eq!(code, Some(0), "{stderr}");
    let v: Value = serde_json::from_str(stdout.lines().last().expect("a line")).expect("JSON");

    // Figures: every one the paper has, drawn as PNGs, and listed in the results.
    for f in FIGURES {
        let path = out.join("figures").join(f);
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{f}");
        assert!(bytes.len() > 3_000, "{f} has ink");
        let listed = v["figures"]
            .as_array()
            .expect("figures")
            .iter()
            .any(|x| x.as_str() == Some(&format!("figures/{f}")));
        assert!(listed, "{f} not in results.figures");
    }

    // The report: every section, every figure it links exists, every claim with a verdict.
    let report = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    for s in SECTIONS {
        assert!(report.contains(s), "report lacks {s}");
    }
    for link in report.split("](").skip(1) {
        let target = link.split(')').next().expect("link");
        assert!(
            out.join(target).is_file(),
            "report links a missing {target}"
        );
    }
    let claims = v["claims"].as_array().expect("claims");
    assert_eq!(claims.len(), 11, "{claims:?}");
    for c in claims {
        let verdict = c["verdict"].as_str().expect("verdict");
        assert!(
            ["held", "not_held", "not_measured"].contains(&verdict),
            "{c}"
        );
        let text = c["claim"].as_str().expect("claim");
        assert!(report.contains(text), "the report states {text}");
    }

    // The numbers behind the figures.
    let runs = lines(&out.join("data/sweep_runs.csv"));
    assert_eq!(runs.len(), 1 + 8, "8 settings × 1 seed: {runs:?}");
    for env in ["env1", "env2"] {
        for mu in ["1", "2", "3", "5"] {
            let row = runs
                .iter()
                .find(|l| l.starts_with(&format!("{env},{mu},1,")))
                .unwrap_or_else(|| panic!("no run {env} μ {mu}"));
            let steps: u64 = row
                .split(',')
                .nth(10)
                .expect("env_steps")
                .parse()
                .expect("n");
            assert!(steps >= 4_000, "{row}");
        }
    }
    let tracking = lines(&out.join("data/tracking.csv"));
    for c in ["π₁", "π₂", "continuous π₂", "mpc", "greedy", "cem"] {
        for path in ["path1", "path2"] {
            let n = tracking
                .iter()
                .filter(|l| l.starts_with(&format!("{path},{c},")))
                .count();
            assert_eq!(n, 100, "{c} on {path}: one row per step");
        }
    }
    assert!(lines(&out.join("data/sweep_curves.csv")).len() > 8);
    assert!(lines(&out.join("data/components.csv")).len() > 1);
    assert!(lines(&out.join("data/winch_loss.csv")).len() >= 2);
    // The scripted references land where environment.md puts them.
    let mpc = v["tracking"]
        .as_array()
        .expect("tracking")
        .iter()
        .find(|t| t["path"] == "path1" && t["controller"] == "mpc")
        .expect("mpc on path1")["error"]["mean"]
        .as_f64()
        .expect("error");
    assert!((0.01..0.025).contains(&mpc), "MPC path1 error {mpc}");
    assert_eq!(v["sweep"].as_array().map(Vec::len), Some(8));
    // path1, path2 and the seeded Env1 and Env2 episodes, each with every winch controller.
    let collab = v["winch"]["collab"].as_array().expect("collab");
    assert_eq!(collab.len(), 4);
    for c in collab {
        assert_eq!(c["closed_loop"].as_array().map(Vec::len), Some(7), "{c}");
    }
    // The same closed loop under the current of winch/current.toml.
    let under = v["winch"]["collab_current"]
        .as_array()
        .expect("collab_current");
    assert_eq!(under.len(), 4);
    for c in under {
        assert_eq!(c["closed_loop"].as_array().map(Vec::len), Some(7), "{c}");
    }
    assert_eq!(v["winch"]["current_speed"], 0.2);
    assert!(
        std::fs::read_to_string(out.join("winch/current.toml"))
            .expect("current.toml")
            .contains("current_speed = 0.2")
    );
    assert!(report.contains("**Closed loop under a 0.2 units/s current**"));
    for id in ["winch-closed-loop", "winch-closed-loop-current"] {
        let closed = v["claims"]
            .as_array()
            .expect("claims")
            .iter()
            .find(|c| c["id"] == id)
            .expect("closed-loop claim");
        assert_ne!(closed["verdict"], "not_measured", "{closed}");
    }

    // Lose one training run's result and the collaborative run: the rerun resumes that run
    // from its checkpoint, redoes the collaborative run, and reuses the other eleven stages (the
    // continuous π₂'s run among them).
    std::fs::remove_file(out.join("runs/env2-mu3-s1/summary.json")).expect("rm");
    std::fs::remove_file(out.join("winch/collab.json")).expect("rm");
    std::fs::remove_file(out.join("report.md")).expect("rm");
    let (code, _, stderr) = experiment(&dir, &out, &[]);
    assert_eq!(code, Some(0), "{stderr}");
    assert_eq!(
        stderr.matches("done before, reused").count(),
        11,
        "{stderr}"
    );
    assert!(
        stderr.contains("train env2 μ=3 seed 1: done in"),
        "{stderr}"
    );
    assert!(
        stderr.contains("collaborative run (π₂ + winch transformer): done in"),
        "{stderr}"
    );
    assert!(out.join("runs/env2-mu3-s1/summary.json").is_file());
    assert!(out.join("report.md").is_file());

    // Other settings into the same folder are refused before anything runs.
    let (code, _, stderr) = experiment(&dir, &out, &["--seeds", "2"]);
    assert_eq!(code, Some(64), "{stderr}");
    assert!(stderr.contains("other settings"), "{stderr}");
    let _ = std::fs::remove_dir_all(&dir);
}
