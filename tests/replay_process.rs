//! `buoy replay` as a real process: it serves, checkpoints on SIGTERM, restores with
//! `--restore`, refuses a corrupt checkpoint, and rejects bad flags with exit code 64.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use buoy_proto::Transitions;
use buoy_replay_client::{ClientOptions, ReplayClient};

struct Server {
    child: Child,
    addr: String,
    /// Its metrics endpoint (`host:port`), with `--metrics-listen`.
    metrics: Option<String>,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn start(args: &[&str]) -> Server {
    let mut child = Command::new(env!("CARGO_BIN_EXE_buoy"))
        .arg("replay")
        .args(args)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("buoy runs");
    let stdout = child.stdout.take().expect("stdout");
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let mut line = String::new();
        let _ = BufReader::new(stdout).read_line(&mut line);
        let _ = tx.send(line);
    });
    let line = rx
        .recv_timeout(Duration::from_secs(20))
        .expect("the server reports its address");
    let ready = buoy_cluster::ready::ReadyLine::parse(&line).expect("a ready line");
    let addr = format!("http://{}", ready.listening.expect("address"));
    Server {
        child,
        addr,
        metrics: ready.metrics,
    }
}

/// The Prometheus text of the metrics endpoint at `addr` (`host:port`).
fn scrape(addr: &str) -> String {
    use std::io::{Read, Write};
    let mut conn = std::net::TcpStream::connect(addr).expect("metrics endpoint");
    conn.set_read_timeout(Some(Duration::from_secs(10)))
        .expect("timeout");
    conn.write_all(b"GET /metrics HTTP/1.0\r\nHost: x\r\n\r\n")
        .expect("request");
    let mut text = String::new();
    conn.read_to_string(&mut text).expect("response");
    text
}

