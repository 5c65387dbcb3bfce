//! `experiment robustness`: what the paper leaves for future work. π₂ (Env2, μ = 5) is trained
//! in still water and with domain randomisation (`[env.randomize]`), then both, the scripted MPC
//! (which plans with the still-water model) and greedy are evaluated under one disturbance at a
//! time — currents of several speeds from four headings, depth variation, sensor noise,
//! actuation delay — on path1, path2 and seeded Env2 episodes; and π₂ is trained with three
//! switching costs to measure tracking against action switching. Writes `report.md`,
//! `figures/`, `data/robustness.csv`, `data/switching.csv` and `results.json`, with its claims
//! marked held / not held.
//!
//! Training runs are child `buoy train` processes, reused (or resumed from their checkpoint)
//! when the same command runs again; the evaluation grid is recomputed from the saved best
//! policies, deterministically.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use buoy_config::Config;
use buoy_learner::eval::{EvalConfig, EvalReport, evaluate};
use buoy_learner::saved::SavedPolicy;
use buoy_plot::{self as plot, Series};
use buoy_sim::controllers::{Controller, GreedyController, MpcController};
use buoy_sim::{DisturbanceConfig, EnvConfig, Observation};
use serde::Serialize;

use crate::pipeline::{PaperOptions, train_job_at};
use crate::plan::{Budget, PI2, Plan};
use crate::results::{Claim, Verdict};
use crate::stages::{clock, run_jobs, stage_seconds};
use crate::{ExperimentError, io, write, write_report};

/// The current speeds of the grid (units per s; 0 is still water).
pub const SPEEDS: [f64; 5] = [0.0, 0.05, 0.1, 0.2, 0.3];
/// The current headings of the grid (rad: east, north, west, south).
pub const HEADINGS: [f64; 4] = [
    0.0,
    std::f64::consts::FRAC_PI_2,
    std::f64::consts::PI,
    3.0 * std::f64::consts::FRAC_PI_2,
];
/// Sensor noise levels.
pub const NOISE: [f64; 3] = [0.0, 0.01, 0.03];
/// Actuation delays (steps).
pub const DELAYS: [u32; 3] = [0, 1, 2];
/// The switching costs of the trade-off (0 is the still-water run itself).
pub const PENALTIES: [f64; 3] = [0.5, 2.0, 8.0];
/// The randomised policy's budget, in the budget's steps per run: it learns a harder task
/// (every episode a different world) and must catch up with still water.
pub const RANDOMISED_STEPS: u64 = 3;

/// One disturbance setting of the grid.
#[derive(Clone, Debug, Serialize)]
pub struct Condition {
    /// `still`, `current`, `depth`, `noise` or `delay`.
    pub factor: &'static str,
    /// The factor's level (speed, 0/1 for depth, σ, steps).
    pub level: f64,
    /// The current's heading (rad; 0 unless `factor` is `current`).
    pub heading: f64,
    /// The disturbance itself.
    #[serde(skip)]
    pub disturbance: DisturbanceConfig,
}

/// The grid: still water, then one factor at a time.
pub fn conditions() -> Vec<Condition> {
    let d = DisturbanceConfig::default();
    let mut out = vec![Condition {
        factor: "still",
        level: 0.0,
        heading: 0.0,
        disturbance: d,
    }];
    for &speed in &SPEEDS[1..] {
        for &heading in &HEADINGS {
            out.push(Condition {
                factor: "current",
                level: speed,
                heading,
                disturbance: DisturbanceConfig {
                    current_speed: speed,
                    current_heading: heading,
                    ..d
                },
            });
        }
    }
    out.push(Condition {
        factor: "depth",
        level: 1.0,
        heading: 0.0,
        disturbance: DisturbanceConfig {
            depth_offset_range: [-0.1, 0.1],
            depth_scale_range: [0.8, 1.2],
            ..d
        },
    });
    for &s in &NOISE[1..] {
        out.push(Condition {
            factor: "noise",
            level: s,
            heading: 0.0,
            disturbance: DisturbanceConfig {
                obs_noise_std: s,
                ..d
            },
        });
    }
    for &k in &DELAYS[1..] {
        out.push(Condition {
            factor: "delay",
            level: f64::from(k),
            heading: 0.0,
            disturbance: DisturbanceConfig {
                action_delay_steps: k,
                ..d
            },
        });
    }
    out
}

