//! `buoy train`'s topology: a replay server, a learner and N actors inside one process, on
//! ephemeral loopback ports, talking real gRPC exactly as separate processes would; a
//! progress line from the learner's `Status`; the run's summary.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use buoy_config::Config;
use buoy_learner::{LearnerRun, LearnerSummary};
use buoy_net::channel::ChannelOptions;
use buoy_net::stop::Stop;
use buoy_proto::wire;
use buoy_replay::server::{ServerOptions, serve};
use buoy_replay::service::{ReplayService, ServiceConfig};
use buoy_replay::{RateLimiterConfig, ReplayTable};
use serde_json::json;

use crate::{ClusterError, io};

/// The replay rate limiter that holds training to `updates_per_step`.
pub fn train_rate_limiter(cfg: &Config) -> RateLimiterConfig {
    let spi = cfg.train.updates_per_step * cfg.sac.batch_size as f64;
    RateLimiterConfig {
        min_size: cfg.train.learning_starts.max(cfg.sac.batch_size as u64),
        samples_per_insert: Some(spi),
        error_buffer: (spi * cfg.train.ratio_slack as f64).max(spi.max(1.0)),
    }
}

fn fmt_err(v: f64) -> String {
    if v.is_finite() {
        format!("{v:.4}")
    } else {
        "-".into()
    }
}

/// Prints progress from the learner's `Status` until `stop`.
async fn progress(addr: String, stop: Stop, started: Instant) {
    let Ok(ch) = tonic::transport::Endpoint::from_shared(addr) else {
        return;
    };
    let mut client = wire::policy_client::PolicyClient::new(ch.connect_lazy());
    let tty = std::io::stderr().is_terminal();
    let every = if tty {
        Duration::from_secs(1)
    } else {
        Duration::from_secs(10)
    };
    let mut last: Option<(Instant, u64, u64)> = None;
    let mut stopped = Box::pin(stop.waiter());
    loop {
        tokio::select! {
            _ = tokio::time::sleep(every) => {},
            _ = &mut stopped => break,
        }
        let Ok(s) = client.status(wire::LearnerStatusRequest {}).await else {
            continue;
        };
        let s = s.into_inner();
        let now = Instant::now();
        let (sps, ups) = match last {
            Some((t, e, u)) => {
                let dt = now.duration_since(t).as_secs_f64().max(1e-9);
                (
                    s.env_steps.saturating_sub(e) as f64 / dt,
                    s.updates.saturating_sub(u) as f64 / dt,
                )
            }
            None => (f64::NAN, f64::NAN),
        };
        last = Some((now, s.env_steps, s.updates));
        let line = format!(
            "[{:>6.1}s] env steps {:>8} ({:>6.0}/s)  updates {:>7} ({:>5.0}/s)  policy v{}  alpha {:.4}  path1 {}  path2 {}",
            started.elapsed().as_secs_f64(),
            s.env_steps,
            sps,
            s.updates,
            ups,
            s.policy_version,
            s.alpha,
            fmt_err(s.last_path1_error),
            fmt_err(s.last_path2_error),
        );
        if tty {
            eprint!("\r{line}\x1b[K");
        } else {
            eprintln!("{line}");
        }
    }
    if tty {
        eprintln!();
    }
}

