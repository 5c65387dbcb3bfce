//! The learner's `Policy` service: versioned weights for actors (`Get`, `Watch`), the
//! actors' episode reports, and the learner's status.
//!
//! The training thread publishes into a [`PolicyHub`]; the gRPC side only reads it, so a slow
//! or misbehaving client never holds up training.

use std::collections::VecDeque;
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use buoy_base::stats::quantile_sorted;
use buoy_net::NetError;
use buoy_proto::{MAX_MESSAGE_BYTES, wire};
use buoy_server::{GrpcOptions, serve_grpc};
use bytes::Bytes;
use tokio::net::TcpListener;
use tokio::sync::watch;
use tonic::{Request, Response, Status};

/// One published policy.
#[derive(Clone, Debug, PartialEq)]
pub struct Published {
    /// Version (1, 2, … across resumes).
    pub version: u64,
    /// Updates done when published.
    pub updates: u64,
    /// Safetensors bytes.
    pub weights: Bytes,
    /// When it was published (Unix µs; set by [`PolicyHub::publish`]).
    pub published_unix_us: u64,
}

pub use buoy_base::clock::unix_us;

/// A publication whose version is not newer than the current one.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("policy version {version} is not newer than {current}")]
pub struct StaleVersion {
    /// The version offered.
    pub version: u64,
    /// The version already published.
    pub current: u64,
}

/// What the service accepts from its clients: each bound a report or a call must keep, or it is
/// refused whole (`INVALID_ARGUMENT` naming the field, `RESOURCE_EXHAUSTED` for the tables) and
/// nothing of it is recorded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ServiceLimits {
    /// Actors in the table at most; a new actor beyond it is refused until one falls silent.
    pub max_actors: usize,
    /// An actor silent this long is forgotten (its totals stay in the learner's counters).
    pub actor_timeout: Duration,
    /// The fastest an actor can step: a report may carry at most this rate times the time since
    /// its previous report (since the learner started, for its first), plus `step_grace` of it.
    pub max_steps_per_s: u64,
    /// The allowance of steps beyond the rate, as time at that rate (an actor's backlog while
    /// the learner was away).
    pub step_grace: Duration,
    /// Open `Watch` streams at most.
    pub max_watchers: usize,
    /// The longest a `Get` waits, whatever the request asks.
    pub max_get_wait: Duration,
    /// Bytes of weights per second the periodic publishes may send to all watchers together:
    /// a publish is due only once the previous one, sent to every open `Watch`, had time to go
    /// out at this rate ([`PolicyHub::fanout_due`]).
    pub max_fanout_bytes_per_s: u64,
}

impl Default for ServiceLimits {
    fn default() -> Self {
        Self {
            max_actors: 4096,
            actor_timeout: Duration::from_secs(600),
            max_steps_per_s: 10_000_000,
            step_grace: Duration::from_secs(10),
            max_watchers: 4096,
            max_get_wait: Duration::from_secs(60),
            max_fanout_bytes_per_s: 100_000_000,
        }
    }
}

/// What the hub keeps per actor.
#[derive(Clone, Debug)]
struct ActorSeen {
    policy_version: u64,
    env_steps: u64,
    episodes: u64,
    at: std::time::Instant,
}

/// Adoption latencies kept for the percentiles.
const LATENCIES: usize = 10_000;
/// Adoption latencies accepted in one report at most (an actor adopts a version at most once).
pub const MAX_REPORT_LATENCIES: usize = 10_000;
/// The longest adoption latency a report may carry, µs (a day). Not this learner's uptime: an
/// actor whose report was due when the learner died reports its adoptions of the earlier
/// incarnation's versions to the resumed one, and its steps must not be refused with them.
pub const MAX_ADOPTION_LATENCY_US: u64 = 86_400_000_000;
/// Steps one reported episode may have at most.
pub const MAX_EPISODE_STEPS: u32 = 1_000_000;

/// One episode an actor reported.
#[derive(Clone, Debug, PartialEq)]
pub struct ReportedEpisode {
    /// The reporting actor.
    pub actor_id: u64,
    /// Its statistics.
    pub stats: wire::EpisodeStats,
}

/// The learner's status as the service reports it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StatusView {
    /// Updates done.
    pub updates: u64,
    /// Temperature.
    pub alpha: f64,
    /// Last evaluation's path errors.
    pub last_path_errors: Option<(f64, f64)>,
}

