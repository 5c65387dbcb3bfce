//! The collaborative control system: the buoy acts with its policy while the winch model, fed
//! the last τ steps of [u_t, l_t], predicts the cable lengths of the next H steps. The
//! next-step prediction is scored against the lengths the simulation then produces, beside
//! persistence and linear extrapolation (open loop); the predicted L_AB over the horizon feeds
//! the predictive winch controller, which plans the reel's line speed through the drive's
//! model, beside the reactive controllers, the next-step transformer and the oracle of
//! [`crate::closed_loop`] (closed loop), the tension controllers' gains tuned on training
//! episodes first.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use buoy_dataset::{L_DIM, TOKEN_DIM};
use buoy_model::PolicyRunner;
use buoy_plot::{self as plot, Series};
use buoy_sim::{Acting, Action, Agent, EnvConfig, EpisodeRunner, Mode, Transition, VecEnv};
use serde::{Deserialize, Serialize};

use crate::closed_loop::{ControllerScore, Course, Loop, TensionGains, WinchController};
use crate::{WinchError, WinchModel};

/// Mean and largest absolute error of one predictor on one cable length.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize)]
pub struct AbsError {
    /// Mean |predicted − actual|.
    pub mean: f64,
    /// Largest |predicted − actual|.
    pub max: f64,
}

/// Errors of one predictor on the three lengths.
#[derive(Clone, Copy, Debug, Default, Serialize, Deserialize)]
pub struct LengthErrors {
    /// L_AB, the surface cable the winch pays out.
    pub l_ab: AbsError,
    /// L_BC(A), the underwater cable's horizontal length (`l_bc_a` in files before the rename).
    #[serde(alias = "l_bc_h")]
    pub l_bc_a: AbsError,
    /// L_BC(L), the underwater cable's vertical length (`l_bc_l` in files before the rename).
    #[serde(alias = "l_bc_v")]
    pub l_bc_l: AbsError,
}

/// One path driven by the collaborative system.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CollabPath {
    /// Path name.
    pub path: String,
    /// Mean buoy–robot tracking error over the episode.
    pub tracking_error: f64,
    /// The winch transformer.
    pub winch: LengthErrors,
    /// Persistence: l̂_{t+1} = l_t.
    pub persistence: LengthErrors,
    /// Linear extrapolation: l̂_{t+1} = 2 l_t − l_{t−1}.
    pub linear: LengthErrors,
    /// Steps driven.
    pub steps: usize,
    /// Episodes driven (1 on a path; the seeded episodes on env1/env2).
    #[serde(default)]
    pub episodes: usize,
    /// The closed loop: each winch controller driving its own reel (`WinchController::ALL` order).
    #[serde(default)]
    pub closed_loop: Vec<ControllerScore>,
}

impl CollabPath {
    /// Merges more episodes of the same mode: means weighted by steps, maxima of maxima.
    fn merge(&mut self, other: &Self) {
        let (a, b) = (self.steps as f64, other.steps as f64);
        let w = |x: f64, y: f64| (x * a + y * b) / (a + b).max(1.0);
        let abs = |x: &mut AbsError, y: &AbsError| {
            x.mean = w(x.mean, y.mean);
            x.max = x.max.max(y.max);
        };
        for (x, y) in [
            (&mut self.winch, &other.winch),
            (&mut self.persistence, &other.persistence),
            (&mut self.linear, &other.linear),
        ] {
            abs(&mut x.l_ab, &y.l_ab);
            abs(&mut x.l_bc_a, &y.l_bc_a);
            abs(&mut x.l_bc_l, &y.l_bc_l);
        }
        self.tracking_error = w(self.tracking_error, other.tracking_error);
        for (x, y) in self.closed_loop.iter_mut().zip(&other.closed_loop) {
            x.merge(y);
        }
        self.steps += other.steps;
        self.episodes += other.episodes;
    }
}

/// Per-step record of a drive (for the figures).
#[derive(Clone, Debug, Default)]
struct Trace {
    buoy: Vec<(f64, f64)>,
    robot: Vec<(f64, f64)>,
    actual: Vec<[f64; L_DIM]>,
    predicted: Vec<[f64; L_DIM]>,
    /// |A − B| after each step: the least cable that reaches the buoy.
    span: Vec<f64>,
}

fn errors(pred: &[[f64; L_DIM]], actual: &[[f64; L_DIM]]) -> LengthErrors {
    let one = |j: usize| {
        let mut e = AbsError::default();
        for (p, a) in pred.iter().zip(actual) {
            let d = (p[j] - a[j]).abs();
            e.mean += d;
            e.max = e.max.max(d);
        }
        e.mean /= pred.len().max(1) as f64;
        e
    };
    LengthErrors {
        l_ab: one(0),
        l_bc_a: one(1),
        l_bc_l: one(2),
    }
}