/// The summary fields of a finished run.
pub fn summary_json(
    cfg: &Config,
    run_dir: &Path,
    s: &LearnerSummary,
    actors: &[serde_json::Value],
) -> serde_json::Value {
    let best = s.best_eval.as_ref().or(s.final_eval.as_ref());
    let pick = |f: fn(&buoy_learner::eval::EvalReport) -> f64| best.map(f);
    json!({
        "run_dir": run_dir.display().to_string(),
        "env": cfg.actor.env,
        "mu": cfg.env.mu,
        "seed": cfg.train.seed,
        "path1_error": pick(|r| r.path1_error),
        "path2_error": pick(|r| r.path2_error),
        "env1_settled_error": pick(|r| r.env1_settled_error),
        "env2_settled_error": pick(|r| r.env2_settled_error),
        "env2_hit_rate": pick(|r| r.env2_hit_rate),
        "path1_action_switch_rate": pick(|r| r.path1.action_switch_rate),
        "path2_action_switch_rate": pick(|r| r.path2.action_switch_rate),
        "path1_mean_speed_change": pick(|r| r.path1.mean_speed_change),
        "path2_mean_speed_change": pick(|r| r.path2.mean_speed_change),
        "env_steps": s.env_steps,
        "updates": s.updates,
        "wall_s": s.wall_s,
        "policy_version": s.policy_version,
        "target_error": cfg.learner.target_error,
        "time_to_target_s": s.target_reached.map(|t| t.wall_s),
        "steps_to_target": s.target_reached.map(|t| t.env_steps),
        "updates_to_target": s.target_reached.map(|t| t.updates),
        "best_updates": s.best_updates,
        "selected_on": "validation",
        "sampler": s.sampler,
        "priority_updates": s.priority_updates,
        "priority_missing": s.priority_missing,
        "priority_dropped": s.priority_dropped,
        "validation_error": best.map(|r| r.validation_error()),
        "best_policy": run_dir.join("checkpoints").join("best").display().to_string(),
        "final_eval": s.final_eval.as_ref().map(|r| json!({
            "validation_error": r.validation_error(),
            "path1_error": r.path1_error,
            "path2_error": r.path2_error,
            "env1_settled_error": r.env1_settled_error,
            "env2_settled_error": r.env2_settled_error,
            "env2_hit_rate": r.env2_hit_rate,
            "path1_action_switch_rate": r.path1.action_switch_rate,
            "path2_action_switch_rate": r.path2.action_switch_rate,
        })),
        "episodes": s.episodes,
        "updates_per_s": s.updates as f64 / s.wall_s.max(1e-9),
        "env_steps_per_s": s.env_steps as f64 / s.wall_s.max(1e-9),
        "stop_reason": s.stop_reason,
        "checkpoint": s.checkpoint.as_ref().map(|p| p.display().to_string()),
        "actors": actors,
    })
}

/// Runs the job: a replay server, the learner and `cfg.train.actors` actors on ephemeral
/// loopback ports, until the learner ends (budget, stop error, or SIGINT/SIGTERM, which
/// checkpoints); returns `summary.json`'s contents. `config_toml` is saved with every
/// checkpoint; `resume` continues a run folder.
pub async fn train(
    cfg: Config,
    run_dir: PathBuf,
    config_toml: String,
    resume: Option<PathBuf>,
    started: Instant,
) -> Result<serde_json::Value, ClusterError> {
    // The handlers are installed now: a signal during start-up stops the run cleanly too.
    let signal = buoy_net::stop::os_signal();
    // The budget is split between the actors, so the run takes the steps it was given (the
    // replay's rate limiter lets actors run ahead of the learner by `ratio_slack` transitions).
    let done = match &resume {
        Some(dir) => buoy_learner::checkpoint::load(dir).map(|(_, c)| c.state.env_steps)?,
        None => 0,
    };
    let remaining = cfg.train.env_steps.saturating_sub(done);
    let per_actor = remaining.div_ceil(cfg.train.actors as u64);
    let env = Arc::new(cfg.env.clone());
    let loopback = Path::new("127.0.0.1:0");
    let replay_l = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .map_err(io(loopback))?;
    let learner_l = tokio::net::TcpListener::bind("127.0.0.1:0")
        .await
        .map_err(io(loopback))?;
    let replay_url = format!("http://{}", replay_l.local_addr().map_err(io(loopback))?);
    let learner_url = format!("http://{}", learner_l.local_addr().map_err(io(loopback))?);

    let mut replay_cfg = cfg.replay.clone();
    replay_cfg.rate_limiter = train_rate_limiter(&cfg);
    replay_cfg.capacity = replay_cfg.capacity.max(cfg.sac.batch_size);
    let table = ReplayTable::new(
        replay_cfg.table_config(env.policy_obs_dim(), buoy_sim::NUM_ACTIONS as u32),
    )?;
    let svc = ReplayService::new(table, ServiceConfig::default());
    let replay_stop = Stop::new();
    let replay = tokio::spawn(serve(
        svc,
        replay_l,
        ServerOptions::default(),
        replay_stop.waiter(),
    ));

    let learner_stop = Stop::new();
    let mut learner_cfg = cfg.learner.clone();
    learner_cfg.replay = vec![replay_url.clone()];
    let learner = tokio::spawn(buoy_learner::run(
        LearnerRun {
            learner: learner_cfg,
            sac: cfg.sac.clone(),
            env: env.clone(),
            run_dir: run_dir.clone(),
            resume: resume.clone(),
            config_toml,
            net: ChannelOptions::default(),
            tls: None,
        },
        learner_l,
        None,
        learner_stop.waiter(),
    ));

    let actor_stop = Stop::new();
    let mut actors = Vec::new();
    for k in 0..cfg.train.actors {
        let mut a = cfg.actor_settings();
        a.actor_id = k as u64;
        a.envs = cfg.train.envs_per_actor;
        a.seed = cfg.train.seed;
        a.replay = vec![replay_url.clone()];
        a.learner = learner_url.clone();
        a.max_env_steps = Some(per_actor);
        actors.push(tokio::spawn(buoy_actor::run(
            a,
            env.clone(),
            ChannelOptions::default(),
            actor_stop.waiter(),
        )));
    }
    let progress_stop = Stop::new();
    let bar = tokio::spawn(progress(learner_url, progress_stop.clone(), started));

    let mut learner = learner;
    let summary = tokio::select! {
        r = &mut learner => r,
        _ = signal => {
            eprintln!();
            tracing::info!("stopping: checkpointing the learner");
            learner_stop.trigger();
            learner.await
        }
    };
    progress_stop.trigger();
    actor_stop.trigger();
    let mut actor_json = Vec::new();
    for a in actors {
        match tokio::time::timeout(Duration::from_secs(15), a).await {
            Ok(Ok(Ok(s))) => actor_json.push(serde_json::to_value(&s).unwrap_or_default()),
            Ok(Ok(Err(e))) => {
                tracing::warn!(error = %e, "actor failed");
                actor_json.push(json!({ "error": e.to_string() }));
            }
            Ok(Err(e)) => actor_json.push(json!({ "error": e.to_string() })),
            Err(_) => actor_json.push(json!({ "error": "did not stop within 15 s" })),
        }
    }
    replay_stop.trigger();
    let _ = bar.await;
    match replay.await {
        Ok(Err(e)) => tracing::warn!(error = %e, "replay server failed"),
        Err(e) => tracing::warn!(error = %e, "replay task failed"),
        Ok(Ok(())) => {}
    }
    let summary = summary.map_err(|e| ClusterError::Task {
        what: "learner task",
        reason: e.to_string(),
    })??;
    Ok(summary_json(&cfg, &run_dir, &summary, &actor_json))
}

