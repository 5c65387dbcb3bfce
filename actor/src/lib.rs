//! `buoy-actor`: an actor steps a [`VecEnv`] of Env1 or Env2 copies with the learner's newest
//! policy and streams the transitions to a replay shard.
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

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use buoy_base::clock::unix_us;
use buoy_model::PolicyRunner;
use buoy_model::runner::sample_categorical;
use buoy_net::backoff::{Backoff, Jitter};
use buoy_net::channel::{AuthChannel, ChannelOptions, Channels};
use buoy_proto::{MAX_MESSAGE_BYTES, Transitions, wire};
use buoy_replay_client::{ClientOptions, ReplayClient};
use buoy_sim::{EnvConfig, EpisodeMetrics, Mode, NUM_ACTIONS, VecEnv};
use rand_core::SeedableRng;
use serde::{Deserialize, Serialize};
use tokio::sync::{mpsc, watch};

/// `[actor]`: one actor's settings. Every field has a default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ActorConfig {
    /// This actor's id (replay shard choice, seeds, logs).
    pub actor_id: u64,
    /// Environment copies stepped together.
    pub envs: usize,
    /// Threads stepping them (1 = the stepping thread alone).
    pub env_threads: usize,
    /// Training environment: `env1` or `env2`.
    pub env: String,
    /// Base seed; environment i of actor k uses `VecEnv::env_seed(seed + k, i)`.
    pub seed: u64,
    /// Replay shards.
    pub replay: Vec<String>,
    /// The learner's policy service.
    pub learner: String,
    /// File holding the shared auth token (first line).
    pub auth_token_file: Option<PathBuf>,
    /// Transitions per inserted batch.
    pub insert_rows: usize,
    /// Inserted batches awaiting acknowledgement at most.
    pub max_in_flight: usize,
    /// Batches buffered between the stepping thread and the network at most.
    pub buffer_batches: usize,
    /// Milliseconds between episode reports to the learner.
    pub report_every_ms: u64,
    /// Greedy actions instead of sampled ones (evaluation mode; still streams transitions).
    pub greedy: bool,
    /// Stop after this many environment steps (all copies together).
    pub max_env_steps: Option<u64>,
}

impl Default for ActorConfig {
    fn default() -> Self {
        Self {
            actor_id: 0,
            envs: 16,
            env_threads: 1,
            env: "env2".into(),
            seed: 1,
            replay: vec!["http://127.0.0.1:50051".into()],
            learner: "http://127.0.0.1:50061".into(),
            auth_token_file: None,
            insert_rows: 64,
            max_in_flight: 2,
            buffer_batches: 2,
            report_every_ms: 1000,
            greedy: false,
            max_env_steps: None,
        }
    }
}

