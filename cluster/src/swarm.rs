//! The swarm (`buoy loadtest --swarm N`): N lightweight actors in this process, each with its
//! own connections to the learner and to its replay shard, its own policy `Watch` stream,
//! episode reports under its own id every `report_every`, and inserts at a set row rate —
//! what a learner serving N actors meets, without N simulators. Each one measures, on
//! arrival, how long after its publish a policy version reached it.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use buoy_base::clock::unix_us;
use buoy_net::channel::{ChannelOptions, Channels};
use buoy_proto::{Transitions, wire};
use buoy_replay_client::{ClientOptions, ReplayClient};
use serde::Serialize;
use tokio::sync::watch;
use tokio::task::JoinHandle;

use crate::ClusterError;

/// What the swarm does.
#[derive(Clone, Debug)]
pub struct SwarmOptions {
    /// Lightweight actors.
    pub actors: usize,
    /// Actor ids are `first_id..first_id + actors` (clear of the real actors' ids).
    pub first_id: u64,
    /// The learner's address.
    pub learner: String,
    /// The replay shards; actor id k inserts into shard k mod S.
    pub replay: Vec<String>,
    /// Seconds between one actor's episode reports (real actors: 2).
    pub report_every: Duration,
    /// Rows each actor inserts per second, in batches of `batch_rows` (0: no inserts).
    pub rows_per_s: f64,
    /// Rows per insert batch.
    pub batch_rows: usize,
    /// The replay's observation width (`env.policy_obs_dim()`).
    pub obs_dim: usize,
}

/// Counters shared by every swarm actor; read with [`Swarm::snapshot`].
#[derive(Debug, Default)]
struct Counters {
    watching: AtomicU64,
    versions: AtomicU64,
    policy_bytes: AtomicU64,
    reports_ok: AtomicU64,
    rows_inserted: AtomicU64,
    insert_errors: AtomicU64,
    /// Publish → arrival, µs, one per version received.
    latencies_us: Mutex<Vec<u64>>,
    /// Refused or failed RPCs by kind and gRPC code.
    refused: Mutex<BTreeMap<String, u64>>,
    /// The first failure's message.
    first_error: Mutex<Option<String>>,
}

impl Counters {
    /// Keeps the first error's text, for the report.
    fn remember(&self, e: &dyn std::fmt::Display) {
        let mut first = self.first_error.lock().unwrap_or_else(|p| p.into_inner());
        if first.is_none() {
            *first = Some(e.to_string());
        }
    }

    fn refuse(&self, rpc: &str, status: &tonic::Status) {
        self.remember(&format!("{rpc}: {}", status.message()));
        let key = format!("{rpc}: {:?}", status.code());
        *self
            .refused
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .entry(key)
            .or_default() += 1;
    }
}

/// A window's worth of what the swarm saw.
#[derive(Clone, Debug, Default, Serialize)]
pub struct SwarmReport {
    /// Lightweight actors started.
    pub actors: usize,
    /// Of them, with a `Watch` stream open at the end.
    pub watching: u64,
    /// Policy versions received, all actors together.
    pub versions_received: u64,
    /// Policy bytes (safetensors) received per second, all actors together.
    pub policy_bytes_per_s: f64,
    /// Publish → arrival at an actor, median, ms.
    pub delivery_p50_ms: f64,
    /// Publish → arrival, 99th percentile, ms.
    pub delivery_p99_ms: f64,
    /// Publish → arrival, worst, ms.
    pub delivery_max_ms: f64,
    /// Episode reports the learner accepted per second.
    pub reports_per_s: f64,
    /// Rows the replay acknowledged per second.
    pub rows_inserted_per_s: f64,
    /// Failed inserts (each retried by the client first).
    pub insert_errors: u64,
    /// RPCs refused or failed, by RPC and gRPC code.
    pub refused: BTreeMap<String, u64>,
    /// The first failure's message, if any.
    pub first_error: Option<String>,
}

/// The running swarm.
pub struct Swarm {
    counters: Arc<Counters>,
    stop: watch::Sender<bool>,
    tasks: Vec<JoinHandle<()>>,
    actors: usize,
}

/// A snapshot of the counters, for the difference over a window.
#[derive(Clone, Debug, Default)]
pub struct SwarmMark {
    versions: u64,
    policy_bytes: u64,
    reports_ok: u64,
    rows_inserted: u64,
    latencies: usize,
}

