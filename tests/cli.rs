//! The `buoy` command as a user runs it: JSON and CSV outputs, action replay, exit codes.

use std::path::PathBuf;
use std::process::{Command, Output};

use serde_json::Value;

fn buoy(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_buoy"))
        .args(args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("the buoy binary runs")
}

fn stdout_json(out: &Output) -> Value {
    assert!(
        out.status.success(),
        "failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("stdout is one JSON object")
}

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("buoy-cli-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    dir
}

#[test]
fn rollout_json_has_the_documented_fields() {
    let v = stdout_json(&buoy(&[
        "sim",
        "rollout",
        "--env",
        "path1",
        "--controller",
        "mpc",
        "--json",
    ]));
    for key in [
        "env",
        "controller",
        "seed",
        "tracking_error",
        "steady_error",
        "settled_error",
        "hit_rate",
        "steps_to_first_hit",
        "return",
        "mean_l_ab",
        "mean_l_bc_a",
        "mean_l_bc_l",
        "mean_r_bc_len",
    ] {
        assert!(v.get(key).is_some(), "missing `{key}` in {v}");
    }
    assert_eq!(v["env"], "path1");
    assert_eq!(v["controller"], "mpc");
    assert_eq!(v["steps"], 100);
    let e = v["tracking_error"].as_f64().expect("number");
    assert!(
        (e - 0.016_684_743_925_873_64).abs() < 1e-9,
        "MPC on path1 scores the reference: {e}"
    );
}

#[test]
fn csv_trajectory_replays_exactly_from_its_action_column() {
    let dir = temp_dir("csv");
    let (csv1, csv2, acts) = (
        dir.join("a.csv"),
        dir.join("b.csv"),
        dir.join("actions.txt"),
    );
    let s = |p: &PathBuf| p.to_str().expect("utf-8 path").to_string();
    let first = stdout_json(&buoy(&[
        "sim",
        "rollout",
        "--env",
        "env2",
        "--controller",
        "random",
        "--seed",
        "7",
        "--mu",
        "2",
        "--json",
        "--csv",
        &s(&csv1),
    ]));
    let text = std::fs::read_to_string(&csv1).expect("csv written");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    for col in [
        "step", "action", "obs_0", "obs_10", "l_ab", "l_bc_a", "l_bc_l", "r_bc_len",
    ] {
        assert!(header.contains(&col), "missing column {col}");
    }
    for col in [
        "r_base", "r_bonus", "r_rope", "reward", "buoy_x", "robot_y", "depth",
    ] {
        assert!(header.contains(&col), "missing column {col}");
    }
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 100);
    assert!(rows.iter().all(|r| r.len() == header.len()));
    assert_eq!(rows[0][0], "1");
    assert_eq!(rows[99][0], "100");
    let action_col = header
        .iter()
        .position(|c| *c == "action")
        .expect("action column");
    let actions: String = rows
        .iter()
        .map(|r| format!("{}\n", r[action_col]))
        .collect();
    std::fs::write(&acts, format!("# replay\n{actions}")).expect("write actions");

    let second = stdout_json(&buoy(&[
        "sim",
        "rollout",
        "--env",
        "env2",
        "--seed",
        "7",
        "--mu",
        "2",
        "--actions",
        &s(&acts),
        "--json",
        "--csv",
        &s(&csv2),
    ]));
    assert_eq!(second["controller"], "actions");
    assert_eq!(
        std::fs::read_to_string(&csv2).expect("csv"),
        text,
        "bit-identical trajectory"
    );
    assert_eq!(first["return"], second["return"]);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn bad_flags_config_and_action_files_exit_64_with_one_line() {
    let dir = temp_dir("bad");
    let out = buoy(&["sim", "rollout", "--no-such-flag"]);
    assert_eq!(out.status.code(), Some(64));
    let out = buoy(&["sim", "rollout", "--env", "env9"]);
    assert_eq!(out.status.code(), Some(64));

    let cfg = dir.join("bad.toml");
    std::fs::write(&cfg, "[env]\ndt_s = -0.1\n").expect("write");
    let out = buoy(&["sim", "rollout", "--config", cfg.to_str().expect("utf-8")]);
    assert_eq!(out.status.code(), Some(64));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("dt_s"), "names the field: {err}");
    assert_eq!(err.trim().lines().count(), 1, "one-line cause: {err}");

    let out = buoy(&["sim", "rollout", "--mu", "-1"]);
    assert_eq!(
        out.status.code(),
        Some(64),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let acts = dir.join("acts.txt");
    std::fs::write(&acts, "1\n2\n7\n").expect("write");
    let out = buoy(&["sim", "rollout", "--actions", acts.to_str().expect("utf-8")]);
    assert_eq!(out.status.code(), Some(64));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains(":3:"),
        "points at the line"
    );

    let out = buoy(&["sim", "rollout", "--config", "/nonexistent/buoy.toml"]);
    assert_eq!(out.status.code(), Some(64));
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn config_file_sets_the_environment() {
    let dir = temp_dir("cfg");
    let cfg = dir.join("c.toml");
    std::fs::write(&cfg, "[env]\nmu = 5.0\nhorizon = 40\n").expect("write");
    let v = stdout_json(&buoy(&[
        "sim",
        "rollout",
        "--config",
        cfg.to_str().expect("utf-8"),
        "--json",
    ]));
    assert_eq!(v["mu"], 5.0);
    assert_eq!(v["steps"], 40);
    let _ = std::fs::remove_dir_all(dir);
}

#[test]
fn help_exits_zero_on_every_subcommand() {
    for args in [
        &["--help"][..],
        &["sim", "rollout", "--help"],
        &["bench", "sim", "--help"],
    ] {
        let out = buoy(args);
        assert_eq!(out.status.code(), Some(0), "{args:?}");
        assert!(String::from_utf8_lossy(&out.stdout).contains("Usage"));
    }
}

#[test]
fn bench_replay_checkpoint_restores_every_item_it_wrote() {
    let v = stdout_json(&buoy(&[
        "bench",
        "replay",
        "--checkpoint",
        "--capacity",
        "20000",
        "--json",
    ]));
    assert_eq!(v["items"], 20000);
    // The ring is full: every insert made while the checkpoint streams evicts an oldest item
    // not yet written, and is itself newer than the checkpoint, so each costs one item.
    let (restored, probes) = (
        v["restored_items"].as_u64().expect("count"),
        v["probes_during"].as_u64().expect("count"),
    );
    assert!(restored <= 20000 && restored + probes >= 20000, "{v}");
    assert!(
        v["checkpoint_bytes"].as_u64().expect("bytes") > 20000 * 100,
        "{v}"
    );
    for key in [
        "checkpoint_s",
        "restore_s",
        "disk_mb_per_s",
        "fill_items_per_s",
    ] {
        assert!(v[key].as_f64().expect("number") > 0.0, "{key}: {v}");
    }
}

#[test]
fn bench_sim_json_reports_both_rates() {
    let v = stdout_json(&buoy(&[
        "bench",
        "sim",
        "--envs",
        "16",
        "--threads",
        "2",
        "--seconds",
        "0.05",
        "--reps",
        "1",
        "--json",
    ]));
    for key in [
        "steps_per_s_single",
        "steps_per_s_vec",
        "steps_per_s_vec_1thread",
    ] {
        assert!(
            v[key].as_f64().expect("number") > 1000.0,
            "{key} = {}",
            v[key]
        );
    }
    assert_eq!(v["envs"], 16);
    assert_eq!(v["threads"], 2);
}

#[test]
fn bench_learner_compare_threads_reports_both_rates_and_their_ratio_per_repetition() {
    let v = stdout_json(&buoy(&[
        "bench",
        "learner",
        "--compare-threads",
        "--action-space",
        "discrete17",
        "--seconds",
        "0.2",
        "--reps",
        "2",
        "--json",
    ]));
    assert_eq!(v["bench"], "learner-threads");
    assert_eq!(v["action_space"], "discrete17");
    let list = |key: &str| -> Vec<f64> {
        v[key]
            .as_array()
            .expect("list")
            .iter()
            .map(|x| x.as_f64().expect("number"))
            .collect()
    };
    let (one, two, ratios) = (list("one_thread"), list("two_threads"), list("ratios"));
    assert_eq!((one.len(), two.len(), ratios.len()), (2, 2, 2), "{v}");
    for ((a, b), r) in one.iter().zip(&two).zip(&ratios) {
        assert!(*a > 0.0 && *b > 0.0, "{v}");
        assert!((r - b / a).abs() < 1e-9, "{v}");
    }
    // Two threads and --threads are one question asked twice.
    let out = buoy(&["bench", "learner", "--compare-threads", "--threads", "2"]);
    assert_eq!(out.status.code(), Some(64));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--threads"));
}
