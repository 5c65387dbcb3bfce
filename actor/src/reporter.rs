//! The reporter: finished-episode statistics, step counts and adoption latencies sent to the
//! learner every `report_every_ms` (kept for the next report when a report fails); the
//! learner's answer says when training is over.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use buoy_proto::wire;

use crate::follower::PolicyGrpc;
use crate::{MAX_UNREPORTED_EPISODES, Shared};

/// Sends finished-episode statistics and step counts to the learner every `every`.
pub(crate) async fn report_episodes(
    mut client: PolicyGrpc,
    actor_id: u64,
    shared: Arc<Shared>,
    every: Duration,
) {
    let mut tick = tokio::time::interval(every);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    loop {
        tick.tick().await;
        let last = shared.stop.is_triggered();
        report_once(&mut client, actor_id, &shared).await;
        if last {
            return;
        }
    }
}

/// One report of what is pending; true when the learner took it. What a failed report held
/// is kept for the next one (unless the learner refused it as invalid).
pub(crate) async fn report_once(client: &mut PolicyGrpc, actor_id: u64, shared: &Shared) -> bool {
    {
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
                if let Some(since) = shared
                    .reports_failing
                    .lock()
                    .ok()
                    .and_then(|mut f| f.take())
                {
                    tracing::info!(
                        after_s = since.elapsed().as_secs_f64(),
                        "episode reports delivered again"
                    );
                }
                if ack.into_inner().stop {
                    shared.learner_done.store(true, Ordering::Relaxed);
                    shared.stop.trigger();
                }
                true
            }
            Ok(Err(s)) if s.code() == tonic::Code::InvalidArgument => {
                // The learner refuses what this report says (this actor's own fault): sending
                // it again would be refused again, so it is dropped.
                tracing::warn!(status = %s, steps, episodes = episodes.len(), "episode report refused; dropped");
                shared.rpc_errors.fetch_add(1, Ordering::Relaxed);
                false
            }
            failed => {
                // Keep what was not delivered for the next report. The first failure of a
                // run of them is a warning (the learner or the link to it is down); the rest
                // are debug lines until one is delivered again.
                let why = match &failed {
                    Ok(Err(s)) => s.to_string(),
                    _ => "no answer within 5 s".to_string(),
                };
                let first = shared
                    .reports_failing
                    .lock()
                    .map(|mut f| {
                        let first = f.is_none();
                        f.get_or_insert_with(std::time::Instant::now);
                        first
                    })
                    .unwrap_or(false);
                if first {
                    tracing::warn!(status = %why, steps, "episode report failed; kept for the next one");
                } else {
                    tracing::debug!(status = %why, "episode report failed");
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
                false
            }
        }
    }
}
