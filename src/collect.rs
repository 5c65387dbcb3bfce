//! `buoy collect`: greedy rollouts of a trained policy, recorded as the winch model's dataset.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::Context;
use buoy_dataset::{Meta, Rollouts};
use buoy_model::PolicyRunner;
use buoy_sim::{Env, EnvConfig, Mode};

use crate::cli::CollectArgs;

/// One recorded state: u_t, l_t and the action that led to it.
type Row = ([f64; 12], [f64; 3], i32);

/// Environments stepped together (one batched forward pass per step).
const BATCH: usize = 256;

/// Runs `episodes` greedy episodes of `mode` (seeds `seed + k`) and records every state.
pub fn rollouts(
    runner: &PolicyRunner,
    env_cfg: &Arc<EnvConfig>,
    mode: Mode,
    episodes: usize,
    seed: u64,
    meta: Meta,
    mut progress: impl FnMut(usize),
) -> anyhow::Result<(Rollouts, f64)> {
    let dim = env_cfg.policy_obs_dim();
    let mut out = Rollouts::new(meta);
    let mut error_sum = 0.0;
    let mut done = 0;
    for first in (0..episodes).step_by(BATCH) {
        let ids: Vec<usize> = (first..episodes.min(first + BATCH)).collect();
        let mut envs = ids
            .iter()
            .map(|&k| Env::new(env_cfg.clone(), mode, seed + k as u64))
            .collect::<Result<Vec<_>, _>>()?;
        let n = envs.len();
        // Rows are appended episode by episode, so gather each episode's rows first.
        let mut rows: Vec<Vec<Row>> = envs
            .iter()
            .map(|e| vec![(e.winch_input(), e.lengths().l(), -1)])
            .collect();
        let mut streaks = vec![0u32; n];
        let mut obs = vec![0.0f32; n * dim];
        for _ in 0..env_cfg.horizon {
            for ((env, row), &s) in envs.iter().zip(obs.chunks_mut(dim)).zip(&streaks) {
                buoy_sim::env::write_policy_obs(env_cfg, &env.observation(), s, row);
            }
            let actions = runner
                .greedy(&obs, n)
                .map_err(|e| anyhow::anyhow!("policy: {e}"))?;
            for (i, env) in envs.iter_mut().enumerate() {
                let st = env.step(actions[i])?;
                streaks[i] = st.streak;
                error_sum += st.error();
                rows[i].push((st.winch_input(), st.l(), actions[i] as i32));
            }
        }
        for (i, ep) in rows.into_iter().enumerate() {
            for (t, (u, l, a)) in ep.iter().enumerate() {
                out.push(u, l, *a, ids[i] as i32, t as i32);
            }
        }
        done += n;
        progress(done);
    }
    let steps = (episodes.max(1) as f64) * f64::from(env_cfg.horizon);
    Ok((out, error_sum / steps))
}

fn default_out(checkpoint: &Path) -> PathBuf {
    if checkpoint.join("checkpoints").is_dir() {
        checkpoint.join("dataset")
    } else {
        PathBuf::from("dataset")
    }
}

/// Runs `buoy collect`.
pub fn run(args: &CollectArgs) -> anyhow::Result<()> {
    buoy_model::flush_denormals_to_zero();
    let crate::eval::SavedPolicy {
        files, runner, env, ..
    } = crate::eval::SavedPolicy::load(&args.checkpoint)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| default_out(&args.checkpoint));
    std::fs::create_dir_all(&out).with_context(|| format!("cannot create {}", out.display()))?;
    let tty = std::io::stderr().is_terminal();
    let mut summary = serde_json::Map::new();
    let sources: [(Mode, usize); 4] = [
        (Mode::Env1, args.episodes),
        (Mode::Env2, args.episodes),
        (Mode::Path1, 1),
        (Mode::Path2, 1),
    ];
    for (mode, episodes) in sources {
        let meta = Meta {
            source: mode.name().to_string(),
            env_config: env.to_toml_string(),
            policy_checkpoint: files.dir.display().to_string(),
            policy_version: runner.version(),
            seed: args.seed,
        };
        let (r, err) = rollouts(&runner, &env, mode, episodes, args.seed, meta, |done| {
            if tty {
                eprint!("\r{:>5}: {done}/{episodes} episodes\x1b[K", mode.name());
            }
        })?;
        if tty {
            eprintln!();
        }
        let path = out.join(format!("{}.safetensors", mode.name()));
        r.write(&path).map_err(|e| anyhow::anyhow!(e))?;
        tracing::info!(source = mode.name(), episodes, rows = r.rows(), tracking_error = err, path = %path.display(), "recorded");
        summary.insert(
            mode.name().to_string(),
            serde_json::json!({
                "episodes": episodes,
                "rows": r.rows(),
                "tracking_error": err,
                "file": path.display().to_string(),
            }),
        );
    }
    let v = serde_json::json!({
        "out": out.display().to_string(),
        "policy": files.dir.display().to_string(),
        "policy_version": runner.version(),
        "sources": summary,
    });
    std::fs::write(out.join("dataset.json"), serde_json::to_vec_pretty(&v)?)
        .with_context(|| format!("cannot write {}", out.join("dataset.json").display()))?;
    if args.json {
        println!("{v}");
    } else {
        for (name, s) in v["sources"].as_object().into_iter().flatten() {
            println!(
                "{name:>5}  {:>4} episodes  {:>6} rows  tracking error {:.4}",
                s["episodes"],
                s["rows"],
                s["tracking_error"].as_f64().unwrap_or(f64::NAN)
            );
        }
        println!("written to {}", out.display());
    }
    Ok(())
}
