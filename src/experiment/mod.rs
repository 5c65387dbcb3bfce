//! `buoy experiment paper`: the paper's section 5 as one resumable pipeline.
//!
//! 1. the bonus sweep: `buoy train` for μ ∈ {1, 2, 3, 5} × {Env1, Env2} × seeds, each a child
//!    process writing its own run folder under `runs/`;
//! 2. from those runs: the r_base curves (train and evaluation), the reward components of π₁
//!    (μ = 1, Env1) and π₂ (μ = 5, Env2), normalised and as interval diagrams;
//! 3. π₁ and π₂ driven on path1 and path2 beside the scripted MPC and greedy controllers;
//! 4. the winch: `buoy collect` from π₂, `buoy distill`, `buoy eval --winch`;
//! 5. `report.md`: every figure, its numbers, and the paper's claims marked held / not held /
//!    not measured.
//!
//! Every stage leaves a file that says it finished (`summary.json`, `dataset.json`,
//! `report.json`, `collab.json`); running the same command again skips what is done and
//! resumes an interrupted training run from its checkpoint.

mod analysis;
mod report;

use std::collections::BTreeMap;
use std::ffi::OsString;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};

use std::time::{Duration, Instant};

use anyhow::Context;
use serde::{Deserialize, Serialize};

use crate::cli::{BudgetArg, ExperimentArgs};
use crate::usage;
use buoy_config::{Config, Preset};

/// The bonus weights of the paper's sweep.
pub const MUS: [f64; 4] = [1.0, 2.0, 3.0, 5.0];
/// The training environments.
pub const ENVS: [&str; 2] = ["env1", "env2"];
/// π₁: trained in Env1 with μ = 1 (the paper's choice).
pub const PI1: (&str, f64) = ("env1", 1.0);
/// π₂: trained in Env2 with μ = 5.
pub const PI2: (&str, f64) = ("env2", 5.0);

/// What an experiment runs; saved as `experiment.json` so a rerun continues the same one.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Plan {
    /// Budget name.
    pub budget: String,
    /// Training seeds (the actors' base seed of each run).
    pub seeds: Vec<u64>,
    /// Environment steps per training run.
    pub steps: u64,
    /// Bonus weights.
    pub mus: Vec<f64>,
    /// Env1 and Env2 episodes each in the winch dataset.
    pub collect_episodes: usize,
    /// Distillation epochs at most.
    pub distill_epochs: usize,
    /// Training windows per distillation epoch at most.
    pub windows_per_epoch: Option<usize>,
    /// The full config every training run uses.
    pub config_toml: String,
}

impl Plan {
    fn new(args: &ExperimentArgs) -> anyhow::Result<Self> {
        let mut cfg = Config::load_over(Preset::Default.config(), args.config.as_deref())?;
        // Episode statistics often enough that every training curve has many points.
        cfg.actor.report_every_ms = cfg.actor.report_every_ms.min(250);
        let (steps, seeds, collect_episodes, distill_epochs, windows_per_epoch) = match args.budget
        {
            BudgetArg::Smoke => {
                // Tiny networks and frequent logs so that every curve has points.
                cfg.sac.hidden = vec![16, 16];
                cfg.sac.batch_size = 16;
                cfg.train.envs_per_actor = 2;
                cfg.train.learning_starts = 100;
                cfg.train.updates_per_step = 0.5;
                cfg.train.ratio_slack = 500;
                cfg.learner.log_every = 20;
                cfg.learner.eval_every = 100;
                cfg.learner.checkpoint_every = 200;
                cfg.learner.eval.episodes = 1;
                cfg.actor.report_every_ms = 50;
                (4_000, 1, 3, 1, Some(200))
            }
            BudgetArg::Quick => {
                cfg.learner.eval_every = 250;
                (150_000, 3, 800, 12, Some(50_000))
            }
            BudgetArg::Full => (1_000_000, 5, 800, 20, None),
        };
        let steps = args.steps.unwrap_or(steps);
        let seeds = args.seeds.map_or(seeds, u64::from);
        cfg.train.env_steps = steps;
        cfg.validate()?;
        Ok(Self {
            budget: format!("{:?}", args.budget).to_lowercase(),
            seeds: (1..=seeds).collect(),
            steps,
            mus: MUS.to_vec(),
            collect_episodes,
            distill_epochs,
            windows_per_epoch,
            config_toml: cfg.to_toml(),
        })
    }

