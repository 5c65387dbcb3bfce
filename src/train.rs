//! `buoy train`: the embedded training job (`buoy_cluster::embedded`): the config from the
//! preset, a file and flags (or a run folder to resume), then `summary.json` written and
//! printed.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;

use crate::usage;
use buoy::cli::TrainArgs;
use buoy_config::Config;

fn resolve_config(args: &TrainArgs) -> anyhow::Result<(Config, PathBuf)> {
    let (mut cfg, run_dir) = match &args.resume {
        Some(dir) => {
            let run_dir = if dir.join("config.toml").is_file() && dir.join("checkpoints").is_dir() {
                dir.clone()
            } else {
                return Err(usage(format!(
                    "--resume {}: not a run folder (needs config.toml and checkpoints/)",
                    dir.display()
                )));
            };
            let text = std::fs::read_to_string(run_dir.join("config.toml")).with_context(|| {
                format!("cannot read {}", run_dir.join("config.toml").display())
            })?;
            let origin = run_dir.join("config.toml").display().to_string();
            let cfg = Config::from_toml_over(Config::default(), &text, &origin)?;
            let cfg = match &args.config {
                Some(p) => {
                    let text = std::fs::read_to_string(p)
                        .map_err(|e| usage(format!("cannot read config {}: {e}", p.display())))?;
                    Config::from_toml_over(cfg, &text, &p.display().to_string())?
                }
                None => cfg,
            };
            (cfg, run_dir)
        }
        None => {
            let cfg = Config::load_over(args.preset.config(), args.config.as_deref())?;
            let env = args
                .env
                .map_or(cfg.actor.env.clone(), |e| e.name().to_string());
            let preset = args.preset.name();
            let run_dir = args.run_dir.clone().unwrap_or_else(|| {
                cfg.train
                    .runs_dir
                    .join(format!("{}-{env}-{preset}", buoy_base::clock::utc_stamp()))
            });
            (cfg, run_dir)
        }
    };
    if let Some(e) = args.env {
        cfg.actor.env = e.name().into();
    }
    if let Some(mu) = args.mu {
        cfg.env.mu = mu;
    }
    if let Some(n) = args.actors {
        cfg.train.actors = n;
    }
    if let Some(n) = args.steps {
        cfg.train.env_steps = n;
    }
    if let Some(s) = args.seed {
        cfg.train.seed = s;
    }
    if let Some(e) = args.stop_error {
        cfg.learner.stop_error = Some(e);
    }
    cfg.learner.max_env_steps = Some(cfg.train.env_steps);
    cfg.validate()?;
    Ok((cfg, run_dir))
}

/// Runs `buoy train`.
pub fn run(args: &TrainArgs) -> anyhow::Result<()> {
    let (cfg, run_dir) = resolve_config(args)?;
    std::fs::create_dir_all(&run_dir)
        .with_context(|| format!("cannot create {}", run_dir.display()))?;
    let config_toml = cfg.to_toml();
    std::fs::write(run_dir.join("config.toml"), &config_toml)
        .with_context(|| format!("cannot write {}", run_dir.join("config.toml").display()))?;
    tracing::info!(run_dir = %run_dir.display(), env = %cfg.actor.env, actors = cfg.train.actors, env_steps = cfg.train.env_steps, "training");
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .max_blocking_threads(cfg.train.actors + 8)
        .thread_name("buoy-train")
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    let started = Instant::now();
    let resume = args.resume.clone();
    let summary = rt.block_on(buoy_cluster::embedded::train(
        cfg.clone(),
        run_dir.clone(),
        config_toml,
        resume,
        started,
    ))?;
    std::fs::write(
        run_dir.join("summary.json"),
        serde_json::to_vec_pretty(&summary)?,
    )
    .with_context(|| format!("cannot write {}", run_dir.join("summary.json").display()))?;
    if args.json {
        println!("{summary}");
    } else {
        println!("{}", buoy_cluster::embedded::summary_text(&summary));
    }
    Ok(())
}