/// Shared between the training thread and the service.
#[derive(Debug)]
pub struct PolicyHub {
    current: watch::Sender<Option<Arc<Published>>>,
    recent: Mutex<VecDeque<ReportedEpisode>>,
    pending: Mutex<Vec<ReportedEpisode>>,
    env_steps: AtomicU64,
    episodes: AtomicU64,
    finished: AtomicBool,
    closing: watch::Sender<bool>,
    status: Mutex<StatusView>,
    actors: Mutex<std::collections::BTreeMap<u64, ActorSeen>>,
    latencies: Mutex<VecDeque<u64>>,
    adoptions: AtomicU64,
    /// The version a resumed run had published, reported until it publishes again.
    base_version: AtomicU64,
    limits: ServiceLimits,
    started: std::time::Instant,
    /// `Watch` streams open now.
    watchers: Arc<std::sync::atomic::AtomicUsize>,
    /// When the newest policy was published and its size in bytes.
    last_publish: Mutex<Option<(std::time::Instant, usize)>>,
    /// Periodic publishes the fan-out budget deferred.
    deferred: AtomicU64,
    /// Updates done again in this run folder (set at the start).
    updates_redone: AtomicU64,
}

/// Episodes kept for the status view.
const RECENT_EPISODES: usize = 1000;
/// Episodes held for the training thread at most (older ones are dropped from the queue; the
/// counters still count them).
const PENDING_EPISODES: usize = 100_000;

impl PolicyHub {
    /// A hub with nothing published and the default limits; `env_steps` and `episodes`
    /// continue a resumed run's counts.
    pub fn new(env_steps: u64, episodes: u64) -> Arc<Self> {
        Self::with_limits(env_steps, episodes, ServiceLimits::default())
    }

    /// [`PolicyHub::new`] whose service keeps `limits`.
    pub fn with_limits(env_steps: u64, episodes: u64, limits: ServiceLimits) -> Arc<Self> {
        Arc::new(Self {
            current: watch::channel(None).0,
            recent: Mutex::new(VecDeque::new()),
            pending: Mutex::new(Vec::new()),
            env_steps: AtomicU64::new(env_steps),
            episodes: AtomicU64::new(episodes),
            finished: AtomicBool::new(false),
            closing: watch::channel(false).0,
            status: Mutex::new(StatusView::default()),
            actors: Mutex::new(std::collections::BTreeMap::new()),
            latencies: Mutex::new(VecDeque::new()),
            adoptions: AtomicU64::new(0),
            base_version: AtomicU64::new(0),
            limits,
            started: std::time::Instant::now(),
            watchers: Arc::new(std::sync::atomic::AtomicUsize::new(0)),
            last_publish: Mutex::new(None),
            deferred: AtomicU64::new(0),
            updates_redone: AtomicU64::new(0),
        })
    }

    /// Whether a periodic publish is due under `max_fanout_bytes_per_s`: the previous policy's
    /// bytes times the open `Watch` streams, sent at that rate, take no longer than the time
    /// since it was published. A deferred publish is counted ([`PolicyHub::deferred`]). With
    /// two actors a 281 kB policy is due again after 6 ms; with a thousand, after 2.8 s. O(1).
    pub fn fanout_due(&self) -> bool {
        let Some((at, bytes)) = *self.last_publish.lock().unwrap_or_else(|p| p.into_inner()) else {
            return true;
        };
        let out = (bytes * self.watchers.load(Ordering::Relaxed)) as f64;
        let due = at.elapsed().as_secs_f64() * self.limits.max_fanout_bytes_per_s as f64 >= out;
        if !due {
            self.deferred.fetch_add(1, Ordering::Relaxed);
        }
        due
    }

    /// Periodic publishes deferred by the fan-out budget so far.
    pub fn deferred(&self) -> u64 {
        self.deferred.load(Ordering::Relaxed)
    }

    /// The newest version published (the resumed run's until this one publishes).
    fn version(&self) -> u64 {
        self.current()
            .map_or(self.base_version.load(Ordering::Relaxed), |p| p.version)
    }

