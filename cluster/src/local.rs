//! The distributed topology as separate OS processes on loopback (`buoy cluster local`) —
//! replay shard(s), one learner, N actors — the same processes and flags as the compose file.
//! Every child is this binary; each binds port 0 and its ready line (one JSON object on
//! stdout) tells the launcher where it listens. Child output goes to `<run>/logs/`. SIGINT and
//! SIGTERM are forwarded (actors first, then the learner, which checkpoints, then the replay
//! shards, which checkpoint), and the launcher waits for all of them.

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use buoy_net::stop::Stop;
use serde_json::Value;

use crate::ready::ReadyLine;
use crate::{ClusterError, io};

/// One child process.
#[derive(Debug)]
pub struct Proc {
    /// `replay-0`, `learner`, `actor-3`…
    pub name: String,
    /// The process.
    pub child: Child,
    /// Its ready line.
    pub ready: ReadyLine,
}

impl Proc {
    /// The address it listens on (`host:port`), from its ready line.
    pub fn listening(&self) -> Option<&str> {
        self.ready.listening.as_deref()
    }

    /// Its metrics endpoint, from its ready line.
    pub fn metrics(&self) -> Option<&str> {
        self.ready.metrics.as_deref()
    }

    /// Sends `signal` (SIGTERM, SIGKILL…); a process that has exited is left alone.
    pub fn signal(&mut self, signal: nix::sys::signal::Signal) {
        if matches!(self.child.try_wait(), Ok(None)) {
            let pid = nix::unistd::Pid::from_raw(self.child.id() as i32);
            let _ = nix::sys::signal::kill(pid, signal);
        }
    }

    /// Waits up to `limit` for the exit; its code (None: still running, or killed by a signal).
    pub fn wait(&mut self, limit: Duration) -> Option<i32> {
        let start = Instant::now();
        while start.elapsed() < limit {
            if let Ok(Some(s)) = self.child.try_wait() {
                return s.code();
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        None
    }
}

/// What to start.
#[derive(Clone, Debug)]
pub struct LocalOptions {
    /// The `buoy` binary.
    pub exe: PathBuf,
    /// Config file for every process (BUOY_CONFIG).
    pub config: Option<PathBuf>,
    /// Run folder: `learner/`, `replay-K/`, `logs/`.
    pub dir: PathBuf,
    /// Actor processes.
    pub actors: usize,
    /// Replay servers; actor k inserts into shard k mod shards, the learner samples from all.
    pub replay_shards: usize,
    /// Extra learner flags.
    pub learner_args: Vec<String>,
    /// Extra actor flags.
    pub actor_args: Vec<String>,
    /// How long a child may take to print its ready line.
    pub ready_timeout: Duration,
    /// The processes' log filter (`RUST_LOG`); none: inherited.
    pub log_filter: Option<String>,
}

/// The running topology.
#[derive(Debug)]
pub struct Local {
    /// Replay shards.
    pub replay: Vec<Proc>,
    /// The learner.
    pub learner: Proc,
    /// Actors.
    pub actors: Vec<Proc>,
    opts: LocalOptions,
}

/// Starts `exe args…` as `name`, logging to `dir/logs/name.{log,stdout}`, and waits for its
/// ready line.
pub fn spawn(opts: &LocalOptions, name: &str, args: &[String]) -> Result<Proc, ClusterError> {
    let logs = opts.dir.join("logs");
    std::fs::create_dir_all(&logs).map_err(io(&logs))?;
    let log_path = logs.join(format!("{name}.log"));
    let stderr = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .map_err(io(&log_path))?;
    let mut cmd = Command::new(&opts.exe);
    cmd.args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::from(stderr));
    if let Some(c) = &opts.config {
        cmd.env("BUOY_CONFIG", c);
    }
    if let Some(f) = &opts.log_filter {
        cmd.env("RUST_LOG", f);
    }
    // A role outlives no launcher: killed with SIGKILL, this process cannot stop its roles, so
    // each stops itself once its parent is gone.
    cmd.env(
        buoy_net::stop::PARENT_PID_VAR,
        std::process::id().to_string(),
    );
    let mut child = cmd.spawn().map_err(io(&opts.exe))?;
    let Some(stdout) = child.stdout.take() else {
        return Err(ClusterError::BadReadyLine {
            name: name.to_string(),
            line: "(no stdout)".into(),
        });
    };
    let out_path = logs.join(format!("{name}.stdout"));
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let mut file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(out_path)
            .ok();
        let mut first = true;
        for line in BufReader::new(stdout).lines().map_while(Result::ok) {
            if first {
                let _ = tx.send(line.clone());
                first = false;
            }
            if let Some(f) = file.as_mut() {
                let _ = writeln!(f, "{line}");
            }
        }
    });
    let line = match rx.recv_timeout(opts.ready_timeout) {
        Ok(l) => l,
        Err(_) => {
            let _ = child.kill();
            let _ = child.wait();
            let log = std::fs::read_to_string(&log_path).unwrap_or_default();
            let tail: Vec<&str> = log.lines().rev().take(5).collect();
            return Err(ClusterError::NotReady {
                name: name.to_string(),
                log_tail: tail.into_iter().rev().collect::<Vec<_>>().join(" | "),
            });
        }
    };
    let ready = ReadyLine::parse(&line).ok_or_else(|| ClusterError::BadReadyLine {
        name: name.to_string(),
        line: line.clone(),
    })?;
    Ok(Proc {
        name: name.to_string(),
        child,
        ready,
    })
}