    /// The config the runs use.
    pub fn config(&self) -> anyhow::Result<Config> {
        Ok(Config::from_toml_over(
            Config::default(),
            &self.config_toml,
            "experiment.json",
        )?)
    }
}

/// The run folder of one training setting.
pub fn run_dir(out: &Path, env: &str, mu: f64, seed: u64) -> PathBuf {
    out.join("runs").join(format!("{env}-mu{mu}-s{seed}"))
}

/// The folder the winch stages write.
pub fn winch_dir(out: &Path) -> PathBuf {
    out.join("winch")
}

/// One child process the experiment runs.
struct Job {
    /// Shown in the progress lines.
    name: String,
    /// `buoy` arguments.
    args: Vec<OsString>,
    /// Its log (stdout and stderr).
    log: PathBuf,
    /// Where its stdout goes instead of the log, when the output is the result (written to
    /// `<file>.part` and renamed once the process succeeded).
    stdout: Option<PathBuf>,
    /// The file whose existence says it is done (checked by `done`).
    done: Box<dyn Fn() -> bool>,
}

impl Job {
    fn spawn(&self, exe: &Path) -> anyhow::Result<Child> {
        if let Some(dir) = self.log.parent() {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create {}", dir.display()))?;
        }
        // Appended to: a stage resumed after an interruption keeps the earlier attempt's log.
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&self.log)
            .with_context(|| format!("cannot open {}", self.log.display()))?;
        let stdout = match &self.stdout {
            Some(p) => {
                let part = part_file(p);
                Stdio::from(
                    std::fs::File::create(&part)
                        .with_context(|| format!("cannot create {}", part.display()))?,
                )
            }
            None => Stdio::from(log.try_clone()?),
        };
        Command::new(exe)
            .args(&self.args)
            .stdin(Stdio::null())
            .stdout(stdout)
            .stderr(Stdio::from(log))
            .spawn()
            .with_context(|| format!("cannot start {}", exe.display()))
    }
}

fn part_file(p: &Path) -> PathBuf {
    let mut name = p.file_name().unwrap_or_default().to_os_string();
    name.push(".part");
    p.with_file_name(name)
}

fn os(args: &[&dyn AsRef<std::ffi::OsStr>]) -> Vec<OsString> {
    args.iter().map(|a| a.as_ref().to_os_string()).collect()
}

/// Whether a training run finished its budget (a run stopped by a signal did not).
fn train_done(dir: &Path) -> bool {
    let Ok(text) = std::fs::read_to_string(dir.join("summary.json")) else {
        return false;
    };
    serde_json::from_str::<serde_json::Value>(&text)
        .ok()
        .and_then(|v| v["stop_reason"].as_str().map(|s| s != "shutdown requested"))
        .unwrap_or(false)
}

fn train_job(out: &Path, cfg_file: &Path, steps: u64, env: &str, mu: f64, seed: u64) -> Job {
    let dir = run_dir(out, env, mu, seed);
    let name = format!("train {env} μ={mu} seed {seed}");
    let log = out
        .join("logs")
        .join(format!("train-{env}-mu{mu}-s{seed}.log"));
    let steps = steps.to_string();
    // A folder with a checkpoint continues from it; anything else starts over.
    let args = if dir.join("checkpoints").join("latest").is_file() {
        os(&[&"train", &"--resume", &dir, &"--steps", &steps, &"--json"])
    } else {
        let _ = std::fs::remove_dir_all(&dir);
        os(&[
            &"train",
            &"--config",
            &cfg_file,
            &"--env",
            &env,
            &"--mu",
            &mu.to_string(),
            &"--seed",
            &seed.to_string(),
            &"--steps",
            &steps,
            &"--run-dir",
            &dir,
            &"--json",
        ])
    };
    let d = dir.clone();
    Job {
        name,
        args,
        log,
        stdout: None,
        done: Box::new(move || train_done(&d)),
    }
}