fn batch(obs_dim: usize, rows: usize, seed: u64) -> Transitions {
    let mut t = Transitions::with_obs_dim(obs_dim);
    for r in 0..rows {
        let v = ((seed as usize + r) % 200) as f32 / 100.0 - 1.0;
        let o = vec![v; obs_dim];
        t.push(
            &o,
            ((seed as usize + r) % 5) as u32,
            v,
            &o,
            false,
            r + 1 == rows,
        );
    }
    t
}

impl Swarm {
    /// Starts the actors on the current tokio runtime (a multi-thread one, so that they run
    /// while its caller sleeps).
    pub fn start(opts: &SwarmOptions) -> Result<Self, ClusterError> {
        let counters = Arc::new(Counters::default());
        let (stop, stopped) = watch::channel(false);
        let channels = Channels::new(&ChannelOptions::default())?;
        let mut tasks = Vec::with_capacity(opts.actors);
        for k in 0..opts.actors {
            let id = opts.first_id + k as u64;
            // One channel each: its own HTTP/2 connection, as separate processes would have.
            let policy = wire::policy_client::PolicyClient::new(channels.lazy(&opts.learner)?)
                .max_decoding_message_size(buoy_proto::MAX_MESSAGE_BYTES);
            let replay = (opts.rows_per_s > 0.0)
                .then(|| {
                    ReplayClient::new(&ClientOptions {
                        endpoints: opts.replay.clone(),
                        auth_token: None,
                        tls_ca: None,
                        tls_identity: None,
                        tls_domain: None,
                        backoff: buoy_net::backoff::Backoff::default(),
                        client_id: id,
                    })
                })
                .transpose()
                .map_err(|e| ClusterError::Task {
                    what: "swarm replay client",
                    reason: e.to_string(),
                })?;
            let (counters, stopped, opts) = (counters.clone(), stopped.clone(), opts.clone());
            tasks.push(tokio::spawn(async move {
                one_actor(id, policy, replay, &opts, &counters, stopped).await;
            }));
        }
        Ok(Self {
            counters,
            stop,
            tasks,
            actors: opts.actors,
        })
    }

    /// The counters now.
    pub fn mark(&self) -> SwarmMark {
        let c = &self.counters;
        SwarmMark {
            versions: c.versions.load(Ordering::Relaxed),
            policy_bytes: c.policy_bytes.load(Ordering::Relaxed),
            reports_ok: c.reports_ok.load(Ordering::Relaxed),
            rows_inserted: c.rows_inserted.load(Ordering::Relaxed),
            latencies: c.latencies_us.lock().map_or(0, |l| l.len()),
        }
    }

    /// What happened between `from` and now, over `seconds`.
    pub fn report(&self, from: &SwarmMark, seconds: f64) -> SwarmReport {
        let (c, now) = (&self.counters, self.mark());
        let mut lat: Vec<f64> = c
            .latencies_us
            .lock()
            .map(|l| l[from.latencies.min(l.len())..].to_vec())
            .unwrap_or_default()
            .into_iter()
            .map(|us| us as f64 / 1e3)
            .collect();
        lat.sort_unstable_by(f64::total_cmp);
        let q = |p: f64| {
            if lat.is_empty() {
                0.0
            } else {
                buoy_base::stats::quantile_sorted(&lat, p)
            }
        };
        let per_s = |a: u64, b: u64| (b - a) as f64 / seconds.max(1e-9);
        SwarmReport {
            actors: self.actors,
            watching: c.watching.load(Ordering::Relaxed),
            versions_received: now.versions - from.versions,
            policy_bytes_per_s: per_s(from.policy_bytes, now.policy_bytes),
            delivery_p50_ms: q(0.5),
            delivery_p99_ms: q(0.99),
            delivery_max_ms: lat.last().copied().unwrap_or(0.0),
            reports_per_s: per_s(from.reports_ok, now.reports_ok),
            rows_inserted_per_s: per_s(from.rows_inserted, now.rows_inserted),
            insert_errors: c.insert_errors.load(Ordering::Relaxed),
            refused: c.refused.lock().map(|r| r.clone()).unwrap_or_default(),
            first_error: c.first_error.lock().ok().and_then(|f| f.clone()),
        }
    }

    /// Stops every actor (each closes its streams) and waits for them, at most `timeout`.
    pub async fn stop(self, timeout: Duration) {
        let _ = self.stop.send(true);
        let all = futures_join(self.tasks);
        let _ = tokio::time::timeout(timeout, all).await;
    }
}

