//! The distributed roles as processes (`buoy replay`, `buoy learner`, `buoy actor`): each
//! builds its runtime, binds its listeners, announces its ready line (one JSON object with
//! its addresses, which the local launcher and the compose tests read), serves until
//! SIGINT/SIGTERM or the end of its work, and stops cleanly (the replay and the learner write
//! a checkpoint first). The caller resolves the config; the role does the rest.

use buoy_base::InvalidSetting;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use buoy_actor::ActorSummary;
use buoy_config::Config;
use buoy_learner::{LearnerRun, LearnerSummary};
use buoy_net::channel::ChannelOptions;
use buoy_net::stop::os_signal;
use buoy_replay::ReplayTable;
use buoy_replay::server::{ServerOptions, serve};
use buoy_replay::service::{ReplayService, ServiceConfig};
use buoy_server::{TlsFiles, server_tls};
use tokio::net::TcpListener;

use crate::ready::ReadyLine;
use crate::{ClusterError, io};

/// Reads a token file: its first line, trimmed; an empty one is refused.
pub fn read_token(path: &Path) -> Result<String, ClusterError> {
    let bad = |reason: String| {
        ClusterError::Net(buoy_net::NetError::Settings {
            what: format!("auth token file {}", path.display()),
            reason,
        })
    };
    let text = std::fs::read_to_string(path).map_err(|e| bad(e.to_string()))?;
    let token = text.lines().next().unwrap_or("").trim().to_string();
    if token.is_empty() {
        return Err(bad("is empty".into()));
    }
    Ok(token)
}

fn runtime(name: &str, workers: usize) -> Result<tokio::runtime::Runtime, ClusterError> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(workers.max(1))
        .thread_name(name)
        .enable_all()
        .build()
        .map_err(io(Path::new(name)))
}

async fn bind(addr: SocketAddr) -> Result<TcpListener, ClusterError> {
    TcpListener::bind(addr)
        .await
        .map_err(io(Path::new(&addr.to_string())))
}

async fn bind_both(
    listen: SocketAddr,
    metrics: Option<SocketAddr>,
) -> Result<(TcpListener, Option<TcpListener>), ClusterError> {
    let listener = bind(listen).await?;
    let metrics = match metrics {
        Some(a) => Some(bind(a).await?),
        None => None,
    };
    Ok((listener, metrics))
}

/// What a replay server starts from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Restore {
    /// An empty table.
    No,
    /// The checkpoint, which must exist.
    Required,
    /// The checkpoint when there is one, else empty (supervised restarts).
    IfPresent,
}

/// Runs a replay server with `cfg.replay` until SIGINT/SIGTERM.
pub fn replay(
    cfg: &Config,
    restore: Restore,
    ready: &mut dyn FnMut(ReadyLine),
) -> Result<(), ClusterError> {
    let r = cfg.replay.clone();
    let table_cfg = r.table_config(
        cfg.env.policy_obs_dim(),
        buoy_proto::ActionSpec::from(cfg.env.action_space),
    );
    let auth_token = r.auth_token_file.as_deref().map(read_token).transpose()?;
    let tls = match (&r.tls_cert, &r.tls_key) {
        (Some(cert), Some(key)) => {
            let files = TlsFiles {
                cert: cert.clone(),
                key: key.clone(),
                client_ca: r.tls_client_ca.clone(),
            };
            // Read the PEM files now: a bad path is the user's mistake, reported before binding.
            server_tls(&files)?;
            Some(files)
        }
        _ => None,
    };
    let ckpt = r.checkpoint_path();
    let restoring = match restore {
        Restore::No => false,
        Restore::Required => true,
        Restore::IfPresent => ckpt.as_ref().is_some_and(|p| p.exists()),
    };
    if restore != Restore::No && ckpt.is_none() {
        return Err(ClusterError::Replay(
            InvalidSetting::new("restore", "needs a checkpoint folder (--checkpoint-dir)").into(),
        ));
    }
    let table = match (&ckpt, restoring) {
        (Some(path), true) => {
            let t = ReplayTable::restore(table_cfg, path)?;
            tracing::info!(items = t.size(), path = %path.display(), "restored");
            t
        }
        _ => ReplayTable::new(table_cfg)?,
    };
    // What the previous process accepted after the checkpoint restored (or after its start,
    // when there was none) and lost with it. A start without --restore discards the folder's
    // past on purpose: nothing of it counts as lost.
    let lost_at_restore = ckpt
        .as_deref()
        .filter(|_| restore != Restore::No)
        .and_then(|p| buoy_replay::accepted::lost_since(p, table.info().next_key))
        .unwrap_or(0);
    if lost_at_restore > 0 {
        tracing::warn!(
            lost = lost_at_restore,
            "the previous server accepted {lost_at_restore} items after its last checkpoint and lost them when its process died"
        );
    }
    if let Some(dir) = &r.checkpoint_dir {
        std::fs::create_dir_all(dir).map_err(io(dir))?;
    }
    let svc = ReplayService::new(
        table,
        ServiceConfig {
            default_timeout: std::time::Duration::from_millis(r.timeout_ms),
            checkpoint_path: ckpt,
            lost_at_restore,
            ..ServiceConfig::default()
        },
    );
    runtime("buoy-replay", r.worker_threads)?.block_on(async move {
        let stop = os_signal();
        let (listener, metrics) = bind_both(r.listen, r.metrics_listen).await?;
        ready(ReadyLine::server(&listener, metrics.as_ref()));
        let opts = ServerOptions {
            auth_token,
            tls,
            checkpoint_every: r.checkpoint_every(),
            metrics,
        };
        Ok(serve(svc, listener, opts, stop).await?)
    })
}

