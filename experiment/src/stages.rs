//! The pipeline's stages: child `buoy` processes run several at a time, each with its log,
//! skipped when its result is there, with a progress line per start and finish (on a terminal,
//! live bars: the stages finished and each running stage's own progress), every finished
//! stage's wall time appended to `stages.jsonl`.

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

/// The latest progress line in a stage's log text (a `buoy` job's plain line: it carries the
/// share of its budget as `(NN%)`), with that share in thousandths. O(text).
pub fn latest_progress(log_tail: &str) -> Option<(&str, u64)> {
    log_tail.lines().rev().find_map(|line| {
        let close = line.find("%)")?;
        let open = line[..close].rfind('(')?;
        let share: f64 = line[open + 1..close].trim().parse().ok()?;
        Some((line.trim(), (share.clamp(0.0, 100.0) * 10.0).round() as u64))
    })
}

/// The last few kB of a log: where its latest progress line is.
fn log_tail(path: &Path) -> String {
    use std::io::{Read, Seek, SeekFrom};
    let Ok(mut f) = std::fs::File::open(path) else {
        return String::new();
    };
    let len = f.metadata().map(|m| m.len()).unwrap_or(0);
    let _ = f.seek(SeekFrom::Start(len.saturating_sub(4096)));
    let mut bytes = Vec::new();
    let _ = f.read_to_end(&mut bytes);
    String::from_utf8_lossy(&bytes).into_owned()
}

/// What the pipeline shows: on a terminal, a bar of the stages finished and a bar per running
/// stage with that stage's own latest progress line (its share, rates and path errors, read
/// from its log), redrawn in place; elsewhere a plain line per start and finish.
struct Progress {
    total: usize,
    parallel: usize,
    started: Instant,
    /// On a terminal: every bar, and the stages' bar.
    bars: Option<(indicatif::MultiProgress, indicatif::ProgressBar)>,
}

impl Progress {
    fn new(total: usize, to_run: usize, parallel: usize, started: Instant) -> Self {
        let bars = std::io::stderr().is_terminal().then(|| {
            let multi =
                indicatif::MultiProgress::with_draw_target(indicatif::ProgressDrawTarget::stderr());
            let stages = multi.add(bar(to_run as u64));
            stages.set_message(format!("0/{to_run} stages"));
            (multi, stages)
        });
        Self {
            total,
            parallel,
            started,
            bars,
        }
    }

    /// A line that stays (above the bars on a terminal).
    fn say(&self, line: &str) {
        match &self.bars {
            Some((multi, _)) => {
                let _ = multi.println(line);
            }
            None => eprintln!("{line}"),
        }
    }

    /// Stage `i` starts; its bar on a terminal.
    fn start(&self, i: usize, name: &str) -> Option<indicatif::ProgressBar> {
        match &self.bars {
            Some((multi, _)) => {
                let b = multi.add(bar(1000));
                b.set_message(format!("{name}: starting"));
                Some(b)
            }
            None => {
                eprintln!("[{:>2}/{}] {name} …", i + 1, self.total);
                None
            }
        }
    }

    /// Stage `i` finished in `took` s, `finished` of `to_run` so far after `busy_s` of work.
    fn finish(
        &self,
        i: usize,
        name: &str,
        took: f64,
        (finished, to_run, busy_s): (usize, usize, f64),
    ) {
        let left =
            busy_s / finished.max(1) as f64 * (to_run - finished) as f64 / self.parallel as f64;
        self.say(&format!(
            "[{:>2}/{}] {name}: done in {took:.0} s (elapsed {}, about {} left in this stage)",
            i + 1,
            self.total,
            clock(self.started.elapsed().as_secs_f64()),
            clock(left),
        ));
        if let Some((_, stages)) = &self.bars {
            stages.inc(1);
            stages.set_message(format!(
                "{finished}/{to_run} stages, {} elapsed, about {} left",
                clock(self.started.elapsed().as_secs_f64()),
                clock(left)
            ));
        }
    }

