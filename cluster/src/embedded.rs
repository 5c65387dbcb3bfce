//! `buoy train`'s topology: a replay server, a learner and N actors inside one process, on
//! ephemeral loopback ports, talking real gRPC exactly as separate processes would; its
//! progress from the learner's `Status`; the run's summary.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use buoy_config::{ActorLine, Config, TrainSummary};
use buoy_learner::LearnerRun;
use buoy_net::channel::ChannelOptions;
use buoy_net::stop::Stop;
use buoy_proto::wire;
use buoy_replay::ReplayTable;
use buoy_replay::server::{ServerOptions, serve};
use buoy_replay::service::{ReplayService, ServiceConfig};

use crate::{ClusterError, io};

/// Shows progress from the learner's `Status` until `stop` (`crate::progress`), then the
/// last reading.
async fn progress(addr: String, stop: Stop, pace: crate::progress::Pace) {
    let Ok(ch) = tonic::transport::Endpoint::from_shared(addr) else {
        return;
    };
    let mut client = wire::policy_client::PolicyClient::new(ch.connect_lazy());
    let tty = std::io::stderr().is_terminal();
    let mut display = crate::progress::Display::new(pace, tty, Duration::from_secs(10));
    let mut last = None;
    let mut stopped = Box::pin(stop.waiter());
    loop {
        tokio::select! {
            _ = tokio::time::sleep(Duration::from_millis(500)) => {},
            _ = &mut stopped => break,
        }
        if let Ok(s) = client.status(wire::LearnerStatusRequest {}).await {
            let r = crate::progress::Reading::from(&s.into_inner());
            display.show(r);
            last = Some(r);
        }
    }
    if let Some(r) = last {
        display.finish(r);
    }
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
) -> Result<TrainSummary, ClusterError> {
    // The handlers are installed now: a signal during start-up stops the run cleanly too.
    let signal = buoy_net::stop::os_signal();
    // The budget is split between the actors, so the run takes the steps it was given (the
    // replay's rate limiter lets actors run ahead of the learner by `ratio_slack` transitions).
    let done = match &resume {
        Some(dir) => {
            buoy_learner::checkpoint::load_resumable(dir).map(|r| r.checkpoint.state.env_steps)?
        }
        None => 0,
    };
    let per_actor = (cfg.learner.max_env_steps).map(|budget| {
        budget
            .saturating_sub(done)
            .div_ceil(cfg.train.actors as u64)
    });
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
    replay_cfg.rate_limiter = cfg.train_rate_limiter();
    replay_cfg.capacity = replay_cfg.capacity.max(cfg.sac.batch_size);
    let table = ReplayTable::new(replay_cfg.table_config(
        env.policy_obs_dim(),
        buoy_proto::ActionSpec::from(env.action_space),
    ))?;
    let svc = ReplayService::new(table, ServiceConfig::default());
    let replay_stop = Stop::new();
    let replay = tokio::spawn(serve(
        svc,
        replay_l,
        ServerOptions::default(),
        replay_stop.waiter(),
    ));

    let learner_stop = Stop::new();
    let mut learner_cfg = cfg.learner_settings();
    learner_cfg.replay = vec![replay_url.clone()];
    let lockstep = cfg.train.deterministic.then(|| cfg.train.schedule());
    if let (Some(schedule), Some(per_actor)) = (lockstep, per_actor) {
        // The actor's last step ends on a multiple of its environments; the learner does
        // exactly the updates due then, however late the last report arrives.
        let envs = cfg.train.envs_per_actor as u64;
        let last = (done + per_actor).div_ceil(envs) * envs;
        learner_cfg.max_updates = Some(schedule.updates_due(last));
        learner_cfg.max_env_steps = Some(last);
    }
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
            lockstep,
        },
        learner_l,
        None,
        learner_stop.waiter(),
    ));

    let actor_stop = Stop::new();
    let actors = spawn_actors(
        &cfg,
        &env,
        per_actor,
        (&replay_url, &learner_url),
        &actor_stop,
    );
    let progress_stop = Stop::new();
    let pace = crate::progress::Pace::new(started, cfg.learner.max_env_steps, done);
    let bar = tokio::spawn(progress(learner_url, progress_stop.clone(), pace));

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
    let actor_lines = actor_lines(actors).await;
    replay_stop.trigger();
    let _ = bar.await;
    match replay.await {
        Ok(Err(e)) => tracing::warn!(error = %buoy_base::Chain(&e), "replay server failed"),
        Err(e) => tracing::warn!(error = %buoy_base::Chain(&e), "replay task failed"),
        Ok(Ok(())) => {}
    }
    let summary = summary.map_err(|e| ClusterError::Task {
        what: "learner task",
        reason: e.to_string(),
    })??;
    Ok(TrainSummary::of(&cfg, &run_dir, &summary, actor_lines))
}