impl Local {
    /// Starts the replay shards, then the learner, then the actors.
    pub fn start(opts: LocalOptions) -> Result<Self, ClusterError> {
        let mut replay = Vec::new();
        for k in 0..opts.replay_shards.max(1) {
            let ckpt = opts.dir.join(format!("replay-{k}"));
            let args = vec![
                "replay".into(),
                "--listen".into(),
                "127.0.0.1:0".into(),
                "--metrics-listen".into(),
                "127.0.0.1:0".into(),
                "--checkpoint-dir".into(),
                ckpt.display().to_string(),
            ];
            replay.push(spawn(&opts, &format!("replay-{k}"), &args)?);
        }
        let urls: Vec<String> = replay
            .iter()
            .filter_map(|r| r.listening().map(|a| format!("http://{a}")))
            .collect();
        let mut args: Vec<String> = vec![
            "learner".into(),
            "--listen".into(),
            "127.0.0.1:0".into(),
            "--metrics-listen".into(),
            "127.0.0.1:0".into(),
            "--run-dir".into(),
            opts.dir.join("learner").display().to_string(),
        ];
        for u in &urls {
            args.extend(["--replay".into(), u.clone()]);
        }
        args.extend(opts.learner_args.iter().cloned());
        let learner = spawn(&opts, "learner", &args)?;
        let mut local = Self {
            replay,
            learner,
            actors: Vec::new(),
            opts,
        };
        for id in 0..local.opts.actors {
            let a = local.spawn_actor(id)?;
            local.actors.push(a);
        }
        Ok(local)
    }

    /// The learner's gRPC URL.
    pub fn learner_url(&self) -> String {
        format!(
            "http://{}",
            self.learner.listening().unwrap_or("127.0.0.1:0")
        )
    }

    /// The replay shards' gRPC URLs.
    pub fn replay_urls(&self) -> Vec<String> {
        self.replay
            .iter()
            .map(|r| format!("http://{}", r.listening().unwrap_or("127.0.0.1:0")))
            .collect()
    }

    /// Starts actor `id` (a new process; used again to restart a crashed one).
    pub fn spawn_actor(&self, id: usize) -> Result<Proc, ClusterError> {
        let urls = self.replay_urls();
        let mut args: Vec<String> = vec![
            "actor".into(),
            "--actor-id".into(),
            id.to_string(),
            "--seed".into(),
            (id + 1).to_string(),
            "--replay".into(),
            urls[id % urls.len()].clone(),
            "--learner".into(),
            self.learner_url(),
        ];
        args.extend(self.opts.actor_args.iter().cloned());
        spawn(&self.opts, &format!("actor-{id}"), &args)
    }

    /// Where everything is, as one JSON object: the run folder, the gRPC URLs, each process's
    /// metrics endpoint and the actor count (the launcher's ready line).
    pub fn addresses(&mut self) -> Value {
        let metrics: std::collections::BTreeMap<String, String> = self
            .all()
            .filter_map(|p| p.metrics().map(|m| (p.name.clone(), m.to_string())))
            .collect();
        serde_json::json!({
            "run_dir": self.opts.dir.display().to_string(),
            "replay": self.replay_urls(),
            "learner": self.learner_url(),
            "metrics": metrics,
            "actors": self.actors.len(),
        })
    }

    /// Every process, for signalling and measuring.
    pub fn all(&mut self) -> impl Iterator<Item = &mut Proc> {
        self.actors
            .iter_mut()
            .chain(std::iter::once(&mut self.learner))
            .chain(self.replay.iter_mut())
    }

