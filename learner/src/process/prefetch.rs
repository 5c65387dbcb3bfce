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

/// Streams sampled batches into `tx` until `stop`, reconnecting through replay outages.
pub(crate) async fn prefetch(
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
