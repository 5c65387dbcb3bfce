//! The learner process: prefetches batches from the replay servers, trains on its own thread,
//! publishes policies, evaluates, logs and checkpoints.
//!
//! ```text
//! replay shards ──Sample streams──► prefetch task ──bounded channel──► training thread
//!                                                                      │ SacAgent::update
//!                       actors ◄──Watch── policy service ◄── PolicyHub ◄┘ publish / status
//! ```
//!
//! tokio owns only the network edges; the training thread runs candle synchronously and never
//! waits on a client.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use buoy_base::StopReason;
use buoy_net::channel::ChannelOptions;
use buoy_net::stop::Stop;
use buoy_replay_client::{ClientOptions, ReplayClient, ReplayClientError, SampledBatch};
use buoy_sim::{EnvConfig, NUM_ACTIONS};
use candle_core::Tensor;
use serde::{Deserialize, Serialize};
use tokio::net::TcpListener;
use tokio::sync::mpsc;

use crate::InvalidConfig;
use crate::checkpoint::{self, Checkpoint, CheckpointError, LearnerState};
use crate::eval::{EvalConfig, EvalReport, evaluate};
use crate::metrics::{Gauges, ScalarLog};
use crate::policy_service::{PolicyHub, Published, StatusView};

use crate::priorities::{self, Priorities, PriorityUpdate, beta_at, importance_weights};
use crate::sac::{SacAgent, SacBatch, SacConfig, UpdateStats};

/// `[learner]`: the learner process's settings. Every field has a default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LearnerConfig {
    /// Policy service listen address.
    pub listen: SocketAddr,
    /// Prometheus `/metrics` listen address; none by default.
    pub metrics_listen: Option<SocketAddr>,
    /// Replay shards to sample from.
    pub replay: Vec<String>,
    /// File holding the shared auth token (first line), used as client and server.
    pub auth_token_file: Option<PathBuf>,
    /// Batches fetched ahead of the training thread, per shard.
    pub prefetch: usize,
    /// How long one sampled batch may wait for the replay's rate limiter (ms).
    pub sample_timeout_ms: u64,
    /// Publish the policy every this many updates.
    pub publish_every: u64,
    /// Log training scalars every this many updates.
    pub log_every: u64,
    /// Evaluate every this many updates.
    pub eval_every: u64,
    /// Checkpoint every this many updates (and always at the end and on SIGINT/SIGTERM).
    pub checkpoint_every: u64,
    /// Checkpoints kept.
    pub keep_checkpoints: usize,
    /// Stop after this many updates.
    pub max_updates: Option<u64>,
    /// Stop once actors have reported this many environment steps.
    pub max_env_steps: Option<u64>,
    /// Both path errors at or below this count as "target reached" (time to target).
    pub target_error: f64,
    /// Stop once both path errors are at or below this.
    pub stop_error: Option<f64>,
    /// Start of the importance-weight exponent β for batches from a prioritized shard,
    /// annealed linearly to 1 over the run (the larger of updates / `max_updates` and env
    /// steps / `max_env_steps`). The learner computes the weights itself from each batch's
    /// draw probabilities; the shard's own fixed-β weight column is not used.
    pub priority_beta: f64,
    /// Batches of new priorities queued for sending at most; past it they are dropped (and
    /// counted) rather than slowing training.
    pub priority_queue: usize,
    /// What the evaluator runs.
    pub eval: EvalConfig,
}

impl Default for LearnerConfig {
    fn default() -> Self {
        Self {
            listen: SocketAddr::from(([127, 0, 0, 1], 50061)),
            metrics_listen: None,
            replay: vec!["http://127.0.0.1:50051".into()],
            auth_token_file: None,
            prefetch: 16,
            sample_timeout_ms: 1000,
            publish_every: 20,
            log_every: 100,
            eval_every: 1000,
            checkpoint_every: 10_000,
            keep_checkpoints: 3,
            max_updates: None,
            max_env_steps: None,
            target_error: 0.05,
            stop_error: None,
            priority_beta: 0.4,
            priority_queue: 64,
            eval: EvalConfig::default(),
        }
    }
}

