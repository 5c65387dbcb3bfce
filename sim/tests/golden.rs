//! The simulator against golden trajectories of the independent NumPy reference
//! (`bench/python/gen_golden.py`): path1 and path2 under three action sequences, every
//! observation, cable length, depth and reward component after every step, to 1e-12.

use buoy_sim::controllers::{Controller, MpcController};
use buoy_sim::{Env, EnvConfig, EpisodeMetrics, Mode};
use serde_json::Value;

const TOL: f64 = 1e-12;

fn load(name: &str) -> Value {
    let path = format!("{}/tests/golden/{name}.json", env!("CARGO_MANIFEST_DIR"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path}: {e}"))
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

fn close(what: &str, step: usize, got: &[f64], want: &[f64]) {
    assert_eq!(got.len(), want.len(), "{what} at step {step}: length");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w).abs() <= TOL,
            "{what}[{i}] at step {step}: got {g}, want {w}"
        );
    }
}

fn replay(name: &str) {
    let doc = load(name);
    let mode: Mode = doc["mode"]
        .as_str()
        .expect("mode")
        .parse()
        .expect("known mode");
    let actions: Vec<u32> = doc["actions"]
        .as_array()
        .expect("actions")
        .iter()
        .map(|a| a.as_u64().expect("int") as u32)
        .collect();
    for (mu, key) in [(1.0, "rewards_mu1"), (5.0, "rewards_mu5")] {
        let cfg = EnvConfig {
            mu,
            ..EnvConfig::default()
        };
        let mut env = Env::new(cfg.clone(), mode, 0).expect("valid config");
        let reset = &doc["reset"];
        close("reset obs", 0, &env.observation(), &floats(&reset["obs"]));
        close("reset l", 0, &env.lengths().l(), &floats(&reset["l"]));
        close(
            "reset |R_BC|",
            0,
            &[env.lengths().bc_3d],
            &[reset["r_bc_len"].as_f64().expect("f")],
        );
        let mut errors = Vec::new();
        for (t, &a) in actions.iter().enumerate() {
            let s = env.step(a).expect("valid step");
            close("obs", t + 1, &s.obs, &floats(&doc["obs"][t]));
            close("l", t + 1, &s.l(), &floats(&doc["l"][t]));
            close(
                "|R_BC|",
                t + 1,
                &[s.lengths.bc_3d],
                &[doc["r_bc_len"][t].as_f64().expect("f")],
            );
            close(
                "depth",
                t + 1,
                &[s.depth],
                &[doc["depth"][t].as_f64().expect("f")],
            );
            let r = &doc[key];
            let want: Vec<f64> = ["r_base", "r_bonus", "r_rope", "r"]
                .iter()
                .map(|k| r[k][t].as_f64().expect("f"))
                .collect();
            let got = [s.reward.base, s.reward.bonus, s.reward.rope, s.reward.total];
            close(key, t + 1, &got, &want);
            assert_eq!(
                s.truncated,
                t + 1 == actions.len(),
                "truncation at step {}",
                t + 1
            );
            errors.push(s.error());
        }
        let m = EpisodeMetrics::from_errors(&errors, &cfg);
        close(
            "tracking_error",
            100,
            &[m.tracking_error],
            &[doc["tracking_error"].as_f64().expect("f")],
        );
        close(
            "steady_error",
            100,
            &[m.steady_error],
            &[doc["steady_error"].as_f64().expect("f")],
        );
    }
}

#[test]
fn path1_zero_actions_match_reference() {
    replay("path1_zero");
}

#[test]
fn path1_random_actions_match_reference() {
    replay("path1_random7");
}

#[test]
fn path1_mpc_actions_match_reference() {
    replay("path1_mpc");
}

#[test]
fn path2_zero_actions_match_reference() {
    replay("path2_zero");
}

#[test]
fn path2_random_actions_match_reference() {
    replay("path2_random7");
}

#[test]
fn path2_mpc_actions_match_reference() {
    replay("path2_mpc");
}

/// The branch-and-bound MPC chooses exactly the actions of the reference's exhaustive 5^8
/// search on both paths.
#[test]
fn mpc_reproduces_the_exhaustive_search_actions() {
    for name in ["path1_mpc", "path2_mpc"] {
        let doc = load(name);
        let mode: Mode = doc["mode"].as_str().expect("mode").parse().expect("mode");
        let want: Vec<u64> = doc["actions"]
            .as_array()
            .expect("a")
            .iter()
            .map(|a| a.as_u64().expect("i"))
            .collect();
        let cfg = EnvConfig::default();
        let mut env = Env::new(cfg.clone(), mode, 0).expect("valid");
        let mut mpc = MpcController::new(&cfg, MpcController::DEFAULT_HORIZON);
        let mut obs = env.observation();
        for (t, &w) in want.iter().enumerate() {
            let a = mpc.act(&obs);
            let index = a.index().map(u64::from);
            assert_eq!(index, Some(w), "{name}: action at step {}", t + 1);
            obs = env.step(a).expect("valid").obs;
        }
    }
}