/// One controller under one condition.
#[derive(Clone, Debug, Serialize)]
pub struct Score {
    /// `still-water π₂`, `randomised π₂`, `mpc` or `greedy`.
    pub controller: String,
    /// The training seed (0 for the scripted controllers).
    pub seed: u64,
    /// The condition's factor.
    pub factor: &'static str,
    /// Its level.
    pub level: f64,
    /// Its heading.
    pub heading: f64,
    /// path1 tracking error.
    pub path1: f64,
    /// path2 tracking error.
    pub path2: f64,
    /// Mean tracking error of the seeded Env2 episodes.
    pub env2: f64,
    /// Mean of the three: the figure the claims and figures use.
    pub error: f64,
    /// Mean action-switch rate over the three.
    pub switch_rate: f64,
}

/// One point of the switching trade-off.
#[derive(Clone, Debug, Serialize)]
pub struct SwitchPoint {
    /// The controller (`π₂, cost c` or a scripted one).
    pub controller: String,
    /// Its switching cost (scripted: none).
    pub penalty: Option<f64>,
    /// Mean tracking error (path1, path2, Env2), mean over the seeds.
    pub error: f64,
    /// Mean action-switch rate, mean over the seeds.
    pub switch_rate: f64,
    /// Standard deviation of `error` over the seeds (0 for one).
    #[serde(default)]
    pub error_sd: f64,
    /// Standard deviation of `switch_rate` over the seeds.
    #[serde(default)]
    pub switch_rate_sd: f64,
    /// Seeds (learned policies; 1 for a scripted controller).
    #[serde(default)]
    pub seeds: usize,
}

impl SwitchPoint {
    /// A learned policy's point from its seeds' `(error, switch rate)`.
    fn of(controller: String, penalty: f64, runs: &[(f64, f64)]) -> Self {
        let e: Vec<f64> = runs.iter().map(|r| r.0).collect();
        let w: Vec<f64> = runs.iter().map(|r| r.1).collect();
        Self {
            controller,
            penalty: Some(penalty),
            error: buoy_base::stats::mean(&e),
            switch_rate: buoy_base::stats::mean(&w),
            error_sd: sd(&e),
            switch_rate_sd: sd(&w),
            seeds: runs.len(),
        }
    }
}

/// Sample standard deviation (0 for fewer than two values).
fn sd(v: &[f64]) -> f64 {
    if v.len() < 2 {
        return 0.0;
    }
    let m = buoy_base::stats::mean(v);
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() - 1) as f64).sqrt()
}

/// Everything `experiment robustness` measured.
#[derive(Clone, Debug, Serialize)]
pub struct RobustnessResults {
    /// Budget name.
    pub budget: String,
    /// The preset the training config started from.
    pub preset: String,
    /// Training seeds.
    pub seeds: Vec<u64>,
    /// Environment steps per training run.
    pub steps: u64,
    /// What the learned policies see beside the observation (`[env.policy_input]`).
    pub policy_input: buoy_sim::PolicyInputConfig,
    /// Seeded Env2 episodes per evaluation.
    pub episodes: usize,
    /// The grid.
    pub conditions: Vec<Condition>,
    /// Every controller × seed × condition.
    pub scores: Vec<Score>,
    /// The switching trade-off.
    pub switching: Vec<SwitchPoint>,
    /// The claims.
    pub claims: Vec<Claim>,
    /// Wall seconds per stage.
    pub stage_seconds: BTreeMap<String, f64>,
}

/// The learned controllers' names.
const STILL: &str = "still-water π₂";
const RANDOMISED: &str = "randomised π₂";
/// MPC planning with the current it is told (the bound on what adapting to it can buy).
const MPC_TOLD: &str = "mpc told the current";
/// Every controller group, in report order.
const GROUPS: [&str; 5] = [STILL, RANDOMISED, "mpc", MPC_TOLD, "greedy"];

fn summarise(controller: &str, seed: u64, c: &Condition, r: &EvalReport) -> Score {
    let switch_rate =
        (r.path1.action_switch_rate + r.path2.action_switch_rate + r.env2.action_switch_rate) / 3.0;
    Score {
        controller: controller.into(),
        seed,
        factor: c.factor,
        level: c.level,
        heading: c.heading,
        path1: r.path1_error,
        path2: r.path2_error,
        env2: r.env2.tracking_error,
        error: (r.path1_error + r.path2_error + r.env2.tracking_error) / 3.0,
        switch_rate,
    }
}