    /// Redraws each running stage's bar from its log's latest progress line.
    fn tick(&self, running: &[(usize, Job, Child, Instant, Option<indicatif::ProgressBar>)]) {
        for (_, j, _, t0, b) in running {
            let Some(b) = b else { continue };
            let tail = log_tail(&j.log);
            let secs = t0.elapsed().as_secs_f64();
            match latest_progress(&tail) {
                Some((line, permille)) => {
                    b.set_position(permille);
                    b.set_message(format!("{} ({secs:.0} s): {line}", j.name));
                }
                None => b.set_message(format!("{} ({secs:.0} s)", j.name)),
            }
        }
    }
}

/// A bar of `len` steps with its message beside it.
fn bar(len: u64) -> indicatif::ProgressBar {
    let b = indicatif::ProgressBar::new(len);
    b.set_style(
        indicatif::ProgressStyle::with_template("{bar:24.cyan/blue} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("█▉▊▋▌▍▎▏ "),
    );
    b
}

/// Runs `jobs` at most `parallel` at a time, showing their progress ([`Progress`]); on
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
    let mut reused = Vec::new();
    let mut pending: std::collections::VecDeque<(usize, Job)> = jobs
        .into_iter()
        .enumerate()
        .filter(|(i, j)| {
            let done = (j.done)();
            if done {
                reused.push(format!(
                    "[{:>2}/{total}] {}: done before, reused",
                    i + 1,
                    j.name
                ));
            }
            !done
        })
        .collect();
    let to_run = pending.len();
    let progress = Progress::new(total, to_run, parallel, started);
    for line in &reused {
        progress.say(line);
    }
    let mut running: Vec<(usize, Job, Child, Instant, Option<indicatif::ProgressBar>)> = Vec::new();
    let mut finished = 0usize;
    let mut busy_s = 0.0f64;
    let mut last_tick = Instant::now();
    while !pending.is_empty() || !running.is_empty() {
        if stop.is_triggered() {
            for (_, j, c, _, _) in &mut running {
                progress.say(&format!("stopping {} (it checkpoints)", j.name));
                let _ = nix::sys::signal::kill(
                    nix::unistd::Pid::from_raw(c.id() as i32),
                    nix::sys::signal::Signal::SIGINT,
                );
            }
            let deadline = Instant::now() + Duration::from_secs(60);
            for (_, _, c, _, _) in &mut running {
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
            let b = progress.start(i, &j.name);
            running.push((i, j, child, Instant::now(), b));
        }
        let mut k = 0;
        while k < running.len() {
            let status: Option<ExitStatus> = running[k].2.try_wait().map_err(io(exe))?;
            let Some(status) = status else {
                k += 1;
                continue;
            };
            let (i, j, _, t0, b) = running.swap_remove(k);
            if let Some(b) = b {
                b.finish_and_clear();
            }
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
            progress.finish(i, &j.name, took, (finished, to_run, busy_s));
        }
        if last_tick.elapsed() > Duration::from_millis(500) && !running.is_empty() {
            last_tick = Instant::now();
            progress.tick(&running);
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stages_latest_progress_line_and_its_share_are_read_from_its_log() {
        let log = "2026-12-24T12:35:48Z  INFO evaluated updates=24500 path1=0.0125\n\
                   10 s: 100k/400k steps (25%), 30 s left | 8565 steps/s | 6.2k updates (651/s)\n\
                   2026-12-24T12:35:49Z  INFO checkpoint written\n\
                   20 s: 300k/400k steps (75%), 7 s left | 9000 steps/s | 18.7k updates (640/s)\n\
                   2026-12-24T12:35:50Z  INFO learner finished\n";
        let (line, permille) = latest_progress(log).expect("a progress line");
        assert!(line.starts_with("20 s: 300k/400k"), "{line}");
        assert_eq!(permille, 750);
        // A share over 100 (a resumed run past its budget) is drawn full; no line, nothing.
        assert_eq!(
            latest_progress("1 s: 5/4 windows (125%)").map(|p| p.1),
            Some(1000)
        );
        assert_eq!(latest_progress("INFO listening\nno share here\n"), None);
        assert_eq!(latest_progress(""), None);
    }
}
