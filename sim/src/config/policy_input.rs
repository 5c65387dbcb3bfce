//! `[env.policy_input]`: how much of the recent past a policy input carries, as configured (the
//! inputs themselves are built by [`crate::policy_input`]).

use serde::{Deserialize, Serialize};

use super::{EnvConfig, OBS_DIM};

/// `[env.policy_input]`: how much of the recent past the policy input carries.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PolicyInputConfig {
    /// The last m actions, newest first: one-hot (5 values each) for discrete actions, the
    /// command on the disc (2 values) for continuous ones; all zero before the episode's first
    /// action. 0: none (the specification).
    pub previous_actions: u32,
    /// The last k observations (each as the current one is written, newest first; the
    /// episode's first observation repeated before it began). 0: none (the specification).
    pub previous_observations: u32,
    /// Four values after the observation: the robot's position relative to the buoy, ×10
    /// (so the tolerance 0.05 reads 0.5), and its velocity relative to the buoy's over the
    /// buoy's top speed — what a tracking controller acts on, which the observation holds only
    /// as differences of its values. False: none (the specification).
    pub relative: bool,
}

/// How much the relative position is magnified in the policy input.
pub const RELATIVE_POSITION_SCALE: f64 = 10.0;
/// Values `relative` adds.
pub const RELATIVE_DIM: usize = 4;

impl PolicyInputConfig {
    /// The largest count accepted for either field.
    pub const MAX: u32 = 16;

    /// Values the past adds to an input whose observation part has `observation_dim` values
    /// and whose actions take `action_width` values each.
    pub fn extra_dim(&self, observation_dim: usize, action_width: usize) -> usize {
        usize::from(self.relative) * RELATIVE_DIM
            + self.previous_actions as usize * action_width
            + self.previous_observations as usize * observation_dim
    }

    /// True when the input is the observation alone.
    pub fn is_observation_only(&self) -> bool {
        !self.relative && self.previous_actions == 0 && self.previous_observations == 0
    }
}

/// The observation part's length for `cfg` (11, or 12 with the streak).
pub(crate) fn observation_dim(cfg: &EnvConfig) -> usize {
    OBS_DIM + usize::from(cfg.obs_include_streak)
}
