//! The pipeline's stages: child `buoy` processes run several at a time, each with its log,
//! skipped when its result is there, with a progress line per start and finish (and a live
//! line on a terminal), every finished stage's wall time appended to `stages.jsonl`.

use std::collections::BTreeMap;
use std::ffi::OsString;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use crate::{ExperimentError, io};

/// One child process the experiment runs.
pub struct Job {
    /// Shown in the progress lines.
    pub name: String,
    /// `buoy` arguments.
    pub args: Vec<OsString>,
    /// Its log (stdout and stderr).
    pub log: PathBuf,
    /// Where its stdout goes instead of the log, when the output is the result (written to
    /// `<file>.part` and renamed once the process succeeded).
    pub stdout: Option<PathBuf>,
    /// Whether its result is there (a finished stage is not run again).
    pub done: Box<dyn Fn() -> bool>,
}

impl Job {
    fn spawn(&self, exe: &Path) -> Result<Child, ExperimentError> {
        if let Some(dir) = self.log.parent() {
            std::fs::create_dir_all(dir).map_err(io(dir))?;
        }
        // Appended to: a stage resumed after an interruption keeps the earlier attempt's log.
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&self.log)
            .map_err(io(&self.log))?;
        let stdout = match &self.stdout {
            Some(p) => {
                let part = part_file(p);
                Stdio::from(std::fs::File::create(&part).map_err(io(&part))?)
            }
            None => Stdio::from(log.try_clone().map_err(io(&self.log))?),
        };
        Command::new(exe)
            .args(&self.args)
            .stdin(Stdio::null())
            .stdout(stdout)
            .stderr(Stdio::from(log))
            .spawn()
            .map_err(io(exe))
    }
}

fn part_file(p: &Path) -> PathBuf {
    let mut name = p.file_name().unwrap_or_default().to_os_string();
    name.push(".part");
    p.with_file_name(name)
}

/// Command-line arguments from anything path- or string-like.
pub fn os(args: &[&dyn AsRef<std::ffi::OsStr>]) -> Vec<OsString> {
    args.iter().map(|a| a.as_ref().to_os_string()).collect()
}

/// `h:mm:ss`.
pub fn clock(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    format!("{}:{:02}:{:02}", s / 3600, s / 60 % 60, s % 60)
}

/// The file where every finished stage's wall time is appended (one JSON object per line), so
/// a report written after a resumed run still states what the whole experiment took.
fn stages_file(out: &Path) -> PathBuf {
    out.join("stages.jsonl")
}

fn record_stage(out: &Path, name: &str, seconds: f64) -> Result<(), ExperimentError> {
    use std::io::Write;
    let path = stages_file(out);
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .map_err(io(&path))?;
    writeln!(
        f,
        "{}",
        serde_json::json!({ "stage": name, "seconds": seconds })
    )
    .map_err(io(&path))
}

/// Wall seconds of each stage that finished (the last record of a stage that ran twice).
pub fn stage_seconds(out: &Path) -> BTreeMap<String, f64> {
    let mut m = BTreeMap::new();
    for line in std::fs::read_to_string(stages_file(out))
        .unwrap_or_default()
        .lines()
    {
        if let Ok(v) = serde_json::from_str::<serde_json::Value>(line)
            && let (Some(name), Some(s)) = (v["stage"].as_str(), v["seconds"].as_f64())
        {
            m.insert(name.to_string(), s);
        }
    }
    m
}

/// Runs `jobs` at most `parallel` at a time, with a progress line per start and finish; on
/// `stop` the running ones get SIGINT (training checkpoints) and 60 s to exit.
pub fn run_jobs(
    exe: &Path,
    out: &Path,
    jobs: Vec<Job>,
    parallel: usize,
    stop: &buoy_net::stop::Stop,
    started: Instant,
) -> Result<(), ExperimentError> {
    let total = jobs.len();
    let mut pending: std::collections::VecDeque<(usize, Job)> = jobs
        .into_iter()
        .enumerate()
        .filter(|(i, j)| {
            let done = (j.done)();
            if done {
                eprintln!("[{:>2}/{total}] {}: done before, reused", i + 1, j.name);
            }
            !done
        })
        .collect();
    let to_run = pending.len();
    let mut running: Vec<(usize, Job, Child, Instant)> = Vec::new();
    let mut finished = 0usize;
    let mut busy_s = 0.0f64;
    let tty = std::io::stderr().is_terminal();
    let mut last_tick = Instant::now();
    while !pending.is_empty() || !running.is_empty() {
        if stop.is_triggered() {
            for (_, j, c, _) in &mut running {
                eprintln!("stopping {} (it checkpoints)", j.name);
                let _ = nix::sys::signal::kill(
                    nix::unistd::Pid::from_raw(c.id() as i32),
                    nix::sys::signal::Signal::SIGINT,
                );
            }
            let deadline = Instant::now() + Duration::from_secs(60);
            for (_, _, c, _) in &mut running {
                while Instant::now() < deadline && matches!(c.try_wait(), Ok(None)) {
                    std::thread::sleep(Duration::from_millis(100));
                }
                let _ = c.kill();
                let _ = c.wait();
            }
            return Err(ExperimentError::Interrupted);
        }
        while running.len() < parallel
            && let Some((i, j)) = pending.pop_front()
        {
            let child = j.spawn(exe)?;
            if !tty {
                eprintln!("[{:>2}/{total}] {} …", i + 1, j.name);
            }
            running.push((i, j, child, Instant::now()));
        }
        let mut k = 0;
        while k < running.len() {
            let status: Option<ExitStatus> = running[k].2.try_wait().map_err(io(exe))?;
            let Some(status) = status else {
                k += 1;
                continue;
            };
            let (i, j, _, t0) = running.swap_remove(k);
            let took = t0.elapsed().as_secs_f64();
            if status.success()
                && let Some(p) = &j.stdout
            {
                std::fs::rename(part_file(p), p).map_err(io(p))?;
            }
            if !status.success() || !(j.done)() {
                let tail = std::fs::read_to_string(&j.log)
                    .ok()
                    .and_then(|t| t.lines().last().map(str::to_string))
                    .unwrap_or_default();
                return Err(ExperimentError::StageFailed {
                    stage: j.name.clone(),
                    status: status.to_string(),
                    last_line: tail,
                    log: j.log.clone(),
                });
            }
            record_stage(out, &j.name, took)?;
            finished += 1;
            busy_s += took;
            let left = busy_s / finished as f64 * (to_run - finished) as f64 / parallel as f64;
            eprintln!(
                "{}[{:>2}/{total}] {}: done in {took:.0} s (elapsed {}, about {} left in this stage)",
                if tty { "\r\x1b[K" } else { "" },
                i + 1,
                j.name,
                clock(started.elapsed().as_secs_f64()),
                clock(left),
            );
        }
        if tty && last_tick.elapsed() > Duration::from_millis(500) && !running.is_empty() {
            last_tick = Instant::now();
            let names: Vec<String> = running
                .iter()
                .map(|(_, j, _, t0)| format!("{} ({:.0} s)", j.name, t0.elapsed().as_secs_f64()))
                .collect();
            eprint!(
                "\r\x1b[K{finished}/{to_run} finished, running: {}",
                names.join(", ")
            );
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    Ok(())
}
