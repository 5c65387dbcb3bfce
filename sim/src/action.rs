//! The action set's one home: [`ActionSpace`] says which actions the buoy takes — a finite
//! [`DiscreteSet`] of pushes on the unit disc (the paper's five, or a finer grid), or the whole
//! disc — and [`Action`] is one of them. The wire's action spec, the replay's checks, the
//! policy head, the actors' exploration, the scripted controllers, the command line and the
//! Python package all derive what they need from an `ActionSpace`; adding a discrete set is
//! one line in [`DiscreteSet::ALL`].
//!
//! - **Discrete**: an index 0..n of the set's points; index 0 is always "stay". The paper's set
//!   (`discrete`) is stay, north, south, east, west ([`ACTION_DIRS`]); the grids are stay and
//!   `directions` headings from east, counter-clockwise, at `magnitudes` strengths up to a full
//!   push.
//! - **Continuous**: a command a ∈ ℝ² taken onto the unit disc (a / ‖a‖ when ‖a‖ > 1), the push
//!   along it scaled by `buoy_accel` as a discrete push is. The strongest continuous push equals
//!   a discrete one, and every discrete set's points are points of the disc: `[0, 1]` moves the
//!   buoy exactly as the paper's action 1 does.

use std::fmt;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::SimError;

/// Values of one continuous buoy action (east, north).
pub const ACTION_DIM: usize = 2;

/// The paper's action → unit direction: 0 stay, 1 north, 2 south, 3 east, 4 west.
pub const ACTION_DIRS: [[f64; 2]; 5] =
    [[0.0, 0.0], [0.0, 1.0], [0.0, -1.0], [1.0, 0.0], [-1.0, 0.0]];

/// How a discrete set's points are laid out on the disc.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Layout {
    /// The paper's five, in its order: stay, north, south, east, west.
    Paper,
    /// Stay, then `directions` headings evenly spaced from east (counter-clockwise) at each of
    /// `magnitudes` strengths evenly spaced up to a full push, the weakest ring first:
    /// 1 + directions × magnitudes points.
    Grid {
        /// Headings.
        directions: u32,
        /// Strengths per heading (1: full pushes only).
        magnitudes: u32,
    },
}

impl Layout {
    fn len(self) -> usize {
        match self {
            Self::Paper => ACTION_DIRS.len(),
            Self::Grid {
                directions,
                magnitudes,
            } => 1 + (directions * magnitudes) as usize,
        }
    }

    /// Point `i`, or none past the end. A grid's point is r·(cos θ, sin θ), computed each
    /// time (tens of nanoseconds; the environment keeps its set's points in a table).
    fn point(self, i: usize) -> Option<[f64; 2]> {
        match self {
            Self::Paper => ACTION_DIRS.get(i).copied(),
            Self::Grid {
                directions,
                magnitudes,
            } => {
                if i == 0 {
                    return Some([0.0; 2]);
                }
                if i >= self.len() {
                    return None;
                }
                let k = (i - 1) as u32;
                let r = f64::from(k / directions + 1) / f64::from(magnitudes);
                let theta =
                    std::f64::consts::TAU * f64::from(k % directions) / f64::from(directions);
                Some([r * theta.cos(), r * theta.sin()])
            }
        }
    }
}

/// A finite set of pushes on the unit disc: the actions of a discrete action space, index i
/// pushing along `point(i)`, index 0 staying. Sets are constants, compared by name.
#[derive(Clone, Copy)]
pub struct DiscreteSet {
    name: &'static str,
    planner: &'static str,
    summary: &'static str,
    layout: Layout,
    best_horizon: usize,
}

