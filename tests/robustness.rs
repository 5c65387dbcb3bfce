//! `buoy experiment robustness` end to end at the smoke budget: the seven training runs as the
//! user runs them, every controller under every condition of the grid, the report, figures,
//! data and claims; a rerun reuses the training runs.

mod common;

use std::path::Path;
use std::time::Duration;

use common::{p, run_buoy, temp_dir};
use serde_json::Value;

fn robustness(dir: &Path, out: &Path) -> (Option<i32>, String, String) {
    let args = [
        "experiment",
        "robustness",
        "--budget",
        "smoke",
        "--out",
        p(out),
        "--json",
    ];
    run_buoy(dir, &args, Duration::from_secs(300))
}

#[test]
fn the_smoke_budget_scores_every_controller_under_every_disturbance_and_reruns_from_its_runs() {
    let dir = temp_dir("robustness");
    let out = dir.join("out");
    let (code, stdout, stderr) = robustness(&dir, &out);
    assert_eq!(code, Some(0), "{stderr}");
    let v: Value = serde_json::from_str(stdout.trim()).expect("json");
    // 1 still water + 16 currents + depth + 2 noise levels + 2 delays.
    let conditions = v["conditions"].as_array().expect("conditions");
    assert_eq!(conditions.len(), 22);
    let scores = v["scores"].as_array().expect("scores");
    // Four learned policies (five actions and continuous, each in still water and randomised;
    // one seed each at smoke) and the four scripted controllers (MPC planning in still water,
    // MPC told the current, greedy, CEM over the disc).
    assert_eq!(scores.len(), 8 * 22, "{}", scores.len());
    // In still water, MPC told the current (none) is the still-water MPC.
    let still = |c: &str| {
        scores
            .iter()
            .find(|s| s["controller"] == c && s["factor"] == "still")
            .map(|s| s["error"].clone())
    };
    assert_eq!(still("mpc"), still("mpc told the current"));
    // The continuous policies and CEM are scored, each with figures of its own.
    for c in [
        "still-water continuous π₂",
        "randomised continuous π₂",
        "cem",
    ] {
        assert!(still(c).is_some(), "{c} scored");
        assert_ne!(still(c), still("mpc"), "{c}");
    }
    for s in scores {
        for k in ["path1", "path2", "env2", "error", "switch_rate"] {
            let x = s[k].as_f64().unwrap_or(f64::NAN);
            assert!(x.is_finite() && x >= 0.0, "{k}: {s}");
        }
    }
    // A constant current from the east and from the west move the scripted greedy buoy
    // differently: the disturbances reached the simulator.
    let greedy = |heading: f64| {
        scores
            .iter()
            .find(|s| {
                s["controller"] == "greedy"
                    && s["factor"] == "current"
                    && s["level"] == 0.3
                    && (s["heading"].as_f64().unwrap_or(-1.0) - heading).abs() < 1e-9
            })
            .map(|s| s["error"].as_f64().unwrap_or(f64::NAN))
            .expect("greedy at 0.3")
    };
    assert_ne!(greedy(0.0), greedy(std::f64::consts::PI));
    let switching = v["switching"].as_array().expect("switching");
    assert_eq!(
        switching.len(),
        1 + 3 + 2,
        "cost 0, three costs, mpc, greedy"
    );
    let claims = v["claims"].as_array().expect("claims");
    assert_eq!(claims.len(), 5);
    for c in claims {
        assert_ne!(c["verdict"], "not_measured", "{c}");
    }
    let report = std::fs::read_to_string(out.join("report.md")).expect("report");
    for link in report.split("](").skip(1) {
        let target = link.split(')').next().expect("link");
        assert!(
            out.join(target).is_file(),
            "report links a missing {target}"
        );
    }
    for f in ["robustness.csv", "switching.csv"] {
        let text = std::fs::read_to_string(out.join("data").join(f)).expect("csv");
        assert!(text.lines().count() > 1, "{f}");
    }
    assert_eq!(
        std::fs::read_to_string(out.join("data/robustness.csv"))
            .expect("csv")
            .lines()
            .count(),
        1 + 8 * 22
    );
    // Again: the runs are reused, the grid is scored the same.
    let (code, stdout2, stderr) = robustness(&dir, &out);
    assert_eq!(code, Some(0), "{stderr}");
    assert_eq!(stderr.matches("done before, reused").count(), 7, "{stderr}");
    let v2: Value = serde_json::from_str(stdout2.trim()).expect("json");
    assert_eq!(v2["scores"], v["scores"]);
    let _ = std::fs::remove_dir_all(&dir);
}
