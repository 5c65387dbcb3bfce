//! [`Transitions`]: a columnar batch of transitions, its validation and its wire form.

use bytes::Bytes;

use crate::wire;

/// Why a batch was refused. Each maps to `INVALID_ARGUMENT` at a service edge.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ProtoError {
    /// `obs_dim` differs from the table's.
    #[error("obs_dim is {got}, the table stores {expected}")]
    WrongObsDim {
        /// What the table stores.
        expected: usize,
        /// What the batch says.
        got: usize,
    },
    /// Columns of different lengths, or a float column whose byte length is not
    /// 4 · rows · obs_dim.
    #[error("ragged batch: column `{column}` has {got} values, expected {expected}")]
    Ragged {
        /// The offending column.
        column: &'static str,
        /// Values expected from the other columns.
        expected: usize,
        /// Values found.
        got: usize,
    },
    /// A NaN or infinite value.
    #[error("non-finite value in `{column}` at row {row}")]
    NonFinite {
        /// The offending column.
        column: &'static str,
        /// Its row.
        row: usize,
    },
    /// An action outside 0..num_actions.
    #[error("action {action} at row {row} is outside 0..{num_actions}")]
    ActionOutOfRange {
        /// The action.
        action: u32,
        /// Its row.
        row: usize,
        /// The number of actions.
        num_actions: u32,
    },
    /// More rows than the server accepts in one batch.
    #[error("batch of {rows} rows exceeds the limit of {max_rows}")]
    Oversized {
        /// Rows in the batch.
        rows: usize,
        /// The limit.
        max_rows: usize,
    },
    /// A batch with no rows.
    #[error("empty batch")]
    Empty,
    /// A batch with `obs_dim` 0.
    #[error("obs_dim must be at least 1")]
    ZeroObsDim,
    /// A row's step count outside 1..=MAX_RETURN_STEPS.
    #[error("steps {steps} at row {row} is outside 1..={max}", max = MAX_RETURN_STEPS)]
    StepsOutOfRange {
        /// The count.
        steps: u32,
        /// Its row.
        row: usize,
    },
    /// A required message field is absent.
    #[error("missing field `{0}`")]
    Missing(&'static str),
}

/// The most rewards one row may sum (an n-step return's n).
pub const MAX_RETURN_STEPS: u32 = 64;

impl From<ProtoError> for tonic::Status {
    fn from(e: ProtoError) -> Self {
        tonic::Status::invalid_argument(e.to_string())
    }
}

/// What a receiver accepts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BatchLimits {
    /// Observation length every row must have.
    pub obs_dim: usize,
    /// Actions are in 0..num_actions.
    pub num_actions: u32,
    /// Most rows in one batch.
    pub max_rows: usize,
}

/// A columnar batch: row i is (obs[i], action[i], reward[i], next_obs[i], terminated[i],
/// truncated[i]); `obs` and `next_obs` are row-major `[rows, obs_dim]`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Transitions {
    /// Observation length.
    pub obs_dim: usize,
    /// Observations, `[rows, obs_dim]`.
    pub obs: Vec<f32>,
    /// Next observations, `[rows, obs_dim]` (the final observation on truncation).
    pub next_obs: Vec<f32>,
    /// Actions taken.
    pub action: Vec<u32>,
    /// Rewards received.
    pub reward: Vec<f32>,
    /// Episode ended in a terminal state (no bootstrap).
    pub terminated: Vec<bool>,
    /// Episode was cut by the time limit (bootstrap through it).
    pub truncated: Vec<bool>,
    /// Policy version that chose the actions.
    pub policy_version: u64,
    /// Producing actor.
    pub actor_id: u64,
    /// Rewards summed into each row's reward (its next observation is that many steps on);
    /// empty: every row is one step.
    pub steps: Vec<u32>,
}

fn f32_from_le(bytes: &[u8]) -> Vec<f32> {
    bytes
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect()
}

fn f32_to_le(values: &[f32]) -> Bytes {
    let mut out = Vec::with_capacity(values.len() * 4);
    for v in values {
        out.extend_from_slice(&v.to_le_bytes());
    }
    Bytes::from(out)
}

impl Transitions {
    /// An empty batch for observations of length `obs_dim`.
    pub fn with_obs_dim(obs_dim: usize) -> Self {
        Self {
            obs_dim,
            ..Self::default()
        }
    }

    /// Number of rows (by the action column).
    pub fn rows(&self) -> usize {
        self.action.len()
    }

    /// Row `row`'s step count (1 without a `steps` column).
    pub fn steps_of(&self, row: usize) -> u32 {
        self.steps.get(row).copied().unwrap_or(1)
    }

