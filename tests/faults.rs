//! Faults a real run meets, against real processes on loopback: an actor killed with SIGKILL
//! and restarted, and the replay server stopped (SIGTERM → checkpoint) and restored on the
//! same address while the learner and an actor keep running.

mod common;

use std::time::{Duration, Instant};

use common::{
    Proc, TINY, free_port, p, replay_info, start, start_learner, temp_dir, wait_exit, wait_for,
};

fn replay(args: &[&str]) -> Proc {
    common::start_replay(args)
}

fn actor(id: &str, replay_url: &str, learner_url: &str, cfg: &str) -> Proc {
    start(&[
        "actor",
        "--actor-id",
        id,
        "--replay",
        replay_url,
        "--learner",
        learner_url,
        "--config",
        cfg,
    ])
}

#[test]
fn a_killed_actor_leaves_the_rest_running_and_its_restart_adopts_the_current_policy() {
    let dir = temp_dir("fault-actor");
    let cfg = dir.join("tiny.toml");
    std::fs::write(&cfg, TINY).expect("config");
    let replay = replay(&["--listen", "127.0.0.1:0"]);
    let learner = start_learner("127.0.0.1:0", &replay.url(), &dir.join("run"), &cfg, &[]);
    let lurl = learner.url();
    let a0 = actor("0", &replay.url(), &lurl, p(&cfg));
    let _a1 = actor("1", &replay.url(), &lurl, p(&cfg));
    wait_for(&lurl, "both actors reporting and training", |s| {
        s.updates >= 50 && s.actors.len() == 2 && s.actors.iter().all(|a| a.env_steps > 0)
    });

    a0.signal(true);
    let mut a0 = a0;
    assert_eq!(
        wait_exit(&mut a0.child, Duration::from_secs(10)),
        None,
        "killed by a signal"
    );
    let killed = wait_for(&lurl, "status after the kill", |_| true);
    let inserted = replay_info(&replay.url())
        .expect("replay answers")
        .inserted_total;
    let steps_of = |s: &buoy_proto::wire::LearnerStatus, id: u64| {
        s.actors
            .iter()
            .find(|a| a.actor_id == id)
            .map_or(0, |a| a.env_steps)
    };
    let a1_before = steps_of(&killed, 1);
    // Learner and replay keep going on the other actor's data.
    let on = wait_for(&lurl, "training to go on without actor 0", |s| {
        s.updates >= killed.updates + 50 && steps_of(s, 1) > a1_before
    });
    assert!(replay_info(&replay.url()).expect("replay").inserted_total > inserted);

    // A restarted actor 0 rejoins and acts with the current version (or a newer one).
    let version = on.policy_version;
    let a0_before = steps_of(&on, 0);
    let _a0 = actor("0", &replay.url(), &lurl, p(&cfg));
    let back = wait_for(&lurl, "the restarted actor to report", |s| {
        s.actors
            .iter()
            .any(|a| a.actor_id == 0 && a.env_steps > a0_before && a.policy_version >= version)
    });
    assert!(back.updates > on.updates, "{back:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_restored_replay_server_loses_nothing_checkpointed_and_everyone_reconnects() {
    let dir = temp_dir("fault-replay");
    let cfg = dir.join("tiny.toml");
    std::fs::write(&cfg, TINY).expect("config");
    let addr = format!("127.0.0.1:{}", free_port());
    let ckpt = dir.join("replay");
    let args = ["--listen", addr.as_str(), "--checkpoint-dir", p(&ckpt)];
    let mut server = replay(&args);
    let rurl = server.url();
    let learner = start_learner("127.0.0.1:0", &rurl, &dir.join("run"), &cfg, &[]);
    let lurl = learner.url();
    let _actor = actor("0", &rurl, &lurl, p(&cfg));
    wait_for(&lurl, "training", |s| s.updates >= 50 && s.env_steps > 0);

    let before = replay_info(&rurl).expect("info");
    server.signal(false);
    assert_eq!(
        wait_exit(&mut server.child, Duration::from_secs(30)),
        Some(0),
        "SIGTERM checkpoints and exits 0"
    );
    let stopped = wait_for(&lurl, "the learner to answer with the replay down", |_| {
        true
    });

    let mut restore = args.to_vec();
    restore.push("--restore");
    let restarted = Instant::now();
    let _server = replay(&restore);
    let after = replay_info(&rurl).expect("restored info");
    assert!(
        after.size >= before.size && after.inserted_total >= before.inserted_total,
        "every item stored before the stop is back: {before:?} -> {after:?}"
    );
    let resumed = wait_for(&lurl, "learner and actor to reconnect", |s| {
        s.updates >= stopped.updates + 50 && s.env_steps > stopped.env_steps
    });
    let recovery = restarted.elapsed();
    assert!(
        recovery < Duration::from_secs(30),
        "reconnected after {recovery:?}"
    );
    // The actor's steps reach the learner in episode reports, which can run ahead of its
    // inserts (batches waiting out a reconnect backoff): wait for one to land.
    let deadline = Instant::now() + Duration::from_secs(30);
    while replay_info(&rurl).expect("info").inserted_total <= after.inserted_total {
        assert!(
            Instant::now() < deadline,
            "the actor inserted nothing into the restored server within 30 s"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    eprintln!(
        "replay restart: {} items before, {} restored, training resumed {:.1} s after the restart ({} -> {} updates)",
        before.size,
        after.size,
        recovery.as_secs_f64(),
        stopped.updates,
        resumed.updates
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_client_that_holds_its_connection_open_cannot_block_the_replay_checkpoint() {
    let dir = temp_dir("fault-idle");
    let ckpt = dir.join("replay");
    let mut server = replay(&["--listen", "127.0.0.1:0", "--checkpoint-dir", p(&ckpt)]);
    let url = server.url();
    // One RPC on a runtime that is then never driven again: its HTTP/2 connection stays open
    // and never answers the server's goodbye.
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime");
    let client = rt.block_on(async {
        let mut c = buoy_proto::wire::replay_client::ReplayClient::connect(url.clone())
            .await
            .expect("connect");
        c.info(buoy_proto::wire::InfoRequest {})
            .await
            .expect("info");
        c
    });
    let stopped = Instant::now();
    server.signal(false);
    assert_eq!(
        wait_exit(&mut server.child, Duration::from_secs(20)),
        Some(0),
        "the server exits cleanly anyway"
    );
    assert!(
        stopped.elapsed() < Duration::from_secs(15),
        "{:?}",
        stopped.elapsed()
    );
    assert!(
        std::fs::read_dir(&ckpt).expect("checkpoint folder").count() > 0,
        "the shutdown checkpoint was written"
    );
    drop(client);
    drop(rt);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_learner_killed_with_sigkill_resumes_from_its_checkpoint_and_versions_never_go_back() {
    let dir = temp_dir("fault-learner");
    let cfg = dir.join("tiny.toml");
    std::fs::write(
        &cfg,
        TINY.replace("checkpoint_every = 100000", "checkpoint_every = 100"),
    )
    .expect("config");
    let run = dir.join("run");
    let server = replay(&["--listen", "127.0.0.1:0"]);
    let rurl = server.url();
    let addr = format!("127.0.0.1:{}", free_port());
    let lurl = format!("http://{addr}");
    let first = start_learner(&addr, &rurl, &run, &cfg, &[]);
    let _actor = actor("0", &rurl, &lurl, p(&cfg));
    let before = wait_for(&lurl, "a few checkpoints", |s| s.updates >= 350);
    first.signal(true);
    let mut first = first;
    assert_eq!(wait_exit(&mut first.child, Duration::from_secs(10)), None);
    let (_, saved) = buoy_learner::checkpoint::load(&run).expect("the last periodic checkpoint");
    assert!(saved.state.updates >= 300 && saved.state.updates <= before.updates + 200);

    let restarted = Instant::now();
    let _second = start_learner(&addr, &rurl, &run, &cfg, &["--auto-resume"]);
    let resumed = wait_for(&lurl, "the resumed learner", |_| true);
    assert!(
        resumed.updates >= saved.state.updates,
        "continues from the checkpoint: {} < {}",
        resumed.updates,
        saved.state.updates
    );
    assert!(resumed.policy_version >= saved.state.policy_version);
    // The actor, which kept running, switches to the resumed learner's new versions.
    let after = wait_for(&lurl, "the actor on a resumed version", |s| {
        s.actors
            .iter()
            .any(|a| a.policy_version > saved.state.policy_version)
    });
    assert!(after.policy_version > saved.state.policy_version);
    eprintln!(
        "learner SIGKILL: checkpoint at {} updates (version {}), killed at ≥ {}; resumed at {} updates, actor on version {} {:.1} s after the restart",
        saved.state.updates,
        saved.state.policy_version,
        before.updates,
        resumed.updates,
        after.policy_version,
        restarted.elapsed().as_secs_f64()
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_learner_killed_before_its_first_checkpoint_starts_above_its_versions_and_counts_its_updates_redone()
 {
    // Nothing to resume from (TINY checkpoints every 100,000 updates): the restart is a fresh
    // agent, and its versions still start above the killed one's, from the run's lease.
    let dir = temp_dir("fault-lease");
    let cfg = dir.join("tiny.toml");
    std::fs::write(&cfg, TINY).expect("config");
    let replay = replay(&["--listen", "127.0.0.1:0"]);
    let run = dir.join("run");
    let port = free_port().to_string();
    let addr = format!("127.0.0.1:{port}");
    let first = start_learner(&addr, &replay.url(), &run, &cfg, &["--auto-resume"]);
    let lurl = first.url();
    let _a = actor("0", &replay.url(), &lurl, p(&cfg));
    let before = wait_for(&lurl, "a few publications", |s| s.policy_version >= 3);
    first.signal(true);
    let mut first = first;
    assert_eq!(wait_exit(&mut first.child, Duration::from_secs(10)), None);
    assert!(
        !run.join("checkpoints").join("latest").exists(),
        "no checkpoint was due"
    );
    // Every version the killed learner published is within the lease it wrote first.
    let lease: u64 = std::fs::read_to_string(run.join("version-lease"))
        .expect("a version lease")
        .trim()
        .parse()
        .expect("a number");
    assert!(
        lease >= before.policy_version,
        "lease {lease} behind version {}",
        before.policy_version
    );
    // The updates mark holds every update the killed learner did.
    let mark = std::fs::read(run.join("updates-mark")).expect("an updates mark");
    let reached = u64::from_le_bytes(mark[..8].try_into().expect("8 bytes"));
    assert!(
        reached >= before.updates,
        "mark {reached} behind the {} updates seen",
        before.updates
    );
    let _second = start_learner(&addr, &replay.url(), &run, &cfg, &["--auto-resume"]);
    // From its first answer on, the restarted learner is at or above the lease, and counts
    // every update it does again: all of the killed one's, since it starts from nothing.
    let after = wait_for(&lurl, "the restarted learner", |_| true);
    assert!(
        after.policy_version >= lease,
        "version {} after the restart, the lease {lease} before",
        after.policy_version
    );
    assert_eq!(after.updates_redone, reached, "updates redone");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_supervised_learner_whose_every_checkpoint_is_unreadable_starts_from_nothing_and_says_so() {
    // A restart under supervision (`--auto-resume`) that finds no checkpoint it can load (here
    // the only ones are corrupt) used to fail at every restart; it starts from nothing, names
    // what it passed over, and trains, above every version the killed learner published.
    let dir = temp_dir("fault-unreadable");
    let cfg = dir.join("tiny.toml");
    let tiny = TINY.replace("checkpoint_every = 100000", "checkpoint_every = 100");
    assert_ne!(tiny, TINY);
    std::fs::write(&cfg, tiny).expect("config");
    let replay = replay(&["--listen", "127.0.0.1:0"]);
    let run = dir.join("run");
    let addr = format!("127.0.0.1:{}", free_port());
    let mut first = start_learner(&addr, &replay.url(), &run, &cfg, &["--auto-resume"]);
    let lurl = first.url();
    let _a = actor("0", &replay.url(), &lurl, p(&cfg));
    let ck = run.join("checkpoints");
    let deadline = Instant::now() + Duration::from_secs(90);
    while !ck.join("latest").is_file() {
        assert!(Instant::now() < deadline, "no checkpoint written");
        std::thread::sleep(Duration::from_millis(50));
    }
    let before = wait_for(&lurl, "a checkpoint's publications", |s| {
        s.policy_version >= 1
    });
    first.signal(true);
    assert_eq!(wait_exit(&mut first.child, Duration::from_secs(10)), None);
    let mut corrupted = 0;
    for e in std::fs::read_dir(&ck).expect("checkpoints").flatten() {
        let manifest = e.path().join("manifest.json");
        if manifest.is_file() {
            std::fs::write(&manifest, "{\"files\": [tor").expect("corrupt");
            corrupted += 1;
        }
    }
    assert!(corrupted >= 1, "nothing to corrupt in {}", ck.display());
    let log = dir.join("second.log");
    let mut again = std::process::Command::new(env!("CARGO_BIN_EXE_buoy"));
    again
        .args(["learner", "--listen", &addr, "--replay", &replay.url()])
        .args(["--run-dir", p(&run), "--config", p(&cfg), "--auto-resume"])
        .env("RUST_LOG", "warn")
        .stderr(std::fs::File::create(&log).expect("log"));
    let _second = common::start_command(again);
    let after = wait_for(&lurl, "the restarted learner training", |s| s.updates > 0);
    let text = std::fs::read_to_string(&log).expect("log");
    assert!(
        text.contains("starting from nothing") && text.contains("manifest.json"),
        "{text}"
    );
    assert!(
        after.policy_version > before.policy_version,
        "version {} after the restart, {} before",
        after.policy_version,
        before.policy_version
    );
    assert!(after.updates_redone >= before.updates, "{after:?}");
    let _ = std::fs::remove_dir_all(&dir);
}
