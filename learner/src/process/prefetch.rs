//! The prefetch task: sampled batches streamed from the replay shards into the training
//! thread's bounded channel, through replay outages and rate-limiter waits.

use std::time::Duration;

use buoy_net::stop::Stop;
use buoy_replay_client::{ReplayClient, ReplayClientError, SampledBatch};
use tokio::sync::mpsc;

/// What the prefetch task hands the training thread.
pub(crate) enum Fetched {
    /// A sampled batch, with its keys and draw probabilities.
    Batch(Box<SampledBatch>),
    /// No batch within the sample timeout (the rate limiter is waiting for actors): the
    /// training thread re-checks its stop conditions.
    Idle,
    /// The replay failed for good.
    Failed(ReplayClientError),
}

/// In lockstep, when the next batch may be drawn: once the actors have reported the steps
/// after which its update falls due (they wait for that update, so the table holds exactly
/// those steps' transitions while it is drawn).
pub(crate) struct Gate {
    pub(crate) schedule: buoy_base::schedule::UpdateSchedule,
    pub(crate) hub: std::sync::Arc<crate::policy_service::PolicyHub>,
    /// The update the next batch is for.
    pub(crate) next_update: u64,
}

impl Gate {
    /// Waits until the next batch may be drawn, telling the training thread every 20 ms that
    /// none is coming yet (so it re-checks its stop conditions); false on a stop.
    async fn open(&self, stop: &Stop, tx: &mpsc::Sender<Fetched>) -> bool {
        let needed = self.schedule.steps_needed(self.next_update);
        let mut idle = tokio::time::Instant::now();
        while self.hub.env_steps() < needed {
            tokio::select! {
                _ = tokio::time::sleep(Duration::from_micros(200)) => {}
                _ = stop.wait() => return false,
            }
            if idle.elapsed() >= Duration::from_millis(20) {
                let _ = tx.try_send(Fetched::Idle);
                idle = tokio::time::Instant::now();
            }
        }
        true
    }
}

/// Draws one batch when `gate` opens, for every update in turn, until `stop` (lockstep: the
/// first shard's, one `Sample` call each).
async fn gated(
    client: ReplayClient,
    batch_size: u32,
    timeout: Duration,
    tx: mpsc::Sender<Fetched>,
    stop: Stop,
    mut gate: Gate,
) {
    while gate.open(&stop, &tx).await {
        let drawn = tokio::select! {
            b = client.sample_once(0, batch_size, timeout) => b,
            _ = stop.wait() => return,
        };
        match drawn {
            Ok(b) => {
                gate.next_update += 1;
                if tx.send(Fetched::Batch(Box::new(b))).await.is_err() {
                    return;
                }
            }
            Err(e) if e.code() == Some(tonic::Code::DeadlineExceeded) => {
                let _ = tx.try_send(Fetched::Idle);
            }
            Err(e) if e.code() == Some(tonic::Code::Unavailable) => {
                tracing::warn!(error = %buoy_base::Chain(&e), "replay unavailable; retrying");
                tokio::time::sleep(Duration::from_secs(1)).await;
            }
            Err(e) => {
                let _ = tx.send(Fetched::Failed(e)).await;
                return;
            }
        }
    }
}

/// Streams sampled batches into `tx` until `stop`, reconnecting through replay outages; with a
/// `gate`, one batch at a time, each when the gate opens.
pub(crate) async fn prefetch(
    client: ReplayClient,
    batch_size: u32,
    per_shard: usize,
    timeout: Duration,
    tx: mpsc::Sender<Fetched>,
    stop: Stop,
    gate: Option<Gate>,
) {
    if let Some(gate) = gate {
        return gated(client, batch_size, timeout, tx, stop, gate).await;
    }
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
                        tracing::warn!(error = %buoy_base::Chain(&e), "replay unavailable; retrying");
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
