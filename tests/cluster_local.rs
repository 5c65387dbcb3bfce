//! `buoy cluster local` as a user runs it: real processes on loopback, a short budget, plain
//! progress lines on stderr (not a terminal), the learner's summary, and every process gone,
//! even when the launcher itself is killed with SIGKILL.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod common;

#[test]
fn cluster_local_runs_to_its_budget_and_shows_its_progress_in_plain_lines() {
    let dir = std::env::temp_dir().join(format!("buoy-cluster-local-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("dir");
    let cfg = dir.join("tiny.toml");
    std::fs::write(
        &cfg,
        "[sac]\nhidden = [16, 16]\nbatch_size = 16\n\n[train]\nenvs_per_actor = 2\n\
         learning_starts = 100\n\n[actor]\nenvs = 2\n\n[replay.rate_limiter]\nmin_size = 100\n\n\
         [learner]\neval_every = 200\ncheckpoint_every = 200\n\n[learner.eval]\nepisodes = 1\n",
    )
    .expect("config");
    let run = dir.join("run");
    let out = Command::new(env!("CARGO_BIN_EXE_buoy"))
        .args([
            "cluster",
            "local",
            "--actors",
            "1",
            "--max-env-steps",
            "3000",
            "--config",
            cfg.to_str().expect("utf-8"),
            "--run-dir",
            run.to_str().expect("utf-8"),
        ])
        .env("RUST_LOG", "warn")
        .output()
        .expect("buoy runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    // At least the final line: the share of the 3000-step budget, rates, no NaN.
    assert!(stderr.contains("/3000 steps ("), "{stderr}");
    assert!(stderr.contains("steps/s |"), "{stderr}");
    assert!(!stderr.contains("NaN"), "{stderr}");
    assert!(stderr.contains("learner finished"), "{stderr}");
    let summary = std::fs::read_to_string(run.join("logs/learner.stdout")).expect("summary");
    let last: serde_json::Value =
        serde_json::from_str(summary.lines().last().expect("a line")).expect("JSON");
    // The budget is the actors' too: the run stops at it rather than running on while the
    // learner finishes (once 83k steps for this budget).
    let steps = last["env_steps"].as_u64().expect("steps");
    assert!((3000..3100).contains(&steps), "{last}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn every_role_stops_itself_when_its_launcher_is_killed_with_sigkill() {
    let dir = common::temp_dir("cluster-orphans");
    let cfg = dir.join("tiny.toml");
    std::fs::write(
        &cfg,
        "[sac]\nhidden = [16, 16]\nbatch_size = 16\n\n[actor]\nenvs = 2\n\n\
         [replay.rate_limiter]\nmin_size = 100\n\n[learner]\ncheckpoint_every = 200\n",
    )
    .expect("config");
    let run = dir.join("run");
    // No budget: the roles would train until stopped.
    let mut launcher = Command::new(env!("CARGO_BIN_EXE_buoy"))
        .args(["cluster", "local", "--actors", "1", "--config"])
        .args([common::p(&cfg), "--run-dir", common::p(&run)])
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("buoy runs");
    // The launcher's first line comes once every role is up.
    let mut line = String::new();
    BufReader::new(launcher.stdout.take().expect("stdout"))
        .read_line(&mut line)
        .expect("the addresses");
    assert!(line.contains("\"learner\""), "{line}");
    assert!(
        common::left_running(&dir).len() >= 4,
        "launcher, replay, learner, actor"
    );
    launcher.kill().expect("SIGKILL");
    launcher.wait().expect("reaped");
    // Each role sees its parent gone within a second and stops as on SIGTERM.
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let left = common::left_running(&dir);
        if left.is_empty() {
            break;
        }
        assert!(Instant::now() < deadline, "left running: {left:?}");
        std::thread::sleep(Duration::from_millis(200));
    }
    let log = std::fs::read_to_string(run.join("logs/learner.log")).expect("learner log");
    assert!(
        log.contains("the launcher that started this process is gone"),
        "{log}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
