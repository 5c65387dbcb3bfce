//! Helpers for the tests that run `buoy` processes on loopback.
#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use buoy_proto::wire;

/// A running `buoy` process, killed when dropped.
pub struct Proc {
    pub child: Child,
    /// Its ready line.
    pub ready: buoy_cluster::ready::ReadyLine,
}

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Proc {
    /// `http://` + the address of its ready line.
    pub fn url(&self) -> String {
        format!(
            "http://{}",
            self.ready
                .listening
                .as_deref()
                .expect("a listening address")
        )
    }

    /// Sends SIGTERM (SIGKILL with `kill9`).
    pub fn signal(&self, kill9: bool) {
        let sig = if kill9 { "-KILL" } else { "-TERM" };
        let ok = Command::new("kill")
            .args([sig, &self.child.id().to_string()])
            .status()
            .expect("kill");
        assert!(ok.success());
    }
}

/// Starts `buoy args…` and waits for its ready line. Its log is dropped; with
/// `BUOY_TEST_LOGS` set it goes to the test's stderr (at `RUST_LOG`'s level, default `warn`).
pub fn start(args: &[&str]) -> Proc {
    let mut c = Command::new(env!("CARGO_BIN_EXE_buoy"));
    c.args(args);
    if std::env::var_os("BUOY_TEST_LOGS").is_some() {
        let level = std::env::var("RUST_LOG").unwrap_or_else(|_| "warn".into());
        c.env("RUST_LOG", level).stderr(Stdio::inherit());
    } else {
        c.env("RUST_LOG", "warn").stderr(Stdio::null());
    }
    start_command(c)
}

/// Starts `command` (a `buoy` role, however launched) and waits for its ready line on stdout.
pub fn start_command(mut command: Command) -> Proc {
    let mut child = command.stdout(Stdio::piped()).spawn().expect("buoy runs");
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
    let ready = buoy_cluster::ready::ReadyLine::parse(&line).expect("a ready line");
    Proc { child, ready }
}

/// Starts `buoy replay` with `args` and the rate limiter [`TINY`]'s runs train under: 64 items
/// before sampling, 4 samples per insert, a buffer of 4096.
pub fn start_replay(args: &[&str]) -> Proc {
    let mut a = vec![
        "replay",
        "--min-size",
        "64",
        "--samples-per-insert",
        "4",
        "--error-buffer",
        "4096",
    ];
    a.extend_from_slice(args);
    start(&a)
}

/// Starts `buoy learner` on `addr` sampling from `replay`, with `extra` flags appended.
pub fn start_learner(addr: &str, replay: &str, run: &Path, cfg: &Path, extra: &[&str]) -> Proc {
    let mut a = vec![
        "learner",
        "--listen",
        addr,
        "--replay",
        replay,
        "--run-dir",
        p(run),
        "--config",
        p(cfg),
    ];
    a.extend_from_slice(extra);
    start(&a)
}

/// A port nothing listens on right now.
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .expect("bind")
        .local_addr()
        .expect("addr")
        .port()
}

fn rt() -> tokio::runtime::Runtime {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .expect("runtime")
}

/// The learner's status, or None when it does not answer.
pub fn status(url: &str) -> Option<wire::LearnerStatus> {
    rt().block_on(async {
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

/// A replay server's info, or None when it does not answer.
pub fn replay_info(url: &str) -> Option<wire::InfoResponse> {
    rt().block_on(async {
        let mut c = wire::replay_client::ReplayClient::connect(url.to_string())
            .await
            .ok()?;
        let s = tokio::time::timeout(Duration::from_secs(5), c.info(wire::InfoRequest {}))
            .await
            .ok()?
            .ok()?;
        Some(s.into_inner())
    })
}

/// Polls the learner at `url` until `ok` holds (90 s at most).
pub fn wait_for(
    url: &str,
    what: &str,
    ok: impl Fn(&wire::LearnerStatus) -> bool,
) -> wire::LearnerStatus {
    let deadline = Instant::now() + Duration::from_secs(90);
    let mut last = None;
    loop {
        if let Some(s) = status(url) {
            if ok(&s) {
                return s;
            }
            last = Some(s);
        }
        assert!(
            Instant::now() < deadline,
            "timed out waiting for {what}; the last status: {last:?}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}

/// Waits up to `limit` for `child` to exit; its exit code.
pub fn wait_exit(child: &mut Child, limit: Duration) -> Option<i32> {
    let deadline = Instant::now() + limit;
    while Instant::now() < deadline {
        if let Ok(Some(st)) = child.try_wait() {
            return st.code();
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    None
}

/// Runs `buoy args…` to the end (at most `limit`, then killed), its stdout and stderr in files
/// under `dir`; (exit code, stdout, stderr).
pub fn run_buoy(dir: &Path, args: &[&str], limit: Duration) -> (Option<i32>, String, String) {
    let (so, se) = (dir.join("stdout"), dir.join("stderr"));
    let mut child = Command::new(env!("CARGO_BIN_EXE_buoy"))
        .args(args)
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(std::fs::File::create(&so).expect("stdout file"))
        .stderr(std::fs::File::create(&se).expect("stderr file"))
        .spawn()
        .expect("buoy runs");
    let code = wait_exit(&mut child, limit);
    if code.is_none() {
        let _ = child.kill();
    }
    let read = |f: &Path| std::fs::read_to_string(f).unwrap_or_default();
    (code, read(&so), read(&se))
}

pub fn p(path: &Path) -> &str {
    path.to_str().expect("utf-8")
}

/// A fresh temporary folder.
pub fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("buoy-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("dir");
    d
}

/// Small networks and frequent reports, so processes train and report within seconds.
pub const TINY: &str = r#"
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

/// Processes that still name `run_dir` in their command line or environment (every role a
/// launcher starts has its settings file there, `BUOY_CONFIG`), with their command lines.
pub fn left_running(run_dir: &Path) -> Vec<String> {
    let needle = run_dir.display().to_string();
    let mut left = Vec::new();
    for e in std::fs::read_dir("/proc")
        .expect("/proc")
        .filter_map(Result::ok)
    {
        let p = e.path();
        if !e
            .file_name()
            .to_string_lossy()
            .bytes()
            .all(|b| b.is_ascii_digit())
        {
            continue;
        }
        let read = |f: &str| {
            String::from_utf8_lossy(&std::fs::read(p.join(f)).unwrap_or_default())
                .replace('\0', " ")
        };
        let (cmd, env) = (read("cmdline"), read("environ"));
        if cmd.contains(&needle) || env.contains(&needle) {
            left.push(cmd);
        }
    }
    left
}
