//! `buoy train`: the embedded training job (`buoy_cluster::embedded`): the config from the
//! preset, a file and flags (or a run folder to resume), then `summary.json` written and
//! printed.

use std::path::PathBuf;

use anyhow::Context;
use buoy::cli::TrainArgs;
use buoy_config::Config;

use crate::{set, set_some};

fn resolve_config(args: &TrainArgs) -> anyhow::Result<(Config, PathBuf)> {
    let (mut cfg, run_dir) = match &args.resume {
        Some(dir) => (Config::of_run(dir, args.config.as_deref())?, dir.clone()),
        None => {
            let cfg = Config::load_over(args.preset.config(), args.config.as_deref())?;
            let env = args
                .env
                .map_or(cfg.actor.env.clone(), |e| e.name().to_string());
            let name = format!(
                "{}-{env}-{}",
                buoy_base::clock::utc_stamp(),
                args.preset.name()
            );
            let run_dir = (args.run_dir.clone()).unwrap_or_else(|| cfg.train.runs_dir.join(name));
            (cfg, run_dir)
        }
    };
    if let Some(e) = args.env {
        cfg.actor.env = e.name().into();
    }
    set(&mut cfg.env.mu, args.mu);
    if let Some(space) = args.action_space {
        if args.resume.is_some() && space != cfg.env.action_space {
            anyhow::bail!(
                "--action-space {} cannot resume a run trained over {}",
                space.name(),
                cfg.env.action_space.name()
            );
        }
        cfg.env.action_space = space;
    }
    set(&mut cfg.train.actors, args.actors);
    set_some(&mut cfg.learner.max_env_steps, args.steps);
    set(&mut cfg.train.seed, args.seed);
    // One seed for the run: the learner's networks and draws and the replay's sampler too.
    cfg.sac.seed = cfg.train.seed;
    cfg.replay.seed = cfg.train.seed;
    set_some(&mut cfg.learner.stop_error, args.stop_error);
    if let Some(sampler) = args.sampler {
        cfg.replay.sampler = sampler.config();
    }
    if args.randomize {
        cfg.env.randomize.enabled = true;
    }
    if args.deterministic {
        cfg.train.deterministic = true;
        cfg.train.actors = 1;
    }
    cfg.learner
        .max_env_steps
        .get_or_insert(buoy_config::TRAIN_BUDGET);
    cfg.validate()?;
    refuse_own_rate_limiter(&cfg)?;
    Ok((cfg, run_dir))
}

/// `buoy train` holds its replay to `[train] updates_per_step` with the rate limiter it derives
/// (`Config::train_rate_limiter`), so a `[replay.rate_limiter]` of the file's own would be
/// replaced without a word, and the run folder's `config.toml` would say otherwise: refused,
/// naming the keys that set it. The default section, or the derived one written out (as
/// `deploy/config/buoy.toml` does), is accepted.
fn refuse_own_rate_limiter(cfg: &Config) -> anyhow::Result<()> {
    let (own, derived) = (cfg.replay.rate_limiter, cfg.train_rate_limiter());
    if own == Default::default() || own == derived {
        return Ok(());
    }
    let ratio = derived
        .samples_per_insert
        .map_or("none (deterministic)".to_string(), |r| r.to_string());
    Err(crate::usage(format!(
        "replay.rate_limiter: buoy train derives it from [train] updates_per_step, \
         learning_starts and ratio_slack (here {ratio} samples per insert, learning after {} \
         transitions); set those instead",
        derived.min_size
    )))
}

/// Runs `buoy train`.
pub fn run(args: &TrainArgs) -> anyhow::Result<()> {
    let (cfg, run_dir) = resolve_config(args)?;
    let log = run_dir.join("train.log");
    crate::logs::to_file(&log).with_context(|| format!("cannot write {}", log.display()))?;
    let summary = buoy_cluster::embedded::run(&cfg, &run_dir, args.resume.clone())?;
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        println!("{summary}");
    }
    Ok(())
}
