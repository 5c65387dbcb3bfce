//! The short seeded soak: `buoy soak` for 20 s on a small network, its nemesis drawing every
//! kind of fault (kills and restarts of every role, a corrupted newest checkpoint, SIGSTOP,
//! links slowed, dropping and cut, the learner's checkpoint disk filled) with overlaps; afterwards no invariant is broken, every
//! kind was injected and recovered from, the loss account is in the report, and no process is
//! left behind.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::left_running;

/// A small run: tiny networks, frequent checkpoints.
const TINY: &str = "[sac]\nhidden = [16, 16]\nbatch_size = 16\n\n[actor]\nenvs = 2\n\n[replay]\ncapacity = 20000\n\n\
     [replay.rate_limiter]\nmin_size = 100\nsamples_per_insert = 1.0\nerror_buffer = 2000\n\n\
     [learner]\neval_every = 1000000\ncheckpoint_every = 200\n\n[learner.eval]\nepisodes = 1\n";

/// A fresh folder `name` with the tiny settings in it; (folder, settings, run folder).
fn setup(name: &str) -> (PathBuf, PathBuf, PathBuf) {
    let dir = std::env::temp_dir().join(format!("buoy-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("dir");
    let cfg = dir.join("tiny.toml");
    std::fs::write(&cfg, TINY).expect("config");
    let run_dir = dir.join("run");
    (dir, cfg, run_dir)
}

/// `buoy soak ARGS --json --config CFG --run-dir RUN` (ARGS split at spaces), its report on
/// a pipe.
fn soak(args: &str, cfg: &Path, run_dir: &Path) -> Child {
    Command::new(env!("CARGO_BIN_EXE_buoy"))
        .arg("soak")
        .args(args.split_whitespace())
        .arg("--json")
        .arg("--config")
        .arg(cfg)
        .arg("--run-dir")
        .arg(run_dir)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("buoy soak starts")
}

/// Waits at most `limit` for `child` to exit; its status and the JSON report it printed.
fn finished(mut child: Child, limit: Duration) -> (ExitStatus, serde_json::Value) {
    let deadline = Instant::now() + limit;
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait") {
            break s;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("the soak did not end within {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let mut out = String::new();
    std::io::Read::read_to_string(&mut child.stdout.take().expect("stdout"), &mut out)
        .expect("stdout");
    let report = serde_json::from_str(out.trim()).unwrap_or_else(|e| {
        panic!("no report ({e}): {out}");
    });
    (status, report)
}

#[test]
fn a_short_seeded_soak_breaks_no_invariant_and_recovers_from_every_kind_of_fault() {
    let (dir, cfg, run_dir) = setup("soak");
    let child = soak(
        "--seconds 20 --seed 7 --mean-gap-s 0.8 --settle-s 3 --actors 2 --replay-shards 2",
        &cfg,
        &run_dir,
    );
    // Bounded: 20 s of faults, a fault's recovery at most 30 s, the stop at most 30 s a role.
    let (status, report) = finished(child, Duration::from_secs(240));
    let violations: Vec<&str> = report["violations"]
        .as_array()
        .expect("violations")
        .iter()
        .filter_map(|v| v["what"].as_str())
        .collect();
    assert!(violations.is_empty(), "{violations:?}");
    assert!(status.success(), "the soak failed: {status}");
    // A full disk needs a tmpfs in a mount namespace (root); without one the report says why.
    let mut kinds = vec!["kill", "corrupt-checkpoint", "stop", "slow", "drop", "cut"];
    match report["fill_skipped"].as_str() {
        None => kinds.push("fill"),
        Some(why) => eprintln!("no fill faults: {why}"),
    }
    for kind in kinds {
        let n = report["counts"][kind].as_u64().unwrap_or(0);
        let recovered = report["recovery"][kind]["faults"].as_u64().unwrap_or(0);
        assert!(
            n >= 1 && recovered >= n,
            "{kind}: {n} injected, {recovered} recovered"
        );
    }
    // The account of what the faults cost is there, and the run trained on after them.
    assert!(report["lost_items"].is_u64() && report["updates_redone"].is_u64());
    // The shards' own account of a kill's loss is exact, the soak's a lower bound.
    assert!(
        report["reported_lost_items"].as_u64() >= report["lost_items"].as_u64(),
        "{} reported, {} seen",
        report["reported_lost_items"],
        report["lost_items"]
    );
    assert!(report["settle_updates"].as_u64().unwrap_or(0) > 0);
    assert!(report["final_policy_version"].as_u64().unwrap_or(0) > 0);
    let faults = std::fs::read_to_string(run_dir.join("soak/faults.jsonl")).expect("fault log");
    assert_eq!(
        faults.lines().count() as u64,
        report["faults"].as_array().map_or(0, |f| f.len() as u64)
    );
    assert!(run_dir.join("soak/report.md").is_file());
    // Nothing is left running: every role the soak started has exited.
    let left = left_running(&run_dir);
    assert!(left.is_empty(), "left running: {left:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_soak_stopped_by_sigterm_heals_its_faults_stops_every_process_and_reports_what_ran() {
    let (dir, cfg, run_dir) = setup("soak-term");
    let mut child = soak(
        "--seconds 600 --seed 3 --mean-gap-s 0.5 --settle-s 600 --actors 1 --replay-shards 1",
        &cfg,
        &run_dir,
    );
    // Once faults are being injected, SIGTERM.
    let faults = run_dir.join("soak/faults.jsonl");
    let limit = Instant::now() + Duration::from_secs(120);
    while std::fs::read_to_string(&faults).map_or(0, |f| f.lines().count()) < 2 {
        assert!(Instant::now() < limit, "no fault within 120 s");
        assert!(
            child.try_wait().expect("wait").is_none(),
            "the soak ended by itself"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let term = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .expect("kill");
    assert!(term.success());
    // Faults in flight heal (at most 4 s and a 30 s recovery), then the roles stop in order.
    let (status, report) = finished(child, Duration::from_secs(150));
    assert!(!status.success(), "an interrupted soak is not a pass");
    assert_eq!(report["interrupted"], true, "{report}");
    let n = report["faults"].as_array().map_or(0, Vec::len);
    assert!(n >= 2, "{report}");
    assert!(run_dir.join("soak/report.json").is_file());
    let left = left_running(&run_dir);
    assert!(left.is_empty(), "left running: {left:?}");
    assert!(
        !std::fs::read_to_string("/proc/mounts")
            .unwrap_or_default()
            .contains(&run_dir.display().to_string()),
        "a mount was left"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