type ActorTask = tokio::task::JoinHandle<Result<buoy_actor::ActorSummary, buoy_actor::ActorError>>;

/// `cfg.train.actors` actors, each with its share of the steps, on the replay and learner at
/// `urls`, stopping when `stop` fires.
fn spawn_actors(
    cfg: &Config,
    env: &Arc<buoy_sim::EnvConfig>,
    per_actor: Option<u64>,
    (replay_url, learner_url): (&str, &str),
    stop: &Stop,
) -> Vec<ActorTask> {
    (0..cfg.train.actors)
        .map(|k| {
            let mut a = cfg.actor_settings();
            a.actor_id = k as u64;
            a.envs = cfg.train.envs_per_actor;
            a.seed = cfg.train.seed;
            a.replay = vec![replay_url.to_string()];
            a.learner = learner_url.to_string();
            a.max_env_steps = per_actor;
            a.lockstep = cfg.train.deterministic.then(|| cfg.train.schedule());
            tokio::spawn(buoy_actor::run(
                a,
                env.clone(),
                ChannelOptions::default(),
                stop.waiter(),
            ))
        })
        .collect()
}

/// Each stopped actor's line for the summary: its totals, or why it has none.
async fn actor_lines(actors: Vec<ActorTask>) -> Vec<ActorLine> {
    let mut lines = Vec::new();
    for a in actors {
        let failed = |error: String| ActorLine::Failed { error };
        lines.push(
            match tokio::time::timeout(Duration::from_secs(15), a).await {
                Ok(Ok(Ok(s))) => ActorLine::Done(s),
                Ok(Ok(Err(e))) => {
                    tracing::warn!(error = %buoy_base::Chain(&e), "actor failed");
                    failed(buoy_base::Chain(&e).to_string())
                }
                Ok(Err(e)) => failed(e.to_string()),
                Err(_) => failed("did not stop within 15 s".into()),
            },
        );
    }
    lines
}

/// Runs the job on a runtime of its own: the run folder with its `config.toml`, the training
/// ([`train`]), then `summary.json`, which it returns.
pub fn run(
    cfg: &Config,
    run_dir: &Path,
    resume: Option<PathBuf>,
) -> Result<TrainSummary, ClusterError> {
    std::fs::create_dir_all(run_dir).map_err(io(run_dir))?;
    let config_toml = cfg.to_toml();
    let write = |name: &str, bytes: &[u8]| {
        let path = run_dir.join(name);
        buoy_base::durable::write_file(&path, bytes).map_err(|e| io(&path)(e.source))
    };
    write("config.toml", config_toml.as_bytes())?;
    tracing::info!(run_dir = %run_dir.display(), env = %cfg.actor.env, actors = cfg.train.actors, budget = cfg.learner.max_env_steps, "training");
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
    let mut summary = summary;
    summary.plots = draw_figures(run_dir);
    let text = serde_json::to_vec_pretty(&summary).unwrap_or_default();
    write("summary.json", &text)?;
    Ok(summary)
}

/// The selected policy's figures in `run_dir/plots/` ([`crate::figures`]); a figure that
/// cannot be drawn is a warning, never a lost run.
fn draw_figures(run_dir: &Path) -> Vec<PathBuf> {
    let drawn = buoy_learner::saved::SavedPolicy::load(run_dir)
        .map_err(ClusterError::from)
        .and_then(|p| {
            crate::figures::draw(
                &p.env,
                &p.runner,
                Some(&run_dir.join("metrics.csv")),
                &run_dir.join("plots"),
            )
        });
    drawn.unwrap_or_else(|e| {
        tracing::warn!(error = %buoy_base::Chain(&e), "no figures drawn");
        Vec::new()
    })
}