    /// Checks `report` against the limits and, when it passes, records it whole; a refused
    /// report changes nothing. O(episodes + latencies + actors when the table is full).
    fn admit(&self, report: wire::EpisodeReport) -> Result<(), Status> {
        let invalid = |m: String| Err(Status::invalid_argument(m));
        let limits = &self.limits;
        if report.episodes.len() > MAX_REPORT_EPISODES {
            return invalid(format!(
                "episodes: at most {MAX_REPORT_EPISODES} per report, got {}",
                report.episodes.len()
            ));
        }
        let version = self.version();
        for s in &report.episodes {
            check_stats(s, version)?;
        }
        if report.policy_version > version {
            return invalid(format!(
                "policy_version {} is newer than the newest published, {version}",
                report.policy_version
            ));
        }
        if report.adoption_latency_us.len() > MAX_REPORT_LATENCIES {
            return invalid(format!(
                "adoption_latency_us: at most {MAX_REPORT_LATENCIES} per report, got {}",
                report.adoption_latency_us.len()
            ));
        }
        if let Some(l) = report
            .adoption_latency_us
            .iter()
            .find(|&&l| l > MAX_ADOPTION_LATENCY_US)
        {
            return invalid(format!(
                "adoption_latency_us {l} is longer than a day ({MAX_ADOPTION_LATENCY_US} µs)"
            ));
        }
        let mut actors = self
            .actors
            .lock()
            .map_err(|_| Status::internal("actor table lock poisoned"))?;
        let now = std::time::Instant::now();
        let since = actors.get(&report.actor_id).map_or(self.started, |a| a.at);
        let allowed = (now.duration_since(since) + limits.step_grace).as_secs_f64()
            * limits.max_steps_per_s as f64;
        if report.env_steps as f64 > allowed {
            return invalid(format!(
                "env_steps {} is more than one actor can have stepped since its last report                  ({allowed:.0} at {} steps/s)",
                report.env_steps, limits.max_steps_per_s
            ));
        }
        let seen_steps = actors.get(&report.actor_id).map_or(0, |a| a.env_steps);
        let (Some(total), Some(per_actor)) = (
            self.env_steps().checked_add(report.env_steps),
            seen_steps.checked_add(report.env_steps),
        ) else {
            return invalid(format!(
                "env_steps {} would overflow the step counters",
                report.env_steps
            ));
        };
        if !actors.contains_key(&report.actor_id) && actors.len() >= limits.max_actors {
            let timeout = limits.actor_timeout;
            actors.retain(|_, a| now.duration_since(a.at) < timeout);
            if actors.len() >= limits.max_actors {
                return Err(Status::resource_exhausted(format!(
                    "the learner follows at most {} actors (learner.max_actors); actor {} is refused                      until one has been silent for {} s",
                    limits.max_actors,
                    report.actor_id,
                    timeout.as_secs()
                )));
            }
        }
        let seen = actors.entry(report.actor_id).or_insert(ActorSeen {
            policy_version: 0,
            env_steps: 0,
            episodes: 0,
            at: now,
        });
        seen.policy_version = report.policy_version;
        seen.env_steps = per_actor;
        seen.episodes = seen.episodes.saturating_add(report.episodes.len() as u64);
        seen.at = now;
        drop(actors);
        self.env_steps.store(total, Ordering::Relaxed);
        self.record(report);
        Ok(())
    }

    /// Starts the status of a resumed run at its checkpoint: `updates` done and `version`
    /// published, so what the service reports never goes back.
    pub fn resume_at(&self, updates: u64, version: u64) {
        self.base_version.store(version, Ordering::Relaxed);
        if let Ok(mut s) = self.status.lock() {
            s.updates = s.updates.max(updates);
        }
    }

    /// Sets the updates done again in this run folder, reported in `Status`.
    pub fn set_updates_redone(&self, redone: u64) {
        self.updates_redone.store(redone, Ordering::Relaxed);
    }

    /// Updates done again in this run folder.
    pub fn updates_redone(&self) -> u64 {
        self.updates_redone.load(Ordering::Relaxed)
    }

    /// Publishes a new policy. Versions must grow; an older or equal one is refused.
    pub fn publish(&self, mut p: Published) -> Result<(), StaleVersion> {
        p.published_unix_us = unix_us();
        let mut result = Ok(());
        self.current.send_if_modified(|cur| match cur {
            Some(c) if c.version >= p.version => {
                result = Err(StaleVersion {
                    version: p.version,
                    current: c.version,
                });
                false
            }
            _ => {
                *cur = Some(Arc::new(p.clone()));
                true
            }
        });
        if result.is_ok() {
            *self.last_publish.lock().unwrap_or_else(|p| p.into_inner()) =
                Some((std::time::Instant::now(), p.weights.len()));
        }
        // The status's update count follows every publication, not only the logged ones.
        if result.is_ok()
            && let Ok(mut s) = self.status.lock()
        {
            s.updates = s.updates.max(p.updates);
        }
        result
    }

