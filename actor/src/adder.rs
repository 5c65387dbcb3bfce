//! The adder: the stepping thread's transitions turned into n-step rows ([`NStepAdder`], as
//! Acme's `NStepTransitionAdder`) written into the stepping agent's batch (the stepping thread,
//! `stepping.rs`, cuts it every `insert_rows` rows), each batch handed to the insert task through
//! a bounded queue (a full queue stops the stepping instead of dropping data) and streamed to
//! the actor's replay shard, kept until acknowledged.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use buoy_proto::{RowAction, Transitions, wire};
use buoy_replay_client::ReplayClient;
use buoy_sim::Action;
use tokio::sync::mpsc;

use crate::{ActorError, Shared};

/// The returns an adder writes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Returns {
    /// Rewards per row (1: one-step transitions, the paper's).
    pub n: u32,
    /// The discount γ of the sum Σ_{j<n} γ^j r_{t+j} (the learner's `sac.gamma`).
    pub gamma: f64,
}

impl Default for Returns {
    fn default() -> Self {
        Self { n: 1, gamma: 0.99 }
    }
}

/// One step waiting for the rest of its n-step window.
#[derive(Clone, Debug)]
struct Pending {
    obs: Vec<f32>,
    action: Action,
    reward: f64,
}

/// `a` as a row of the batch: its index, or its command's values as f32 (the policy's values
/// are f32 already, so nothing is rounded).
fn row_action(a: Action, values: &mut [f32; 2]) -> RowAction<'_> {
    match a {
        Action::Discrete(i) => RowAction::Index(i),
        Action::Continuous(c) => {
            *values = c.map(|v| v as f32);
            RowAction::Values(values)
        }
    }
}

/// Turns each environment's steps into n-step rows: the row of step t is (s_t, a_t,
/// Σ_{j<n} γ^j r_{t+j}, s_{t+n}), written once step t + n − 1 is seen. When an episode ends
/// first (at t + k − 1, k < n) the remaining rows are written with the k rewards they have and
/// the episode's final observation, and bootstrap with γ^k (the row's step count tells the
/// learner k); a terminated ending is carried on every such row. With n = 1 the rows are the
/// transitions themselves, with no step counts. Cost per step: O(n + obs_dim).
#[derive(Clone, Debug)]
pub struct NStepAdder {
    returns: Returns,
    /// Per environment, oldest first.
    pending: Vec<std::collections::VecDeque<Pending>>,
}

impl NStepAdder {
    /// An adder for `envs` environments.
    pub fn new(returns: Returns, envs: usize) -> Self {
        Self {
            returns,
            pending: vec![std::collections::VecDeque::new(); envs],
        }
    }

    /// Environment `env` moved from `obs` by `action`, received `reward` and arrived at
    /// `next_obs` (the final observation when the episode `terminated` or was `truncated`);
    /// every row this completes is appended to `out`.
    #[allow(clippy::too_many_arguments)]
    pub fn add(
        &mut self,
        env: usize,
        obs: &[f32],
        action: Action,
        reward: f64,
        next_obs: &[f32],
        terminated: bool,
        truncated: bool,
        out: &mut Transitions,
    ) {
        let mut values = [0f32; 2];
        if self.returns.n == 1 {
            let a = row_action(action, &mut values);
            out.push(obs, a, reward as f32, next_obs, terminated, truncated);
            return;
        }
        let gamma = self.returns.gamma;
        let q = &mut self.pending[env];
        q.push_back(Pending {
            obs: obs.to_vec(),
            action,
            reward,
        });
        let emit = |q: &std::collections::VecDeque<Pending>, out: &mut Transitions| {
            // The oldest pending step's return over everything after it, newest last.
            let ret = q.iter().rev().fold(0.0, |acc, p| p.reward + gamma * acc);
            let first = &q[0];
            let mut values = [0f32; 2];
            out.push_steps(
                &first.obs,
                row_action(first.action, &mut values),
                ret as f32,
                next_obs,
                terminated,
                truncated,
                q.len() as u32,
            );
        };
        if terminated || truncated {
            while !q.is_empty() {
                emit(q, out);
                q.pop_front();
            }
        } else if q.len() == self.returns.n as usize {
            emit(q, out);
            q.pop_front();
        }
    }
}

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
                if shared.stop.is_triggered() {
                    return true;
                }
                batch = b;
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    }
}