/// The paper's five actions: stay and a full push north, south, east or west.
pub const PAPER: DiscreteSet = DiscreteSet::new(
    "discrete",
    "mpc",
    "the paper's five: stay and a full push north, south, east or west",
    Layout::Paper,
    3,
);
/// Stay and eight full pushes (the four axes and the diagonals).
pub const GRID9: DiscreteSet = DiscreteSet::new(
    "discrete9",
    "mpc9",
    "stay and eight full pushes (the axes and the diagonals)",
    Layout::Grid {
        directions: 8,
        magnitudes: 1,
    },
    3,
);
/// Stay and eight headings at half and full push.
pub const GRID17: DiscreteSet = DiscreteSet::new(
    "discrete17",
    "mpc17",
    "stay and eight headings at half and full push",
    Layout::Grid {
        directions: 8,
        magnitudes: 2,
    },
    2,
);
/// Stay and sixteen headings at half and full push.
pub const GRID33: DiscreteSet = DiscreteSet::new(
    "discrete33",
    "mpc33",
    "stay and sixteen headings at half and full push",
    Layout::Grid {
        directions: 16,
        magnitudes: 2,
    },
    3,
);

impl DiscreteSet {
    /// Every discrete set, the paper's first. A new set is a constant above and a line here;
    /// every command, config file, controller and test that lists sets reads this.
    pub const ALL: [&'static DiscreteSet; 4] = [&PAPER, &GRID9, &GRID17, &GRID33];

    const fn new(
        name: &'static str,
        planner: &'static str,
        summary: &'static str,
        layout: Layout,
        best_horizon: usize,
    ) -> Self {
        Self {
            name,
            planner,
            summary,
            layout,
            best_horizon,
        }
    }

    /// The horizon at which the exhaustive MPC over these points tracks the held-out paths
    /// best of those measured (`docs/experiments/action-sets/report.md`).
    pub fn best_horizon(&self) -> usize {
        self.best_horizon
    }

    /// The action space's name in config files and on the command line (`discrete` is the
    /// paper's five).
    pub fn name(&self) -> &'static str {
        self.name
    }

    /// The name of the exhaustive MPC over these points (`mpc` for the paper's five).
    pub fn planner_name(&self) -> &'static str {
        self.planner
    }

    /// What the set is, in words.
    pub fn summary(&self) -> &'static str {
        self.summary
    }

    /// How its points are laid out.
    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// The push of action `i`, or none past the set's end.
    pub fn point(&self, i: usize) -> Option<[f64; 2]> {
        self.layout.point(i)
    }

    /// Every push, index 0 (stay) first.
    pub fn points(&self) -> Vec<[f64; 2]> {
        (0..self.len()).filter_map(|i| self.point(i)).collect()
    }

    /// Number of actions.
    pub fn len(&self) -> usize {
        self.layout.len()
    }

    /// Never: every set holds at least "stay".
    pub fn is_empty(&self) -> bool {
        false
    }
}

impl PartialEq for DiscreteSet {
    fn eq(&self, other: &Self) -> bool {
        self.name == other.name
    }
}

impl Eq for DiscreteSet {}

impl std::hash::Hash for DiscreteSet {
    fn hash<H: std::hash::Hasher>(&self, state: &mut H) {
        self.name.hash(state);
    }
}

impl fmt::Debug for DiscreteSet {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name)
    }
}

/// Which actions the buoy takes (`[env] action_space`, `docs/environment.md` section 3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ActionSpace {
    /// A finite set of pushes, chosen by index (the default: the paper's five).
    Discrete(&'static DiscreteSet),
    /// A 2-D acceleration command taken onto the unit disc.
    Continuous,
}

impl Default for ActionSpace {
    fn default() -> Self {
        Self::PAPER
    }
}

impl ActionSpace {
    /// The paper's five actions.
    pub const PAPER: Self = Self::Discrete(&PAPER);

    /// Every action space: the discrete sets (the paper's first), then the disc.
    pub fn all() -> impl Iterator<Item = Self> {
        DiscreteSet::ALL
            .into_iter()
            .map(Self::Discrete)
            .chain([Self::Continuous])
    }

