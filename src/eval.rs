//! `buoy eval`: the learner's evaluation for any saved policy, and with `--winch` the
//! collaborative run, open and closed loop, and with `--plots` the policy's figures (the work is
//! `buoy_learner::eval`, `buoy_winch::collab` and `buoy_cluster::figures`).

use std::sync::Arc;

use buoy::cli::EvalArgs;
use buoy_learner::eval::{Segments, evaluate_runner, segments, trace_controller, trace_runner};
use buoy_learner::saved::SavedPolicy;
use buoy_sim::controllers::ControllerKind;
use buoy_sim::{ActionSpace, EnvConfig, Mode};
use serde::Serialize;

use crate::{set, usage};

/// One row of `--beside`'s table: who drove, on which path, and where its error was.
#[derive(Serialize)]
struct WhereRow {
    path: &'static str,
    who: String,
    tracking_error: f64,
    #[serde(flatten)]
    segments: Segments,
}

/// The horizon a controller is compared at: a grid's planner at its set's best, the others at
/// their defaults.
fn compared_horizon(kind: ControllerKind, space: ActionSpace) -> usize {
    match (kind, space) {
        (ControllerKind::Grid(set), _) => set.best_horizon(),
        (ControllerKind::Mpc, _) => ControllerKind::strongest(space).1,
        _ => kind.default_horizon(),
    }
}

/// The policy's and each controller's per-step errors on both paths, split into segments.
fn where_the_error_is(
    env: &Arc<EnvConfig>,
    runner: &buoy_model::PolicyRunner,
    beside: &[ControllerKind],
) -> anyhow::Result<Vec<WhereRow>> {
    let approach = env.steady_from_step.saturating_sub(1) as usize;
    let mean = |e: &[f64]| e.iter().sum::<f64>() / e.len().max(1) as f64;
    let mut rows = Vec::new();
    for (mode, path) in [(Mode::Path1, "path1"), (Mode::Path2, "path2")] {
        let t = trace_runner(env, mode, runner)?;
        rows.push(WhereRow {
            path,
            who: "policy".into(),
            tracking_error: mean(&t.error),
            segments: segments(&t, approach),
        });
        for &kind in beside {
            let h = compared_horizon(kind, env.action_space);
            let cfg = Arc::new(kind.config(env));
            let mut c = kind.build(&cfg, 1, Some(h))?;
            let t = trace_controller(&cfg, mode, c.as_mut())?;
            rows.push(WhereRow {
                path,
                who: kind.label(h),
                tracking_error: mean(&t.error),
                segments: segments(&t, approach),
            });
        }
    }
    Ok(rows)
}

/// Runs `buoy eval`.
pub fn run(args: &EvalArgs) -> anyhow::Result<()> {
    // Inference as the learner's evaluator runs it.
    buoy_model::flush_denormals_to_zero();
    let mut p =
        SavedPolicy::load(&args.checkpoint).map_err(|e| usage(buoy_base::Chain(&e).to_string()))?;
    if let Some(file) = &args.config {
        let text = std::fs::read_to_string(file)
            .map_err(|e| usage(format!("cannot read config {}: {e}", file.display())))?;
        let env = buoy_config::Config::env_over(&p.env, &text, &file.display().to_string())
            .map_err(|e| usage(e.to_string()))?;
        p.env = Arc::new(env);
    }
    let mut eval = p.eval.clone();
    set(&mut eval.episodes, args.episodes);
    let r = evaluate_runner(&p.env, &eval, &p.runner)?;
    let plots = match &args.plots {
        Some(dir) => buoy_cluster::figures::draw(
            &p.env,
            &p.runner,
            buoy_cluster::figures::run_metrics(&p.files.dir).as_deref(),
            dir,
        )?,
        None => Vec::new(),
    };
    let beside = if args.beside.is_empty() {
        None
    } else {
        Some(where_the_error_is(&p.env, &p.runner, &args.beside)?)
    };
    let collab = match &args.winch {
        None => None,
        Some(dir) => Some(buoy_winch::collab::run(
            &p.runner,
            &p.env,
            dir,
            args.plots.clone(),
            buoy_winch::collab::Seeded {
                episodes: eval.episodes,
                seed: eval.seed,
            },
        )?),
    };
    if args.json {
        let mut v = serde_json::to_value(&r)?;
        v["checkpoint"] = p.files.dir.display().to_string().into();
        v["policy_version"] = p.runner.version().into();
        v["episodes"] = eval.episodes.into();
        v["disturbance"] = serde_json::to_value(&p.env.disturbance)?;
        if let Some(c) = &collab {
            v["collaborative"] = serde_json::to_value(c)?;
        }
        v["plots"] = serde_json::to_value(&plots)?;
        if let Some(rows) = &beside {
            v["where_the_error_is"] = serde_json::to_value(rows)?;
        }
        println!("{v}");
        return Ok(());
    }
    let (dir, version) = (p.files.dir.display(), p.runner.version());
    println!("policy            {dir} (version {version})");
    if p.env.disturbance != buoy_sim::DisturbanceConfig::default() {
        println!("disturbance       {:?}", p.env.disturbance);
    }
    println!("{}", r.text(eval.episodes));
    if let Some(dir) = &args.plots {
        println!(
            "figures           {} ({} files)",
            dir.display(),
            plots.len()
        );
    }
    if let Some(rows) = &beside {
        println!("where the error is (mean distance per step, steps in brackets)");
        println!(
            "{:6} {:14} {:>8} {:>15} {:>15} {:>15}",
            "path", "driver", "all", "approach", "turns", "steady"
        );
        for r in rows {
            let seg =
                |s: buoy_learner::eval::SegmentError| format!("{:.4} ({:>3})", s.error, s.steps);
            println!(
                "{:6} {:14} {:>8.4} {:>15} {:>15} {:>15}",
                r.path,
                r.who,
                r.tracking_error,
                seg(r.segments.approach),
                seg(r.segments.turns),
                seg(r.segments.steady)
            );
        }
    }
    if let Some(c) = &collab {
        println!("{c}");
    }
    Ok(())
}