    /// Appends one n-step row: `reward` sums `steps` rewards and `next_obs` is that many
    /// steps on. The first such row gives earlier rows a step count of 1.
    #[allow(clippy::too_many_arguments)]
    pub fn push_steps(
        &mut self,
        obs: &[f32],
        action: u32,
        reward: f32,
        next_obs: &[f32],
        terminated: bool,
        truncated: bool,
        steps: u32,
    ) {
        self.push(obs, action, reward, next_obs, terminated, truncated);
        self.steps.resize(self.rows(), 1);
        if let Some(last) = self.steps.last_mut() {
            *last = steps;
        }
    }

    /// Appends one row. `obs` and `next_obs` must have `obs_dim` values (checked by
    /// [`Transitions::validate`], not here).
    pub fn push(
        &mut self,
        obs: &[f32],
        action: u32,
        reward: f32,
        next_obs: &[f32],
        terminated: bool,
        truncated: bool,
    ) {
        self.obs.extend_from_slice(obs);
        self.next_obs.extend_from_slice(next_obs);
        self.action.push(action);
        self.reward.push(reward);
        self.terminated.push(terminated);
        self.truncated.push(truncated);
        if !self.steps.is_empty() {
            self.steps.push(1);
        }
    }

    /// Checks the whole batch against `limits`: shape, finiteness, action range, size.
    pub fn validate(&self, limits: &BatchLimits) -> Result<(), ProtoError> {
        if self.obs_dim == 0 {
            return Err(ProtoError::ZeroObsDim);
        }
        if self.obs_dim != limits.obs_dim {
            return Err(ProtoError::WrongObsDim {
                expected: limits.obs_dim,
                got: self.obs_dim,
            });
        }
        let rows = self.rows();
        if rows == 0 {
            return Err(ProtoError::Empty);
        }
        if rows > limits.max_rows {
            return Err(ProtoError::Oversized {
                rows,
                max_rows: limits.max_rows,
            });
        }
        let columns = [
            ("reward", self.reward.len()),
            ("terminated", self.terminated.len()),
            ("truncated", self.truncated.len()),
        ];
        if !self.steps.is_empty() && self.steps.len() != rows {
            return Err(ProtoError::Ragged {
                column: "steps",
                expected: rows,
                got: self.steps.len(),
            });
        }
        for (column, got) in columns {
            if got != rows {
                return Err(ProtoError::Ragged {
                    column,
                    expected: rows,
                    got,
                });
            }
        }
        for (column, m) in [("obs", &self.obs), ("next_obs", &self.next_obs)] {
            if m.len() != rows * self.obs_dim {
                return Err(ProtoError::Ragged {
                    column,
                    expected: rows * self.obs_dim,
                    got: m.len(),
                });
            }
            if let Some(i) = m.iter().position(|v| !v.is_finite()) {
                return Err(ProtoError::NonFinite {
                    column,
                    row: i / self.obs_dim,
                });
            }
        }
        if let Some(row) = self.reward.iter().position(|v| !v.is_finite()) {
            return Err(ProtoError::NonFinite {
                column: "reward",
                row,
            });
        }
        if let Some(row) = self
            .steps
            .iter()
            .position(|&k| k == 0 || k > MAX_RETURN_STEPS)
        {
            return Err(ProtoError::StepsOutOfRange {
                steps: self.steps[row],
                row,
            });
        }
        if let Some(row) = self.action.iter().position(|&a| a >= limits.num_actions) {
            return Err(ProtoError::ActionOutOfRange {
                action: self.action[row],
                row,
                num_actions: limits.num_actions,
            });
        }
        Ok(())
    }
}

impl TryFrom<wire::TransitionBatch> for Transitions {
    type Error = ProtoError;

    /// Decodes the float columns; shape problems that the byte lengths reveal are reported
    /// here, the rest by [`Transitions::validate`].
    fn try_from(b: wire::TransitionBatch) -> Result<Self, Self::Error> {
        let obs_dim = b.obs_dim as usize;
        for (column, bytes) in [("obs", &b.obs), ("next_obs", &b.next_obs)] {
            if bytes.len() % 4 != 0 {
                return Err(ProtoError::Ragged {
                    column,
                    expected: (bytes.len() / 4) * 4,
                    got: bytes.len(),
                });
            }
        }
        Ok(Self {
            obs_dim,
            obs: f32_from_le(&b.obs),
            next_obs: f32_from_le(&b.next_obs),
            action: b.action,
            reward: b.reward,
            terminated: b.terminated,
            truncated: b.truncated,
            policy_version: b.policy_version,
            actor_id: b.actor_id,
            steps: b.steps,
        })
    }
}