async fn futures_join(tasks: Vec<JoinHandle<()>>) {
    for t in tasks {
        let _ = t.await;
    }
}

/// One lightweight actor until `stopped`: keeps a `Watch` open (reopening it after an error),
/// reports every `report_every`, inserts at its row rate.
async fn one_actor(
    id: u64,
    mut policy: wire::policy_client::PolicyClient<buoy_net::channel::AuthChannel>,
    replay: Option<ReplayClient>,
    opts: &SwarmOptions,
    c: &Counters,
    mut stopped: watch::Receiver<bool>,
) {
    let mut writer = replay.as_ref().map(|r| r.writer(id, 2));
    let rows = batch(opts.obs_dim, opts.batch_rows.max(1), id);
    let insert_every = Duration::from_secs_f64(
        (opts.batch_rows.max(1) as f64 / opts.rows_per_s.max(1e-9)).min(3600.0),
    );
    // Spread the actors' ticks so that a thousand do not report in the same millisecond.
    let phase = Duration::from_micros(id.wrapping_mul(0x9E37_79B9) % 1_000_000);
    let start = tokio::time::Instant::now() + phase;
    let mut report_tick = tokio::time::interval_at(start + opts.report_every, opts.report_every);
    let mut insert_tick = tokio::time::interval_at(start, insert_every);
    report_tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    insert_tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let (mut version, mut pending_latencies) = (0u64, Vec::<u64>::new());
    let mut stream: Option<tonic::Streaming<wire::PolicyWeights>> = None;
    let steps_per_report = (opts.rows_per_s * opts.report_every.as_secs_f64()) as u64;
    loop {
        if stream.is_none() {
            tokio::select! {
                _ = stopped.changed() => break,
                r = policy.watch(wire::WatchPolicyRequest { after_version: version }) => match r {
                    Ok(s) => {
                        stream = Some(s.into_inner());
                        c.watching.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(status) => {
                        c.refuse("Watch", &status);
                        tokio::time::sleep(Duration::from_millis(500)).await;
                        continue;
                    }
                },
            }
        }
        let Some(s) = stream.as_mut() else { continue };
        tokio::select! {
            _ = stopped.changed() => break,
            m = s.message() => match m {
                Ok(Some(w)) => {
                    let lag = unix_us().saturating_sub(w.published_unix_us);
                    version = version.max(w.version);
                    c.versions.fetch_add(1, Ordering::Relaxed);
                    c.policy_bytes.fetch_add(w.safetensors.len() as u64, Ordering::Relaxed);
                    if let Ok(mut l) = c.latencies_us.lock() {
                        l.push(lag);
                    }
                    pending_latencies.push(lag);
                }
                other => {
                    if let Err(status) = other {
                        c.refuse("Watch", &status);
                    }
                    stream = None;
                    c.watching.fetch_sub(1, Ordering::Relaxed);
                }
            },
            _ = report_tick.tick() => {
                let report = wire::EpisodeReport {
                    actor_id: id,
                    episodes: Vec::new(),
                    env_steps: steps_per_report,
                    policy_version: version,
                    adoption_latency_us: std::mem::take(&mut pending_latencies),
                };
                match policy.report_episodes(report).await {
                    Ok(_) => { c.reports_ok.fetch_add(1, Ordering::Relaxed); }
                    Err(status) => c.refuse("ReportEpisodes", &status),
                }
            }
            _ = insert_tick.tick(), if writer.is_some() => {
                if let Some(w) = writer.as_mut() {
                    match w.send(&rows).await {
                        Ok(acks) => {
                            let n: u64 = acks.iter().map(|a| u64::from(a.items)).sum();
                            c.rows_inserted.fetch_add(n, Ordering::Relaxed);
                        }
                        Err(e) => {
                            c.insert_errors.fetch_add(1, Ordering::Relaxed);
                            match &e {
                                buoy_replay_client::ReplayClientError::Rpc { status, .. } => {
                                    c.refuse("Insert", status);
                                    c.remember(&e);
                                }
                                other => c.remember(other),
                            }
                        }
                    }
                }
            }
        }
    }
    if stream.is_some() {
        c.watching.fetch_sub(1, Ordering::Relaxed);
    }
    if let Some(mut w) = writer {
        let _ = tokio::time::timeout(Duration::from_secs(2), w.flush()).await;
    }
}
