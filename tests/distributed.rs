//! The distributed topology as separate processes: `buoy replay`, `buoy learner` and
//! `buoy actor` on loopback. The learner checkpoints on SIGTERM and exits 0; restarted with
//! `--resume` on the same address, it continues its update count and policy versions, and
//! the actor, which kept running, reconnects to it and adopts the new versions.

mod common;

use std::path::PathBuf;
use std::process::Command;
use std::time::Duration;

use common::{TINY, free_port, p, start, start_learner, start_replay, wait_exit, wait_for};

#[test]
fn sigterm_checkpoints_the_learner_and_resume_continues_with_the_same_actor() {
    let dir: PathBuf =
        std::env::temp_dir().join(format!("buoy-distributed-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("dir");
    let cfg = dir.join("tiny.toml");
    std::fs::write(&cfg, TINY).expect("config");
    let run = dir.join("run");

    let replay = start_replay(&["--listen", "127.0.0.1:0"]);
    let replay_url = format!(
        "http://{}",
        replay.ready.listening.as_deref().expect("addr")
    );
    let learner_addr = format!("127.0.0.1:{}", free_port());
    let learner_url = format!("http://{learner_addr}");
    let mut learner = start_learner(&learner_addr, &replay_url, &run, &cfg, &[]);
    let _actor = start(&[
        "actor",
        "--replay",
        &replay_url,
        "--learner",
        &learner_url,
        "--config",
        p(&cfg),
    ]);
    let before = wait_for(&learner_url, "100 updates and reported steps", |s| {
        s.updates >= 100 && s.env_steps > 0 && s.policy_version > 1
    });

    let kill = Command::new("kill")
        .args(["-TERM", &learner.child.id().to_string()])
        .status()
        .expect("kill");
    assert!(kill.success());
    assert_eq!(
        wait_exit(&mut learner.child, Duration::from_secs(30)),
        Some(0)
    );
    let (_, saved) = buoy_learner::checkpoint::load(&run).expect("checkpoint on SIGTERM");
    assert!(
        saved.state.updates >= before.updates,
        "{:?} vs {before:?}",
        saved.state
    );
    assert!(saved.state.policy_version >= before.policy_version);

    let _learner = start_learner(
        &learner_addr,
        &replay_url,
        &run,
        &cfg,
        &["--resume", p(&run)],
    );
    let after = wait_for(&learner_url, "the resumed learner to train on", |s| {
        s.updates > saved.state.updates + 50 && s.env_steps > saved.state.env_steps
    });
    assert!(
        after.policy_version > saved.state.policy_version,
        "{after:?}"
    );
    assert!(
        after.env_steps > saved.state.env_steps,
        "the actor reconnected: {after:?}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