    /// The newest policy.
    pub fn current(&self) -> Option<Arc<Published>> {
        self.current.borrow().clone()
    }

    /// Environment steps reported so far.
    pub fn env_steps(&self) -> u64 {
        self.env_steps.load(Ordering::Relaxed)
    }

    /// Episodes reported so far.
    pub fn episodes(&self) -> u64 {
        self.episodes.load(Ordering::Relaxed)
    }

    /// Takes the episodes reported since the last call.
    pub fn take_episodes(&self) -> Vec<ReportedEpisode> {
        self.pending
            .lock()
            .map(|mut p| std::mem::take(&mut *p))
            .unwrap_or_default()
    }

    /// Updates the status view.
    pub fn set_status(&self, mut s: StatusView) {
        if let Ok(mut g) = self.status.lock() {
            s.updates = s.updates.max(g.updates);
            *g = s;
        }
    }

    /// Ends the watch streams. With `training_over`, reports are answered with `stop` so
    /// actors finish too; without (the learner is only stopping, to be resumed), actors keep
    /// their data and reconnect to the next learner.
    pub fn finish(&self, training_over: bool) {
        if training_over {
            self.finished.store(true, Ordering::SeqCst);
        }
        let _ = self.closing.send(true);
    }

    /// Whether training has finished.
    pub fn is_finished(&self) -> bool {
        self.finished.load(Ordering::SeqCst)
    }

    /// Keeps an admitted report's latencies and episodes (its steps and actor are counted by
    /// [`PolicyHub::admit`]).
    fn record(&self, report: wire::EpisodeReport) {
        if !report.adoption_latency_us.is_empty() {
            self.adoptions
                .fetch_add(report.adoption_latency_us.len() as u64, Ordering::Relaxed);
            if let Ok(mut l) = self.latencies.lock() {
                l.extend(report.adoption_latency_us.iter().copied());
                let over = l.len().saturating_sub(LATENCIES);
                l.drain(..over);
            }
        }
        self.episodes
            .fetch_add(report.episodes.len() as u64, Ordering::Relaxed);
        let eps: Vec<ReportedEpisode> = report
            .episodes
            .into_iter()
            .map(|stats| ReportedEpisode {
                actor_id: report.actor_id,
                stats,
            })
            .collect();
        if let Ok(mut r) = self.recent.lock() {
            r.extend(eps.iter().cloned());
            while r.len() > RECENT_EPISODES {
                r.pop_front();
            }
        }
        if let Ok(mut p) = self.pending.lock() {
            p.extend(eps);
            let over = p.len().saturating_sub(PENDING_EPISODES);
            p.drain(..over);
        }
    }
}

fn to_wire(p: &Published) -> wire::PolicyWeights {
    wire::PolicyWeights {
        version: p.version,
        published_unix_us: p.published_unix_us,
        safetensors: p.weights.clone(),
        updates: p.updates,
    }
}

/// The tonic service over a hub.
#[derive(Clone, Debug)]
pub struct PolicyService {
    hub: Arc<PolicyHub>,
    default_timeout: Duration,
}

impl PolicyService {
    /// A service over `hub`; `Get` waits `default_timeout` unless the request says (never more
    /// than the hub's `max_get_wait`).
    pub fn new(hub: Arc<PolicyHub>, default_timeout: Duration) -> Self {
        Self {
            hub,
            default_timeout,
        }
    }
}

/// Holds one of the hub's `Watch` slots; gives it back when the stream's task ends.
struct WatchSlot(Arc<std::sync::atomic::AtomicUsize>);

impl WatchSlot {
    /// A slot when fewer than `max` are held.
    fn take(count: &Arc<std::sync::atomic::AtomicUsize>, max: usize) -> Option<Self> {
        count
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| {
                (n < max).then_some(n + 1)
            })
            .ok()
            .map(|_| Self(count.clone()))
    }
}

impl Drop for WatchSlot {
    fn drop(&mut self) {
        self.0.fetch_sub(1, Ordering::AcqRel);
    }
}

