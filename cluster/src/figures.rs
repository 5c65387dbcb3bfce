//! A trained policy's figures (`runs/<id>/plots/`, `buoy eval --plots`): each held-out path
//! with the robot's course, the policy's buoy track and the strongest scripted controller's
//! over the same action set; the learning curve (path and validation errors, the training
//! return, α, against env steps) from the run's `metrics.csv`; the policy's pushes and the
//! buoy's speed over path1; and each path's per-step error beside the controller's.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use buoy_learner::eval::{Trace, trace_controller, trace_runner};
use buoy_learner::metrics::MetricsCsv;
use buoy_model::PolicyRunner;
use buoy_plot::{self as plot, Series};
use buoy_sim::controllers::ControllerKind;
use buoy_sim::{EnvConfig, Mode};

use crate::ClusterError;

fn xy(points: &[[f64; 2]]) -> Vec<(f64, f64)> {
    points.iter().map(|p| (p[0], p[1])).collect()
}

fn over_steps(values: impl Iterator<Item = f64>) -> Vec<(f64, f64)> {
    values
        .enumerate()
        .map(|(i, v)| ((i + 1) as f64, v))
        .collect()
}

fn failed(what: &'static str, e: impl std::fmt::Display) -> ClusterError {
    ClusterError::Task {
        what,
        reason: e.to_string(),
    }
}

/// Draws the figures of the policy `runner` (trained for `env`) into `dir`, the learning
/// curve when `metrics` (a run's `metrics.csv`) is given and readable; returns the files
/// written, in order.
pub fn draw(
    env: &Arc<EnvConfig>,
    runner: &PolicyRunner,
    metrics: Option<&Path>,
    dir: &Path,
) -> Result<Vec<PathBuf>, ClusterError> {
    std::fs::create_dir_all(dir).map_err(crate::io(dir))?;
    let (kind, horizon) = ControllerKind::strongest(env.action_space);
    let scripted_cfg = Arc::new(kind.config(env));
    let mut written = Vec::new();
    let mut path1 = Trace::default();
    let mut errors = Vec::new();
    for (mode, name) in [(Mode::Path1, "path1"), (Mode::Path2, "path2")] {
        let policy = trace_runner(env, mode, runner).map_err(|e| failed("policy trace", e))?;
        let mut controller = kind
            .build(&scripted_cfg, 1, Some(horizon))
            .map_err(|e| failed("scripted controller", e))?;
        let scripted = trace_controller(&scripted_cfg, mode, controller.as_mut())
            .map_err(|e| failed("scripted trace", e))?;
        let file = dir.join(format!("{name}.png"));
        plot::lines(
            &file,
            &format!("{name}: the robot and the buoy, seen from above"),
            "x",
            "y",
            &[
                Series::dashed("robot", xy(&policy.robot)),
                Series::new("buoy: trained policy", xy(&policy.buoy)),
                Series::new(
                    format!("buoy: {} (horizon {horizon})", kind.name()),
                    xy(&scripted.buoy),
                ),
            ],
        )?;
        written.push(file);
        // Errors span two orders of magnitude between the approach and steady tracking.
        let log = |e: &[f64]| over_steps(e.iter().map(|v| v.max(1e-6).log10()));
        errors.push(Series::new(
            format!("{name}: trained policy"),
            log(&policy.error),
        ));
        errors.push(Series::dashed(
            format!("{name}: {} (horizon {horizon})", kind.name()),
            log(&scripted.error),
        ));
        if mode == Mode::Path1 {
            path1 = policy;
        }
    }
    let file = dir.join("errors.png");
    plot::lines(
        &file,
        "where the error is: the buoy's distance to the robot, per step",
        "step",
        "log10 distance",
        &errors,
    )?;
    written.push(file);
    let file = dir.join("actions.png");
    plot::lines(
        &file,
        "path1: the policy's push and the buoy's speed",
        "step",
        "push (unit disc) / speed",
        &[
            Series::new("push x", over_steps(path1.push.iter().map(|p| p[0]))),
            Series::new("push y", over_steps(path1.push.iter().map(|p| p[1]))),
            Series::new("buoy speed", over_steps(path1.buoy_speed.iter().copied())),
        ],
    )?;
    written.push(file);
    if let Some(csv) = metrics.and_then(|p| MetricsCsv::read(p).ok()) {
        written.extend(learning_curves(&csv, dir)?);
    }
    Ok(written)
}

/// The learning curve's two figures from a run's scalars: errors, then return and α.
fn learning_curves(csv: &MetricsCsv, dir: &Path) -> Result<Vec<PathBuf>, ClusterError> {
    // The actors report their steps in bursts, so the steps interpolated at an update can dip
    // below the previous update's: the running maximum keeps every curve going forward.
    let against_steps = |tag: &str| -> Vec<(f64, f64)> {
        let mut reached = f64::NEG_INFINITY;
        csv.get(tag)
            .iter()
            .map(|&(u, v)| {
                reached = reached.max(csv.env_steps_at(u));
                (reached, v)
            })
            .collect()
    };
    // Errors fall by two orders of magnitude: on a log scale the plateau stays readable.
    let log = |points: Vec<(f64, f64)>| -> Vec<(f64, f64)> {
        points
            .into_iter()
            .filter(|p| p.1 > 0.0)
            .map(|(s, e)| (s, e.log10()))
            .collect()
    };
    let validation: Vec<(f64, f64)> = against_steps("eval/env1_tracking_error")
        .into_iter()
        .zip(against_steps("eval/env2_tracking_error"))
        .map(|((s, a), (_, b))| (s, a.max(b)))
        .collect();
    let errors = dir.join("learning.png");
    plot::lines(
        &errors,
        "learning curve: tracking errors of the greedy policy",
        "environment steps",
        "log10 of the mean tracking error (-2 is 0.01)",
        &[
            Series::new("path1 (held out)", log(against_steps("eval/path1_error"))),
            Series::new("path2 (held out)", log(against_steps("eval/path2_error"))),
            Series::new("validation (Env1/Env2 seeds)", log(validation)),
        ],
    )?;
    let ret = dir.join("return.png");
    plot::lines(
        &ret,
        "training episodes' return",
        "environment steps",
        "return",
        &[Series::new(
            "episode return",
            against_steps("train/episode_return"),
        )],
    )?;
    let alpha = dir.join("alpha.png");
    plot::lines(
        &alpha,
        "the entropy temperature α",
        "environment steps",
        "α",
        &[Series::new("α", against_steps("alpha"))],
    )?;
    Ok(vec![errors, ret, alpha])
}

/// The `metrics.csv` of the run that holds `dir` (a run folder, or a checkpoint inside one).
pub fn run_metrics(dir: &Path) -> Option<PathBuf> {
    dir.ancestors()
        .take(4)
        .map(|d| d.join("metrics.csv"))
        .find(|p| p.is_file())
}