/// Runs the job on a runtime of its own: the run folder with its `config.toml`, the training
/// ([`train`]), then `summary.json`, which it returns.
pub fn run(
    cfg: &Config,
    run_dir: &Path,
    resume: Option<PathBuf>,
) -> Result<serde_json::Value, ClusterError> {
    std::fs::create_dir_all(run_dir).map_err(io(run_dir))?;
    let config_toml = cfg.to_toml();
    let write = |name: &str, bytes: &[u8]| {
        let path = run_dir.join(name);
        buoy_base::durable::write_file(&path, bytes).map_err(|e| io(&path)(e.source))
    };
    write("config.toml", config_toml.as_bytes())?;
    tracing::info!(run_dir = %run_dir.display(), env = %cfg.actor.env, actors = cfg.train.actors, env_steps = cfg.train.env_steps, "training");
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .max_blocking_threads(cfg.train.actors + 8)
        .thread_name("buoy-train")
        .enable_all()
        .build()
        .map_err(io(run_dir))?;
    let started = Instant::now();
    let summary = rt.block_on(train(
        cfg.clone(),
        run_dir.to_path_buf(),
        config_toml,
        resume,
        started,
    ))?;
    let text = serde_json::to_vec_pretty(&summary).unwrap_or_default();
    write("summary.json", &text)?;
    Ok(summary)
}

/// `summary.json` as `buoy train` prints it.
pub fn summary_text(s: &serde_json::Value) -> String {
    let f = |k: &str| {
        s.get(k)
            .and_then(|v| v.as_f64())
            .map_or("-".into(), |v| format!("{v:.4}"))
    };
    let n = |k: &str| {
        s.get(k)
            .and_then(|v| v.as_u64())
            .map_or("-".into(), |v| v.to_string())
    };
    let text = |k: &str| s[k].as_str().unwrap_or("").to_string();
    format!(
        "run folder        {}\nstopped because   {}\n\
         best policy       path1 {}  path2 {}  env1 settled {}  env2 settled {}  env2 hit rate {}\n\
         time to target    {} s ({} env steps, {} updates) for both path errors <= {}\n\
         totals            {} env steps, {} updates, {} s, policy version {}\n\
         sampler           {} ({} priorities set from TD errors, {} skipped, {} dropped)",
        text("run_dir"),
        text("stop_reason"),
        f("path1_error"),
        f("path2_error"),
        f("env1_settled_error"),
        f("env2_settled_error"),
        f("env2_hit_rate"),
        f("time_to_target_s"),
        n("steps_to_target"),
        n("updates_to_target"),
        f("target_error"),
        n("env_steps"),
        n("updates"),
        f("wall_s"),
        n("policy_version"),
        text("sampler"),
        n("priority_updates"),
        n("priority_missing"),
        n("priority_dropped"),
    )
}
