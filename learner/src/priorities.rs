//! Prioritized experience replay on the learner's side (Schaul et al. 2016): the importance
//! weights of a sampled batch, with β annealed from its start value to 1 over the run, and the
//! new priorities — each item's TD error — sent back to the shard the item came from.
//!
//! Sending never blocks training: the training thread hands each batch's priorities to a
//! bounded queue ([`Priorities::submit`]); a task drains it, merges what is waiting per shard
//! and table incarnation, and sends one `UpdatePriorities` per group. A full queue or a failed
//! call drops those updates and counts them; they are never retried onto other items, and keys
//! the shard no longer holds (replaced, or from before a restart) come back as missing.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

use buoy_replay_client::ReplayClient;
use tokio::sync::mpsc;

/// The importance weights of a batch drawn with probabilities `probability` from a shard
/// holding `table_size` items: w_i = (N·P_i)^−β / max_j (N·P_j)^−β, so the largest is 1 (a
/// uniform draw gives all 1). Cost: O(rows).
pub fn importance_weights(probability: &[f64], table_size: u64, beta: f64) -> Vec<f32> {
    let n = table_size.max(1) as f64;
    let raw: Vec<f64> = probability
        .iter()
        .map(|&p| (n * p).max(f64::MIN_POSITIVE).powf(-beta))
        .collect();
    let max = raw.iter().copied().fold(0.0, f64::max);
    if !(max > 0.0 && max.is_finite()) {
        return vec![1.0; probability.len()];
    }
    raw.iter().map(|w| (w / max) as f32).collect()
}

/// β after `progress` (0 at the start, 1 at the end of the run) of linear annealing from
/// `start` to 1.
pub fn beta_at(start: f64, progress: f64) -> f64 {
    start + (1.0 - start) * progress.clamp(0.0, 1.0)
}

/// What became of the priorities the learner computed.
#[derive(Debug, Default)]
pub struct PriorityCounters {
    /// Items whose priority the shard set from a TD error.
    pub updated: AtomicU64,
    /// Items the shard no longer held (replaced, or drawn before it restarted): skipped.
    pub missing: AtomicU64,
    /// Items whose update was dropped: the queue was full or the call failed.
    pub dropped: AtomicU64,
}

impl PriorityCounters {
    /// (updated, missing, dropped).
    pub fn get(&self) -> (u64, u64, u64) {
        (
            self.updated.load(Ordering::Relaxed),
            self.missing.load(Ordering::Relaxed),
            self.dropped.load(Ordering::Relaxed),
        )
    }
}

/// One batch's new priorities for one shard.
#[derive(Debug)]
pub struct PriorityUpdate {
    /// The shard the items came from.
    pub shard: usize,
    /// Its table incarnation when they were drawn.
    pub table_epoch: u64,
    /// Their keys.
    pub keys: Vec<u64>,
    /// Their new priorities.
    pub priorities: Vec<f64>,
}

/// The training thread's end of the queue.
#[derive(Clone, Debug)]
pub struct Priorities {
    tx: mpsc::Sender<PriorityUpdate>,
    counters: Arc<PriorityCounters>,
}

impl Priorities {
    /// A queue of `capacity` batches, drained by the task [`send`] that this returns the
    /// receiving end for.
    pub fn new(capacity: usize) -> (Self, mpsc::Receiver<PriorityUpdate>) {
        let (tx, rx) = mpsc::channel(capacity.max(1));
        let counters = Arc::new(PriorityCounters::default());
        (Self { tx, counters }, rx)
    }

    /// The counters (shared with the sending task).
    pub fn counters(&self) -> &Arc<PriorityCounters> {
        &self.counters
    }

    /// Queues `update` without waiting; a full queue drops it (counted).
    pub fn submit(&self, update: PriorityUpdate) {
        let n = update.keys.len() as u64;
        if self.tx.try_send(update).is_err() {
            self.counters.dropped.fetch_add(n, Ordering::Relaxed);
        }
    }
}

/// Sends queued priority updates until every sender is gone: what is waiting is merged per
/// shard and table incarnation into one `UpdatePriorities` call each.
pub async fn send(
    client: ReplayClient,
    mut rx: mpsc::Receiver<PriorityUpdate>,
    counters: Arc<PriorityCounters>,
) {
    while let Some(first) = rx.recv().await {
        let mut groups: Vec<PriorityUpdate> = vec![first];
        while let Ok(u) = rx.try_recv() {
            match groups
                .iter_mut()
                .find(|g| g.shard == u.shard && g.table_epoch == u.table_epoch)
            {
                Some(g) => {
                    g.keys.extend(u.keys);
                    g.priorities.extend(u.priorities);
                }
                None => groups.push(u),
            }
        }
        for g in groups {
            let n = g.keys.len() as u64;
            match client
                .update_priorities(g.shard, g.table_epoch, g.keys, g.priorities)
                .await
            {
                Ok(r) => {
                    counters
                        .updated
                        .fetch_add(u64::from(r.updated), Ordering::Relaxed);
                    counters
                        .missing
                        .fetch_add(u64::from(r.missing), Ordering::Relaxed);
                }
                Err(e) => {
                    tracing::debug!(error = %buoy_base::Chain(&e), items = n, "priority update lost");
                    counters.dropped.fetch_add(n, Ordering::Relaxed);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_follow_the_formula_and_peak_at_one() {
        // N = 4, P = [0.1, 0.4], β = 0.5: raw (0.4)^-0.5 = 1.5811, (1.6)^-0.5 = 0.7906;
        // over the largest: [1, 0.5].
        let w = importance_weights(&[0.1, 0.4], 4, 0.5);
        assert!(
            (w[0] - 1.0).abs() < 1e-6 && (w[1] - 0.5).abs() < 1e-6,
            "{w:?}"
        );
        // A uniform draw (P = 1/N) weighs every row 1, whatever β.
        assert_eq!(importance_weights(&[0.25; 3], 4, 0.9), vec![1.0; 3]);
        // β = 0: no correction.
        assert_eq!(importance_weights(&[0.1, 0.4], 4, 0.0), vec![1.0; 2]);
    }

    #[test]
    fn beta_anneals_linearly_to_one() {
        assert_eq!(beta_at(0.4, 0.0), 0.4);
        assert!((beta_at(0.4, 0.5) - 0.7).abs() < 1e-12);
        assert_eq!(beta_at(0.4, 1.0), 1.0);
        assert_eq!(beta_at(0.4, 7.0), 1.0);
    }

    #[test]
    fn a_full_queue_drops_and_counts_instead_of_waiting() {
        let (p, _rx) = Priorities::new(1);
        let update = |k| PriorityUpdate {
            shard: 0,
            table_epoch: 1,
            keys: vec![k, k + 1],
            priorities: vec![1.0, 2.0],
        };
        p.submit(update(0));
        p.submit(update(2));
        assert_eq!(
            p.counters().get(),
            (0, 0, 2),
            "the second batch's two items dropped"
        );
    }
}
