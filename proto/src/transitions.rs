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
    /// Actions of the other kind (discrete where the receiver stores continuous ones, or the
    /// reverse), or continuous ones with another number of values.
    #[error("the batch carries {got} actions, the table stores {expected}")]
    WrongActions {
        /// What the receiver stores.
        expected: ActionSpec,
        /// What the batch carries.
        got: ActionSpec,
    },
    /// A continuous action outside the unit ball (beyond f32 rounding).
    #[error("continuous action at row {row} has norm {norm}, outside the unit disc")]
    ActionOutsideDisc {
        /// Its row.
        row: usize,
        /// Its Euclidean norm.
        norm: f32,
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

/// The actions a batch carries or a receiver stores.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ActionSpec {
    /// Indices in 0..n.
    Discrete(u32),
    /// Points of the unit ball in this many dimensions, f32 each.
    Continuous(usize),
}

impl From<buoy_sim::ActionSpace> for ActionSpec {
    /// What a replay table of an environment with `space` stores: the set's indices, or the
    /// command's values.
    fn from(space: buoy_sim::ActionSpace) -> Self {
        match space {
            buoy_sim::ActionSpace::Discrete(set) => Self::Discrete(set.len() as u32),
            buoy_sim::ActionSpace::Continuous => Self::Continuous(buoy_sim::ACTION_DIM),
        }
    }
}

impl std::fmt::Display for ActionSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Discrete(0) => f.write_str("discrete"),
            Self::Discrete(n) => write!(f, "discrete (0..{n})"),
            Self::Continuous(d) => write!(f, "continuous ({d} values)"),
        }
    }
}

/// How far past the unit ball a continuous action may lie: f32 rounding of a point on its
/// edge, with room to spare.
pub const DISC_TOLERANCE: f32 = 1e-4;

/// What a receiver accepts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BatchLimits {
    /// Observation length every row must have.
    pub obs_dim: usize,
    /// The actions every row must have.
    pub actions: ActionSpec,
    /// Most rows in one batch.
    pub max_rows: usize,
}

