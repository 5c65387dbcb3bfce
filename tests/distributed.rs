//! The distributed topology as separate processes: `buoy replay`, `buoy learner` and
//! `buoy actor` on loopback. The learner checkpoints on SIGTERM and exits 0; restarted with
//! `--resume` on the same address, it continues its update count and policy versions, and
//! the actor, which kept running, reconnects to it and adopts the new versions.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use buoy_proto::wire;

struct Proc {
    child: Child,
    ready: serde_json::Value,
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn start(args: &[&str]) -> Proc {
    let mut child = Command::new(env!("CARGO_BIN_EXE_buoy"))
        .args(args)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("buoy runs");
    let stdout = child.stdout.take().expect("stdout");
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut lines = BufReader::new(stdout).lines();
        if let Some(Ok(line)) = lines.next() {
            let _ = tx.send(line);
        }
        // Keep draining so the process never writes into a closed pipe.
        for _ in lines {}
    });
    let line = rx
        .recv_timeout(Duration::from_secs(30))
        .expect("the process reports readiness");
    let ready = serde_json::from_str(line.trim()).expect("one JSON line");
    Proc { child, ready }
}

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .expect("bind")
        .local_addr()
        .expect("addr")
        .port()
}

fn status(url: &str) -> Option<wire::LearnerStatus> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime");
    rt.block_on(async {
        let mut c = wire::policy_client::PolicyClient::connect(url.to_string())
            .await
            .ok()?;
        let s = tokio::time::timeout(
            Duration::from_secs(5),
            c.status(wire::LearnerStatusRequest {}),
        )
        .await
        .ok()?
        .ok()?;
        Some(s.into_inner())
    })
}

fn wait_for(
    url: &str,
    what: &str,
    ok: impl Fn(&wire::LearnerStatus) -> bool,
) -> wire::LearnerStatus {
    let deadline = Instant::now() + Duration::from_secs(90);
    loop {
        if let Some(s) = status(url)
            && ok(&s)
        {
            return s;
        }
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(100));
    }
}

fn wait_exit(child: &mut Child, limit: Duration) -> Option<i32> {
    let deadline = Instant::now() + limit;
    while Instant::now() < deadline {
        if let Ok(Some(st)) = child.try_wait() {
            return st.code();
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    None
}

fn p(path: &Path) -> &str {
    path.to_str().expect("utf-8")
}

const TINY: &str = r#"
[sac]
hidden = [16, 16]
batch_size = 16

[learner]
eval_every = 200
checkpoint_every = 100000
log_every = 50

[learner.eval]
episodes = 1

[actor]
envs = 4
insert_rows = 16
report_every_ms = 100
"#;

#[test]
fn sigterm_checkpoints_the_learner_and_resume_continues_with_the_same_actor() {
    let dir: PathBuf =
        std::env::temp_dir().join(format!("buoy-distributed-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("dir");
    let cfg = dir.join("tiny.toml");
    std::fs::write(&cfg, TINY).expect("config");
    let run = dir.join("run");

    let replay = start(&[
        "replay",
        "--listen",
        "127.0.0.1:0",
        "--min-size",
        "64",
        "--samples-per-insert",
        "4",
        "--error-buffer",
        "4096",
    ]);
    let replay_url = format!(
        "http://{}",
        replay.ready["listening"].as_str().expect("addr")
    );
    let learner_addr = format!("127.0.0.1:{}", free_port());
    let learner_url = format!("http://{learner_addr}");
    let learner_args = |resume: bool| {
        let mut a = vec![
            "learner".to_string(),
            "--listen".into(),
            learner_addr.clone(),
            "--replay".into(),
            replay_url.clone(),
            "--run-dir".into(),
            p(&run).into(),
            "--config".into(),
            p(&cfg).into(),
        ];
        if resume {
            a.push("--resume".into());
            a.push(p(&run).into());
        }
        a
    };
    let args: Vec<String> = learner_args(false);
    let mut learner = start(&args.iter().map(String::as_str).collect::<Vec<_>>());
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

    let args: Vec<String> = learner_args(true);
    let _learner = start(&args.iter().map(String::as_str).collect::<Vec<_>>());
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