/// A scripted controller as the evaluator's batched policy.
fn scripted(c: &mut dyn Controller) -> impl FnMut(&[f32], usize) -> Result<Vec<u32>, String> + '_ {
    move |obs, rows| {
        Ok(obs
            .chunks(obs.len() / rows.max(1))
            .map(|row| {
                let o: Observation = std::array::from_fn(|i| f64::from(row[i]));
                c.act(&o)
            })
            .collect())
    }
}

fn eval_err(e: impl std::fmt::Display) -> ExperimentError {
    ExperimentError::BadFile {
        path: PathBuf::from("evaluation"),
        problem: e.to_string(),
    }
}

/// Mean of `f` over the scores of `group` under `factor` at `level` (every heading, every seed).
fn mean_of(scores: &[Score], group: &str, factor: &str, level: f64) -> Option<f64> {
    mean_where(scores, |s| {
        s.controller == group && s.factor == factor && s.level == level
    })
}

/// Mean error of the scores `keep` keeps (none: `None`).
fn mean_where(scores: &[Score], keep: impl Fn(&Score) -> bool) -> Option<f64> {
    let v: Vec<f64> = scores.iter().filter(|s| keep(s)).map(|s| s.error).collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// Mean error of `group` in a current of `speed` from `heading` (still water at speed 0).
fn current_mean(scores: &[Score], group: &str, speed: f64, heading: f64) -> Option<f64> {
    if speed == 0.0 {
        return mean_of(scores, group, "still", 0.0);
    }
    mean_where(scores, |s| {
        s.controller == group && s.factor == "current" && s.level == speed && s.heading == heading
    })
}

fn claims(scores: &[Score], switching: &[SwitchPoint]) -> Vec<Claim> {
    let mut out = Vec::new();
    let top = SPEEDS[SPEEDS.len() - 1];
    let degradation =
        |g: &str| Some(mean_of(scores, g, "current", top)? - mean_of(scores, g, "still", 0.0)?);
    let (ds, dr) = (degradation(STILL), degradation(RANDOMISED));
    out.push(Claim {
        id: "randomised-degrades-less",
        source: "this project",
        claim: format!(
            "Trained with domain randomisation, π₂ degrades less than when trained in still water at the largest current ({top} units/s, mean over four headings)."
        ),
        measured: format!(
            "rise of the mean tracking error (path1, path2, Env2) from still water: still-water π₂ {}, randomised π₂ {}",
            ds.map_or("—".into(), |v| format!("{v:+.4}")),
            dr.map_or("—".into(), |v| format!("{v:+.4}"))
        ),
        verdict: Verdict::of(ds.zip(dr).map(|(s, r)| r < s)),
    });
    // What adapting can address: a current and a delay the policy infers from what its
    // actions did. The other disturbances are reported beside them.
    let (delay, noise) = (f64::from(DELAYS[DELAYS.len() - 1]), NOISE[NOISE.len() - 1]);
    let mut parts = Vec::new();
    let mut ok = Some(true);
    for (factor, level, counts) in [
        ("current", top, true),
        ("delay", delay, true),
        ("still", 0.0, false),
        ("depth", 1.0, false),
        ("noise", noise, false),
    ] {
        match (
            mean_of(scores, RANDOMISED, factor, level),
            mean_of(scores, "mpc", factor, level),
        ) {
            (Some(r), Some(m)) => {
                let told = mean_of(scores, MPC_TOLD, factor, level)
                    .map_or(String::new(), |t| format!(", MPC told the current {t:.4}"));
                parts.push(format!("{factor} {level}: {r:.4} vs MPC {m:.4}{told}"));
                if counts {
                    ok = ok.map(|o| o && r < m);
                }
            }
            _ if counts => ok = None,
            _ => {}
        }
    }
    out.push(Claim {
        id: "learned-vs-mpc",
        source: "this project",
        claim: format!("Under the largest current ({top} units/s) and the longest delay ({delay} steps), the randomised π₂ tracks better than MPC planning with the still-water model (the other disturbances beside them)."),
        measured: parts.join("; "),
        verdict: Verdict::of(ok),
    });
    let (still_s, still_r) = (
        mean_of(scores, STILL, "still", 0.0),
        mean_of(scores, RANDOMISED, "still", 0.0),
    );
    out.push(Claim {
        id: "randomised-keeps-still-water",
        source: "this project",
        claim: "Trained on randomised worlds, π₂ is no more than 10 % worse in still water than when trained there.".into(),
        measured: format!(
            "mean tracking error in still water: still-water π₂ {}, randomised π₂ {}",
            still_s.map_or("—".into(), |v| format!("{v:.4}")),
            still_r.map_or("—".into(), |v| format!("{v:.4}"))
        ),
        verdict: Verdict::of(still_s.zip(still_r).map(|(s, r)| r <= 1.1 * s)),
    });
    let learned: Vec<&SwitchPoint> = switching.iter().filter(|p| p.penalty.is_some()).collect();
    let falls = (learned.len() >= 2).then(|| {
        learned
            .windows(2)
            .all(|w| w[1].switch_rate <= w[0].switch_rate)
    });
    let seeds = learned.iter().map(|p| p.seeds).max().unwrap_or(0);
    out.push(Claim {
        id: "switch-cost-smooths",
        source: "this project",
        claim: format!(
            "The mean switch rate over {seeds} seeds falls at every step of the switching cost (0, 0.5, 2, 8)."
        ),
        measured: learned
            .iter()
            .map(|p| {
                format!(
                    "cost {}: switch rate {:.3} ± {:.3}, error {:.4} ± {:.4}",
                    p.penalty.unwrap_or(0.0),
                    p.switch_rate,
                    p.switch_rate_sd,
                    p.error,
                    p.error_sd
                )
            })
            .collect::<Vec<_>>()
            .join("; "),
        verdict: Verdict::of(falls),
    });
    out
}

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
    let variants: Vec<(String, Config)> = {
        let mut v = vec![("still".to_string(), base.clone())];
        let mut r = base.clone();
        r.env.randomize.enabled = true;
        v.push(("randomized".into(), r));
        for p in PENALTIES {
            let mut c = base.clone();
            c.env.switch_penalty = p;
            v.push((format!("switch-{p}"), c));
        }
        v
    };
    let mut jobs = Vec::new();
    for (name, cfg) in &variants {
        let cfg_file = out.join(format!("train-{name}.toml"));
        write(&cfg_file, cfg.to_toml().as_bytes())?;
        let steps = if name == "randomized" {
            RANDOMISED_STEPS * plan.steps
        } else {
            plan.steps
        };
        for &seed in &plan.seeds {
            let dir = out.join("runs").join(format!("{name}-s{seed}"));
            let log = out.join("logs").join(format!("train-{name}-s{seed}.log"));
            jobs.push(train_job_at(
                &dir,
                format!("train π₂ {name} seed {seed}"),
                log,
                &cfg_file,
                steps,
                PI2.0,
                PI2.1,
                seed,
            ));
        }
    }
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
    let episodes = if smoke { 1 } else { 10 };
    let eval_cfg = EvalConfig {
        episodes,
        seed: 2_000_000,
    };
    let grid = conditions();
    let env_of = |c: &Condition| -> Arc<EnvConfig> {
        let mut e = base.env.clone();
        e.disturbance = c.disturbance;
        Arc::new(e)
    };
    let mut scores = Vec::new();
    for (group, name) in [(STILL, "still"), (RANDOMISED, "randomized")] {
        for &seed in &plan.seeds {
            let p = SavedPolicy::load(&out.join("runs").join(format!("{name}-s{seed}")))?;
            for c in &grid {
                let r = evaluate(&env_of(c), &eval_cfg, |obs, rows| {
                    p.runner.greedy(obs, rows)
                })
                .map_err(eval_err)?;
                scores.push(summarise(group, seed, c, &r));
            }
        }
    }
    // MPC's search is exhaustive; a short horizon keeps the smoke budget in seconds.
    let horizon = if smoke {
        2
    } else {
        MpcController::DEFAULT_HORIZON
    };
    for c in &grid {
        let env = env_of(c);
        let mut mpc = MpcController::new(&env, horizon);
        let r = evaluate(&env, &eval_cfg, scripted(&mut mpc)).map_err(eval_err)?;
        scores.push(summarise("mpc", 0, c, &r));
        let mut told = MpcController::with_current(&env, horizon, c.disturbance.mean_current());
        let r = evaluate(&env, &eval_cfg, scripted(&mut told)).map_err(eval_err)?;
        scores.push(summarise(MPC_TOLD, 0, c, &r));
        let mut greedy = GreedyController::new(&env);
        let r = evaluate(&env, &eval_cfg, scripted(&mut greedy)).map_err(eval_err)?;
        scores.push(summarise("greedy", 0, c, &r));
    }
    let still = &grid[0];
    let mut switching = Vec::new();
    let cost0: Vec<(f64, f64)> = scores
        .iter()
        .filter(|s| s.controller == STILL && s.factor == "still")
        .map(|s| (s.error, s.switch_rate))
        .collect();
    if !cost0.is_empty() {
        switching.push(SwitchPoint::of("π₂, cost 0".into(), 0.0, &cost0));
    }
    for p in PENALTIES {
        let mut runs = Vec::new();
        for &seed in &plan.seeds {
            let dir = out.join("runs").join(format!("switch-{p}-s{seed}"));
            let policy = SavedPolicy::load(&dir)?;
            let r = evaluate(&env_of(still), &eval_cfg, |obs, rows| {
                policy.runner.greedy(obs, rows)
            })
            .map_err(eval_err)?;
            let s = summarise("switch", seed, still, &r);
            runs.push((s.error, s.switch_rate));
        }
        switching.push(SwitchPoint::of(format!("π₂, cost {p}"), p, &runs));
    }
    for name in ["mpc", "greedy"] {
        if let Some(s) = scores
            .iter()
            .find(|s| s.controller == name && s.factor == "still")
        {
            switching.push(SwitchPoint {
                controller: name.into(),
                penalty: None,
                error: s.error,
                switch_rate: s.switch_rate,
                error_sd: 0.0,
                switch_rate_sd: 0.0,
                seeds: 1,
            });
        }
    }
    let mut stage_seconds = stage_seconds(&out);
    stage_seconds.insert("evaluation grid".into(), t0.elapsed().as_secs_f64());
    let mut results = RobustnessResults {
        budget: plan.budget.clone(),
        preset: plan.preset.clone(),
        seeds: plan.seeds.clone(),
        steps: plan.steps,
        policy_input: base.env.policy_input,
        episodes,
        claims: claims(&scores, &switching),
        conditions: grid,
        scores,
        switching,
        stage_seconds,
    };
    let figures = draw(&results, &out)?;
    write_data(&results, &out)?;
    results
        .stage_seconds
        .insert("total".into(), started.elapsed().as_secs_f64());
    let text = report(&results, &figures, started.elapsed().as_secs_f64());
    write_report(&out, &text, &results, started)?;
    Ok((results, out))
}

