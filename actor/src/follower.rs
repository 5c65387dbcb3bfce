//! The weight follower: the learner's `Watch` stream, reconnected with backoff (jitter seeded by
//! the actor id), feeding a watch channel that the stepping thread swaps from between steps;
//! and the adoption of a new version into the actor's policy.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use buoy_base::clock::unix_us;
use buoy_model::PolicyRunner;
use buoy_net::backoff::{Backoff, Jitter};
use buoy_net::channel::{AuthChannel, Channels};
use buoy_proto::{MAX_MESSAGE_BYTES, wire};
use tokio::sync::watch;

use crate::{ActorError, MAX_UNREPORTED_EPISODES, Shared};

/// The policy client: a channel to the learner, with auth.
pub(crate) type PolicyGrpc = wire::policy_client::PolicyClient<AuthChannel>;

pub(crate) fn policy_client(channels: &Channels, endpoint: &str) -> Result<PolicyGrpc, ActorError> {
    Ok(
        wire::policy_client::PolicyClient::new(channels.lazy(endpoint)?)
            .max_decoding_message_size(MAX_MESSAGE_BYTES)
            .max_encoding_message_size(MAX_MESSAGE_BYTES),
    )
}

/// Jitter purpose of the weight follower's reconnects.
const FOLLOW: u64 = 0x9E37_79B9_7F4A_7C15;

/// Follows the learner's `Watch` stream, reconnecting with backoff, until `stop`.
pub(crate) async fn follow_weights(
    mut client: PolicyGrpc,
    tx: watch::Sender<Option<Arc<wire::PolicyWeights>>>,
    shared: Arc<Shared>,
    backoff: Backoff,
    actor_id: u64,
) {
    let mut attempt = 0;
    let mut jitter = Jitter::new(FOLLOW, actor_id);
    while !shared.stop.is_triggered() {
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
                            if shared.stop.is_triggered() {
                                return;
                            }
                        }
                        Ok(Ok(None)) => break,
                        Ok(Err(s)) => {
                            // The first of a run of failures is a warning, the rest debug.
                            if attempt == 0 {
                                tracing::warn!(status = %s, "policy watch ended; reconnecting");
                            } else {
                                tracing::debug!(status = %s, "policy watch ended");
                            }
                            shared.rpc_errors.fetch_add(1, Ordering::Relaxed);
                            break;
                        }
                        Err(_) => {
                            if shared.stop.is_triggered() {
                                return;
                            }
                        }
                    }
                }
            }
            Err(s) => {
                if attempt == 0 {
                    tracing::warn!(status = %s, "policy watch failed; retrying with backoff");
                } else {
                    tracing::debug!(status = %s, "policy watch failed");
                }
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

/// The policy the stepping thread acts with, swapped to the newest published weights.
#[derive(Default)]
pub(crate) struct Follower {
    /// The policy (none until the first weights arrive).
    pub(crate) policy: Option<PolicyRunner>,
    /// Whether the learner has made an update (until then the actor acts at random).
    pub(crate) learning: bool,
}

impl Follower {
    /// Adopts the newest weights on `weights`, if new ones arrived; counts the adoption and
    /// its publish-to-adoption latency. Weights that do not load are refused and logged; a
    /// policy for another observation size ends the actor.
    pub(crate) fn adopt(
        &mut self,
        weights: &mut watch::Receiver<Option<Arc<wire::PolicyWeights>>>,
        dim: usize,
        actor_id: u64,
        shared: &Shared,
    ) -> Result<(), ActorError> {
        if !weights.has_changed().unwrap_or(false) {
            return Ok(());
        }
        let Some(w) = weights.borrow_and_update().clone() else {
            return Ok(());
        };
        self.load(&w, dim, actor_id, shared)
    }

    /// Adopts `w` (see [`Follower::adopt`]).
    pub(crate) fn load(
        &mut self,
        w: &wire::PolicyWeights,
        dim: usize,
        actor_id: u64,
        shared: &Shared,
    ) -> Result<(), ActorError> {
        // The first weights a (re)started actor gets may be old: only updates count towards
        // the adoption latency.
        let update = self.policy.is_some();
        let loaded = match self.policy.as_mut() {
            Some(p) => p.load(&w.safetensors).map(|_| ()),
            None => PolicyRunner::from_bytes(&w.safetensors).map(|p| {
                self.policy = Some(p);
            }),
        };
        if let Err(e) = loaded {
            tracing::warn!(error = %buoy_base::Chain(&e), version = w.version, "refused policy weights");
            return Ok(());
        }
        if let Some(p) = self.policy.as_ref().filter(|p| p.config().input != dim) {
            return Err(ActorError::PolicyInput {
                policy: p.config().input,
                env: dim,
            });
        }
        self.learning = w.updates > 0;
        shared.policy_updates.fetch_add(1, Ordering::Relaxed);
        shared.policy_version.store(w.version, Ordering::Relaxed);
        if update
            && w.published_unix_us > 0
            && let Ok(mut l) = shared.latencies.lock()
            && l.len() < MAX_UNREPORTED_EPISODES
        {
            l.push(unix_us().saturating_sub(w.published_unix_us));
        }
        tracing::debug!(actor = actor_id, version = w.version, "adopted policy");
        Ok(())
    }
}