type WatchStream =
    Pin<Box<dyn tokio_stream::Stream<Item = Result<wire::PolicyWeights, Status>> + Send>>;

/// Episodes accepted in one report at most (as many as an actor keeps unreported).
pub const MAX_REPORT_EPISODES: usize = 10_000;

/// One episode's statistics: finite, in range, of a version that exists.
fn check_stats(s: &wire::EpisodeStats, version: u64) -> Result<(), Status> {
    if s.policy_version > version {
        return Err(Status::invalid_argument(format!(
            "episodes: policy_version {} is newer than the newest published, {version}",
            s.policy_version
        )));
    }
    if s.steps > MAX_EPISODE_STEPS {
        return Err(Status::invalid_argument(format!(
            "episodes: steps {} is more than {MAX_EPISODE_STEPS}",
            s.steps
        )));
    }
    let vals = [
        s.episode_return,
        s.return_base,
        s.return_bonus,
        s.return_rope,
        s.tracking_error,
        s.settled_error,
        s.hit_rate,
    ];
    if vals.iter().any(|v| !v.is_finite()) {
        return Err(Status::invalid_argument(
            "episode statistics must be finite",
        ));
    }
    if !(0.0..=1.0).contains(&s.hit_rate) || s.tracking_error < 0.0 || s.settled_error < 0.0 {
        return Err(Status::invalid_argument(
            "hit_rate must be in [0, 1] and errors non-negative",
        ));
    }
    Ok(())
}

#[tonic::async_trait]
impl wire::policy_server::Policy for PolicyService {
    async fn get(
        &self,
        req: Request<wire::GetPolicyRequest>,
    ) -> Result<Response<wire::PolicyWeights>, Status> {
        let req = req.into_inner();
        let timeout = if req.timeout_ms == 0 {
            self.default_timeout
        } else {
            Duration::from_millis(u64::from(req.timeout_ms))
        }
        .min(self.hub.limits.max_get_wait);
        let mut rx = self.hub.current.subscribe();
        let wait = rx.wait_for(|p| {
            p.as_ref()
                .is_some_and(|p| p.version >= req.min_version.max(1))
        });
        match tokio::time::timeout(timeout, wait).await {
            Ok(Ok(p)) => match p.as_ref() {
                Some(p) => Ok(Response::new(to_wire(p))),
                None => Err(Status::internal("no policy")),
            },
            Ok(Err(_)) => Err(Status::unavailable("learner is shutting down")),
            Err(_) => Err(Status::deadline_exceeded(format!(
                "no policy version >= {} within {} ms",
                req.min_version,
                timeout.as_millis()
            ))),
        }
    }

    type WatchStream = WatchStream;

    async fn watch(
        &self,
        req: Request<wire::WatchPolicyRequest>,
    ) -> Result<Response<Self::WatchStream>, Status> {
        let mut after = req.into_inner().after_version;
        let max = self.hub.limits.max_watchers;
        let Some(slot) = WatchSlot::take(&self.hub.watchers, max) else {
            return Err(Status::resource_exhausted(format!(
                "at most {max} Watch streams are served at once (learner.max_watchers)"
            )));
        };
        let mut rx = self.hub.current.subscribe();
        let mut closing = self.hub.closing.subscribe();
        let (tx, out) = tokio::sync::mpsc::channel(2);
        tokio::spawn(async move {
            let _slot = slot;
            loop {
                let next = rx.borrow_and_update().clone();
                if let Some(p) = next
                    && p.version > after
                {
                    after = p.version;
                    if tx.send(Ok(to_wire(&p))).await.is_err() {
                        return;
                    }
                }
                if *closing.borrow() {
                    return;
                }
                tokio::select! {
                    r = rx.changed() => if r.is_err() { return },
                    _ = closing.changed() => {},
                    _ = tx.closed() => return,
                }
            }
        });
        Ok(Response::new(Box::pin(
            tokio_stream::wrappers::ReceiverStream::new(out),
        )))
    }

    async fn report_episodes(
        &self,
        req: Request<wire::EpisodeReport>,
    ) -> Result<Response<wire::EpisodeReportAck>, Status> {
        self.hub.admit(req.into_inner())?;
        Ok(Response::new(wire::EpisodeReportAck {
            env_steps_total: self.hub.env_steps(),
            stop: self.hub.is_finished(),
        }))
    }