    /// The name used in config files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Discrete(set) => set.name(),
            Self::Continuous => "continuous",
        }
    }

    /// What it is, in words.
    pub fn summary(self) -> &'static str {
        match self {
            Self::Discrete(set) => set.summary(),
            Self::Continuous => "any command on the unit disc",
        }
    }

    /// Whether actions are indices.
    pub fn is_discrete(self) -> bool {
        matches!(self, Self::Discrete(_))
    }

    /// The discrete set, if it is one.
    pub fn discrete_set(self) -> Option<&'static DiscreteSet> {
        match self {
            Self::Discrete(set) => Some(set),
            Self::Continuous => None,
        }
    }

    /// Number of discrete actions, if discrete.
    pub fn num_actions(self) -> Option<usize> {
        self.discrete_set().map(DiscreteSet::len)
    }

    /// Values one action takes in a policy input's history: n (one-hot) or 2 (the command on
    /// the disc).
    pub fn history_width(self) -> usize {
        match self {
            Self::Discrete(set) => set.len(),
            Self::Continuous => ACTION_DIM,
        }
    }

    /// "Stay": index 0 or the zero command.
    pub fn stay(self) -> Action {
        match self {
            Self::Discrete(_) => Action::Discrete(0),
            Self::Continuous => Action::Continuous([0.0; ACTION_DIM]),
        }
    }

    /// The action if it belongs to this space and is well formed (an index below n, a finite
    /// command); else why not.
    pub fn check(self, action: Action) -> Result<Action, SimError> {
        match (action, self) {
            (Action::Discrete(i), Self::Discrete(set)) if (i as usize) < set.len() => Ok(action),
            (Action::Discrete(action), Self::Discrete(set)) => Err(SimError::InvalidAction {
                action,
                num_actions: set.len() as u32,
            }),
            (Action::Continuous(a), Self::Continuous) if a.iter().all(|v| v.is_finite()) => {
                Ok(action)
            }
            (Action::Continuous(command), Self::Continuous) => {
                Err(SimError::NonFiniteAction { command })
            }
            (Action::Discrete(_), Self::Continuous) => Err(SimError::WrongActionSpace {
                expected: self.name(),
                got: "discrete",
            }),
            (Action::Continuous(_), Self::Discrete(_)) => Err(SimError::WrongActionSpace {
                expected: self.name(),
                got: "continuous",
            }),
        }
    }

    /// The unit-disc direction the buoy is pushed along: the set's point for an index, the
    /// command taken onto the disc for a continuous one. The action must have passed
    /// [`ActionSpace::check`] (an index past the set, or an action of the other kind, pushes
    /// nowhere).
    #[inline]
    pub fn push(self, action: Action) -> [f64; 2] {
        match (self, action) {
            (Self::Discrete(set), Action::Discrete(i)) => set.point(i as usize).unwrap_or([0.0; 2]),
            (Self::Continuous, Action::Continuous(a)) => onto_disc(a),
            _ => [0.0; 2],
        }
    }

    /// The action an exploration draw `u` ∈ [0, 1) (and `v` for the disc) picks uniformly:
    /// index ⌊n·u⌋, or the point of the disc at radius √u and angle 2πv.
    pub fn uniform(self, u: f64, v: f64) -> Action {
        match self {
            Self::Discrete(set) => {
                let n = set.len() as u32;
                Action::Discrete(((u * f64::from(n)) as u32).min(n - 1))
            }
            Self::Continuous => {
                let (r, theta) = (u.sqrt(), std::f64::consts::TAU * v);
                Action::Continuous([r * theta.cos(), r * theta.sin()])
            }
        }
    }
}

impl fmt::Display for ActionSpace {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for ActionSpace {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::all().find(|k| k.name() == s).ok_or_else(|| {
            let names: Vec<&str> = Self::all().map(Self::name).collect();
            format!(
                "unknown action space `{s}` (expected one of {})",
                names.join(", ")
            )
        })
    }
}

impl Serialize for ActionSpace {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for ActionSpace {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let name = String::deserialize(d)?;
        name.parse().map_err(serde::de::Error::custom)
    }
}