impl From<&Transitions> for wire::TransitionBatch {
    fn from(t: &Transitions) -> Self {
        Self {
            obs_dim: t.obs_dim as u32,
            obs: f32_to_le(&t.obs),
            next_obs: f32_to_le(&t.next_obs),
            action: t.action.clone(),
            reward: t.reward.clone(),
            terminated: t.terminated.clone(),
            truncated: t.truncated.clone(),
            policy_version: t.policy_version,
            actor_id: t.actor_id,
            steps: t.steps.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const LIMITS: BatchLimits = BatchLimits {
        obs_dim: 3,
        num_actions: 5,
        max_rows: 4,
    };

    fn batch(rows: usize) -> Transitions {
        let mut t = Transitions::with_obs_dim(3);
        for i in 0..rows {
            let f = i as f32;
            t.push(
                &[f, f + 0.5, -f],
                (i % 5) as u32,
                0.25 * f,
                &[f + 1.0, 2.0, 3.0],
                false,
                i == rows - 1,
            );
        }
        t.policy_version = 7;
        t.actor_id = 3;
        t
    }

    #[test]
    fn wire_round_trip_is_exact() {
        let t = batch(3);
        let w = wire::TransitionBatch::from(&t);
        assert_eq!(w.obs.len(), 3 * 3 * 4);
        assert_eq!(
            &w.obs[4..8],
            &0.5f32.to_le_bytes(),
            "little-endian f32, row-major"
        );
        let back = Transitions::try_from(w).expect("decodes");
        assert_eq!(back, t);
        assert!(back.validate(&LIMITS).is_ok());
    }

    #[test]
    fn n_step_rows_carry_their_step_counts_and_one_step_rows_none() {
        let mut t = batch(1);
        assert!(t.steps.is_empty(), "one-step batches have no steps column");
        t.push_steps(&[0.0; 3], 1, 2.0, &[1.0; 3], false, true, 2);
        t.push(&[0.0; 3], 2, 1.0, &[1.0; 3], false, false);
        assert_eq!(t.steps, [1, 2, 1]);
        assert_eq!((t.steps_of(0), t.steps_of(1)), (1, 2));
        let back = Transitions::try_from(wire::TransitionBatch::from(&t)).expect("decodes");
        assert_eq!(back.steps, [1, 2, 1]);
        assert!(back.validate(&LIMITS).is_ok());
    }

    #[test]
    fn every_malformation_is_named() {
        let check = |t: Transitions| t.validate(&LIMITS).expect_err("refused");
        let mut t = batch(2);
        t.obs_dim = 4;
        assert_eq!(
            check(t),
            ProtoError::WrongObsDim {
                expected: 3,
                got: 4
            }
        );
        let mut t = batch(2);
        t.reward.pop();
        assert_eq!(
            check(t),
            ProtoError::Ragged {
                column: "reward",
                expected: 2,
                got: 1
            }
        );
        let mut t = batch(2);
        t.next_obs.push(1.0);
        assert_eq!(
            check(t),
            ProtoError::Ragged {
                column: "next_obs",
                expected: 6,
                got: 7
            }
        );
        let mut t = batch(2);
        t.obs[4] = f32::NAN;
        assert_eq!(
            check(t),
            ProtoError::NonFinite {
                column: "obs",
                row: 1
            }
        );
        let mut t = batch(2);
        t.reward[0] = f32::INFINITY;
        assert_eq!(
            check(t),
            ProtoError::NonFinite {
                column: "reward",
                row: 0
            }
        );
        let mut t = batch(2);
        t.action[1] = 5;
        assert_eq!(
            check(t),
            ProtoError::ActionOutOfRange {
                action: 5,
                row: 1,
                num_actions: 5
            }
        );
        assert_eq!(
            check(batch(5)),
            ProtoError::Oversized {
                rows: 5,
                max_rows: 4
            }
        );
        assert_eq!(check(batch(0)), ProtoError::Empty);
        let mut t = batch(2);
        t.steps = vec![3];
        assert_eq!(
            check(t),
            ProtoError::Ragged {
                column: "steps",
                expected: 2,
                got: 1
            }
        );
        let mut t = batch(2);
        t.steps = vec![3, 0];
        assert_eq!(check(t), ProtoError::StepsOutOfRange { steps: 0, row: 1 });
        let mut t = batch(2);
        t.steps = vec![MAX_RETURN_STEPS + 1, 1];
        assert_eq!(
            check(t),
            ProtoError::StepsOutOfRange {
                steps: MAX_RETURN_STEPS + 1,
                row: 0
            }
        );
        let mut w = wire::TransitionBatch::from(&batch(1));
        w.obs.truncate(5);
        assert!(matches!(
            Transitions::try_from(w),
            Err(ProtoError::Ragged { column: "obs", .. })
        ));
        let status = tonic::Status::from(ProtoError::Empty);
        assert_eq!(status.code(), tonic::Code::InvalidArgument);
    }
}