    async fn status(
        &self,
        _req: Request<wire::LearnerStatusRequest>,
    ) -> Result<Response<wire::LearnerStatus>, Status> {
        let s = self
            .hub
            .status
            .lock()
            .map(|s| s.clone())
            .unwrap_or_default();
        let (p1, p2) = s.last_path_errors.unwrap_or((f64::NAN, f64::NAN));
        let actors = self
            .hub
            .actors
            .lock()
            .map(|a| {
                a.iter()
                    .map(|(&id, seen)| wire::ActorView {
                        actor_id: id,
                        policy_version: seen.policy_version,
                        env_steps: seen.env_steps,
                        episodes: seen.episodes,
                        last_report_ms_ago: seen.at.elapsed().as_millis() as u64,
                    })
                    .collect()
            })
            .unwrap_or_default();
        let (p50, p99) = self
            .hub
            .latencies
            .lock()
            .map(|l| {
                let mut ms: Vec<f64> = l.iter().map(|&us| us as f64 / 1000.0).collect();
                ms.sort_by(f64::total_cmp);
                (quantile_sorted(&ms, 0.5), quantile_sorted(&ms, 0.99))
            })
            .unwrap_or((f64::NAN, f64::NAN));
        Ok(Response::new(wire::LearnerStatus {
            actors,
            adoption_latency_p50_ms: p50,
            adoption_latency_p99_ms: p99,
            adoptions: self.hub.adoptions.load(Ordering::Relaxed),
            updates: s.updates,
            policy_version: self.hub.version(),
            env_steps: self.hub.env_steps(),
            episodes: self.hub.episodes(),
            alpha: s.alpha,
            last_path1_error: p1,
            last_path2_error: p2,
            finished: self.hub.is_finished(),
            updates_redone: self.hub.updates_redone(),
        }))
    }
}

/// Serves the policy service (with health, reflection, auth and TLS; see
/// [`buoy_server`]) on `listener` until `shutdown`; then the `Watch` streams end and
/// in-flight calls get the drain period to finish.
pub async fn serve(
    hub: Arc<PolicyHub>,
    listener: TcpListener,
    auth_token: Option<String>,
    tls: Option<tonic::transport::ServerTlsConfig>,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> Result<(), NetError> {
    let svc = wire::policy_server::PolicyServer::new(PolicyService::new(
        hub.clone(),
        Duration::from_secs(30),
    ))
    .max_decoding_message_size(MAX_MESSAGE_BYTES)
    .max_encoding_message_size(MAX_MESSAGE_BYTES);
    let opts = GrpcOptions {
        auth_token,
        tls,
        ..GrpcOptions::new("policy")
    };
    // Watch streams end so the graceful shutdown does not wait on them.
    serve_grpc(svc, listener, opts, shutdown, move || {
        let _ = hub.closing.send(true);
    })
    .await
}

#[cfg(test)]
mod tests {
    use super::*;

    fn policy(version: u64, bytes: usize) -> Published {
        Published {
            version,
            updates: version,
            weights: Bytes::from(vec![0u8; bytes]),
            published_unix_us: 0,
        }
    }

    #[test]
    fn the_fanout_budget_spaces_publishes_by_the_bytes_every_watcher_is_sent() {
        let limits = ServiceLimits {
            max_fanout_bytes_per_s: 1000,
            ..ServiceLimits::default()
        };
        let hub = PolicyHub::with_limits(0, 0, limits);
        assert!(hub.fanout_due(), "nothing published yet");
        hub.publish(policy(1, 100)).expect("first");
        // No watcher: nothing to send, due at once.
        assert!(hub.fanout_due());
        // Five watchers: 500 bytes at 1000 B/s take 0.5 s.
        hub.watchers.store(5, Ordering::Relaxed);
        assert!(!hub.fanout_due());
        assert_eq!(hub.deferred(), 1);
        let published = std::time::Instant::now() - Duration::from_millis(400);
        *hub.last_publish.lock().expect("lock") = Some((published, 100));
        assert!(!hub.fanout_due(), "0.4 s is not enough");
        let published = std::time::Instant::now() - Duration::from_millis(600);
        *hub.last_publish.lock().expect("lock") = Some((published, 100));
        assert!(hub.fanout_due(), "0.6 s is");
        assert_eq!(hub.deferred(), 2);
        // A refused (stale) publish leaves the budget's clock alone.
        assert!(hub.publish(policy(1, 100)).is_err());
        assert!(hub.fanout_due());
    }
}
