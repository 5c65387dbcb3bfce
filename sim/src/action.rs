//! [`Action`]: what the buoy is told to do, in either action space (`[env] action_space`), and
//! the one conversion from an action to the push the buoy integrates.
//!
//! - **Discrete** (the paper's): an index 0..5, pushed along [`ACTION_DIRS`] (stay, north,
//!   south, east, west).
//! - **Continuous**: a command a ∈ ℝ² taken onto the unit disc (a / ‖a‖ when ‖a‖ > 1), the push
//!   along it scaled by `buoy_accel` as a discrete push is. The strongest continuous push equals
//!   a discrete one, and the five discrete actions are points of the disc: `[0, 1]` moves the
//!   buoy exactly as action 1 does.

use crate::SimError;
use crate::config::{ACTION_DIM, ActionSpace, NUM_ACTIONS};
use crate::particle::ACTION_DIRS;

/// One buoy action.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Action {
    /// An index 0..5 of [`ACTION_DIRS`].
    Discrete(u32),
    /// An acceleration command (east, north) in units of `buoy_accel`; the environment takes it
    /// onto the unit disc.
    Continuous([f64; ACTION_DIM]),
}

impl Default for Action {
    /// Stay (discrete action 0).
    fn default() -> Self {
        Self::Discrete(0)
    }
}

impl From<u32> for Action {
    fn from(index: u32) -> Self {
        Self::Discrete(index)
    }
}

impl From<[f64; ACTION_DIM]> for Action {
    fn from(command: [f64; ACTION_DIM]) -> Self {
        Self::Continuous(command)
    }
}

impl Action {
    /// "Stay" in `space`: discrete 0 or the zero command.
    pub fn stay(space: ActionSpace) -> Self {
        match space {
            ActionSpace::Discrete => Self::Discrete(0),
            ActionSpace::Continuous => Self::Continuous([0.0; ACTION_DIM]),
        }
    }

    /// The action space it belongs to.
    pub fn space(self) -> ActionSpace {
        match self {
            Self::Discrete(_) => ActionSpace::Discrete,
            Self::Continuous(_) => ActionSpace::Continuous,
        }
    }

    /// The discrete index, if it is one.
    pub fn index(self) -> Option<u32> {
        match self {
            Self::Discrete(i) => Some(i),
            Self::Continuous(_) => None,
        }
    }

    /// The action if it belongs to `space` and is well formed (an index below 5, a finite
    /// command); else why not.
    pub fn check(self, space: ActionSpace) -> Result<Self, SimError> {
        match (self, space) {
            (Self::Discrete(i), ActionSpace::Discrete) if (i as usize) < NUM_ACTIONS => Ok(self),
            (Self::Discrete(action), ActionSpace::Discrete) => {
                Err(SimError::InvalidAction { action })
            }
            (Self::Continuous(a), ActionSpace::Continuous) if a.iter().all(|v| v.is_finite()) => {
                Ok(self)
            }
            (Self::Continuous(command), ActionSpace::Continuous) => {
                Err(SimError::NonFiniteAction { command })
            }
            (a, space) => Err(SimError::WrongActionSpace {
                expected: space.name(),
                got: a.space().name(),
            }),
        }
    }

    /// The unit-disc direction the buoy is pushed along: [`ACTION_DIRS`] for an index, the
    /// command taken onto the disc for a continuous one. The action must have passed
    /// [`Action::check`] (an index past 4 pushes nowhere).
    #[inline]
    pub fn push(self) -> [f64; 2] {
        match self {
            Self::Discrete(i) => ACTION_DIRS.get(i as usize).copied().unwrap_or([0.0; 2]),
            Self::Continuous(a) => onto_disc(a),
        }
    }
}

/// `a` taken onto the unit disc: itself when ‖a‖ ≤ 1, else a / ‖a‖.
#[inline]
pub fn onto_disc(a: [f64; 2]) -> [f64; 2] {
    let norm = a[0].hypot(a[1]);
    if norm > 1.0 {
        [a[0] / norm, a[1] / norm]
    } else {
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_five_discrete_actions_are_points_of_the_disc() {
        for (i, dir) in ACTION_DIRS.iter().enumerate() {
            assert_eq!(Action::Discrete(i as u32).push(), *dir);
            assert_eq!(Action::Continuous(*dir).push(), *dir, "action {i}");
        }
    }

    #[test]
    fn commands_outside_the_disc_are_taken_onto_its_edge() {
        assert_eq!(Action::Continuous([3.0, 4.0]).push(), [0.6, 0.8]);
        assert_eq!(Action::Continuous([0.3, -0.4]).push(), [0.3, -0.4]);
        assert_eq!(Action::Continuous([-2.0, 0.0]).push(), [-1.0, 0.0]);
    }

    #[test]
    fn an_action_of_the_other_space_or_malformed_is_refused() {
        use ActionSpace::{Continuous, Discrete};
        assert!(Action::Discrete(4).check(Discrete).is_ok());
        assert_eq!(
            Action::Discrete(5).check(Discrete),
            Err(SimError::InvalidAction { action: 5 })
        );
        assert!(Action::Continuous([9.0, -9.0]).check(Continuous).is_ok());
        assert!(matches!(
            Action::Continuous([f64::NAN, 0.0]).check(Continuous),
            Err(SimError::NonFiniteAction { .. })
        ));
        assert!(matches!(
            Action::Continuous([0.0, f64::INFINITY]).check(Continuous),
            Err(SimError::NonFiniteAction { .. })
        ));
        assert_eq!(
            Action::Discrete(1).check(Continuous),
            Err(SimError::WrongActionSpace {
                expected: "continuous",
                got: "discrete"
            })
        );
        assert_eq!(
            Action::Continuous([0.0; 2]).check(Discrete),
            Err(SimError::WrongActionSpace {
                expected: "discrete",
                got: "continuous"
            })
        );
    }
}