fn token(u: &[f64; 12], l: &[f64; L_DIM]) -> [f32; TOKEN_DIM] {
    std::array::from_fn(|i| if i < 12 { u[i] } else { l[i - 12] } as f32)
}

/// The collaborative system as an agent: before each step the winch model predicts the
/// lengths the step will produce (beside persistence and linear extrapolation), then the buoy
/// policy acts; after it, the history grows by the new [u_t, l_t].
struct Collaborative<'a> {
    runner: &'a PolicyRunner,
    winch: &'a mut WinchModel,
    history: Vec<[f32; TOKEN_DIM]>,
    l_prev: [f64; L_DIM],
    l_now: [f64; L_DIM],
    pers: Vec<[f64; L_DIM]>,
    lin: Vec<[f64; L_DIM]>,
    trace: Trace,
    error_sum: f64,
    /// The winch A (x, y).
    a: [f64; 2],
    /// The course the closed loop is run over afterwards.
    course: Course,
}

impl Agent for Collaborative<'_> {
    type Error = WinchError;

    fn act(&mut self, acting: &Acting<'_>, actions: &mut Vec<Action>) -> Result<(), WinchError> {
        let ahead = self.winch.predict_ahead(&self.history)?;
        self.trace.predicted.push(ahead[0].map(f64::from));
        self.course
            .predicted
            .push(ahead.iter().map(|l| f64::from(l[0])).collect());
        self.pers.push(self.l_now);
        let (now, prev) = (self.l_now, self.l_prev);
        self.lin
            .push(std::array::from_fn(|j| 2.0 * now[j] - prev[j]));
        actions.extend(self.runner.greedy(acting.obs, 1)?);
        Ok(())
    }

    fn observe(&mut self, _env: usize, t: &Transition<'_>) -> Result<(), WinchError> {
        self.error_sum += t.step.error();
        let u = t.step.winch_input();
        let b = [u[0], u[1]];
        let span = (b[0] - self.a[0]).hypot(b[1] - self.a[1]);
        self.trace.span.push(span);
        self.l_prev = self.l_now;
        self.l_now = t.step.l();
        self.course.buoy.push(b);
        self.course.l_ab.push(self.l_now[0]);
        self.trace.actual.push(self.l_now);
        self.trace.buoy.push((u[0], u[1]));
        self.trace.robot.push((u[2], u[3]));
        self.history.push(token(&u, &self.l_now));
        Ok(())
    }
}

/// One episode driven by the policy with the winch model predicting: the open-loop report
/// (no closed loop yet), the per-step trace, and the course the winch controllers then run.
fn drive(
    runner: &PolicyRunner,
    winch: &mut WinchModel,
    env_cfg: &Arc<EnvConfig>,
    mode: Mode,
    seed: u64,
) -> Result<(CollabPath, Trace, Course), WinchError> {
    let envs = VecEnv::with_seeds(env_cfg.clone(), &[(mode, seed)], 1)?;
    let (u0, l0) = envs.state(0).unwrap_or_default();
    let l0 = l0.l();
    let b0 = [u0[0], u0[1]];
    let mut agent = Collaborative {
        runner,
        winch,
        history: vec![token(&u0, &l0)],
        l_prev: l0,
        l_now: l0,
        pers: Vec::new(),
        lin: Vec::new(),
        trace: Trace::default(),
        error_sum: 0.0,
        a: [env_cfg.winch[0], env_cfg.winch[1]],
        course: Course {
            buoy: vec![b0],
            l_ab: vec![l0[0]],
            predicted: Vec::new(),
        },
    };
    EpisodeRunner::new(envs).run(&mut agent, env_cfg.horizon)?;
    let trace = agent.trace;
    let steps = trace.actual.len();
    let report = CollabPath {
        path: format!("{mode:?}").to_lowercase(),
        tracking_error: agent.error_sum / steps.max(1) as f64,
        winch: errors(&trace.predicted, &trace.actual),
        persistence: errors(&agent.pers, &trace.actual),
        linear: errors(&agent.lin, &trace.actual),
        steps,
        episodes: 1,
        closed_loop: Vec::new(),
    };
    Ok((report, trace, agent.course))
}

/// Every controller over `course`, each on its own reel.
fn closed_loops(env_cfg: &EnvConfig, course: &Course, gains: TensionGains) -> Vec<Loop> {
    WinchController::ALL
        .iter()
        .map(|&c| course.run(env_cfg, c, gains))
        .collect()
}