    /// Stops everything in order — actors, learner (checkpoints), replay (checkpoints) — with
    /// SIGTERM, killing whatever has not exited after `grace`. Returns the learner's exit code.
    pub fn stop(&mut self, grace: Duration) -> Option<i32> {
        stop_group(&mut self.actors.iter_mut().collect::<Vec<_>>(), grace);
        stop_group(&mut [&mut self.learner], grace);
        let code = self
            .learner
            .child
            .try_wait()
            .ok()
            .flatten()
            .and_then(|s| s.code());
        stop_group(&mut self.replay.iter_mut().collect::<Vec<_>>(), grace);
        for p in self.all() {
            let _ = p.child.wait();
        }
        code
    }
}

/// Stops one group of processes: SIGCONT (a stopped process handles nothing) and SIGTERM to
/// all, one shared deadline `grace` away, SIGKILL to whoever is left, each named in a warning.
/// The order between groups (actors, then the learner, then the replay) is the caller's.
pub(crate) fn stop_group(procs: &mut [&mut Proc], grace: Duration) {
    use nix::sys::signal::Signal;
    for p in procs.iter_mut() {
        p.signal(Signal::SIGCONT);
        p.signal(Signal::SIGTERM);
    }
    let deadline = Instant::now() + grace;
    for p in procs.iter_mut() {
        if p.wait(deadline.saturating_duration_since(Instant::now()))
            .is_none()
            && matches!(p.child.try_wait(), Ok(None))
        {
            tracing::warn!(process = %p.name, "did not stop within the grace period; killed");
            p.signal(Signal::SIGKILL);
        }
        let _ = p.child.wait();
    }
}

impl Drop for Local {
    fn drop(&mut self) {
        for p in self.all() {
            let _ = p.child.kill();
            let _ = p.child.wait();
        }
    }
}

/// The default run folder: `runs/cluster-<UTC time>`.
pub fn default_dir() -> PathBuf {
    PathBuf::from("runs").join(format!("cluster-{}", buoy_base::clock::utc_stamp()))
}

/// Supervises a running topology until the learner finishes (Ok) or fails, or `stop` is
/// triggered (Ok: everything was stopped in order). A crashed actor is reported and dropped;
/// the others and the learner go on. Its progress, read from the learner's `Status` once a
/// second, goes to stderr as `buoy train`'s does (`crate::progress`), against `budget`
/// environment steps when the run has one.
pub fn supervise(local: &mut Local, stop: &Stop, budget: Option<u64>) -> Result<(), ClusterError> {
    let mut watch = crate::progress::StatusProgress::new(local.learner_url(), budget);
    let result = supervise_until_done(local, stop, &mut watch);
    watch.finish();
    result
}

fn supervise_until_done(
    local: &mut Local,
    stop: &Stop,
    progress: &mut crate::progress::StatusProgress,
) -> Result<(), ClusterError> {
    let dir = local.opts.dir.clone();
    // When every actor has exited (their shares of the budget spent, or crashed) and the
    // learner has not finished within this long of the last one, nothing more can come: the
    // learner is stopped (it checkpoints; `--resume` goes on from there).
    const NO_ACTORS_GRACE: Duration = Duration::from_secs(10);
    let mut actors_gone_at: Option<Instant> = None;
    loop {
        progress.poll();
        if stop.is_triggered() {
            eprintln!("signal: stopping actors, learner and replay");
            local.stop(Duration::from_secs(30));
            return Ok(());
        }
        if let Ok(Some(status)) = local.learner.child.try_wait() {
            // The learner finished (its budget) and told the actors to stop.
            for a in &mut local.actors {
                a.wait(Duration::from_secs(10));
            }
            local.stop(Duration::from_secs(30));
            return if status.success() {
                eprintln!(
                    "learner finished; results in {}",
                    dir.join("learner").display()
                );
                Ok(())
            } else {
                Err(ClusterError::LearnerFailed {
                    status: status.to_string(),
                    log: log_of(&dir, "learner"),
                })
            };
        }
        local.actors.retain_mut(|a| match a.child.try_wait() {
            Ok(Some(status)) if !status.success() => {
                eprintln!(
                    "{} exited with {status}; see {}",
                    a.name,
                    log_of(&dir, &a.name).display()
                );
                false
            }
            _ => true,
        });
        if local
            .actors
            .iter_mut()
            .all(|a| matches!(a.child.try_wait(), Ok(Some(_))))
        {
            let since = *actors_gone_at.get_or_insert_with(Instant::now);
            if since.elapsed() >= NO_ACTORS_GRACE {
                eprintln!(
                    "every actor has exited and the learner has not finished: stopping it (it checkpoints; --resume goes on); results in {}",
                    dir.join("learner").display()
                );
                local.stop(Duration::from_secs(30));
                return Ok(());
            }
        }
        std::thread::sleep(Duration::from_millis(200));
    }
}

fn log_of(dir: &Path, name: &str) -> PathBuf {
    dir.join("logs").join(format!("{name}.log"))
}