impl LearnerConfig {
    /// Checks the values.
    pub fn validate(&self) -> Result<(), InvalidConfig> {
        if self.replay.is_empty() {
            return Err(InvalidConfig::new(
                "learner.replay",
                "needs at least one endpoint",
            ));
        }
        for (name, v) in [
            ("learner.publish_every", self.publish_every),
            ("learner.log_every", self.log_every),
            ("learner.eval_every", self.eval_every),
            ("learner.checkpoint_every", self.checkpoint_every),
            ("learner.sample_timeout_ms", self.sample_timeout_ms),
        ] {
            if v == 0 {
                return Err(InvalidConfig::new(name, "must be at least 1"));
            }
        }
        if self.prefetch == 0 || self.keep_checkpoints == 0 {
            return Err(InvalidConfig::new(
                "learner.prefetch",
                "and learner.keep_checkpoints must be at least 1",
            ));
        }
        if !(self.target_error > 0.0 && self.target_error.is_finite()) {
            return Err(InvalidConfig::new(
                "learner.target_error",
                "must be positive",
            ));
        }
        if self.stop_error.is_some_and(|e| !(e > 0.0 && e.is_finite())) {
            return Err(InvalidConfig::new("learner.stop_error", "must be positive"));
        }
        if !(0.0..=1.0).contains(&self.priority_beta) {
            return Err(InvalidConfig::new(
                "learner.priority_beta",
                format!("must be in [0, 1], got {}", self.priority_beta),
            ));
        }
        if self.priority_queue == 0 {
            return Err(InvalidConfig::new(
                "learner.priority_queue",
                "must be at least 1",
            ));
        }
        Ok(())
    }
}

