//! The collaborative control system: the buoy acts with its policy while the winch model, fed
//! the last τ steps of [u_t, l_t], predicts the cable lengths of the next step. Open loop: the
//! prediction is scored per path against the lengths the simulation then produces, beside
//! persistence (pay out what is out now) and linear extrapolation; it drives nothing yet.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use buoy_dataset::{L_DIM, TOKEN_DIM};
use buoy_model::PolicyRunner;
use buoy_plot::{self as plot, Series};
use buoy_sim::{Acting, Agent, EnvConfig, EpisodeRunner, Mode, Transition, VecEnv};
use serde::{Deserialize, Serialize};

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
    /// L_BC(A), the underwater cable's horizontal length.
    pub l_bc_h: AbsError,
    /// L_BC(L), the underwater cable's vertical length.
    pub l_bc_v: AbsError,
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
}

/// Per-step record of a drive (for the figures).
#[derive(Clone, Debug, Default)]
struct Trace {
    buoy: Vec<(f64, f64)>,
    robot: Vec<(f64, f64)>,
    actual: Vec<[f64; L_DIM]>,
    predicted: Vec<[f64; L_DIM]>,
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
        l_bc_h: one(1),
        l_bc_v: one(2),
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
}

impl Agent for Collaborative<'_> {
    type Error = WinchError;

    fn act(&mut self, acting: &Acting<'_>, actions: &mut Vec<u32>) -> Result<(), WinchError> {
        let next = self.winch.predict_next(&self.history)?;
        self.trace.predicted.push(next.map(f64::from));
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
        self.l_prev = self.l_now;
        self.l_now = t.step.l();
        self.trace.actual.push(self.l_now);
        self.trace.buoy.push((u[0], u[1]));
        self.trace.robot.push((u[2], u[3]));
        self.history.push(token(&u, &self.l_now));
        Ok(())
    }
}

fn drive(
    runner: &PolicyRunner,
    winch: &mut WinchModel,
    env_cfg: &Arc<EnvConfig>,
    mode: Mode,
) -> Result<(CollabPath, Trace), WinchError> {
    let envs = VecEnv::with_seeds(env_cfg.clone(), &[(mode, 0)], 1)?;
    let (u0, l0) = envs.state(0).unwrap_or_default();
    let l0 = l0.l();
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
    };
    Ok((report, trace))
}

fn draw(trace: &Trace, name: &str, dir: &Path) -> Result<(), WinchError> {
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
    Ok(plot::lines(
        &dir.join(format!("{name}_lengths.png")),
        &format!("{name}: cable lengths, winch model vs simulation"),
        "step",
        "length",
        &series,
    )?)
}

/// Drives path1 and path2 with `runner` and `winch`, drawing `<path>_tracking.png` and
/// `<path>_lengths.png` into `plots` when given.
pub fn evaluate(
    runner: &PolicyRunner,
    winch: &mut WinchModel,
    env_cfg: &Arc<EnvConfig>,
    plots: Option<&Path>,
) -> Result<Vec<CollabPath>, WinchError> {
    let mut out = Vec::new();
    for mode in [Mode::Path1, Mode::Path2] {
        let (report, trace) = drive(runner, winch, env_cfg, mode)?;
        if let Some(dir) = plots {
            draw(&trace, &report.path, dir)?;
        }
        out.push(report);
    }
    Ok(out)
}

/// Draws the distillation's training and validation loss per epoch (the paper's Fig. 14).
pub fn draw_loss(curve: &[(usize, f64, f64)], path: &Path) -> Result<(), WinchError> {
    let pts = |k: usize| -> Vec<(f64, f64)> {
        curve
            .iter()
            .map(|c| (c.0 as f64, if k == 0 { c.1 } else { c.2 }))
            .collect()
    };
    Ok(plot::lines(
        path,
        "winch transformer: loss (standardised Δl MSE)",
        "epoch",
        "loss",
        &[
            Series::new("training", pts(0)),
            Series::new("validation", pts(1)),
        ],
    )?)
}

/// A collaborative run of both paths with a distilled model (what `buoy eval --winch` adds).
#[derive(Clone, Debug, Serialize)]
pub struct CollabRun {
    /// The winch model file.
    pub winch_model: PathBuf,
    /// Where the figures are.
    pub plots: PathBuf,
    /// Per path.
    pub paths: Vec<CollabPath>,
}

impl std::fmt::Display for CollabRun {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "winch model       {}", self.winch_model.display())?;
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
                    e.l_bc_h.mean,
                    e.l_bc_h.max,
                    e.l_bc_v.mean,
                    e.l_bc_v.max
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
) -> Result<CollabRun, WinchError> {
    let (mut winch, winch_model) = crate::load_model(winch_dir)?;
    let plots = plots.unwrap_or_else(|| winch_dir.join("plots"));
    std::fs::create_dir_all(&plots).map_err(crate::io(&plots))?;
    let paths = evaluate(runner, &mut winch, env_cfg, Some(&plots))?;
    if let Ok(text) = std::fs::read_to_string(winch_dir.join("report.json"))
        && let Ok(v) = serde_json::from_str::<serde_json::Value>(&text)
        && let Some(curve) = v
            .get("curve")
            .and_then(|c| serde_json::from_value::<Vec<(usize, f64, f64)>>(c.clone()).ok())
    {
        draw_loss(&curve, &plots.join("loss.png"))?;
    }
    Ok(CollabRun {
        winch_model,
        plots,
        paths,
    })
}
