//! `buoy-actor`: an actor steps Env1 or Env2 copies with the learner's newest policy and
//! streams the transitions to a replay shard ([`run`]): the stepping agent on the simulator's
//! episode runner, the weight follower, the adder and the reporter.
//!
//! ```text
//! learner ──Watch──► weights task ──watch channel──┐
//!                                                  ▼
//!                       stepping thread: one batched forward, one VecEnv step, per step
//!                                                  │ batches (bounded channel)
//! replay ◄──Insert stream (acked, resent)── insert task
//! learner ◄──ReportEpisodes── reporter task ◄── finished-episode statistics
//! ```
//!
//! Until the learner has made an update the actor acts uniformly at random (the replay's
//! `min_size` is the "learning starts" threshold); then it samples from the policy, or picks
//! the most likely action in evaluation mode. Weights are swapped between steps. When the
//! replay or learner is away the actor keeps its unacknowledged batches and retries with
//! backoff; the bounded channel then stops the stepping thread instead of dropping data.

mod adder;
mod config;
mod follower;
mod reporter;
mod stepping;

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use buoy_net::backoff::Backoff;
use buoy_net::channel::{ChannelOptions, Channels};
use buoy_net::stop::Stop;
use buoy_proto::wire;
use buoy_replay_client::{ClientOptions, ReplayClient};
use buoy_sim::EnvConfig;
use tokio::sync::{mpsc, watch};

pub use adder::{NStepAdder, Returns};
pub use config::{ActorConfig, ActorError, ActorSummary, Teacher};

/// Shared between the actor's thread and tasks.
#[derive(Debug, Default)]
pub(crate) struct Shared {
    /// The actor's stop: its shutdown, its budget, or the learner saying training is over.
    stop: Stop,
    env_steps: AtomicU64,
    episodes: AtomicU64,
    policy_updates: AtomicU64,
    policy_version: AtomicU64,
    inserted: AtomicU64,
    unreported_steps: AtomicU64,
    finished: Mutex<Vec<wire::EpisodeStats>>,
    /// Publish-to-adoption latencies not yet reported, µs.
    latencies: Mutex<Vec<u64>>,
    rpc_errors: AtomicU64,
    learner_done: AtomicBool,
    /// Since when episode reports have failed in a row (none: the last one was delivered).
    reports_failing: Mutex<Option<std::time::Instant>>,
}

/// Episode statistics buffered for the learner at most; older ones are dropped first.
pub(crate) const MAX_UNREPORTED_EPISODES: usize = 10_000;

/// Runs an actor until `shutdown`, its step budget, or the learner saying training is over.
/// It inserts into the replay shard `cfg.replay[actor_id mod shards]` and follows the learner
/// at `cfg.learner`, both reached with `net` (token, TLS CA).
pub async fn run(
    cfg: ActorConfig,
    env_cfg: Arc<EnvConfig>,
    net: ChannelOptions,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<ActorSummary, ActorError> {
    cfg.validate()?;
    env_cfg.validate()?;
    let replay_opts = ClientOptions {
        endpoints: cfg.replay.clone(),
        auth_token: net.auth_token.clone(),
        tls_ca: net.tls_ca.clone(),
        tls_identity: net.tls_identity.clone(),
        tls_domain: net.tls_domain.clone(),
        backoff: Backoff::default(),
        client_id: cfg.actor_id,
    };
    let replay = ReplayClient::new(&replay_opts)?;
    // The learner is verified with the same CA as the replay shards.
    let policy = follower::policy_client(&Channels::new(&net)?, &cfg.learner)?;
    let shared = Arc::new(Shared::default());
    let (wtx, wrx) = watch::channel(None);
    let (btx, brx) = mpsc::channel(cfg.buffer_batches);
    let follow = tokio::spawn(follower::follow_weights(
        policy.clone(),
        wtx,
        shared.clone(),
        replay_opts.backoff,
        cfg.actor_id,
    ));
    // In lockstep the stepping thread reports after every step itself; a timed report in
    // between would tell the learner of steps whose transitions are not yet in the replay.
    let lockstep = cfg.lockstep.map(|schedule| stepping::Lockstep {
        schedule,
        client: policy.clone(),
        runtime: tokio::runtime::Handle::current(),
    });
    let reporter = tokio::spawn({
        let (shared, every, id) = (
            shared.clone(),
            Duration::from_millis(cfg.report_every_ms),
            cfg.actor_id,
        );
        let periodic = lockstep.is_none();
        async move {
            if periodic {
                reporter::report_episodes(policy, id, shared, every).await;
            }
        }
    });
    let inserter = tokio::spawn(adder::insert_loop(
        replay,
        (cfg.actor_id, cfg.max_in_flight, cfg.lockstep.is_some()),
        brx,
        shared.clone(),
    ));
    let stopper = tokio::spawn({
        let shared = shared.clone();
        async move {
            shutdown.await;
            shared.stop.trigger();
        }
    });
    let stepping = {
        let (cfg, env_cfg, shared) = (cfg.clone(), env_cfg.clone(), shared.clone());
        tokio::task::spawn_blocking(move || {
            stepping::step_loop(cfg, env_cfg, wrx, btx, shared, lockstep)
        })
    };
    let reason = stepping.await.map_err(ActorError::SteppingThread)?;
    shared.stop.trigger();
    // The insert task drains for a moment; a replay that holds inserts back (its rate limiter
    // waits for a learner that has stopped) does not keep the actor alive.
    let mut inserter = inserter;
    let inserted = match tokio::time::timeout(Duration::from_secs(2), &mut inserter).await {
        Ok(r) => r.map_err(|e| ActorError::Replay(format!("insert task: {e}")))?,
        Err(_) => {
            inserter.abort();
            tracing::info!(
                actor = cfg.actor_id,
                "stopped with batches the replay had not admitted"
            );
            Ok(())
        }
    };
    let _ = reporter.await;
    let _ = follow.await;
    stopper.abort();
    let reason = reason?;
    inserted?;
    Ok(ActorSummary {
        env_steps: shared.env_steps.load(Ordering::Relaxed),
        inserted: shared.inserted.load(Ordering::Relaxed),
        episodes: shared.episodes.load(Ordering::Relaxed),
        policy_updates: shared.policy_updates.load(Ordering::Relaxed),
        policy_version: shared.policy_version.load(Ordering::Relaxed),
        rpc_errors: shared.rpc_errors.load(Ordering::Relaxed),
        stop_reason: reason,
    })
}