/// Errors that end a learner run.
#[derive(Debug, thiserror::Error)]
pub enum LearnerError {
    /// A setting out of range.
    #[error(transparent)]
    Config(#[from] InvalidConfig),
    /// The replay holds observations of another size than the learner's environment.
    #[error(
        "the replay holds observations of {replay} values, the learner's environment has {learner}"
    )]
    ObsDim {
        /// Values per observation in the replay.
        replay: usize,
        /// Values per observation of the environment.
        learner: usize,
    },
    /// A checkpoint could not be read or written.
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    /// The replay servers failed for good (or cannot be reached with these settings).
    #[error("replay: {0}")]
    Replay(#[from] ReplayClientError),
    /// A tensor operation of training failed.
    #[error("training: {0}")]
    Tensor(#[from] candle_core::Error),
    /// Weights that do not serialise.
    #[error("training: {0}")]
    Weights(#[from] buoy_model::ModelError),
    /// The losses stopped being finite.
    #[error("training: losses became non-finite at update {update}: {stats}")]
    Diverged {
        /// The update.
        update: u64,
        /// Its statistics.
        stats: String,
    },
    /// The evaluation failed.
    #[error("evaluation: {0}")]
    Eval(#[from] crate::eval::EvalError<buoy_model::ModelError>),
    /// A version was published out of order.
    #[error(transparent)]
    Publish(#[from] crate::policy_service::StaleVersion),
    /// The training thread died.
    #[error("training thread: {0}")]
    Thread(#[from] tokio::task::JoinError),
    /// A file or folder of the run could not be written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
}

fn io(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> LearnerError + '_ {
    move |source| LearnerError::Io {
        path: path.to_path_buf(),
        source,
    }
}

impl LearnerError {
    /// Whether the user's input caused it (settings, an unusable checkpoint).
    pub fn is_usage(&self) -> bool {
        matches!(
            self,
            Self::Config(_) | Self::Checkpoint(_) | Self::ObsDim { .. }
        ) || matches!(
            self,
            Self::Replay(ReplayClientError::Settings(_) | ReplayClientError::NoEndpoints)
        )
    }
}

/// Everything a learner run needs besides its sockets.
#[derive(Clone, Debug)]
pub struct LearnerRun {
    /// `[learner]`.
    pub learner: LearnerConfig,
    /// `[sac]`.
    pub sac: SacConfig,
    /// `[env]` (rewards and observation size; the evaluator's environments).
    pub env: Arc<EnvConfig>,
    /// The run folder (metrics, eval/, checkpoints/).
    pub run_dir: PathBuf,
    /// Continue from this checkpoint (or run folder).
    pub resume: Option<PathBuf>,
    /// The effective config as TOML, saved with every checkpoint.
    pub config_toml: String,
    /// How the replay shards (`learner.replay`) are reached; its token is also the one the
    /// policy service requires.
    pub net: ChannelOptions,
    /// Serve the policy service over TLS with this configuration.
    pub tls: Option<tonic::transport::ServerTlsConfig>,
}

/// When the target was first reached.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TargetReached {
    /// Training wall time.
    pub wall_s: f64,
    /// Environment steps.
    pub env_steps: u64,
    /// Updates.
    pub updates: u64,
}

/// How a learner run ended.
#[derive(Clone, Debug, Serialize)]
pub struct LearnerSummary {
    /// Why it stopped.
    pub stop_reason: StopReason,
    /// Updates done (in total, across resumes).
    pub updates: u64,
    /// Newest policy version.
    pub policy_version: u64,
    /// Environment steps actors reported.
    pub env_steps: u64,
    /// Episodes actors reported.
    pub episodes: u64,
    /// Training wall time (across resumes).
    pub wall_s: f64,
    /// When both path errors first reached `target_error`.
    pub target_reached: Option<TargetReached>,
    /// The last evaluation.
    pub final_eval: Option<EvalReport>,
    /// The best evaluation (lowest validation error: the larger of the seeded Env1 and Env2
    /// episodes' mean tracking errors); its policy is `checkpoints/best`.
    pub best_eval: Option<EvalReport>,
    /// Update count at the best evaluation.
    pub best_updates: Option<u64>,
    /// The last checkpoint written.
    pub checkpoint: Option<PathBuf>,
    /// How the batches trained on were drawn: `prioritized` when any came from a
    /// prioritized shard, else `uniform`.
    pub sampler: &'static str,
    /// Items whose priority a shard set from a TD error (this process's run).
    pub priority_updates: u64,
    /// Items whose new priority was skipped: the shard no longer held them.
    pub priority_missing: u64,
    /// Items whose new priority was dropped: the queue was full or the call failed.
    pub priority_dropped: u64,
}

/// What the prefetch task hands the training thread.
enum Fetched {
    /// A sampled batch, with its keys and draw probabilities.
    Batch(Box<SampledBatch>),
    /// No batch within the sample timeout (the rate limiter is waiting for actors): the
    /// training thread re-checks its stop conditions.
    Idle,
    /// The replay failed for good.
    Failed(ReplayClientError),
}

/// Streams sampled batches into `tx` until `stop`, reconnecting through replay outages.
async fn prefetch(
    client: ReplayClient,
    batch_size: u32,
    per_shard: usize,
    timeout: Duration,
    tx: mpsc::Sender<Fetched>,
    stop: Stop,
) {
    loop {
        let mut stream = tokio::select! {
            s = client.sample_stream(batch_size, per_shard, timeout) => match s {
                Ok(s) => s,
                Err(e) => { let _ = tx.send(Fetched::Failed(e)).await; return; }
            },
            _ = stop.wait() => return,
        };
        loop {
            let next = tokio::select! {
                n = stream.next() => n,
                _ = stop.wait() => return,
            };
            match next {
                Some(Ok(b)) => {
                    if tx.send(Fetched::Batch(Box::new(b))).await.is_err() {
                        return;
                    }
                }
                Some(Err(e)) => match e.code() {
                    // The rate limiter held the batch back (actors slower than training), or
                    // the shard stayed away past the client's patience: keep asking.
                    Some(tonic::Code::DeadlineExceeded) => {
                        let _ = tx.try_send(Fetched::Idle);
                        break;
                    }
                    Some(tonic::Code::Unavailable) => {
                        tracing::warn!(error = %e, "replay unavailable; retrying");
                        tokio::time::sleep(Duration::from_secs(1)).await;
                        break;
                    }
                    _ => {
                        let _ = tx.send(Fetched::Failed(e)).await;
                        return;
                    }
                },
                None => break,
            }
        }
    }
}

/// A fresh agent, or the checkpointed one of `run.resume` with its counters; a resumed run
/// skips past every version number the interrupted one could have published.
fn start_or_resume(
    run: &LearnerRun,
    obs_dim: usize,
) -> Result<(SacAgent, LearnerState), LearnerError> {
    Ok(match &run.resume {
        Some(path) => {
            let (dir, ck) = checkpoint::load(path)?;
            let agent = SacAgent::restore(run.sac.clone(), obs_dim, NUM_ACTIONS, &ck.agent)
                .map_err(|e| {
                    LearnerError::Checkpoint(CheckpointError::Invalid {
                        path: dir.clone(),
                        reason: e.to_string(),
                    })
                })?;
            tracing::info!(checkpoint = %dir.display(), updates = ck.state.updates, policy_version = ck.state.policy_version, "resuming");
            let mut state = ck.state;
            // A learner killed between checkpoints may have published versions after this
            // one; skip past every number it could have used, so a version number never
            // names two different policies.
            let gap = run.learner.checkpoint_every / run.learner.publish_every.max(1) + 1;
            state.policy_version += gap;
            (agent, state)
        }
        None => {
            let agent = SacAgent::new(run.sac.clone(), obs_dim, NUM_ACTIONS)?;
            let state = LearnerState {
                updates: 0,
                policy_version: 0,
                env_steps: 0,
                episodes: 0,
                wall_s: 0.0,
                best_score: None,
                target_reached: None,
            };
            (agent, state)
        }
    })
}

/// Runs a learner until its budget is spent, its stop error is reached, `shutdown` resolves,
/// or the replay fails for good. `listener` carries the policy service.
pub async fn run(
    run: LearnerRun,
    listener: TcpListener,
    metrics: Option<TcpListener>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<LearnerSummary, LearnerError> {
    run.learner.validate()?;
    run.sac.validate()?;
    let obs_dim = run.env.policy_obs_dim();
    let (agent, state) = start_or_resume(&run, obs_dim)?;
    std::fs::create_dir_all(&run.run_dir).map_err(io(&run.run_dir))?;
    let client = ReplayClient::new(&ClientOptions {
        endpoints: run.learner.replay.clone(),
        auth_token: run.net.auth_token.clone(),
        tls_ca: run.net.tls_ca.clone(),
        tls_identity: run.net.tls_identity.clone(),
        tls_domain: run.net.tls_domain.clone(),
        ..ClientOptions::default()
    })?;
    let hub = PolicyHub::new(state.env_steps, state.episodes);
    hub.resume_at(state.updates, state.policy_version);
    let gauges = Arc::new(Gauges::default());
    let log = ScalarLog::open(&run.run_dir, gauges.clone()).map_err(io(&run.run_dir))?;

    // Training stops on `stop` (the caller's shutdown, or the run's end); the servers a moment
    // after it, on `servers_stop`, so that actors hear that training is over.
    let (stop, servers_stop) = (Stop::new(), Stop::new());
    let server = tokio::spawn(crate::policy_service::serve(
        hub.clone(),
        listener,
        run.net.auth_token.clone(),
        run.tls.clone(),
        servers_stop.waiter(),
    ));
    let metrics_task = metrics.map(|l| {
        let g = gauges.clone();
        let render = move || Ok::<_, std::convert::Infallible>(g.render());
        tokio::spawn(buoy_net::server::serve_metrics(
            l,
            render,
            servers_stop.waiter(),
        ))
    });
    let (tx, rx) = mpsc::channel(run.learner.prefetch * client.shards());
    let (prio, prio_rx) = Priorities::new(run.learner.priority_queue);
    let prio_counters = prio.counters().clone();
    let prio_task = tokio::spawn(priorities::send(
        client.clone(),
        prio_rx,
        prio.counters().clone(),
    ));
    let fetch = tokio::spawn(prefetch(
        client,
        run.sac.batch_size as u32,
        run.learner.prefetch,
        Duration::from_millis(run.learner.sample_timeout_ms),
        tx,
        stop.clone(),
    ));
    let interrupted = Stop::new();
    tokio::spawn({
        let (stop, interrupted) = (stop.clone(), interrupted.clone());
        async move {
            shutdown.await;
            interrupted.trigger();
            stop.trigger();
        }
    });

    let trainer = Trainer {
        agent,
        state,
        hub: hub.clone(),
        log,
        env: run.env.clone(),
        cfg: run.learner.clone(),
        run_dir: run.run_dir.clone(),
        config_toml: run.config_toml.clone(),
        stop: stop.clone(),
        obs_dim,
        best_eval: None,
        best_updates: None,
        final_eval: None,
        evaluated_at: None,
        last_checkpoint: None,
        published_at: None,
        priorities: prio,
        prioritized: false,
    };
    let result = tokio::task::spawn_blocking(move || trainer.train(rx)).await?;
    let interrupted = interrupted.is_triggered();
    stop.trigger();
    hub.finish(!interrupted && result.is_ok());
    // Actors learn that training is over from their next report; give them a moment.
    tokio::time::sleep(Duration::from_millis(300)).await;
    servers_stop.trigger();
    let _ = fetch.await;
    // The trainer (and with it the queue's sender) is gone: what is queued goes out, then the
    // task ends.
    let _ = tokio::time::timeout(Duration::from_secs(5), prio_task).await;
    let result = result.map(|mut summary| {
        (
            summary.priority_updates,
            summary.priority_missing,
            summary.priority_dropped,
        ) = prio_counters.get();
        summary
    });
    // The server gives open connections the drain period, then returns.
    match server.await {
        Ok(Err(e)) => tracing::error!(error = %e, "policy service failed"),
        Err(e) => tracing::error!(error = %e, "policy service task failed"),
        Ok(Ok(())) => {}
    }
    if let Some(t) = metrics_task {
        let _ = t.await;
    }
    result
}

struct Trainer {
    agent: SacAgent,
    state: LearnerState,
    hub: Arc<PolicyHub>,
    log: ScalarLog,
    env: Arc<EnvConfig>,
    cfg: LearnerConfig,
    run_dir: PathBuf,
    config_toml: String,
    stop: Stop,
    obs_dim: usize,
    best_eval: Option<EvalReport>,
    best_updates: Option<u64>,
    final_eval: Option<EvalReport>,
    /// Update count of the last evaluation.
    evaluated_at: Option<u64>,
    last_checkpoint: Option<PathBuf>,
    /// Updates at the last publication.
    published_at: Option<u64>,
    /// Where new priorities go.
    priorities: Priorities,
    /// Whether any batch came from a prioritized shard.
    prioritized: bool,
}

impl Trainer {
    fn wall_s(&self, start: Instant, base: f64) -> f64 {
        base + start.elapsed().as_secs_f64()
    }

    fn publish(&mut self) -> Result<(), LearnerError> {
        if self.published_at == Some(self.state.updates) {
            return Ok(());
        }
        let version = self.state.policy_version + 1;
        let bytes = self.agent.policy_safetensors(version)?;
        self.hub.publish(Published {
            version,
            updates: self.state.updates,
            weights: bytes.into(),
            published_unix_us: 0,
        })?;
        self.state.policy_version = version;
        self.published_at = Some(self.state.updates);
        Ok(())
    }

    fn checkpoint(&mut self) -> Result<(), LearnerError> {
        self.publish()?;
        let agent = self.agent.state(self.state.policy_version)?;
        let dir = checkpoint::save(
            &self.run_dir.join("checkpoints"),
            &Checkpoint {
                agent,
                state: self.state.clone(),
                config_toml: self.config_toml.clone(),
            },
            self.cfg.keep_checkpoints,
        )?;
        tracing::info!(checkpoint = %dir.display(), updates = self.state.updates, "checkpoint written");
        self.last_checkpoint = Some(dir);
        Ok(())
    }

    fn evaluate(&mut self, wall_s: f64) -> Result<EvalReport, LearnerError> {
        let dev = self.agent.device().clone();
        let dim = self.obs_dim;
        let policy = self.agent.evaluation_policy().clone();
        let report = evaluate(&self.env, &self.cfg.eval, |obs, rows| {
            let x = Tensor::from_slice(obs, (rows, dim), &dev)?;
            policy.greedy(&x)
        })?;
        let u = self.state.updates;
        self.log
            .write(
                u,
                wall_s,
                &[
                    ("eval/path1_error", report.path1_error),
                    ("eval/path2_error", report.path2_error),
                    ("eval/env1_tracking_error", report.env1.tracking_error),
                    ("eval/env2_tracking_error", report.env2.tracking_error),
                    ("eval/env1_settled_error", report.env1_settled_error),
                    ("eval/env2_settled_error", report.env2_settled_error),
                    ("eval/env1_hit_rate", report.env1.hit_rate),
                    ("eval/env2_hit_rate", report.env2_hit_rate),
                    ("eval/env1_return_base", report.env1.return_base),
                    ("eval/env2_return_base", report.env2.return_base),
                    ("eval/env1_return_bonus", report.env1.return_bonus),
                    ("eval/env2_return_bonus", report.env2.return_bonus),
                    ("eval/env1_return_rope", report.env1.return_rope),
                    ("eval/env2_return_rope", report.env2.return_rope),
                ],
            )
            .map_err(io(&self.run_dir))?;
        let eval_dir = self.run_dir.join("eval");
        let json = serde_json::json!({
            "updates": u,
            "env_steps": self.hub.env_steps(),
            "wall_s": wall_s,
            "policy_version": self.state.policy_version,
            "report": &report,
        });
        std::fs::create_dir_all(&eval_dir)
            .and_then(|_| {
                std::fs::write(
                    eval_dir.join(format!("{}.json", checkpoint::checkpoint_name(u))),
                    serde_json::to_vec_pretty(&json).unwrap_or_default(),
                )
            })
            .map_err(io(&self.run_dir))?;
        let path_error = report.worst_path_error();
        if self.state.target_reached.is_none() && path_error <= self.cfg.target_error {
            self.state.target_reached = Some((wall_s, self.hub.env_steps(), u));
            tracing::info!(
                wall_s,
                env_steps = self.hub.env_steps(),
                updates = u,
                path1 = report.path1_error,
                path2 = report.path2_error,
                "target reached"
            );
        }
        // The best policy is chosen on validation (seeded Env1/Env2 episodes), not on the
        // paths it is reported on.
        let score = report.validation_error();
        if self.state.best_score.is_none_or(|b| score < b) {
            self.state.best_score = Some(score);
            self.publish()?;
            let bytes = self
                .agent
                .evaluation_safetensors(self.state.policy_version)?;
            let eval = serde_json::to_vec_pretty(&json).unwrap_or_default();
            checkpoint::write_folder(
                &self.run_dir.join("checkpoints").join("best"),
                &[
                    ("policy.safetensors", &bytes),
                    ("eval.json", &eval),
                    ("config.toml", self.config_toml.as_bytes()),
                ],
            )?;
            self.best_eval = Some(report.clone());
            self.best_updates = Some(u);
        }
        self.hub.set_status(StatusView {
            updates: u,
            alpha: self.agent.alpha().unwrap_or(f64::NAN),
            last_path_errors: Some((report.path1_error, report.path2_error)),
        });
        self.final_eval = Some(report.clone());
        self.evaluated_at = Some(u);
        Ok(report)
    }

    /// Why the run should stop now (a stop request or a spent budget), if it should.
    fn stop_now(&self) -> Option<StopReason> {
        if self.stop.is_triggered() {
            return Some(StopReason::Shutdown);
        }
        if let Some(m) = self.cfg.max_updates
            && self.state.updates >= m
        {
            return Some(StopReason::MaxUpdates { limit: m });
        }
        if let Some(m) = self.cfg.max_env_steps
            && self.hub.env_steps() >= m
        {
            return Some(StopReason::MaxEnvSteps { limit: m });
        }
        None
    }

    /// Logs the update's statistics, the rates since the last log and the actors' finished
    /// episodes; refreshes the status the service reports.
    fn log_scalars(
        &mut self,
        stats: &UpdateStats,
        last_log: &mut (Instant, u64, u64),
        waited: &mut Duration,
        wall: f64,
    ) -> Result<(), LearnerError> {
        let u = self.state.updates;
        let dt = last_log.0.elapsed().as_secs_f64().max(1e-9);
        let env_steps = self.hub.env_steps();
        let episodes = self.hub.take_episodes();
        let mut values = vec![
            ("loss/q1", f64::from(stats.q1_loss)),
            ("loss/q2", f64::from(stats.q2_loss)),
            ("loss/policy", f64::from(stats.policy_loss)),
            ("loss/alpha", f64::from(stats.alpha_loss)),
            ("alpha", f64::from(stats.alpha)),
            ("entropy", f64::from(stats.entropy)),
            ("perf/updates_per_s", (u - last_log.1) as f64 / dt),
            (
                "perf/env_steps_per_s",
                env_steps.saturating_sub(last_log.2) as f64 / dt,
            ),
            ("perf/batch_wait_fraction", waited.as_secs_f64() / dt),
            ("progress/env_steps", env_steps as f64),
            ("progress/policy_version", self.state.policy_version as f64),
            ("progress/episodes", self.hub.episodes() as f64),
        ];
        if self.prioritized {
            let (updated, missing, dropped) = self.priorities.counters().get();
            values.push(("replay/priority_updates", updated as f64));
            values.push(("replay/priority_missing", missing as f64));
            values.push(("replay/priority_dropped", dropped as f64));
            values.push((
                "replay/beta",
                beta_at(self.cfg.priority_beta, self.progress()),
            ));
        }
        if !episodes.is_empty() {
            let n = episodes.len() as f64;
            let mean = |f: fn(&crate::policy_service::ReportedEpisode) -> f64| {
                episodes.iter().map(f).sum::<f64>() / n
            };
            values.push(("train/episode_return", mean(|e| e.stats.episode_return)));
            values.push(("train/return_base", mean(|e| e.stats.return_base)));
            values.push(("train/return_bonus", mean(|e| e.stats.return_bonus)));
            values.push(("train/return_rope", mean(|e| e.stats.return_rope)));
            values.push(("train/tracking_error", mean(|e| e.stats.tracking_error)));
            values.push(("train/settled_error", mean(|e| e.stats.settled_error)));
        }
        self.log
            .write(u, wall, &values)
            .map_err(io(&self.run_dir))?;
        let _ = self.log.flush();
        let last_eval = self
            .final_eval
            .as_ref()
            .map(|r| (r.path1_error, r.path2_error));
        self.hub.set_status(StatusView {
            updates: u,
            alpha: f64::from(stats.alpha),
            last_path_errors: last_eval,
        });
        *last_log = (Instant::now(), u, env_steps);
        *waited = Duration::ZERO;
        Ok(())
    }

    /// How far the run is, 0 to 1: the larger of its update and environment-step budgets'
    /// spent fractions (0 without a budget).
    fn progress(&self) -> f64 {
        let frac =
            |done: u64, budget: Option<u64>| budget.map_or(0.0, |m| done as f64 / m.max(1) as f64);
        frac(self.state.updates, self.cfg.max_updates)
            .max(frac(self.hub.env_steps(), self.cfg.max_env_steps))
    }

    /// One update on a fetched batch; from a prioritized shard, importance-weighted, and its
    /// rows' TD errors sent back as their new priorities.
    fn update(
        &mut self,
        sampled: SampledBatch,
        dev: &candle_core::Device,
    ) -> Result<UpdateStats, LearnerError> {
        let b = &sampled.transitions;
        if b.obs_dim != self.obs_dim {
            return Err(LearnerError::ObsDim {
                replay: b.obs_dim,
                learner: self.obs_dim,
            });
        }
        let batch = SacBatch::from_transitions(b, self.agent.config().gamma, dev)?;
        self.agent.schedule(self.progress());
        let stats = if sampled.prioritized {
            self.prioritized = true;
            let beta = beta_at(self.cfg.priority_beta, self.progress());
            let w = importance_weights(&sampled.probability, sampled.table_size, beta);
            let (stats, td) = self.agent.update_with_td(&batch.with_weights(&w)?)?;
            self.priorities.submit(PriorityUpdate {
                shard: sampled.shard,
                table_epoch: sampled.table_epoch,
                keys: sampled.keys,
                priorities: td.into_iter().map(f64::from).collect(),
            });
            stats
        } else {
            self.agent.update(&batch)?
        };
        if !(stats.q1_loss.is_finite() && stats.policy_loss.is_finite()) {
            return Err(LearnerError::Diverged {
                update: self.state.updates + 1,
                stats: format!("{stats:?}"),
            });
        }
        self.state.updates += 1;
        Ok(stats)
    }

    /// Evaluates; the reason to stop when both path errors reached the stop error.
    fn evaluate_and_check(
        &mut self,
        wall: f64,
        alpha: f32,
    ) -> Result<Option<StopReason>, LearnerError> {
        let r = self.evaluate(wall)?;
        tracing::info!(
            updates = self.state.updates,
            env_steps = self.hub.env_steps(),
            path1 = r.path1_error,
            path2 = r.path2_error,
            env2_settled = r.env2_settled_error,
            alpha,
            "evaluated"
        );
        Ok(self
            .cfg
            .stop_error
            .filter(|&e| r.worst_path_error() <= e)
            .map(|error| StopReason::StopError { error }))
    }

    /// The training loop: batches in, updates, publication, logs, evaluations, checkpoints,
    /// until a stop, a budget or the stop error; then the final evaluation and checkpoint.
    fn train(mut self, mut rx: mpsc::Receiver<Fetched>) -> Result<LearnerSummary, LearnerError> {
        buoy_model::flush_denormals_to_zero();
        let start = Instant::now();
        let base_wall = self.state.wall_s;
        let dev = self.agent.device().clone();
        self.publish()?;
        let mut last_log = (Instant::now(), self.state.updates, self.hub.env_steps());
        let mut waited = Duration::ZERO;
        let stop_reason = loop {
            if let Some(why) = self.stop_now() {
                break why;
            }
            let t_wait = Instant::now();
            let Some(batch) = rx.blocking_recv() else {
                break StopReason::Shutdown;
            };
            waited += t_wait.elapsed();
            let b = match batch {
                Fetched::Batch(b) => b,
                Fetched::Idle => continue,
                Fetched::Failed(e) => return Err(LearnerError::Replay(e)),
            };
            let stats = self.update(*b, &dev)?;
            let u = self.state.updates;
            if u.is_multiple_of(self.cfg.publish_every) {
                self.publish()?;
            }
            if u.is_multiple_of(self.cfg.log_every) {
                let wall = self.wall_s(start, base_wall);
                self.log_scalars(&stats, &mut last_log, &mut waited, wall)?;
            }
            if u.is_multiple_of(self.cfg.eval_every) {
                let wall = self.wall_s(start, base_wall);
                if let Some(why) = self.evaluate_and_check(wall, stats.alpha)? {
                    break why;
                }
            }
            if u.is_multiple_of(self.cfg.checkpoint_every) {
                self.state.env_steps = self.hub.env_steps();
                self.state.episodes = self.hub.episodes();
                self.state.wall_s = self.wall_s(start, base_wall);
                self.checkpoint()?;
            }
        };
        self.finish(stop_reason, start, base_wall)
    }

    /// The end of a run: the final weights evaluated (unless that just happened) and
    /// checkpointed; the summary.
    fn finish(
        mut self,
        stop_reason: StopReason,
        start: Instant,
        base_wall: f64,
    ) -> Result<LearnerSummary, LearnerError> {
        let wall = self.wall_s(start, base_wall);
        if self.state.updates > 0 && self.evaluated_at != Some(self.state.updates) {
            self.evaluate(wall)?;
        }
        self.state.env_steps = self.hub.env_steps();
        self.state.episodes = self.hub.episodes();
        self.state.wall_s = self.wall_s(start, base_wall);
        self.checkpoint()?;
        let _ = self.log.flush();
        tracing::info!(reason = %stop_reason, updates = self.state.updates, "learner finished");
        let (priority_updates, priority_missing, priority_dropped) =
            self.priorities.counters().get();
        Ok(LearnerSummary {
            sampler: if self.prioritized {
                "prioritized"
            } else {
                "uniform"
            },
            priority_updates,
            priority_missing,
            priority_dropped,
            stop_reason,
            updates: self.state.updates,
            policy_version: self.state.policy_version,
            env_steps: self.state.env_steps,
            episodes: self.state.episodes,
            wall_s: self.state.wall_s,
            target_reached: self
                .state
                .target_reached
                .map(|(wall_s, env_steps, updates)| TargetReached {
                    wall_s,
                    env_steps,
                    updates,
                }),
            final_eval: self.final_eval,
            best_eval: self.best_eval,
            best_updates: self.best_updates,
            checkpoint: self.last_checkpoint,
        })
    }
}