fn write_data(r: &RobustnessResults, out: &Path) -> Result<(), ExperimentError> {
    let data = out.join("data");
    std::fs::create_dir_all(&data).map_err(io(&data))?;
    let mut csv =
        String::from("controller,seed,factor,level,heading,path1,path2,env2,error,switch_rate\n");
    for s in &r.scores {
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{}",
            s.controller,
            s.seed,
            s.factor,
            s.level,
            s.heading,
            s.path1,
            s.path2,
            s.env2,
            s.error,
            s.switch_rate
        );
    }
    write(&data.join("robustness.csv"), csv.as_bytes())?;
    let mut csv =
        String::from("controller,penalty,seeds,error,error_sd,switch_rate,switch_rate_sd\n");
    for p in &r.switching {
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{}",
            p.controller,
            p.penalty.map_or(String::new(), |v| v.to_string()),
            p.seeds,
            p.error,
            p.error_sd,
            p.switch_rate,
            p.switch_rate_sd
        );
    }
    write(&data.join("switching.csv"), csv.as_bytes())
}

/// The figures; returns their paths relative to `out`.
fn draw(r: &RobustnessResults, out: &Path) -> Result<Vec<String>, ExperimentError> {
    let dir = out.join("figures");
    std::fs::create_dir_all(&dir).map_err(io(&dir))?;
    let mut names = Vec::new();
    let level_mean = |g: &str, factor: &str, level: f64| {
        if level == 0.0 {
            mean_of(&r.scores, g, "still", 0.0)
        } else {
            mean_of(&r.scores, g, factor, level)
        }
    };
    let mut lines = |file: &str, title: &str, x: &str, pts: &dyn Fn(&str) -> Vec<(f64, f64)>| {
        let series: Vec<Series> = GROUPS.iter().map(|g| Series::new(*g, pts(g))).collect();
        names.push(format!("figures/{file}"));
        plot::lines(&dir.join(file), title, x, "mean tracking error", &series)
    };
    lines(
        "current_speed.png",
        "tracking error against current speed (mean over four headings)",
        "current speed (units/s)",
        &|g| {
            SPEEDS
                .iter()
                .filter_map(|&s| Some((s, level_mean(g, "current", s)?)))
                .collect()
        },
    )?;
    lines(
        "noise.png",
        "tracking error against sensor noise",
        "noise σ",
        &|g| {
            NOISE
                .iter()
                .filter_map(|&s| Some((s, level_mean(g, "noise", s)?)))
                .collect()
        },
    )?;
    lines(
        "delay.png",
        "tracking error against actuation delay",
        "delay (steps)",
        &|g| {
            DELAYS
                .iter()
                .filter_map(|&k| Some((f64::from(k), level_mean(g, "delay", f64::from(k))?)))
                .collect()
        },
    )?;
    // Heading × speed: one line per heading (the report's table holds the same numbers).
    for (g, file) in [
        (STILL, "heading_still.png"),
        (RANDOMISED, "heading_randomised.png"),
    ] {
        let series: Vec<Series> = HEADINGS
            .iter()
            .map(|&h| {
                let pts = SPEEDS
                    .iter()
                    .filter_map(|&sp| Some((sp, current_mean(&r.scores, g, sp, h)?)))
                    .collect();
                Series::new(format!("heading {:.0}°", h.to_degrees()), pts)
            })
            .collect();
        names.push(format!("figures/{file}"));
        plot::lines(
            &dir.join(file),
            &format!("{g}: tracking error by current heading and speed"),
            "current speed (units/s)",
            "mean tracking error",
            &series,
        )?;
    }
    // The learned points joined in the order of their cost; the scripted ones as crosses.
    let learned: Vec<(f64, f64)> = r
        .switching
        .iter()
        .filter(|p| p.penalty.is_some())
        .map(|p| (p.switch_rate, p.error))
        .collect();
    let mut pts = vec![Series::new("π₂ by switching cost (0 → 8)", learned)];
    for p in r.switching.iter().filter(|p| p.penalty.is_none()) {
        let (x, y, d) = (p.switch_rate, p.error, 0.01);
        pts.push(Series::new(
            p.controller.clone(),
            vec![(x - d, y), (x + d, y), (x, y), (x, y - d), (x, y + d)],
        ));
    }
    names.push("figures/switching.png".into());
    plot::lines(
        &dir.join("switching.png"),
        "tracking error against action-switch rate",
        "action-switch rate",
        "mean tracking error",
        &pts,
    )?;
    Ok(names)
}