/// Moves batches from the stepping thread into the replay, retrying through outages and
/// rate-limiter waits. After a stop it tries for `DRAIN` to get the rest acknowledged. With
/// `settle` (lockstep) every batch is acknowledged before the next is taken.
pub(crate) async fn insert_loop(
    client: ReplayClient,
    (actor_id, max_in_flight, settle): (u64, usize, bool),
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
                    if settle && w.in_flight() > 0 {
                        sent = w.flush().await;
                        continue;
                    }
                    break;
                }
                Err(e) if e.code() == Some(tonic::Code::InvalidArgument) => {
                    return Err(ActorError::Replay(buoy_base::Chain(&e).to_string()));
                }
                Err(e) => {
                    if e.code() == Some(tonic::Code::DeadlineExceeded) {
                        // The rate limiter is holding inserts back: training is slower than
                        // acting. That is the intended backpressure.
                        tracing::debug!(error = %buoy_base::Chain(&e), "insert waited past its deadline");
                    } else {
                        tracing::warn!(error = %buoy_base::Chain(&e), "replay insert failed; retrying");
                        shared.rpc_errors.fetch_add(1, Ordering::Relaxed);
                        tokio::time::sleep(Duration::from_millis(500)).await;
                    }
                    if shared.stop.is_triggered() {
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
                tracing::debug!(error = %buoy_base::Chain(&e), pending = w.in_flight(), "final flush failed");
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Steps of one environment: observation x = t, reward r_t = t + 1 (so r = 1, 2, 3, …).
    fn feed(
        adder: &mut NStepAdder,
        env: usize,
        steps: u32,
        end: Option<bool>,
        out: &mut Transitions,
    ) {
        for t in 0..steps {
            let last = t + 1 == steps;
            let (terminated, truncated) = match end {
                Some(term) if last => (term, !term),
                _ => (false, false),
            };
            adder.add(
                env,
                &[t as f32],
                Action::Discrete(t % 5),
                f64::from(t + 1),
                &[(t + 1) as f32],
                terminated,
                truncated,
                out,
            );
        }
    }

    #[test]
    fn three_step_rows_sum_discounted_rewards_and_shorten_at_an_episode_end() {
        // γ = 0.5, n = 3, an episode of 5 steps truncated at its end:
        // row 0: r 1 + 0.5·2 + 0.25·3 = 2.75, next x 3, 3 steps;
        // row 1: 2 + 1.5 + 1 = 4.5, next 4; row 2: 3 + 2 + 1.25 = 6.25, next 5 (the final
        // observation); then the episode ends inside the window: row 3: 4 + 0.5·5 = 6.5 over
        // 2 steps, row 4: 5 over 1 step, both to the final observation.
        let mut adder = NStepAdder::new(Returns { n: 3, gamma: 0.5 }, 1);
        let mut out = Transitions::with_obs_dim(1);
        feed(&mut adder, 0, 2, None, &mut out);
        assert_eq!(out.rows(), 0, "no window is complete yet");
        let mut out = Transitions::with_obs_dim(1);
        let mut adder = NStepAdder::new(Returns { n: 3, gamma: 0.5 }, 1);
        feed(&mut adder, 0, 5, Some(false), &mut out);
        assert_eq!(out.obs, [0.0, 1.0, 2.0, 3.0, 4.0]);
        assert_eq!(out.action, [0, 1, 2, 3, 4]);
        assert_eq!(out.reward, [2.75, 4.5, 6.25, 6.5, 5.0]);
        assert_eq!(out.next_obs, [3.0, 4.0, 5.0, 5.0, 5.0]);
        assert_eq!(out.steps, [3, 3, 3, 2, 1]);
        assert_eq!(out.terminated, [false; 5]);
        assert_eq!(out.truncated, [false, false, true, true, true]);
    }

    #[test]
    fn a_terminal_step_ends_every_pending_row_without_bootstrap() {
        let mut adder = NStepAdder::new(Returns { n: 4, gamma: 0.5 }, 1);
        let mut out = Transitions::with_obs_dim(1);
        feed(&mut adder, 0, 2, Some(true), &mut out);
        // row 0: 1 + 0.5·2 over 2 steps; row 1: 2 over 1; both terminal.
        assert_eq!(out.reward, [2.0, 2.0]);
        assert_eq!(out.steps, [2, 1]);
        assert_eq!(out.terminated, [true, true]);
    }

    #[test]
    fn environments_keep_their_own_windows() {
        let mut adder = NStepAdder::new(Returns { n: 2, gamma: 1.0 }, 2);
        let mut out = Transitions::with_obs_dim(1);
        let (a, b) = (Action::Discrete(0), Action::Discrete(1));
        adder.add(0, &[0.0], a, 1.0, &[1.0], false, false, &mut out);
        adder.add(1, &[10.0], b, 100.0, &[11.0], false, false, &mut out);
        adder.add(0, &[1.0], a, 2.0, &[2.0], false, false, &mut out);
        adder.add(1, &[11.0], b, 200.0, &[12.0], false, false, &mut out);
        assert_eq!(out.obs, [0.0, 10.0]);
        assert_eq!(out.reward, [3.0, 300.0]);
        assert_eq!(out.next_obs, [2.0, 12.0]);
    }

    #[test]
    fn continuous_actions_travel_as_their_commands_in_one_and_n_step_rows() {
        let spec = buoy_proto::ActionSpec::Continuous(2);
        for n in [1, 3] {
            let mut adder = NStepAdder::new(Returns { n, gamma: 0.5 }, 1);
            let mut out = Transitions::new(1, spec);
            for t in 0..4 {
                let c = [0.25 * f64::from(t), -0.5];
                let a = Action::Continuous(c);
                adder.add(0, &[t as f32], a, 1.0, &[0.0], false, t == 3, &mut out);
            }
            assert_eq!(out.rows(), 4, "n = {n}");
            assert!(out.action.is_empty());
            assert_eq!(
                out.continuous_action,
                [0.0, -0.5, 0.25, -0.5, 0.5, -0.5, 0.75, -0.5],
                "n = {n}"
            );
            let limits = buoy_proto::BatchLimits {
                obs_dim: 1,
                actions: spec,
                max_rows: 8,
            };
            assert_eq!(out.validate(&limits), Ok(()));
        }
    }

    #[test]
    fn one_step_rows_are_the_transitions_themselves() {
        let mut adder = NStepAdder::new(Returns::default(), 1);
        let mut out = Transitions::with_obs_dim(1);
        feed(&mut adder, 0, 3, Some(false), &mut out);
        assert_eq!(out.reward, [1.0, 2.0, 3.0]);
        assert_eq!(out.next_obs, [1.0, 2.0, 3.0]);
        assert!(out.steps.is_empty(), "no step counts on the wire");
    }
}
