//! `buoy loadtest` over two replay shards (3 s): every process is measured, data flows both ways
//! through both shards, and the replay holds no more than its capacity.

use std::process::Command;

#[test]
fn loadtest_over_two_shards_measures_every_process_and_stays_within_capacity() {
    let dir = std::env::temp_dir().join(format!("buoy-loadtest-test-{}", std::process::id()));
    let out = Command::new(env!("CARGO_BIN_EXE_buoy"))
        .args([
            "loadtest",
            "--actors",
            "2",
            "--replay-shards",
            "2",
            "--seconds",
            "3",
            "--capacity",
            "5000",
            "--envs-per-actor",
            "4",
            "--json",
            "--run-dir",
            dir.to_str().expect("utf-8"),
        ])
        .env("RUST_LOG", "warn")
        .output()
        .expect("buoy runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8_lossy(&out.stdout);
    let r: serde_json::Value =
        serde_json::from_str(text.lines().last().expect("a line")).expect("JSON");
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