fn draw(
    trace: &Trace,
    loops: &[Loop],
    env_cfg: &EnvConfig,
    name: &str,
    dir: &Path,
) -> Result<(), WinchError> {
    let dt = 1.0;
    let over = |f: &dyn Fn(usize) -> f64, n: usize| -> Vec<(f64, f64)> {
        (0..n).map(|i| ((i + 1) as f64 * dt, f(i))).collect()
    };
    let n = trace.actual.len();
    plot::lines(
        &dir.join(format!("{name}_tracking.png")),
        &format!("{name}: buoy and robot positions"),
        "step",
        "position",
        &[
            Series::new("buoy x", over(&|i| trace.buoy[i].0, n)),
            Series::dashed("robot x", over(&|i| trace.robot[i].0, n)),
            Series::new("buoy y", over(&|i| trace.buoy[i].1, n)),
            Series::dashed("robot y", over(&|i| trace.robot[i].1, n)),
        ],
    )?;
    let names = ["L_AB", "L_BC(A)", "L_BC(L)"];
    let mut series = Vec::new();
    for (j, label) in names.iter().enumerate() {
        series.push(Series::new(
            format!("{label} actual"),
            over(&|i| trace.actual[i][j], n),
        ));
        series.push(Series::dashed(
            format!("{label} predicted"),
            over(&|i| trace.predicted[i][j], n),
        ));
    }
    plot::lines(
        &dir.join(format!("{name}_lengths.png")),
        &format!("{name}: cable lengths, winch model vs simulation"),
        "step",
        "length",
        &series,
    )?;
    let mut tension: Vec<Series> = loops
        .iter()
        .zip(WinchController::ALL)
        .map(|(l, c)| Series::new(c.name(), over(&|i| l.tension[i], n)))
        .collect();
    let band = env_cfg.reel.max_tension;
    tension.push(Series::dashed("safe band's edge", over(&|_| band, n)));
    plot::lines(
        &dir.join(format!("{name}_tension.png")),
        &format!("{name}: cable tension (largest segment) per controller"),
        "step",
        "tension",
        &tension,
    )?;
    let mut paid: Vec<Series> = loops
        .iter()
        .zip(WinchController::ALL)
        .map(|(l, c)| Series::new(c.name(), over(&|i| l.paid[i], n)))
        .collect();
    paid.push(Series::dashed(
        "needed (span A-B)",
        over(&|i| trace.span[i], n),
    ));
    Ok(plot::lines(
        &dir.join(format!("{name}_payout.png")),
        &format!("{name}: paid-out against needed cable length"),
        "step",
        "length",
        &paid,
    )?)
}

/// The seeded Env1/Env2 episodes of the closed loop: `episodes` per mode, episode k seeded
/// `seed + k` (the learner's evaluation set when given its `[eval]`).
#[derive(Clone, Copy, Debug)]
pub struct Seeded {
    /// Episodes per mode (0: the paths only).
    pub episodes: usize,
    /// Seed of the first.
    pub seed: u64,
}

/// Where the tuning episodes' seeds start, past the reported ones (`Seeded::seed + k`).
pub const TUNING_SEED_OFFSET: u64 = 700_000;
/// Env1 and Env2 episodes each that the tension controllers are tuned on.
pub const TUNING_EPISODES: u64 = 5;

/// Tunes the tension controllers' gains on training episodes (seeded Env1/Env2 episodes past
/// the reported ones, [`TUNING_SEED_OFFSET`]), then drives path1 and path2 with `runner` and
/// `winch`, drawing `<path>_tracking.png`, `<path>_lengths.png`, `<path>_tension.png` and
/// `<path>_payout.png` into `plots` when given; then the seeded Env1 and Env2 episodes, each
/// mode's merged into one entry. Returns the reports and the tuned gains.
pub fn evaluate(
    runner: &PolicyRunner,
    winch: &mut WinchModel,
    env_cfg: &Arc<EnvConfig>,
    plots: Option<&Path>,
    seeded: Seeded,
) -> Result<(Vec<CollabPath>, TensionGains), WinchError> {
    // Domain randomisation is for training: the collaborative run drives the same episodes.
    let env_cfg = &if env_cfg.randomize.enabled {
        Arc::new(env_cfg.without_randomization())
    } else {
        env_cfg.clone()
    };
    let mut courses = Vec::new();
    for mode in [Mode::Env1, Mode::Env2] {
        for k in 0..TUNING_EPISODES {
            let seed = seeded.seed + TUNING_SEED_OFFSET + k;
            courses.push(drive(runner, winch, env_cfg, mode, seed)?.2);
        }
    }
    let gains = crate::closed_loop::tune(env_cfg, &courses);
    let mut out = Vec::new();
    for mode in [Mode::Path1, Mode::Path2] {
        let (mut report, trace, course) = drive(runner, winch, env_cfg, mode, 0)?;
        let loops = closed_loops(env_cfg, &course, gains);
        report.closed_loop = loops.iter().map(Loop::score).collect();
        if let Some(dir) = plots {
            draw(&trace, &loops, env_cfg, &report.path, dir)?;
        }
        out.push(report);
    }
    for mode in [Mode::Env1, Mode::Env2] {
        let mut merged: Option<CollabPath> = None;
        for k in 0..seeded.episodes as u64 {
            let (mut report, _, course) = drive(runner, winch, env_cfg, mode, seeded.seed + k)?;
            report.closed_loop = closed_loops(env_cfg, &course, gains)
                .iter()
                .map(Loop::score)
                .collect();
            match merged.as_mut() {
                None => merged = Some(report),
                Some(m) => m.merge(&report),
            }
        }
        out.extend(merged);
    }
    Ok((out, gains))
}