/// Errors that end an actor.
#[derive(Debug, thiserror::Error)]
pub enum ActorError {
    /// Bad settings.
    #[error("{0}")]
    Config(String),
    /// Unusable network settings (token, TLS files, URLs).
    #[error(transparent)]
    Net(#[from] buoy_net::NetError),
    /// The replay client could not be set up.
    #[error(transparent)]
    ReplayClient(#[from] buoy_replay_client::ReplayClientError),
    /// The environment refused something.
    #[error("environment: {0}")]
    Sim(#[from] buoy_sim::SimError),
    /// The replay refused our data for good.
    #[error("replay: {0}")]
    Replay(String),
    /// Inference failed.
    #[error("policy: {0}")]
    Policy(String),
}

impl ActorError {
    /// Whether the user's settings caused it.
    pub fn is_usage(&self) -> bool {
        match self {
            Self::Config(_) => true,
            Self::Net(n) => n.is_settings(),
            Self::ReplayClient(e) => matches!(
                e,
                buoy_replay_client::ReplayClientError::Settings(_)
                    | buoy_replay_client::ReplayClientError::NoEndpoints
            ),
            _ => false,
        }
    }
}

impl ActorConfig {
    /// The training mode named by `env`.
    pub fn mode(&self) -> Result<Mode, ActorError> {
        match self.env.as_str() {
            "env1" => Ok(Mode::Env1),
            "env2" => Ok(Mode::Env2),
            other => Err(ActorError::Config(format!(
                "actor.env must be env1 or env2, got {other:?}"
            ))),
        }
    }

    /// Checks the values.
    pub fn validate(&self) -> Result<(), ActorError> {
        self.mode()?;
        let bad = |m: &str| Err(ActorError::Config(m.into()));
        if self.envs == 0 || self.env_threads == 0 {
            return bad("actor.envs and actor.env_threads must be at least 1");
        }
        if self.insert_rows == 0 || self.max_in_flight == 0 || self.buffer_batches == 0 {
            return bad("actor.insert_rows, max_in_flight and buffer_batches must be at least 1");
        }
        if self.report_every_ms == 0 {
            return bad("actor.report_every_ms must be at least 1");
        }
        if self.replay.is_empty() {
            return bad("actor.replay needs at least one endpoint");
        }
        Ok(())
    }
}

/// What an actor did.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ActorSummary {
    /// Environment steps taken (all copies).
    pub env_steps: u64,
    /// Transitions acknowledged by the replay.
    pub inserted: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// Policy versions adopted.
    pub policy_updates: u64,
    /// Newest policy version used.
    pub policy_version: u64,
    /// Failed RPCs (inserts, policy watches, episode reports), each retried.
    pub rpc_errors: u64,
    /// Why it stopped.
    pub stop_reason: String,
}

/// Shared between the actor's thread and tasks.
#[derive(Debug, Default)]
struct Shared {
    stop: AtomicBool,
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
}

/// Episode statistics buffered for the learner at most; older ones are dropped first.
const MAX_UNREPORTED_EPISODES: usize = 10_000;

/// The policy client: a channel to the learner, with auth.
type PolicyGrpc = wire::policy_client::PolicyClient<AuthChannel>;

fn policy_client(channels: &Channels, endpoint: &str) -> Result<PolicyGrpc, ActorError> {
    Ok(
        wire::policy_client::PolicyClient::new(channels.lazy(endpoint)?)
            .max_decoding_message_size(MAX_MESSAGE_BYTES)
            .max_encoding_message_size(MAX_MESSAGE_BYTES),
    )
}

/// Jitter purpose of the weight follower's reconnects.
const FOLLOW: u64 = 0x9E37_79B9_7F4A_7C15;

/// Follows the learner's `Watch` stream, reconnecting with backoff, until `stop`.
async fn follow_weights(
    mut client: PolicyGrpc,
    tx: watch::Sender<Option<Arc<wire::PolicyWeights>>>,
    shared: Arc<Shared>,
    backoff: Backoff,
    actor_id: u64,
) {
    let mut attempt = 0;
    let mut jitter = Jitter::new(FOLLOW, actor_id);
    while !shared.stop.load(Ordering::Relaxed) {
        let after = tx.borrow().as_ref().map_or(0, |w| w.version);
        match client
            .watch(wire::WatchPolicyRequest {
                after_version: after,
            })
            .await
        {
            Ok(resp) => {
                let mut stream = resp.into_inner();
                loop {
                    match tokio::time::timeout(Duration::from_millis(500), stream.message()).await {
                        Ok(Ok(Some(w))) => {
                            attempt = 0;
                            let _ = tx.send(Some(Arc::new(w)));
                            // A learner publishing faster than every 500 ms never lets the
                            // timeout below fire: check for a stop here too.
                            if shared.stop.load(Ordering::Relaxed) {
                                return;
                            }
                        }
                        Ok(Ok(None)) => break,
                        Ok(Err(s)) => {
                            tracing::debug!(status = %s, "policy watch ended");
                            shared.rpc_errors.fetch_add(1, Ordering::Relaxed);
                            break;
                        }
                        Err(_) => {
                            if shared.stop.load(Ordering::Relaxed) {
                                return;
                            }
                        }
                    }
                }
            }
            Err(s) => {
                tracing::debug!(status = %s, "policy watch failed");
                shared.rpc_errors.fetch_add(1, Ordering::Relaxed);
            }
        }
        if shared.learner_done.load(Ordering::Relaxed) {
            return;
        }
        tokio::time::sleep(backoff.delay(attempt, &mut jitter)).await;
        attempt = (attempt + 1).min(20);
    }
}

/// Sends finished-episode statistics and step counts to the learner every `every`.
async fn report_episodes(
    mut client: PolicyGrpc,
    actor_id: u64,
    shared: Arc<Shared>,
    every: Duration,
) {
    let mut tick = tokio::time::interval(every);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tick.tick().await;
        let last = shared.stop.load(Ordering::Relaxed);
        let episodes = shared
            .finished
            .lock()
            .map(|mut f| std::mem::take(&mut *f))
            .unwrap_or_default();
        let steps = shared.unreported_steps.swap(0, Ordering::Relaxed);
        let latencies = shared
            .latencies
            .lock()
            .map(|mut l| std::mem::take(&mut *l))
            .unwrap_or_default();
        let report = wire::EpisodeReport {
            actor_id,
            episodes: episodes.clone(),
            env_steps: steps,
            policy_version: shared.policy_version.load(Ordering::Relaxed),
            adoption_latency_us: latencies.clone(),
        };
        match tokio::time::timeout(Duration::from_secs(5), client.report_episodes(report)).await {
            Ok(Ok(ack)) => {
                if ack.into_inner().stop {
                    shared.learner_done.store(true, Ordering::Relaxed);
                    shared.stop.store(true, Ordering::Relaxed);
                }
            }
            failed => {
                // Keep what was not delivered for the next report.
                if let Ok(Err(s)) = &failed {
                    tracing::debug!(status = %s, "episode report failed");
                }
                shared.rpc_errors.fetch_add(1, Ordering::Relaxed);
                shared.unreported_steps.fetch_add(steps, Ordering::Relaxed);
                if let Ok(mut l) = shared.latencies.lock() {
                    let mut back = latencies;
                    back.append(&mut l);
                    let over = back.len().saturating_sub(MAX_UNREPORTED_EPISODES);
                    back.drain(..over);
                    *l = back;
                }
                if let Ok(mut f) = shared.finished.lock() {
                    let mut back = episodes;
                    back.append(&mut f);
                    let over = back.len().saturating_sub(MAX_UNREPORTED_EPISODES);
                    back.drain(..over);
                    *f = back;
                }
            }
        }
        if last {
            return;
        }
    }
}

/// Per-environment episode bookkeeping.
#[derive(Clone, Debug, Default)]
struct Episode {
    ret: f64,
    /// Σ r_base, Σ r^B, Σ r_rope.
    parts: [f64; 3],
    errors: Vec<f64>,
}

/// Queues `batch` for the insert task, waiting while the queue is full (the replay's rate
/// limiter holding actors to the learner's pace) unless the actor is stopping. False when the
/// insert task is gone.
fn hand_over(out: &mpsc::Sender<Transitions>, mut batch: Transitions, shared: &Shared) -> bool {
    loop {
        match out.try_send(batch) {
            Ok(()) => return true,
            Err(mpsc::error::TrySendError::Closed(_)) => return false,
            Err(mpsc::error::TrySendError::Full(b)) => {
                if shared.stop.load(Ordering::Relaxed) {
                    return true;
                }
                batch = b;
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    }
}

/// The stepping loop (runs on its own thread).
fn step_loop(
    cfg: ActorConfig,
    env_cfg: Arc<EnvConfig>,
    mut weights: watch::Receiver<Option<Arc<wire::PolicyWeights>>>,
    out: mpsc::Sender<Transitions>,
    shared: Arc<Shared>,
) -> Result<String, ActorError> {
    buoy_model::flush_denormals_to_zero();
    let mode = cfg.mode()?;
    let mut envs = VecEnv::new(
        env_cfg.clone(),
        mode,
        cfg.envs,
        cfg.seed.wrapping_add(cfg.actor_id),
        cfg.env_threads,
    )?;
    let n = envs.len();
    let dim = env_cfg.policy_obs_dim();
    let mut rng = rand_pcg::Pcg64::seed_from_u64(
        cfg.seed ^ cfg.actor_id.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xAC70,
    );
    let mut uniform = move || buoy_base::draw::uniform(&mut rng);
    let mut policy: Option<PolicyRunner> = None;
    let mut learning = false;
    let mut obs = vec![0.0f32; n * dim];
    let mut next_row = vec![0.0f32; dim];
    let mut episodes = vec![Episode::default(); n];
    let mut batch = Transitions::with_obs_dim(dim);
    batch.actor_id = cfg.actor_id;
    loop {
        if shared.stop.load(Ordering::Relaxed) {
            break;
        }
        if let Some(m) = cfg.max_env_steps
            && shared.env_steps.load(Ordering::Relaxed) >= m
        {
            shared.stop.store(true, Ordering::Relaxed);
            break;
        }
        if weights.has_changed().unwrap_or(false) {
            let w = weights.borrow_and_update().clone();
            if let Some(w) = w {
                // The first weights a (re)started actor gets may be old: only updates count
                // towards the adoption latency.
                let update = policy.is_some();
                let loaded = match policy.as_mut() {
                    Some(p) => p.load(&w.safetensors).map(|_| ()),
                    None => PolicyRunner::from_bytes(&w.safetensors).map(|p| {
                        policy = Some(p);
                    }),
                };
                match loaded {
                    Ok(()) => {
                        if policy.as_ref().is_some_and(|p| p.config().input != dim) {
                            return Err(ActorError::Policy(format!(
                                "the learner's policy takes {} inputs, this environment gives {dim}",
                                policy.as_ref().map_or(0, |p| p.config().input)
                            )));
                        }
                        learning = w.updates > 0;
                        shared.policy_updates.fetch_add(1, Ordering::Relaxed);
                        shared.policy_version.store(w.version, Ordering::Relaxed);
                        if update
                            && w.published_unix_us > 0
                            && let Ok(mut l) = shared.latencies.lock()
                            && l.len() < MAX_UNREPORTED_EPISODES
                        {
                            l.push(unix_us().saturating_sub(w.published_unix_us));
                        }
                        tracing::debug!(
                            actor = cfg.actor_id,
                            version = w.version,
                            "adopted policy"
                        );
                    }
                    Err(e) => {
                        tracing::warn!(error = %e, version = w.version, "refused policy weights")
                    }
                }
            }
        }
        envs.write_policy_obs(&mut obs)?;
        let actions: Vec<u32> = match (&policy, learning) {
            (Some(p), true) => {
                let logits = p
                    .logits(&obs, n)
                    .map_err(|e| ActorError::Policy(e.to_string()))?;
                logits
                    .chunks_exact(NUM_ACTIONS)
                    .map(|row| {
                        if cfg.greedy {
                            buoy_model::runner::argmax(row)
                        } else {
                            sample_categorical(row, uniform())
                        }
                    })
                    .collect()
            }
            _ => (0..n)
                .map(|_| ((uniform() * NUM_ACTIONS as f64) as u32).min(NUM_ACTIONS as u32 - 1))
                .collect(),
        };
        let version = shared.policy_version.load(Ordering::Relaxed);
        let steps = envs.step(&actions)?;
        for (i, s) in steps.iter().enumerate() {
            let st = &s.step;
            buoy_sim::env::write_policy_obs(&env_cfg, &st.obs, st.streak, &mut next_row);
            batch.push(
                &obs[i * dim..(i + 1) * dim],
                actions[i],
                st.reward.total as f32,
                &next_row,
                st.terminated,
                st.truncated,
            );
            let ep = &mut episodes[i];
            ep.ret += st.reward.total;
            ep.parts[0] += st.reward.base;
            ep.parts[1] += st.reward.bonus;
            ep.parts[2] += st.reward.rope;
            ep.errors.push(st.error());
            if st.truncated || st.terminated {
                let m = EpisodeMetrics::from_errors(&ep.errors, &env_cfg);
                let stats = wire::EpisodeStats {
                    policy_version: version,
                    episode_return: ep.ret,
                    return_base: ep.parts[0],
                    return_bonus: ep.parts[1],
                    return_rope: ep.parts[2],
                    tracking_error: m.tracking_error,
                    settled_error: if m.settled_error.is_finite() {
                        m.settled_error
                    } else {
                        0.0
                    },
                    hit_rate: if m.hit_rate.is_finite() {
                        m.hit_rate
                    } else {
                        0.0
                    },
                    steps: ep.errors.len() as u32,
                };
                if let Ok(mut f) = shared.finished.lock()
                    && f.len() < MAX_UNREPORTED_EPISODES
                {
                    f.push(stats);
                }
                shared.episodes.fetch_add(1, Ordering::Relaxed);
                *ep = Episode::default();
            }
        }
        shared.env_steps.fetch_add(n as u64, Ordering::Relaxed);
        shared
            .unreported_steps
            .fetch_add(n as u64, Ordering::Relaxed);
        if batch.rows() >= cfg.insert_rows {
            batch.policy_version = version;
            let full = std::mem::replace(&mut batch, Transitions::with_obs_dim(dim));
            batch.actor_id = cfg.actor_id;
            if !hand_over(&out, full, &shared) {
                return Ok("the insert task ended".into());
            }
        }
    }
    if batch.rows() > 0 {
        batch.policy_version = shared.policy_version.load(Ordering::Relaxed);
        let _ = out.try_send(batch);
    }
    Ok(if shared.learner_done.load(Ordering::Relaxed) {
        "the learner finished".into()
    } else if cfg
        .max_env_steps
        .is_some_and(|m| shared.env_steps.load(Ordering::Relaxed) >= m)
    {
        "max_env_steps reached".into()
    } else {
        "shutdown requested".into()
    })
}

/// Moves batches from the stepping thread into the replay, retrying through outages and
/// rate-limiter waits. After a stop it tries for `DRAIN` to get the rest acknowledged.
async fn insert_loop(
    client: ReplayClient,
    actor_id: u64,
    max_in_flight: usize,
    mut rx: mpsc::Receiver<Transitions>,
    shared: Arc<Shared>,
) -> Result<(), ActorError> {
    const DRAIN: Duration = Duration::from_secs(2);
    let mut w = client.writer(actor_id, max_in_flight);
    let count = |acks: &[wire::InsertAck], shared: &Shared| {
        let n: u64 = acks.iter().map(|a| u64::from(a.items)).sum();
        shared.inserted.fetch_add(n, Ordering::Relaxed);
    };
    let mut drain_until = None;
    'batches: while let Some(batch) = rx.recv().await {
        let mut sent = w.send(&batch).await;
        loop {
            match sent {
                Ok(acks) => {
                    count(&acks, &shared);
                    break;
                }
                Err(e) if e.code() == Some(tonic::Code::InvalidArgument) => {
                    return Err(ActorError::Replay(e.to_string()));
                }
                Err(e) => {
                    if e.code() == Some(tonic::Code::DeadlineExceeded) {
                        // The rate limiter is holding inserts back: training is slower than
                        // acting. That is the intended backpressure.
                        tracing::debug!(error = %e, "insert waited past its deadline");
                    } else {
                        tracing::warn!(error = %e, "replay insert failed; retrying");
                        shared.rpc_errors.fetch_add(1, Ordering::Relaxed);
                        tokio::time::sleep(Duration::from_millis(500)).await;
                    }
                    if shared.stop.load(Ordering::Relaxed) {
                        let until =
                            *drain_until.get_or_insert_with(|| tokio::time::Instant::now() + DRAIN);
                        if tokio::time::Instant::now() >= until {
                            break 'batches;
                        }
                    }
                    // The writer keeps every unacknowledged batch and resends it.
                    sent = w.flush().await;
                }
            }
        }
    }
    let until = drain_until.unwrap_or_else(|| tokio::time::Instant::now() + DRAIN);
    while w.in_flight() > 0 && tokio::time::Instant::now() < until {
        match tokio::time::timeout_at(until, w.flush()).await {
            Ok(Ok(acks)) => count(&acks, &shared),
            Ok(Err(e)) => {
                tracing::debug!(error = %e, pending = w.in_flight(), "final flush failed");
                tokio::time::sleep(Duration::from_millis(100)).await;
            }
            Err(_) => break,
        }
    }
    if w.in_flight() > 0 {
        tracing::info!(
            batches = w.in_flight(),
            "stopped with unacknowledged batches"
        );
    }
    Ok(())
}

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
    let policy = policy_client(&Channels::new(&net)?, &cfg.learner)?;
    let shared = Arc::new(Shared::default());
    let (wtx, wrx) = watch::channel(None);
    let (btx, brx) = mpsc::channel(cfg.buffer_batches);
    let follow = tokio::spawn(follow_weights(
        policy.clone(),
        wtx,
        shared.clone(),
        replay_opts.backoff,
        cfg.actor_id,
    ));
    let reporter = tokio::spawn(report_episodes(
        policy,
        cfg.actor_id,
        shared.clone(),
        Duration::from_millis(cfg.report_every_ms),
    ));
    let inserter = tokio::spawn(insert_loop(
        replay,
        cfg.actor_id,
        cfg.max_in_flight,
        brx,
        shared.clone(),
    ));
    let stopper = tokio::spawn({
        let shared = shared.clone();
        async move {
            shutdown.await;
            shared.stop.store(true, Ordering::Relaxed);
        }
    });
    let stepping = {
        let (cfg, env_cfg, shared) = (cfg.clone(), env_cfg.clone(), shared.clone());
        tokio::task::spawn_blocking(move || step_loop(cfg, env_cfg, wrx, btx, shared))
    };
    let reason = stepping
        .await
        .map_err(|e| ActorError::Policy(format!("stepping thread: {e}")))?;
    shared.stop.store(true, Ordering::Relaxed);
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