fn wait_exit(child: &mut Child, limit: Duration) -> Option<i32> {
    let deadline = Instant::now() + limit;
    while Instant::now() < deadline {
        if let Ok(Some(status)) = child.try_wait() {
            return status.code();
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    None
}

fn sigterm(child: &Child) {
    let ok = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .expect("kill runs");
    assert!(ok.success());
}

/// Rows of the size a `buoy replay` started from the default preset stores.
fn rows(n: usize) -> Transitions {
    let dim = buoy_config::Preset::Default.config().env.policy_obs_dim();
    let mut t = Transitions::with_obs_dim(dim);
    for i in 0..n {
        let f = i as f32;
        t.push(
            &vec![f; dim],
            (i % 5) as u32,
            f,
            &vec![f + 1.0; dim],
            false,
            false,
        );
    }
    t
}

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime")
}

fn info(addr: &str) -> buoy_proto::wire::InfoResponse {
    rt().block_on(async {
        let c = ReplayClient::new(&ClientOptions {
            endpoints: vec![addr.to_string()],
            ..Default::default()
        })
        .expect("client");
        tokio::time::timeout(Duration::from_secs(20), c.info(0))
            .await
            .expect("in time")
            .expect("info")
    })
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("buoy-replay-proc-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("dir");
    d
}

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 path")
}

/// Inserts `batches` batches of 40 rows into the server at `addr` and waits for their acks.
fn send(addr: &str, batches: usize) {
    rt().block_on(async {
        let c = ReplayClient::new(&ClientOptions {
            endpoints: vec![addr.to_string()],
            ..Default::default()
        })
        .expect("client");
        let mut w = c.writer(3, 4);
        for _ in 0..batches {
            w.send(&rows(40)).await.expect("sent");
        }
        tokio::time::timeout(Duration::from_secs(20), w.flush())
            .await
            .expect("in time")
            .expect("acked");
    })
}

#[test]
fn sigterm_checkpoints_and_restore_brings_every_item_back() {
    let dir = temp_dir("restore");
    let args = [
        "--listen",
        "127.0.0.1:0",
        "--capacity",
        "1000",
        "--min-size",
        "1",
        "--checkpoint-dir",
        s(&dir),
    ];
    let mut server = start(&args);
    send(&server.addr, 3);
    let before = info(&server.addr);
    assert_eq!(before.size, 120);
    sigterm(&server.child);
    assert_eq!(
        wait_exit(&mut server.child, Duration::from_secs(20)),
        Some(0),
        "graceful exit"
    );
    assert!(
        dir.join("replay.ckpt").exists(),
        "checkpoint written at shutdown"
    );

    let mut restored_args = args.to_vec();
    restored_args.push("--restore");
    let restored = start(&restored_args);
    let after = info(&restored.addr);
    assert_eq!(
        (after.size, after.next_key, after.inserted_total),
        (before.size, before.next_key, before.inserted_total)
    );
    drop(restored);

    let path = dir.join("replay.ckpt");
    let mut bytes = std::fs::read(&path).expect("read");
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x01;
    std::fs::write(&path, bytes).expect("write");
    let out = Command::new(env!("CARGO_BIN_EXE_buoy"))
        .arg("replay")
        .args(&restored_args)
        .env("RUST_LOG", "warn")
        .output()
        .expect("runs");
    assert_eq!(
        out.status.code(),
        Some(1),
        "a corrupt checkpoint is a runtime failure"
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("checksum"), "says why: {err}");
}

#[test]
fn bad_replay_flags_exit_64() {
    let dir = temp_dir("flags");
    let cases: Vec<Vec<String>> = vec![
        vec!["--tls-cert".into(), "/nonexistent.pem".into()],
        vec!["--restore".into()],
        vec!["--capacity".into(), "0".into()],
        vec![
            "--samples-per-insert".into(),
            "8".into(),
            "--error-buffer".into(),
            "1".into(),
            "--min-size".into(),
            "1".into(),
        ],
        vec![
            "--auth-token-file".into(),
            s(&dir.join("missing-token")).into(),
        ],
        vec![
            "--tls-cert".into(),
            "/nonexistent.pem".into(),
            "--tls-key".into(),
            "/nonexistent.key".into(),
        ],
    ];
    for args in cases {
        let out = Command::new(env!("CARGO_BIN_EXE_buoy"))
            .arg("replay")
            .args(["--listen", "127.0.0.1:0"])
            .args(&args)
            .env("RUST_LOG", "warn")
            .output()
            .expect("runs");
        assert_eq!(
            out.status.code(),
            Some(64),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

/// Rows of `dim` observation values whose actions are `actions`.
fn rows_with(dim: usize, actions: &[u32]) -> Transitions {
    let mut t = Transitions::with_obs_dim(dim);
    for (i, &a) in actions.iter().enumerate() {
        let f = i as f32;
        t.push(&vec![f; dim], a, f, &vec![f + 1.0; dim], false, false);
    }
    t
}

#[test]
fn a_replay_for_a_finer_action_set_stores_its_actions_and_refuses_one_past_it() {
    let dir = temp_dir("discrete17");
    let cfg = dir.join("discrete17.toml");
    std::fs::write(&cfg, "[env]\naction_space = \"discrete17\"\n").expect("config");
    let server = start(&[
        "--listen",
        "127.0.0.1:0",
        "--min-size",
        "1",
        "--config",
        s(&cfg),
    ]);
    assert_eq!(info(&server.addr).num_actions, 17);
    let dim = buoy_config::Preset::Default.config().env.policy_obs_dim();
    let refusal = rt().block_on(async {
        let c = ReplayClient::new(&ClientOptions {
            endpoints: vec![server.addr.clone()],
            ..Default::default()
        })
        .expect("client");
        let mut w = c.writer(0, 1);
        w.send(&rows_with(dim, &[0, 5, 16])).await.expect("sent");
        tokio::time::timeout(Duration::from_secs(20), w.flush())
            .await
            .expect("in time")
            .expect("every index of the set is stored");
        let mut w = c.writer(0, 1);
        let sent = w.send(&rows_with(dim, &[3, 17])).await;
        let flushed = tokio::time::timeout(Duration::from_secs(20), w.flush())
            .await
            .expect("in time");
        sent.and(flushed).expect_err("index 17 is outside the set")
    });
    assert_eq!(
        refusal.code(),
        Some(tonic::Code::InvalidArgument),
        "{refusal}"
    );
    assert!(
        refusal
            .to_string()
            .contains("action 17 at row 1 is outside 0..17"),
        "says why: {refusal}"
    );
    let after = info(&server.addr);
    assert_eq!(
        (after.size, after.rejected_batches),
        (3, 1),
        "nothing of the refused batch is stored"
    );
}

#[test]
fn a_killed_replay_restored_from_its_checkpoint_reports_exactly_what_it_accepted_since() {
    let dir = temp_dir("lost");
    let args = [
        "--listen",
        "127.0.0.1:0",
        "--capacity",
        "1000",
        "--min-size",
        "1",
        "--checkpoint-dir",
        s(&dir),
    ];
    let mut server = start(&args);
    send(&server.addr, 2);
    let saved = rt().block_on(async {
        let ch = tonic::transport::Endpoint::from_shared(server.addr.clone())
            .expect("url")
            .connect()
            .await
            .expect("connect");
        buoy_proto::wire::replay_client::ReplayClient::new(ch)
            .checkpoint(buoy_proto::wire::CheckpointRequest {})
            .await
            .expect("checkpoint")
            .into_inner()
    });
    assert_eq!(saved.items, 80);
    // Three more batches acknowledged after the checkpoint, then the process dies.
    send(&server.addr, 3);
    assert_eq!(info(&server.addr).next_key, 200);
    let _ = server.child.kill();
    let _ = server.child.wait();

    let mut restored_args = args.to_vec();
    restored_args.push("--restore");
    let mut with_metrics = restored_args.clone();
    with_metrics.extend(["--metrics-listen", "127.0.0.1:0"]);
    let restored = start(&with_metrics);
    let after = info(&restored.addr);
    assert_eq!((after.size, after.next_key), (80, 80));
    assert_eq!(
        after.lost_at_restore, 120,
        "the three batches acknowledged since"
    );
    let text = scrape(restored.metrics.as_deref().expect("a metrics address"));
    assert!(
        text.contains("\nbuoy_replay_lost_at_restore 120\n"),
        "the loss in the metrics: {text}"
    );
    drop(restored);
    // A graceful stop loses nothing: the next restore reports none.
    let mut again = start(&restored_args);
    sigterm(&again.child);
    assert_eq!(
        wait_exit(&mut again.child, Duration::from_secs(20)),
        Some(0)
    );
    let last = start(&restored_args);
    assert_eq!(info(&last.addr).lost_at_restore, 0);
}