/// A collaborative run of both paths with a distilled model (what `buoy eval --winch` adds).
#[derive(Clone, Debug, Serialize)]
pub struct CollabRun {
    /// The winch model file.
    pub winch_model: PathBuf,
    /// Where the figures are.
    pub plots: PathBuf,
    /// Steps the winch model predicts.
    pub horizon: usize,
    /// The tension controllers' gains, tuned on training episodes.
    pub gains: TensionGains,
    /// Per path.
    pub paths: Vec<CollabPath>,
}

impl std::fmt::Display for CollabRun {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "winch model       {} ({} step{} ahead)",
            self.winch_model.display(),
            self.horizon,
            if self.horizon == 1 { "" } else { "s" }
        )?;
        writeln!(
            f,
            "tuned gains       tension kp {} ki {}; feed-forward + PI kp {} ki {} (on training episodes)",
            self.gains.tension.kp,
            self.gains.tension.ki,
            self.gains.feedforward.kp,
            self.gains.feedforward.ki
        )?;
        for p in &self.paths {
            writeln!(
                f,
                "{:<6} collaborative: tracking error {:.4}; winch |error| mean / max",
                p.path, p.tracking_error
            )?;
            for (name, e) in [
                ("transformer", &p.winch),
                ("persistence", &p.persistence),
                ("linear", &p.linear),
            ] {
                writeln!(
                    f,
                    "  {name:<12} L_AB {:.2e} / {:.2e}   L_BC(A) {:.2e} / {:.2e}   L_BC(L) {:.2e} / {:.2e}",
                    e.l_ab.mean,
                    e.l_ab.max,
                    e.l_bc_a.mean,
                    e.l_bc_a.max,
                    e.l_bc_l.mean,
                    e.l_bc_l.max
                )?;
            }
            writeln!(
                f,
                "  closed loop ({} episode{}): {:<11} {:>8} {:>8} {:>8} {:>8} {:>8}",
                p.episodes,
                if p.episodes == 1 { "" } else { "s" },
                "controller",
                "peak T",
                "mean T",
                "above",
                "slack",
                "travel"
            )?;
            for c in &p.closed_loop {
                writeln!(
                    f,
                    "  {:>28} {:>8.3} {:>8.3} {:>7.1}% {:>7.1}% {:>8.3}",
                    c.controller,
                    c.peak_tension,
                    c.mean_tension,
                    100.0 * c.above_band,
                    100.0 * c.slack_beyond,
                    c.reel_travel
                )?;
            }
        }
        write!(f, "figures           {}", self.plots.display())
    }
}

/// Loads the winch model of `winch_dir` (a `buoy distill` folder or a model file), drives both
/// paths with it and `runner`, and draws the figures into `plots` (default
/// `<winch_dir>/plots`), the distillation's loss curve (Fig. 14) among them when its report is
/// there.
pub fn run(
    runner: &PolicyRunner,
    env_cfg: &Arc<EnvConfig>,
    winch_dir: &Path,
    plots: Option<PathBuf>,
    seeded: Seeded,
) -> Result<CollabRun, WinchError> {
    let (mut winch, winch_model) = crate::load_model(winch_dir)?;
    let plots = plots.unwrap_or_else(|| winch_dir.join("plots"));
    std::fs::create_dir_all(&plots).map_err(crate::io(&plots))?;
    let (paths, gains) = evaluate(runner, &mut winch, env_cfg, Some(&plots), seeded)?;
    // The loss curve, when the folder holds the distillation's report (a model copied alone
    // has none); a report that is there but unreadable is an error naming it.
    let report_path = winch_dir.join("report.json");
    if report_path.is_file() {
        let text = std::fs::read_to_string(&report_path).map_err(crate::io(&report_path))?;
        let report: crate::distill::DistillReport =
            serde_json::from_str(&text).map_err(|e| WinchError::ModelFile {
                path: report_path.clone(),
                source: Box::new(WinchError::Json(e)),
            })?;
        crate::distill::draw_loss(&report.curve, &plots.join("loss.png"))?;
    }
    Ok(CollabRun {
        winch_model,
        plots,
        horizon: winch.horizon,
        gains,
        paths,
    })
}
