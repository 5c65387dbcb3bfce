//! `buoy loadtest` over two replay shards (3 s): every process is measured, data flows both ways
//! through both shards, and the replay holds no more than its capacity; with a swarm of 300
//! lightweight actors, the learner's defaults serve every one of them.

use std::path::Path;
use std::process::Command;

/// `buoy loadtest ARGS` over shards of 5000 items and actors of 4 environments, its report.
fn loadtest(dir: &Path, args: &[&str]) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_buoy"))
        .arg("loadtest")
        .args(args)
        .args([
            "--capacity",
            "5000",
            "--envs-per-actor",
            "4",
            "--json",
            "--run-dir",
        ])
        .arg(dir)
        .env("RUST_LOG", "warn")
        .output()
        .expect("buoy runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(text.lines().last().expect("a line")).expect("JSON")
}

#[test]
fn a_swarm_of_300_actors_is_served_by_the_learners_defaults_with_nothing_refused() {
    let dir = std::env::temp_dir().join(format!("buoy-swarm-test-{}", std::process::id()));
    let r = loadtest(
        &dir,
        &[
            "--actors",
            "1",
            "--replay-shards",
            "2",
            "--seconds",
            "5",
            "--swarm",
            "300",
            "--swarm-rows-per-s",
            "32",
        ],
    );
    let w = &r["swarm"];
    assert_eq!(w["actors"], 300, "{r}");
    assert_eq!(w["watching"], 300, "every Watch stream is open: {r}");
    assert_eq!(w["refused"], serde_json::json!({}), "{r}");
    // Beyond the old limit of 256 actors: the learner follows all 300 and the real one.
    assert_eq!(r["learner_actors"], 301, "{r}");
    for k in ["reports_per_s", "rows_inserted_per_s", "policy_bytes_per_s"] {
        assert!(w[k].as_f64().expect(k) > 0.0, "{k}: {r}");
    }
    let (p50, p99, max) = (
        w["delivery_p50_ms"].as_f64().expect("p50"),
        w["delivery_p99_ms"].as_f64().expect("p99"),
        w["delivery_max_ms"].as_f64().expect("max"),
    );
    assert!(p50 <= p99 && p99 <= max, "{r}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn loadtest_over_two_shards_measures_every_process_and_stays_within_capacity() {
    let dir = std::env::temp_dir().join(format!("buoy-loadtest-test-{}", std::process::id()));
    let r = loadtest(
        &dir,
        &["--actors", "2", "--replay-shards", "2", "--seconds", "3"],
    );
    for k in [
        "transitions_in_per_s",
        "samples_out_per_s",
        "learner_updates_per_s",
    ] {
        assert!(r[k].as_f64().expect(k) > 0.0, "{k}: {r}");
    }
    assert_eq!(r["replay_capacity"], 10_000, "two shards of 5000");
    assert!(r["replay_items_at_end"].as_u64().expect("items") <= 10_000);
    let memory = r["memory"].as_object().expect("memory");
    for name in ["replay-0", "replay-1", "learner", "actor-0", "actor-1"] {
        let peak = memory[name]["peak_rss_bytes"].as_u64().expect(name);
        assert!(peak > 1 << 20, "{name}: {peak}");
    }
    // Actor k inserted into shard k mod 2: both shards received data.
    for k in 0..2 {
        let log = std::fs::read_to_string(dir.join(format!("logs/actor-{k}.stdout"))).expect("log");
        let ready: serde_json::Value =
            serde_json::from_str(log.lines().next().expect("ready line")).expect("JSON");
        assert_eq!(ready["replay"].as_array().map(Vec::len), Some(1), "{ready}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
