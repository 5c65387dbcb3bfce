//! `experiment robustness`: what the paper leaves for future work. π₂ (Env2, μ = 5) is trained
//! in still water and with domain randomisation (`[env.randomize]`), then both, the scripted MPC
//! (which plans with the still-water model, and once told the current) and greedy are evaluated
//! under one disturbance at a time — currents of several speeds from four headings, depth
//! variation, sensor noise, actuation delay — on path1, path2 and seeded Env2 episodes; and π₂
//! is trained with three switching costs to measure tracking against action switching. Writes
//! `report.md`, `figures/`, `data/robustness.csv`, `data/switching.csv` and `results.json`, with
//! its claims marked held / not held.
//!
//! Training runs are child `buoy train` processes, reused (or resumed from their checkpoint)
//! when the same command runs again; the evaluation grid is recomputed from the saved best
//! policies, deterministically.
//!
//! - [`plan`]: the trained variants and their jobs;
//! - [`grid`]: the conditions and the controllers;
//! - [`score`]: every controller scored under each condition, and the switching trade-off;
//! - [`results`]: the scores, the trade-off and their means, as JSON and CSV;
//! - [`claims`] and [`report`]: the claims checked, the figures and the markdown.

pub mod claims;
pub mod grid;
pub mod plan;
pub mod report;
pub mod results;
pub mod score;

use std::path::PathBuf;
use std::time::Instant;

use buoy_config::Config;
use buoy_learner::eval::EvalConfig;
use buoy_sim::controllers::MpcController;

pub use results::RobustnessResults;

use crate::paper::plan::{Budget, PaperOptions, Plan};
use crate::stages::{run_jobs, stage_seconds};
use crate::{ExperimentError, io, write_report};

/// Trains what is not trained yet, evaluates the grid, writes the report; returns the results
/// and the folder.
pub fn robustness(opts: &PaperOptions) -> Result<(RobustnessResults, PathBuf), ExperimentError> {
    buoy_model::flush_denormals_to_zero();
    let started = Instant::now();
    let plan = Plan::new(opts)?;
    let out = opts.out.clone().unwrap_or_else(|| {
        PathBuf::from("runs").join(format!("experiment-robustness-{}", plan.budget))
    });
    std::fs::create_dir_all(&out).map_err(io(&out))?;
    let base = Config::from_toml_over(Config::default(), &plan.config_toml, "the plan")?;
    let jobs = plan::training_jobs(&out, &plan, &base)?;
    let stop = buoy_net::stop::Stop::on_os_signal();
    let parallel = opts
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    eprintln!(
        "experiment robustness ({} budget) in {}: {} training runs ({} env steps each, {parallel} at a time), then the evaluation grid",
        plan.budget,
        out.display(),
        jobs.len(),
        plan.steps
    );
    run_jobs(&opts.exe, &out, jobs, parallel, &stop, started)?;

    eprintln!("evaluating the grid");
    let t0 = Instant::now();
    let smoke = opts.budget == Budget::Smoke;
    let scorer = score::Scorer {
        base: &base.env,
        eval: EvalConfig {
            episodes: if smoke { 1 } else { 10 },
            seed: 2_000_000,
            ..EvalConfig::default()
        },
        // MPC's search is exhaustive; a short horizon keeps the smoke budget in seconds.
        horizon: if smoke {
            2
        } else {
            MpcController::DEFAULT_HORIZON
        },
    };
    let conditions = grid::conditions();
    let scores = scorer.grid(&out, &plan.seeds, &conditions)?;
    let switching = scorer.trade_off(&out, &plan.seeds, &scores)?;
    let mut stage_seconds = stage_seconds(&out);
    stage_seconds.insert("evaluation grid".into(), t0.elapsed().as_secs_f64());
    let mut r = RobustnessResults {
        budget: plan.budget.clone(),
        preset: plan.preset.clone(),
        seeds: plan.seeds.clone(),
        steps: plan.steps,
        policy_input: base.env.policy_input,
        episodes: scorer.eval.episodes,
        claims: claims::claims(&scores, &switching),
        conditions,
        scores,
        switching,
        stage_seconds,
    };
    let figures = report::draw(&r, &out)?;
    results::write_data(&r, &out)?;
    r.stage_seconds
        .insert("total".into(), started.elapsed().as_secs_f64());
    let text = report::report(&r, &figures, started.elapsed().as_secs_f64());
    write_report(&out, &text, &r, started)?;
    Ok((r, out))
}
