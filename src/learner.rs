//! `buoy learner` and `buoy actor`: the distributed roles as separate processes. Each prints
//! one JSON line with its bound addresses when ready, and stops cleanly on SIGINT/SIGTERM
//! (the learner writes a checkpoint first).

use std::sync::Arc;

use anyhow::Context;
use buoy_learner::LearnerRun;
use buoy_net::channel::ChannelOptions;
use buoy_net::stop::os_signal;

use crate::replay::read_token;
use crate::usage;
use buoy::cli::{ActorArgs, LearnerArgs};
use buoy_config::Config;

/// Prints a result line; a closed stdout (the reader only wanted the ready line) is not an
/// error worth failing a finished run for.
fn print_line(line: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stdout(), "{line}");
}

fn runtime(name: &str) -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .thread_name(name)
        .enable_all()
        .build()
        .context("cannot start the async runtime")
}

/// Runs `buoy learner`.
pub fn run_learner(args: &LearnerArgs) -> anyhow::Result<()> {
    let mut cfg = Config::load_over(args.preset.config(), args.config.as_deref())?;
    let l = &mut cfg.learner;
    if let Some(a) = args.listen {
        l.listen = a;
    }
    if !args.replay.is_empty() {
        l.replay = args.replay.clone();
    }
    if let Some(n) = args.max_updates {
        l.max_updates = Some(n);
    }
    if let Some(n) = args.max_env_steps {
        l.max_env_steps = Some(n);
    }
    if let Some(a) = args.metrics_listen {
        l.metrics_listen = Some(a);
    }
    if let Some(f) = &args.auth_token_file {
        l.auth_token_file = Some(f.clone());
    }
    cfg.validate()?;
    let token = cfg
        .learner
        .auth_token_file
        .as_deref()
        .map(read_token)
        .transpose()?;
    let resume = match (&args.resume, args.auto_resume) {
        (Some(r), _) => Some(r.clone()),
        (None, true) if args.run_dir.join("checkpoints").join("latest").is_file() => {
            Some(args.run_dir.clone())
        }
        _ => None,
    };
    if let Some(r) = &resume {
        buoy_learner::checkpoint::resolve(r).map_err(|e| usage(e.to_string()))?;
    }
    std::fs::create_dir_all(&args.run_dir)
        .with_context(|| format!("cannot create {}", args.run_dir.display()))?;
    let config_toml = cfg.to_toml();
    std::fs::write(args.run_dir.join("config.toml"), &config_toml).with_context(|| {
        format!(
            "cannot write {}",
            args.run_dir.join("config.toml").display()
        )
    })?;
    let tls = match (&args.tls_cert, &args.tls_key) {
        (Some(cert), Some(key)) => Some(
            buoy_net::server::server_tls(&buoy_net::server::TlsFiles {
                cert: cert.clone(),
                key: key.clone(),
                client_ca: None,
            })
            .map_err(|e| usage(e.to_string()))?,
        ),
        _ => None,
    };
    let run = LearnerRun {
        learner: cfg.learner.clone(),
        sac: cfg.sac.clone(),
        env: Arc::new(cfg.env.clone()),
        run_dir: args.run_dir.clone(),
        resume,
        config_toml,
        net: ChannelOptions {
            auth_token: token,
            tls_ca: args.tls_ca.clone(),
            ..ChannelOptions::default()
        },
        tls,
    };
    runtime("buoy-learner")?.block_on(async move {
        let listener = tokio::net::TcpListener::bind(cfg.learner.listen)
            .await
            .with_context(|| format!("cannot listen on {}", cfg.learner.listen))?;
        let metrics = match cfg.learner.metrics_listen {
            Some(a) => Some(
                tokio::net::TcpListener::bind(a)
                    .await
                    .with_context(|| format!("cannot listen on {a} for metrics"))?,
            ),
            None => None,
        };
        println!(
            "{}",
            serde_json::json!({
                "listening": listener.local_addr()?.to_string(),
                "metrics": metrics.as_ref().and_then(|m| m.local_addr().ok()).map(|a| a.to_string()),
            })
        );
        let summary = buoy_learner::run(run, listener, metrics, os_signal())
            .await
            ?;
        print_line(&serde_json::to_string(&summary)?);
        anyhow::Ok(())
    })
}

/// Runs `buoy actor`.
pub fn run_actor(args: &ActorArgs) -> anyhow::Result<()> {
    let mut cfg = Config::load_over(args.preset.config(), args.config.as_deref())?;
    let a = &mut cfg.actor;
    if !args.replay.is_empty() {
        a.replay = args.replay.clone();
    }
    if let Some(v) = &args.learner {
        a.learner = v.clone();
    }
    if let Some(v) = args.actor_id {
        a.actor_id = v;
    }
    if let Some(v) = args.envs {
        a.envs = v;
    }
    if let Some(v) = args.env {
        a.env = v.name().into();
    }
    if let Some(v) = args.seed {
        a.seed = v;
    }
    if args.greedy {
        a.greedy = true;
    }
    if let Some(v) = args.max_env_steps {
        a.max_env_steps = Some(v);
    }
    if let Some(f) = &args.auth_token_file {
        a.auth_token_file = Some(f.clone());
    }
    cfg.validate()?;
    let token = cfg
        .actor
        .auth_token_file
        .as_deref()
        .map(read_token)
        .transpose()?;
    let net = ChannelOptions {
        auth_token: token,
        tls_ca: args.tls_ca.clone(),
        ..ChannelOptions::default()
    };
    let env = Arc::new(cfg.env.clone());
    runtime("buoy-actor")?.block_on(async move {
        println!(
            "{}",
            serde_json::json!({
                "actor_id": cfg.actor.actor_id,
                "replay": cfg.actor.replay,
                "learner": cfg.actor.learner,
            })
        );
        let s = buoy_actor::run(cfg.actor.clone(), env, net, os_signal()).await?;
        print_line(&serde_json::to_string(&s)?);
        anyhow::Ok(())
    })
}
