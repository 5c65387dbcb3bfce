//! `buoy sim rollout`: one episode with a scripted controller or a replayed action file, its
//! metrics as text or JSON, and optionally the per-step trajectory as CSV.

use std::io::{BufWriter, Write};
use std::path::Path;
use std::time::Instant;

use anyhow::Context;
use buoy_sim::controllers::{Controller, ControllerKind, MpcController};
use buoy_sim::{Env, EpisodeMetrics, Mode, Step};
use serde::Serialize;

use crate::cli::RolloutArgs;
use crate::usage;
use buoy_config::Config;

/// The JSON summary of one episode.
#[derive(Debug, Serialize)]
struct RolloutSummary {
    env: &'static str,
    controller: String,
    seed: u64,
    mu: f64,
    steps: usize,
    tracking_error: f64,
    steady_error: f64,
    settled_error: f64,
    hit_rate: f64,
    steps_to_first_hit: Option<u32>,
    #[serde(rename = "return")]
    return_total: f64,
    return_base: f64,
    return_bonus: f64,
    return_rope: f64,
    mean_l_ab: f64,
    mean_l_bc_a: f64,
    mean_l_bc_l: f64,
    mean_r_bc_len: f64,
    wall_ms: f64,
}

/// Reads an action file: one integer in 0..=4 per line; blank lines and `#` comments skipped.
fn read_actions(path: &Path, horizon: u32) -> anyhow::Result<Vec<u32>> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| usage(format!("cannot read actions {}: {e}", path.display())))?;
    let mut actions = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let a: u32 = line.parse().map_err(|_| {
            usage(format!(
                "{}:{}: `{line}` is not an action (0..=4)",
                path.display(),
                i + 1
            ))
        })?;
        buoy_sim::controllers::check_action(a)
            .map_err(|e| usage(format!("{}:{}: {e}", path.display(), i + 1)))?;
        actions.push(a);
    }
    if actions.is_empty() {
        return Err(usage(format!("{}: no actions", path.display())));
    }
    if actions.len() > horizon as usize {
        return Err(usage(format!(
            "{}: {} actions, but an episode has {horizon} steps",
            path.display(),
            actions.len()
        )));
    }
    Ok(actions)
}

const CSV_HEADER: &str = "step,action,obs_0,obs_1,obs_2,obs_3,obs_4,obs_5,obs_6,obs_7,obs_8,obs_9,obs_10,\
l_ab,l_bc_a,l_bc_l,r_bc_len,r_base,r_bonus,r_rope,reward,buoy_x,buoy_y,buoy_vx,buoy_vy,\
robot_x,robot_y,robot_vx,robot_vy,depth,winch_tension,streak";

fn csv_row(w: &mut impl Write, s: &Step) -> std::io::Result<()> {
    write!(w, "{},{}", s.t, s.action)?;
    for v in s.obs {
        write!(w, ",{v}")?;
    }
    let l = &s.lengths;
    let r = &s.reward;
    let (b, c) = (&s.buoy, &s.robot);
    writeln!(
        w,
        ",{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
        l.ab,
        l.bc_horizontal,
        l.bc_vertical,
        l.bc_3d,
        r.base,
        r.bonus,
        r.rope,
        r.total,
        b.p[0],
        b.p[1],
        b.v[0],
        b.v[1],
        c.p[0],
        c.p[1],
        c.v[0],
        c.v[1],
        s.depth,
        l.winch_tension,
        s.streak
    )
}

/// The mean of `f` over the steps.
fn mean(steps: &[Step], f: impl Fn(&Step) -> f64) -> f64 {
    buoy_base::stats::mean(&steps.iter().map(f).collect::<Vec<_>>())
}

