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
}

/// Episodes kept for the status view.
const RECENT_EPISODES: usize = 1000;
/// Episodes held for the training thread at most (older ones are dropped from the queue; the
/// counters still count them).
const PENDING_EPISODES: usize = 100_000;

impl PolicyHub {
    /// A hub with nothing published; `env_steps` and `episodes` continue a resumed run's counts.
    pub fn new(env_steps: u64, episodes: u64) -> Arc<Self> {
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
        })
    }

    /// Starts the status of a resumed run at its checkpoint: `updates` done and `version`
    /// published, so what the service reports never goes back.
    pub fn resume_at(&self, updates: u64, version: u64) {
        self.base_version.store(version, Ordering::Relaxed);
        if let Ok(mut s) = self.status.lock() {
            s.updates = s.updates.max(updates);
        }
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

    fn record(&self, report: wire::EpisodeReport) {
        self.env_steps
            .fetch_add(report.env_steps, Ordering::Relaxed);
        if let Ok(mut a) = self.actors.lock() {
            let seen = a.entry(report.actor_id).or_insert(ActorSeen {
                policy_version: 0,
                env_steps: 0,
                episodes: 0,
                at: std::time::Instant::now(),
            });
            seen.policy_version = report.policy_version;
            seen.env_steps += report.env_steps;
            seen.episodes += report.episodes.len() as u64;
            seen.at = std::time::Instant::now();
        }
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
    /// A service over `hub`; `Get` waits at most `default_timeout` unless the request says.
    pub fn new(hub: Arc<PolicyHub>, default_timeout: Duration) -> Self {
        Self {
            hub,
            default_timeout,
        }
    }
}

type WatchStream =
    Pin<Box<dyn tokio_stream::Stream<Item = Result<wire::PolicyWeights, Status>> + Send>>;

/// Episodes accepted in one report at most.
pub const MAX_REPORT_EPISODES: usize = 100_000;

fn check_stats(s: &wire::EpisodeStats) -> Result<(), Status> {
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
        };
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
        let mut rx = self.hub.current.subscribe();
        let mut closing = self.hub.closing.subscribe();
        let (tx, out) = tokio::sync::mpsc::channel(2);
        tokio::spawn(async move {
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
        let report = req.into_inner();
        if report.episodes.len() > MAX_REPORT_EPISODES {
            return Err(Status::invalid_argument(format!(
                "at most {MAX_REPORT_EPISODES} episodes per report"
            )));
        }
        for s in &report.episodes {
            check_stats(s)?;
        }
        self.hub.record(report);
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
            policy_version: self
                .hub
                .current()
                .map_or(self.hub.base_version.load(Ordering::Relaxed), |p| p.version),
            env_steps: self.hub.env_steps(),
            episodes: self.hub.episodes(),
            alpha: s.alpha,
            last_path1_error: p1,
            last_path2_error: p2,
            finished: self.hub.is_finished(),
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