/// What the learned policies see, in words.
fn policy_input_sentence(p: &buoy_sim::PolicyInputConfig) -> String {
    let mut parts = Vec::new();
    if p.previous_actions > 0 {
        parts.push(format!("their last {} actions", p.previous_actions));
    }
    if p.previous_observations > 0 {
        parts.push(format!(
            "their last {} observations",
            p.previous_observations
        ));
    }
    if p.relative {
        parts.push("the robot relative to the buoy".to_string());
    }
    if parts.is_empty() {
        "The learned policies see the observation alone (the paper's input).".into()
    } else {
        format!(
            "The learned policies see {} beside the observation (`[env.policy_input]`).",
            parts.join(", ")
        )
    }
}

fn report(r: &RobustnessResults, figures: &[String], wall_s: f64) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# Robustness — `{}` budget\n\nWritten by `buoy experiment robustness --budget {}` on 2 cores: this invocation took {}, the stages' own wall times add up to {} (every invocation that worked on this folder). \
         π₂ (Env2, μ = 5, the `{}` preset) trained for {} environment steps per run in still water and with switching costs, \
         and {} with domain randomisation (`[env.randomize]`'s defaults), seeds {:?}; each evaluation is \
         path1, path2 and {} seeded Env2 episodes, one disturbance at a time; the error is the mean of the three tracking \
         errors. MPC plans with the still-water model; \"MPC told the current\" plans with the true mean current (the bound \
         on what inferring the current can buy). {}\n",
        r.budget,
        r.budget,
        clock(wall_s),
        clock(
            r.stage_seconds
                .iter()
                .filter(|(k, _)| k.as_str() != "total")
                .map(|(_, v)| v)
                .sum()
        ),
        r.preset,
        r.steps,
        RANDOMISED_STEPS * r.steps,
        r.seeds,
        r.episodes,
        policy_input_sentence(&r.policy_input)
    );
    let _ = writeln!(
        s,
        "## Claims\n\n| claim | measured | verdict |\n| --- | --- | --- |"
    );
    for c in &r.claims {
        let _ = writeln!(
            s,
            "| {} | {} | **{}** |",
            c.claim,
            c.measured,
            c.verdict.label()
        );
    }
    let _ = writeln!(
        s,
        "\n## Each disturbance at each level\n\nMean tracking error (over headings for currents, over seeds for the learned policies):\n"
    );
    let _ = writeln!(
        s,
        "| factor | level | {} |\n| --- | --- | {} |",
        GROUPS.join(" | "),
        GROUPS.map(|_| "---").join(" | ")
    );
    let mut rows: Vec<(&str, f64)> = vec![("still", 0.0)];
    rows.extend(SPEEDS[1..].iter().map(|&v| ("current", v)));
    rows.push(("depth", 1.0));
    rows.extend(NOISE[1..].iter().map(|&v| ("noise", v)));
    rows.extend(DELAYS[1..].iter().map(|&v| ("delay", f64::from(v))));
    for (factor, level) in rows {
        let cells: Vec<String> = GROUPS
            .iter()
            .map(|g| {
                mean_of(&r.scores, g, factor, level).map_or("—".into(), |v| format!("{v:.4}"))
            })
            .collect();
        let _ = writeln!(s, "| {factor} | {level} | {} |", cells.join(" | "));
    }
    let _ = writeln!(
        s,
        "\nDepth variation moves the robot up and down only: it changes the cables and r_rope, not the horizontal tracking error, so its row equals still water's."
    );
    for g in [STILL, RANDOMISED] {
        let _ = writeln!(
            s,
            "\n**{g}: heading × current speed** (mean tracking error)\n\n| heading | {} |\n| --- | {} |",
            SPEEDS[1..]
                .iter()
                .map(|v| v.to_string())
                .collect::<Vec<_>>()
                .join(" | "),
            vec!["---"; SPEEDS.len() - 1].join(" | ")
        );
        for &h in &HEADINGS {
            let cells: Vec<String> = SPEEDS[1..]
                .iter()
                .map(|&sp| {
                    current_mean(&r.scores, g, sp, h).map_or("—".into(), |v| format!("{v:.4}"))
                })
                .collect();
            let _ = writeln!(s, "| {:.0}° | {} |", h.to_degrees(), cells.join(" | "));
        }
    }
    let _ = writeln!(
        s,
        "\n## Smoothness: switching cost against tracking\n\nStill water; learned policies mean ± sd over their seeds.\n\n| controller | switching cost | seeds | action-switch rate | mean tracking error |\n| --- | --- | --- | --- | --- |"
    );
    for p in &r.switching {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {:.3} ± {:.3} | {:.4} ± {:.4} |",
            p.controller,
            p.penalty.map_or("—".into(), |v| v.to_string()),
            p.seeds,
            p.switch_rate,
            p.switch_rate_sd,
            p.error,
            p.error_sd
        );
    }
    let _ = writeln!(s, "\n## Figures\n");
    for f in figures {
        let _ = writeln!(s, "![{f}]({f})\n");
    }
    let _ = writeln!(
        s,
        "## Files\n\n- `results.json`: the grid, every score, the trade-off and the claims\n- `data/robustness.csv`, `data/switching.csv`\n- `runs/`: the training runs; `train-*.toml`: their configs; `logs/`"
    );
    s
}

#[cfg(test)]
mod tests {
    use super::policy_input_sentence;
    use buoy_sim::PolicyInputConfig;

    #[test]
    fn the_report_says_what_the_policies_see() {
        assert_eq!(
            policy_input_sentence(&PolicyInputConfig::default()),
            "The learned policies see the observation alone (the paper's input)."
        );
        let history = PolicyInputConfig {
            previous_actions: 2,
            previous_observations: 2,
            relative: false,
        };
        assert_eq!(
            policy_input_sentence(&history),
            "The learned policies see their last 2 actions, their last 2 observations beside the \
             observation (`[env.policy_input]`)."
        );
    }
}