/// How a learner process runs beyond its config.
#[derive(Clone, Debug)]
pub struct LearnerProcess {
    /// The run folder.
    pub run_dir: PathBuf,
    /// Continue from this checkpoint or run folder.
    pub resume: Option<PathBuf>,
    /// Continue from `run_dir` when it holds a checkpoint (supervised restarts).
    pub auto_resume: bool,
    /// Serve the policy service over TLS: certificate and key.
    pub tls: Option<(PathBuf, PathBuf)>,
    /// CA that signed the replay shards' certificates.
    pub tls_ca: Option<PathBuf>,
}

/// Runs a learner with `cfg` until its budget, its stop error or SIGINT/SIGTERM (which
/// checkpoints); `config.toml` is written into the run folder first.
pub fn learner(
    cfg: &Config,
    p: &LearnerProcess,
    ready: &mut dyn FnMut(ReadyLine),
) -> Result<LearnerSummary, ClusterError> {
    let token = cfg
        .learner
        .auth_token_file
        .as_deref()
        .map(read_token)
        .transpose()?;
    let has_checkpoint = p.run_dir.join("checkpoints").join("latest").is_file();
    let resume = match (&p.resume, p.auto_resume && has_checkpoint) {
        // Named: refused before anything starts when no checkpoint there loads.
        (Some(r), _) => {
            buoy_learner::checkpoint::load_resumable(r)?;
            Some(r.clone())
        }
        // Supervised: a restart whose every checkpoint is unreadable starts from nothing,
        // saying so, rather than failing at every restart. The version lease keeps its
        // versions above every earlier one, and the updates mark counts what it does again.
        (None, true) => match buoy_learner::checkpoint::load_resumable(&p.run_dir) {
            Ok(_) => Some(p.run_dir.clone()),
            Err(e) => {
                tracing::warn!(
                    "no checkpoint in {} loads ({}); starting from nothing",
                    p.run_dir.join("checkpoints").display(),
                    buoy_base::Chain(&e)
                );
                None
            }
        },
        (None, false) => {
            if p.auto_resume {
                tracing::info!(
                    "no checkpoint in {} yet; starting from nothing",
                    p.run_dir.join("checkpoints").display()
                );
            }
            None
        }
    };
    std::fs::create_dir_all(&p.run_dir).map_err(io(&p.run_dir))?;
    let config_toml = cfg.to_toml();
    let cfg_file = p.run_dir.join("config.toml");
    buoy_base::durable::write_file(&cfg_file, config_toml.as_bytes())
        .map_err(|e| io(&cfg_file)(e.source))?;
    let tls = match &p.tls {
        Some((cert, key)) => Some(server_tls(&TlsFiles {
            cert: cert.clone(),
            key: key.clone(),
            client_ca: None,
        })?),
        None => None,
    };
    let run = LearnerRun {
        learner: cfg.learner_settings(),
        sac: cfg.sac.clone(),
        env: Arc::new(cfg.env.clone()),
        run_dir: p.run_dir.clone(),
        resume,
        config_toml,
        net: ChannelOptions {
            auth_token: token,
            tls_ca: p.tls_ca.clone(),
            ..ChannelOptions::default()
        },
        tls,
        lockstep: None,
    };
    let l = &cfg.learner;
    runtime("buoy-learner", 2)?.block_on(async move {
        let stop = os_signal();
        let (listener, metrics) = bind_both(l.listen, l.metrics_listen).await?;
        ready(ReadyLine::server(&listener, metrics.as_ref()));
        Ok(buoy_learner::run(run, listener, metrics, stop).await?)
    })
}

/// Runs an actor with `cfg.actor` until SIGINT/SIGTERM, its step budget or the learner
/// saying training is over; `tls_ca` verifies both servers.
pub fn actor(
    cfg: &Config,
    tls_ca: Option<PathBuf>,
    ready: &mut dyn FnMut(ReadyLine),
) -> Result<ActorSummary, ClusterError> {
    let token = cfg
        .actor
        .auth_token_file
        .as_deref()
        .map(read_token)
        .transpose()?;
    let net = ChannelOptions {
        auth_token: token,
        tls_ca,
        ..ChannelOptions::default()
    };
    let (a, env) = (cfg.actor_settings(), Arc::new(cfg.env.clone()));
    runtime("buoy-actor", 2)?.block_on(async move {
        let stop = os_signal();
        ready(ReadyLine::actor(a.actor_id, &a.replay, &a.learner));
        Ok(buoy_actor::run(a, env, net, stop).await?)
    })
}