/// Runs `buoy sim rollout`.
pub fn run(args: &RolloutArgs) -> anyhow::Result<()> {
    let mut cfg = Config::load(args.config.as_deref())?;
    if let Some(mu) = args.mu {
        cfg.env.mu = mu;
    }
    cfg.validate()?;
    let env_cfg = cfg.env;
    let mode: Mode = args.env.into();
    let replay = args
        .actions
        .as_deref()
        .map(|p| read_actions(p, env_cfg.horizon))
        .transpose()?;
    let kind: ControllerKind = args.controller.into();
    let (mut controller, controller_name): (Box<dyn Controller>, String) = match kind {
        ControllerKind::Mpc => (
            Box::new(MpcController::new(&env_cfg, usize::from(args.mpc_horizon))),
            format!(
                "mpc{}",
                if args.mpc_horizon == 8 {
                    String::new()
                } else {
                    format!("-h{}", args.mpc_horizon)
                }
            ),
        ),
        other => (other.build(&env_cfg, args.seed), other.name().to_string()),
    };
    let controller_name = if replay.is_some() {
        "actions".to_string()
    } else {
        controller_name
    };
    let steps_to_run = replay.as_ref().map_or(env_cfg.horizon as usize, Vec::len);

    let mut csv = match &args.csv {
        Some(path) => {
            let f = std::fs::File::create(path)
                .with_context(|| format!("cannot create {}", path.display()))?;
            let mut w = BufWriter::new(f);
            writeln!(w, "{CSV_HEADER}")?;
            Some((w, path))
        }
        None => None,
    };

    let started = Instant::now();
    let mut env = Env::new(env_cfg.clone(), mode, args.seed).map_err(|e| usage(e.to_string()))?;
    let mut obs = env.observation();
    let mut steps = Vec::with_capacity(steps_to_run);
    for t in 0..steps_to_run {
        let action = match &replay {
            Some(actions) => actions[t],
            None => controller.act(&obs),
        };
        let s = env.step(action)?;
        if let Some((w, path)) = csv.as_mut() {
            csv_row(w, &s).with_context(|| format!("writing {}", path.display()))?;
        }
        obs = s.obs;
        steps.push(s);
    }
    let wall_ms = started.elapsed().as_secs_f64() * 1e3;
    if let Some((mut w, path)) = csv {
        w.flush()
            .with_context(|| format!("writing {}", path.display()))?;
    }

    let errors: Vec<f64> = steps.iter().map(Step::error).collect();
    let m = EpisodeMetrics::from_errors(&errors, &env_cfg);
    let sum = |f: fn(&Step) -> f64| steps.iter().map(f).sum::<f64>();
    let summary = RolloutSummary {
        env: mode.name(),
        controller: controller_name,
        seed: args.seed,
        mu: env_cfg.mu,
        steps: steps.len(),
        tracking_error: m.tracking_error,
        steady_error: m.steady_error,
        settled_error: m.settled_error,
        hit_rate: m.hit_rate,
        steps_to_first_hit: m.steps_to_first_hit,
        return_total: sum(|s| s.reward.total),
        return_base: sum(|s| s.reward.base),
        return_bonus: sum(|s| s.reward.bonus),
        return_rope: sum(|s| s.reward.rope),
        mean_l_ab: mean(&steps, |s| s.lengths.ab),
        mean_l_bc_a: mean(&steps, |s| s.lengths.bc_horizontal),
        mean_l_bc_l: mean(&steps, |s| s.lengths.bc_vertical),
        mean_r_bc_len: mean(&steps, |s| s.lengths.bc_3d),
        wall_ms,
    };
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        let first = summary
            .steps_to_first_hit
            .map_or("never".to_string(), |t| format!("step {t}"));
        println!(
            "{} with {} (seed {}, μ = {}), {} steps:",
            summary.env, summary.controller, summary.seed, summary.mu, summary.steps
        );
        println!(
            "  tracking error {:.5}   steady {:.5}   settled {:.5}",
            summary.tracking_error, summary.steady_error, summary.settled_error
        );
        println!(
            "  hit rate {:.1} %   first hit {first}",
            100.0 * summary.hit_rate
        );
        println!(
            "  return {:.3} (base {:.3}, bonus {:.3}, rope {:.3})",
            summary.return_total, summary.return_base, summary.return_bonus, summary.return_rope
        );
        println!(
            "  mean cable lengths: L_AB {:.4}  L_BC(A) {:.4}  L_BC(L) {:.4}  |R_BC| {:.4}",
            summary.mean_l_ab, summary.mean_l_bc_a, summary.mean_l_bc_l, summary.mean_r_bc_len
        );
    }
    Ok(())
}
