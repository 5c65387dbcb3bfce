//! `experiment paper`: the paper's section 5 as one resumable pipeline.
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

use std::path::{Path, PathBuf};
use std::time::Instant;

use super::plan::{
    CLOSED_LOOP_CURRENT, ENVS, PI2, PaperOptions, Plan, closed_loop_current_toml,
    continuous_run_dir, run_dir, winch_dir,
};
use super::results::Results;
use super::{analysis, report};
use crate::stages::{Job, os, run_jobs, stage_seconds};
use crate::{ExperimentError, io, write, write_report};

/// Whether a training run finished its budget (a run stopped by a signal did not).
fn train_done(dir: &Path) -> bool {
    buoy_config::TrainSummary::read(&dir.join("summary.json")).is_ok_and(|s| s.finished())
}

fn train_job(out: &Path, cfg_file: &Path, steps: u64, env: &str, mu: f64, seed: u64) -> Job {
    let log = out
        .join("logs")
        .join(format!("train-{env}-mu{mu}-s{seed}.log"));
    train_job_at(
        &run_dir(out, env, mu, seed),
        format!("train {env} μ={mu} seed {seed}"),
        log,
        cfg_file,
        steps,
        env,
        mu,
        seed,
    )
}

/// A `buoy train` stage writing run folder `dir` with `cfg_file`; a folder with a checkpoint
/// resumes, anything else starts over.
#[allow(clippy::too_many_arguments)]
pub(crate) fn train_job_at(
    dir: &Path,
    name: String,
    log: PathBuf,
    cfg_file: &Path,
    steps: u64,
    env: &str,
    mu: f64,
    seed: u64,
) -> Job {
    let dir = dir.to_path_buf();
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

/// π₂ over continuous actions, one run per seed, for the tracking section beside the discrete
/// π₂: the plan's config with the `continuous` preset's changes, in `train-continuous.toml`.
fn continuous_jobs(plan: &Plan, out: &Path) -> Result<Vec<Job>, ExperimentError> {
    let mut cfg = plan.config()?;
    buoy_config::with_continuous_actions(&mut cfg);
    let cfg_file = out.join("train-continuous.toml");
    write(&cfg_file, cfg.to_toml().as_bytes())?;
    Ok(plan
        .seeds
        .iter()
        .map(|&seed| {
            let log = out
                .join("logs")
                .join(format!("train-continuous-s{seed}.log"));
            train_job_at(
                &continuous_run_dir(out, seed),
                format!("train continuous π₂ seed {seed}"),
                log,
                &cfg_file,
                plan.steps,
                PI2.0,
                PI2.1,
                seed,
            )
        })
        .collect())
}

/// The winch stages: collect from π₂ (the first seed's), distill, the collaborative run, and
/// the same run under [`CLOSED_LOOP_CURRENT`] (each run's JSON on stdout is its stage's result).
fn winch_jobs(plan: &Plan, out: &Path, cfg_file: &Path) -> Result<Vec<Job>, ExperimentError> {
    let pi2 = run_dir(out, PI2.0, PI2.1, plan.seeds[0]);
    let w = winch_dir(out);
    let figures = out.join("figures");
    std::fs::create_dir_all(figures.join("winch")).map_err(io(&figures))?;
    std::fs::create_dir_all(figures.join("winch-current")).map_err(io(&figures))?;
    std::fs::create_dir_all(&w).map_err(io(&w))?;
    let (dataset, model, collab) = (w.join("dataset"), w.join("model"), w.join("collab.json"));
    let (current_toml, collab_current) = (w.join("current.toml"), w.join("collab-current.json"));
    write(&current_toml, closed_loop_current_toml().as_bytes())?;
    Ok(vec![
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
        collab_job(
            "collaborative run (π₂ + winch transformer)".into(),
            &pi2,
            &model,
            None,
            &figures.join("winch"),
            out.join("logs").join("collab.log"),
            collab,
        ),
        collab_job(
            format!("collaborative run under a {CLOSED_LOOP_CURRENT} current"),
            &pi2,
            &model,
            Some(&current_toml),
            &figures.join("winch-current"),
            out.join("logs").join("collab-current.log"),
            collab_current,
        ),
    ])
}

/// `buoy eval --winch` of π₂ with the distilled model (under `config`'s `[env]` when given):
/// its JSON on stdout is the stage's result, `result`.
fn collab_job(
    name: String,
    pi2: &Path,
    model: &Path,
    config: Option<&Path>,
    plots: &Path,
    log: PathBuf,
    result: PathBuf,
) -> Job {
    let mut args = os(&[&"eval", &"--checkpoint", &pi2, &"--winch", &model]);
    if let Some(c) = config {
        args.extend(os(&[&"--config", &c]));
    }
    args.extend(os(&[&"--plots", &plots, &"--json"]));
    Job {
        name,
        args,
        log,
        stdout: Some(result.clone()),
        done: Box::new(move || result.is_file()),
    }
}

/// Runs the paper's experiments (see the crate docs); returns the results and the folder
/// they were written to (`report.md`, `results.json`, `figures/`, `data/`).
pub fn paper(opts: &PaperOptions) -> Result<(Results, PathBuf), ExperimentError> {
    buoy_model::flush_denormals_to_zero();
    let started = Instant::now();
    let plan = Plan::new(opts)?;
    let out = opts
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("runs").join(format!("experiment-paper-{}", plan.budget)));
    std::fs::create_dir_all(&out).map_err(io(&out))?;
    let plan_file = out.join("experiment.json");
    if let Ok(text) = std::fs::read_to_string(&plan_file) {
        let before: Plan = serde_json::from_str(&text).map_err(|e| ExperimentError::BadFile {
            path: plan_file.clone(),
            problem: e.to_string(),
        })?;
        if before != plan {
            return Err(ExperimentError::OtherPlan {
                out,
                budget: before.budget,
                seeds: before.seeds.len(),
                steps: before.steps,
            });
        }
    } else {
        write(&plan_file, &serde_json::to_vec_pretty(&plan)?)?;
    }
    let cfg_file = out.join("train.toml");
    write(&cfg_file, plan.config_toml.as_bytes())?;
    let exe = opts.exe.clone();
    // Set by SIGINT/SIGTERM; running children are then asked to stop (training checkpoints).
    let stop = buoy_net::stop::Stop::on_os_signal();
    let parallel = opts
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));

    let settings = ENVS.len() * plan.mus.len();
    eprintln!(
        "experiment paper ({} budget) in {}: {} training runs ({settings} settings × {} seeds and a continuous π₂ per seed, {} env steps each, {parallel} at a time), then the winch",
        plan.budget,
        out.display(),
        (settings + 1) * plan.seeds.len(),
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
    trains.extend(continuous_jobs(&plan, &out)?);
    run_jobs(&exe, &out, trains, parallel, &stop, started)?;

    let winch_jobs = winch_jobs(&plan, &out, &cfg_file)?;
    run_jobs(&exe, &out, winch_jobs, 1, &stop, started)?;

    eprintln!("analysing the runs and drawing the figures");
    let t0 = Instant::now();
    let mut results = analysis::analyse(&plan, &out)?;
    results.claims = super::claims::claims(&results);
    results.stage_seconds = stage_seconds(&out);
    results
        .stage_seconds
        .insert("analysis and figures".into(), t0.elapsed().as_secs_f64());
    let text = report::markdown(&results, started.elapsed().as_secs_f64());
    write_report(&out, &text, &results, started)?;
    Ok((results, out))
}