fn clock(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    format!("{}:{:02}:{:02}", s / 3600, s / 60 % 60, s % 60)
}

/// The file where every finished stage's wall time is appended (one JSON object per line), so
/// a report written after a resumed run still states what the whole experiment took.
fn stages_file(out: &Path) -> PathBuf {
    out.join("stages.jsonl")
}

fn record_stage(out: &Path, name: &str, seconds: f64) -> anyhow::Result<()> {
    use std::io::Write;
    let path = stages_file(out);
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .with_context(|| format!("cannot open {}", path.display()))?;
    writeln!(
        f,
        "{}",
        serde_json::json!({ "stage": name, "seconds": seconds })
    )
    .with_context(|| format!("cannot write {}", path.display()))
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

/// Runs `jobs` at most `parallel` at a time, with a progress line per start and finish.
fn run_jobs(
    exe: &Path,
    out: &Path,
    jobs: Vec<Job>,
    parallel: usize,
    stop: &buoy_net::stop::Stop,
    started: Instant,
) -> anyhow::Result<()> {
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
            anyhow::bail!("interrupted; run the same command again to continue");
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
            let status: Option<ExitStatus> = running[k].2.try_wait()?;
            let Some(status) = status else {
                k += 1;
                continue;
            };
            let (i, j, _, t0) = running.swap_remove(k);
            let took = t0.elapsed().as_secs_f64();
            if status.success()
                && let Some(p) = &j.stdout
            {
                std::fs::rename(part_file(p), p)
                    .with_context(|| format!("cannot write {}", p.display()))?;
            }
            if !status.success() || !(j.done)() {
                let tail = std::fs::read_to_string(&j.log)
                    .ok()
                    .and_then(|t| t.lines().last().map(str::to_string))
                    .unwrap_or_default();
                anyhow::bail!(
                    "{} exited with {status} ({tail}); its log: {}",
                    j.name,
                    j.log.display()
                );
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

/// Runs `buoy experiment paper`.
pub fn paper(args: &ExperimentArgs) -> anyhow::Result<()> {
    buoy_model::flush_denormals_to_zero();
    let started = Instant::now();
    let plan = Plan::new(args)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("experiment-paper-{}", plan.budget)));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let plan_file = out.join("experiment.json");
    if let Ok(text) = std::fs::read_to_string(&plan_file) {
        let before: Plan = serde_json::from_str(&text)
            .map_err(|e| usage(format!("{}: {e}", plan_file.display())))?;
        if before != plan {
            return Err(usage(format!(
                "{} holds an experiment with other settings (budget {}, {} seeds, {} steps); \
                 choose another --out or the same flags",
                out.display(),
                before.budget,
                before.seeds.len(),
                before.steps
            )));
        }
    } else {
        std::fs::write(&plan_file, serde_json::to_vec_pretty(&plan)?)
            .with_context(|| format!("cannot write {}", plan_file.display()))?;
    }
    let cfg_file = out.join("train.toml");
    std::fs::write(&cfg_file, &plan.config_toml)
        .with_context(|| format!("cannot write {}", cfg_file.display()))?;
    let exe = std::env::current_exe().context("cannot find the buoy binary")?;
    // Set by SIGINT/SIGTERM; running children are then asked to stop (training checkpoints).
    let stop = buoy_net::stop::Stop::on_os_signal();
    let parallel = args.jobs.map_or_else(
        || std::thread::available_parallelism().map_or(1, |n| n.get()),
        usize::from,
    );

    let settings = ENVS.len() * plan.mus.len();
    eprintln!(
        "experiment paper ({} budget) in {}: {} training runs ({settings} settings × {} seeds, {} env steps each, {parallel} at a time), then the winch",
        plan.budget,
        out.display(),
        settings * plan.seeds.len(),
        plan.seeds.len(),
        plan.steps
    );
    let mut trains = Vec::new();
    // Seed-major order: a stopped quick run has every setting at least once.
    for &seed in &plan.seeds {
        for env in ENVS {
            for &mu in &plan.mus {
                trains.push(train_job(&out, &cfg_file, plan.steps, env, mu, seed));
            }
        }
    }
    run_jobs(&exe, &out, trains, parallel, &stop, started)?;

    let pi2 = run_dir(&out, PI2.0, PI2.1, plan.seeds[0]);
    let w = winch_dir(&out);
    let figures = out.join("figures");
    std::fs::create_dir_all(figures.join("winch"))
        .with_context(|| format!("cannot create {}", figures.display()))?;
    let (dataset, model, collab) = (w.join("dataset"), w.join("model"), w.join("collab.json"));
    let winch_jobs = vec![
        Job {
            name: format!(
                "collect π₂ ({} + {} episodes)",
                plan.collect_episodes, plan.collect_episodes
            ),
            args: os(&[
                &"collect",
                &"--checkpoint",
                &pi2,
                &"--episodes",
                &plan.collect_episodes.to_string(),
                &"--out",
                &dataset,
                &"--json",
            ]),
            log: out.join("logs").join("collect.log"),
            stdout: None,
            done: {
                let d = dataset.join("dataset.json");
                Box::new(move || d.is_file())
            },
        },
        Job {
            name: format!(
                "distill the winch transformer ({} epochs at most)",
                plan.distill_epochs
            ),
            args: {
                let mut a = os(&[
                    &"distill",
                    &"--dataset",
                    &dataset,
                    &"--out",
                    &model,
                    &"--config",
                    &cfg_file,
                    &"--epochs",
                    &plan.distill_epochs.to_string(),
                    &"--json",
                ]);
                if let Some(n) = plan.windows_per_epoch {
                    a.extend(os(&[&"--windows-per-epoch", &n.to_string()]));
                }
                a
            },
            log: out.join("logs").join("distill.log"),
            stdout: None,
            done: {
                let d = model.join("report.json");
                Box::new(move || d.is_file())
            },
        },
        Job {
            name: "collaborative run (π₂ + winch transformer)".into(),
            args: os(&[
                &"eval",
                &"--checkpoint",
                &pi2,
                &"--winch",
                &model,
                &"--plots",
                &figures.join("winch"),
                &"--json",
            ]),
            log: out.join("logs").join("collab.log"),
            stdout: Some(collab.clone()),
            done: {
                let d = collab.clone();
                Box::new(move || d.is_file())
            },
        },
    ];
    run_jobs(&exe, &out, winch_jobs, 1, &stop, started)?;

    eprintln!("analysing the runs and drawing the figures");
    let t0 = Instant::now();
    let mut results = analysis::analyse(&plan, &out)?;
    results.stage_seconds = stage_seconds(&out);
    results
        .stage_seconds
        .insert("analysis and figures".into(), t0.elapsed().as_secs_f64());
    let text = report::markdown(&results, started.elapsed().as_secs_f64());
    std::fs::write(out.join("report.md"), text)
        .with_context(|| format!("cannot write {}", out.join("report.md").display()))?;
    let v = serde_json::to_value(&results)?;
    std::fs::write(out.join("results.json"), serde_json::to_vec_pretty(&v)?)
        .with_context(|| format!("cannot write {}", out.join("results.json").display()))?;
    if args.json {
        println!("{v}");
    } else {
        for c in &results.claims {
            println!("{:<13} {}", c.verdict.label(), c.claim);
        }
        println!("report: {}", out.join("report.md").display());
    }
    eprintln!(
        "experiment finished in {}",
        clock(started.elapsed().as_secs_f64())
    );
    Ok(())
}
