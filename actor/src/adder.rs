//! The adder: the stepping thread's transitions batched into `Transitions` of `insert_rows`
//! rows, handed to the insert task through a bounded queue (a full queue stops the stepping
//! instead of dropping data), and streamed to the actor's replay shard with every batch kept
//! until acknowledged.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use buoy_proto::{Transitions, wire};
use buoy_replay_client::ReplayClient;
use tokio::sync::mpsc;

use crate::{ActorError, Shared};

/// Queues `batch` for the insert task, waiting while the queue is full (the replay's rate
/// limiter holding actors to the learner's pace) unless the actor is stopping. False when the
/// insert task is gone.
pub(crate) fn hand_over(
    out: &mpsc::Sender<Transitions>,
    mut batch: Transitions,
    shared: &Shared,
) -> bool {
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

/// Moves batches from the stepping thread into the replay, retrying through outages and
/// rate-limiter waits. After a stop it tries for `DRAIN` to get the rest acknowledged.
pub(crate) async fn insert_loop(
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