/// A columnar batch: row i is (obs[i], action[i], reward[i], next_obs[i], terminated[i],
/// truncated[i]); `obs` and `next_obs` are row-major `[rows, obs_dim]`. Its actions are either
/// discrete (`action`, one index per row; `action_dim` 0) or continuous (`continuous_action`,
/// `[rows, action_dim]`; `action` empty).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Transitions {
    /// Observation length.
    pub obs_dim: usize,
    /// Observations, `[rows, obs_dim]`.
    pub obs: Vec<f32>,
    /// Next observations, `[rows, obs_dim]` (the final observation on truncation).
    pub next_obs: Vec<f32>,
    /// Discrete actions taken (empty in a continuous batch).
    pub action: Vec<u32>,
    /// Values per continuous action (0: the batch's actions are discrete).
    pub action_dim: usize,
    /// Continuous actions taken, `[rows, action_dim]` (empty in a discrete batch).
    pub continuous_action: Vec<f32>,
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
    /// An empty batch of discrete actions for observations of length `obs_dim`.
    pub fn with_obs_dim(obs_dim: usize) -> Self {
        Self {
            obs_dim,
            ..Self::default()
        }
    }

    /// An empty batch for observations of length `obs_dim` and actions of `actions`' kind.
    pub fn new(obs_dim: usize, actions: ActionSpec) -> Self {
        Self {
            obs_dim,
            action_dim: match actions {
                ActionSpec::Discrete(_) => 0,
                ActionSpec::Continuous(d) => d,
            },
            ..Self::default()
        }
    }

    /// Number of rows (by the `terminated` column, which every kind of batch has).
    pub fn rows(&self) -> usize {
        self.terminated.len()
    }

    /// Row `row`'s action.
    pub fn action_of(&self, row: usize) -> RowAction<'_> {
        if self.action_dim == 0 {
            RowAction::Index(self.action.get(row).copied().unwrap_or(0))
        } else {
            let d = self.action_dim;
            RowAction::Values(
                self.continuous_action
                    .get(row * d..(row + 1) * d)
                    .unwrap_or(&[]),
            )
        }
    }

    /// Row `row`'s step count (1 without a `steps` column).
    pub fn steps_of(&self, row: usize) -> u32 {
        self.steps.get(row).copied().unwrap_or(1)
    }

    /// Appends one n-step row: `reward` sums `steps` rewards and `next_obs` is that many
    /// steps on. The first such row gives earlier rows a step count of 1.
    #[allow(clippy::too_many_arguments)]
    pub fn push_steps<'a>(
        &mut self,
        obs: &[f32],
        action: impl Into<RowAction<'a>>,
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

    /// Appends one row. `obs` and `next_obs` must have `obs_dim` values and the action must be
    /// of the batch's kind (checked by [`Transitions::validate`], not here).
    pub fn push<'a>(
        &mut self,
        obs: &[f32],
        action: impl Into<RowAction<'a>>,
        reward: f32,
        next_obs: &[f32],
        terminated: bool,
        truncated: bool,
    ) {
        self.obs.extend_from_slice(obs);
        self.next_obs.extend_from_slice(next_obs);
        match action.into() {
            RowAction::Index(a) => self.action.push(a),
            RowAction::Values(v) => self.continuous_action.extend_from_slice(v),
        }
        self.reward.push(reward);
        self.terminated.push(terminated);
        self.truncated.push(truncated);
        if !self.steps.is_empty() {
            self.steps.push(1);
        }
    }

    /// The kind of actions the batch carries.
    pub fn action_spec(&self, num_actions: u32) -> ActionSpec {
        match self.action_dim {
            0 => ActionSpec::Discrete(num_actions),
            d => ActionSpec::Continuous(d),
        }
    }

    /// Checks the whole batch against `limits`: shape, finiteness, action kind and range, size.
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
        self.validate_actions(limits.actions)
    }

    /// The action columns against `spec`: the kind, the shape, and every value (an index in
    /// range; a finite point of the unit ball, within [`DISC_TOLERANCE`]).
    fn validate_actions(&self, spec: ActionSpec) -> Result<(), ProtoError> {
        let rows = self.rows();
        match spec {
            ActionSpec::Discrete(n) => {
                if self.action_dim != 0 {
                    return Err(ProtoError::WrongActions {
                        expected: spec,
                        got: ActionSpec::Continuous(self.action_dim),
                    });
                }
                let column = ("action", self.action.len(), rows);
                let extra = ("continuous_action", self.continuous_action.len(), 0);
                for (column, got, expected) in [column, extra] {
                    if got != expected {
                        return Err(ProtoError::Ragged {
                            column,
                            expected,
                            got,
                        });
                    }
                }
                if let Some(row) = self.action.iter().position(|&a| a >= n) {
                    return Err(ProtoError::ActionOutOfRange {
                        action: self.action[row],
                        row,
                        num_actions: n,
                    });
                }
            }
            ActionSpec::Continuous(d) => {
                if self.action_dim != d {
                    return Err(ProtoError::WrongActions {
                        expected: spec,
                        got: self.action_spec(0),
                    });
                }
                let column = ("continuous_action", self.continuous_action.len(), rows * d);
                let extra = ("action", self.action.len(), 0);
                for (column, got, expected) in [column, extra] {
                    if got != expected {
                        return Err(ProtoError::Ragged {
                            column,
                            expected,
                            got,
                        });
                    }
                }
                for (row, a) in self.continuous_action.chunks_exact(d).enumerate() {
                    if a.iter().any(|v| !v.is_finite()) {
                        return Err(ProtoError::NonFinite {
                            column: "continuous_action",
                            row,
                        });
                    }
                    let norm = a.iter().map(|v| v * v).sum::<f32>().sqrt();
                    if norm > 1.0 + DISC_TOLERANCE {
                        return Err(ProtoError::ActionOutsideDisc { row, norm });
                    }
                }
            }
        }
        Ok(())
    }
}

/// One row's action as [`Transitions::push`] takes it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RowAction<'a> {
    /// A discrete action's index.
    Index(u32),
    /// A continuous action's values.
    Values(&'a [f32]),
}