/// One buoy action.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Action {
    /// An index into the action space's [`DiscreteSet`].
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
    /// The discrete index, if it is one.
    pub fn index(self) -> Option<u32> {
        match self {
            Self::Discrete(i) => Some(i),
            Self::Continuous(_) => None,
        }
    }

    /// The action if it belongs to `space` and is well formed ([`ActionSpace::check`]).
    pub fn check(self, space: ActionSpace) -> Result<Self, SimError> {
        space.check(self)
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
    fn the_paper_set_is_the_five_axis_pushes_and_they_are_points_of_the_disc() {
        let paper = ActionSpace::PAPER;
        assert_eq!(paper.num_actions(), Some(5));
        for (i, dir) in ACTION_DIRS.iter().enumerate() {
            assert_eq!(paper.push(Action::Discrete(i as u32)), *dir);
            assert_eq!(ActionSpace::Continuous.push(Action::Continuous(*dir)), *dir);
        }
    }

    #[test]
    fn grids_are_stay_then_rings_from_east_counter_clockwise() {
        assert_eq!(GRID9.len(), 9);
        assert_eq!(GRID17.len(), 17);
        assert_eq!(GRID33.len(), 33);
        let p = GRID17.points();
        assert_eq!(p[0], [0.0, 0.0]);
        // Ring 1 (half push), heading 0 (east) and heading 2 (north, 90°).
        assert!((p[1][0] - 0.5).abs() < 1e-15 && p[1][1].abs() < 1e-15);
        assert!(p[3][0].abs() < 1e-15 && (p[3][1] - 0.5).abs() < 1e-15);
        // Ring 2 (full push), heading 1 (north-east).
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert!((p[10][0] - h).abs() < 1e-15 && (p[10][1] - h).abs() < 1e-15);
        for set in DiscreteSet::ALL {
            assert_eq!(set.points()[0], [0.0; 2], "{}: index 0 stays", set.name());
            for q in &set.points() {
                assert!(
                    q[0].hypot(q[1]) <= 1.0 + 1e-12,
                    "{}: on the disc",
                    set.name()
                );
            }
        }
    }

    #[test]
    fn every_space_reads_back_from_its_name_and_unknown_names_list_them_all() {
        for space in ActionSpace::all() {
            assert_eq!(space.name().parse::<ActionSpace>(), Ok(space));
        }
        let err = "discrete7".parse::<ActionSpace>().expect_err("no such set");
        assert!(err.contains("discrete, discrete9, discrete17, discrete33, continuous"));
        assert_eq!(ActionSpace::default(), ActionSpace::PAPER);
    }

    #[test]
    fn commands_outside_the_disc_are_taken_onto_its_edge() {
        let c = ActionSpace::Continuous;
        assert_eq!(c.push(Action::Continuous([3.0, 4.0])), [0.6, 0.8]);
        assert_eq!(c.push(Action::Continuous([0.3, -0.4])), [0.3, -0.4]);
        assert_eq!(c.push(Action::Continuous([-2.0, 0.0])), [-1.0, 0.0]);
    }

    #[test]
    fn uniform_draws_cover_every_index_and_stay_inside_the_disc() {
        let s = ActionSpace::Discrete(&GRID17);
        assert_eq!(s.uniform(0.0, 0.0), Action::Discrete(0));
        assert_eq!(s.uniform(0.999_999, 0.0), Action::Discrete(16));
        assert_eq!(s.uniform(0.5, 0.0), Action::Discrete(8));
        let Action::Continuous(a) = ActionSpace::Continuous.uniform(0.25, 0.25) else {
            panic!("a command")
        };
        assert!(a[0].abs() < 1e-15 && (a[1] - 0.5).abs() < 1e-15);
    }

    #[test]
    fn an_action_of_the_other_space_or_malformed_is_refused() {
        use ActionSpace::Continuous;
        let discrete = ActionSpace::PAPER;
        assert!(Action::Discrete(4).check(discrete).is_ok());
        assert_eq!(
            Action::Discrete(5).check(discrete),
            Err(SimError::InvalidAction {
                action: 5,
                num_actions: 5
            })
        );
        let grid = ActionSpace::Discrete(&GRID17);
        assert!(Action::Discrete(16).check(grid).is_ok());
        assert_eq!(
            Action::Discrete(17).check(grid),
            Err(SimError::InvalidAction {
                action: 17,
                num_actions: 17
            })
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
            Action::Continuous([0.0; 2]).check(grid),
            Err(SimError::WrongActionSpace {
                expected: "discrete17",
                got: "continuous"
            })
        );
    }
}