impl From<u32> for RowAction<'_> {
    fn from(a: u32) -> Self {
        Self::Index(a)
    }
}

impl<'a> From<&'a [f32]> for RowAction<'a> {
    fn from(v: &'a [f32]) -> Self {
        Self::Values(v)
    }
}

impl<'a, const N: usize> From<&'a [f32; N]> for RowAction<'a> {
    fn from(v: &'a [f32; N]) -> Self {
        Self::Values(v)
    }
}

impl TryFrom<wire::TransitionBatch> for Transitions {
    type Error = ProtoError;

    /// Decodes the float columns; shape problems that the byte lengths reveal are reported
    /// here, the rest by [`Transitions::validate`].
    fn try_from(b: wire::TransitionBatch) -> Result<Self, Self::Error> {
        let obs_dim = b.obs_dim as usize;
        for (column, bytes) in [
            ("obs", &b.obs),
            ("next_obs", &b.next_obs),
            ("continuous_action", &b.continuous_action),
        ] {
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
            action_dim: b.action_dim as usize,
            continuous_action: f32_from_le(&b.continuous_action),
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
            action_dim: t.action_dim as u32,
            continuous_action: f32_to_le(&t.continuous_action),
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
        actions: ActionSpec::Discrete(5),
        max_rows: 4,
    };

    const CONTINUOUS: BatchLimits = BatchLimits {
        obs_dim: 3,
        actions: ActionSpec::Continuous(2),
        max_rows: 4,
    };

    fn continuous(rows: usize) -> Transitions {
        let mut t = Transitions::new(3, ActionSpec::Continuous(2));
        for i in 0..rows {
            let f = i as f32;
            t.push(&[f; 3], &[0.6, -0.8 + 0.1 * f], 0.5, &[f; 3], false, false);
        }
        t
    }

    #[test]
    fn continuous_batches_round_trip_and_are_checked_value_by_value() {
        let t = continuous(3);
        let w = wire::TransitionBatch::from(&t);
        assert_eq!((w.action_dim, w.continuous_action.len()), (2, 3 * 2 * 4));
        assert!(w.action.is_empty());
        let back = Transitions::try_from(w).expect("decodes");
        assert_eq!(back, t);
        assert_eq!(back.validate(&CONTINUOUS), Ok(()));
        assert_eq!(back.action_of(1), RowAction::Values(&[0.6, -0.7]));
        let check = |t: Transitions| t.validate(&CONTINUOUS).expect_err("refused");
        let mut bad = continuous(2);
        bad.continuous_action[3] = f32::NAN;
        assert_eq!(
            check(bad),
            ProtoError::NonFinite {
                column: "continuous_action",
                row: 1
            }
        );
        let mut bad = continuous(2);
        bad.continuous_action[2] = f32::NEG_INFINITY;
        assert!(matches!(check(bad), ProtoError::NonFinite { row: 1, .. }));
        let mut bad = continuous(2);
        bad.continuous_action[0] = 0.61;
        assert!(matches!(
            check(bad),
            ProtoError::ActionOutsideDisc { row: 0, .. }
        ));
        // On the edge, as f32 rounds it: accepted.
        let mut edge = continuous(1);
        edge.continuous_action = vec![0.6, 0.8];
        assert_eq!(edge.validate(&CONTINUOUS), Ok(()));
        let mut bad = continuous(2);
        bad.continuous_action.pop();
        assert!(matches!(
            check(bad),
            ProtoError::Ragged {
                column: "continuous_action",
                ..
            }
        ));
        assert_eq!(
            check(batch(2)),
            ProtoError::WrongActions {
                expected: ActionSpec::Continuous(2),
                got: ActionSpec::Discrete(0)
            }
        );
        assert_eq!(
            continuous(2).validate(&LIMITS),
            Err(ProtoError::WrongActions {
                expected: ActionSpec::Discrete(5),
                got: ActionSpec::Continuous(2)
            })
        );
        let mut three = Transitions::new(3, ActionSpec::Continuous(3));
        three.push(&[0.0; 3], &[0.0; 3], 0.0, &[0.0; 3], false, false);
        assert!(matches!(check(three), ProtoError::WrongActions { .. }));
    }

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
