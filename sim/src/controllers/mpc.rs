//! [`MpcController`]: receding-horizon search over a finite set of pushes — the paper's five
//! actions, or a finer [`ActionGrid`] of the unit disc — exact by branch and bound.

use crate::action::Action;
use crate::config::{ActionSpace, EnvConfig};
use crate::env::Observation;
use crate::particle::{ACTION_DIRS, Particle, ParticleParams};

use super::{Controller, buoy_of};

/// A grid of pushes on the unit disc: stay, then `directions` headings evenly spaced from east
/// (counter-clockwise), each at `magnitudes` evenly spaced strengths up to a full push —
/// 1 + directions × magnitudes points.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ActionGrid {
    /// Headings.
    pub directions: u32,
    /// Strengths per heading (1: full pushes only).
    pub magnitudes: u32,
}

impl ActionGrid {
    /// Stay and eight full pushes (the four axes and the diagonals).
    pub const NINE: Self = Self {
        directions: 8,
        magnitudes: 1,
    };
    /// Stay and eight headings at half and full push.
    pub const SEVENTEEN: Self = Self {
        directions: 8,
        magnitudes: 2,
    };
    /// Stay and sixteen headings at half and full push.
    pub const THIRTY_THREE: Self = Self {
        directions: 16,
        magnitudes: 2,
    };

    /// Its controller's name: `mpc<points>`.
    pub fn name(self) -> &'static str {
        match (self.directions, self.magnitudes) {
            (8, 1) => "mpc9",
            (8, 2) => "mpc17",
            (16, 2) => "mpc33",
            _ => "mpc-grid",
        }
    }

    /// The points, stay first.
    pub fn points(self) -> Vec<[f64; 2]> {
        let mut out = vec![[0.0; 2]];
        for m in 1..=self.magnitudes {
            let r = f64::from(m) / f64::from(self.magnitudes);
            for d in 0..self.directions {
                let theta = std::f64::consts::TAU * f64::from(d) / f64::from(self.directions);
                out.push([r * theta.cos(), r * theta.sin()]);
            }
        }
        out
    }
}

/// Receding-horizon search over all N^H sequences of its pushes: cost of a sequence =
/// Σ_{k=1..H} of the distance between the predicted buoy and the robot extrapolated at constant
/// velocity, r + k·dt·v_r. The first push of the cheapest sequence is applied; ties go to the
/// lexicographically lowest sequence.
///
/// Depth-first branch and bound returns exactly the exhaustive search's answer: a subtree is
/// cut only when its cost so far plus an admissible bound on the rest (the distance can close
/// by at most (v_max + ‖v_r‖)·dt per step) cannot beat the best sequence found, so the visit
/// order and the strict comparison keep the exhaustive tie-breaking. Worst case N^H leaves;
/// typically a few thousand nodes per decision for the five actions at H = 8.
#[derive(Clone, Debug)]
pub struct MpcController {
    buoy: ParticleParams,
    horizon: usize,
    dt_s: f64,
    /// The water velocity its model integrates the buoy in (units/s; zero: still water).
    water: [f64; 2],
    /// The pushes it chooses among.
    pushes: Vec<[f64; 2]>,
    /// Answers with the push's index (the five discrete actions) or the push itself.
    space: ActionSpace,
}

struct Search {
    target: [f64; 2],
    target_v: [f64; 2],
    closing_per_step: f64,
    best_cost: f64,
    best_first: usize,
}

impl MpcController {
    /// The spec's reference horizon (≈ 0.017 / 0.015 path tracking error).
    pub const DEFAULT_HORIZON: usize = 8;

    /// The search over the five actions with the given horizon (clamped to 1..=12), planning
    /// in still water; in a continuous environment it answers with the five as points of the
    /// disc.
    pub fn new(cfg: &EnvConfig, horizon: usize) -> Self {
        Self {
            buoy: ParticleParams::buoy(cfg),
            horizon: horizon.clamp(1, 12),
            dt_s: cfg.dt_s,
            water: [0.0; 2],
            pushes: ACTION_DIRS.to_vec(),
            space: cfg.action_space,
        }
    }

    /// The search over `grid`'s points, answering with continuous commands.
    pub fn on_grid(cfg: &EnvConfig, horizon: usize, grid: ActionGrid) -> Self {
        Self {
            pushes: grid.points(),
            space: ActionSpace::Continuous,
            ..Self::new(cfg, horizon)
        }
    }

    /// An MPC told the surface current: its model moves the buoy in water at `water`
    /// (units/s), as the environment does. With the true current of a world, the bound on
    /// what a controller that infers the current could reach.
    pub fn with_current(cfg: &EnvConfig, horizon: usize, water: [f64; 2]) -> Self {
        Self {
            water,
            ..Self::new(cfg, horizon)
        }
    }

    fn expand(&self, s: &mut Search, level: usize, state: Particle, cost: f64, first: usize) {
        let kdt = level as f64 * self.dt_s;
        let tx = s.target[0] + kdt * s.target_v[0];
        let ty = s.target[1] + kdt * s.target_v[1];
        for (a, dir) in self.pushes.iter().enumerate() {
            let mut b = state;
            if self.water == [0.0; 2] {
                b.integrate(*dir, &self.buoy);
            } else {
                b.integrate_in(*dir, &self.buoy, self.water);
            }
            let (dx, dy) = (b.p[0] - tx, b.p[1] - ty);
            let dist = (dx * dx + dy * dy).sqrt();
            let c = cost + dist;
            let first = if level == 1 { a } else { first };
            if level == self.horizon {
                if c < s.best_cost {
                    s.best_cost = c;
                    s.best_first = first;
                }
                continue;
            }
            let lower: f64 = (1..=self.horizon - level)
                .map(|j| (dist - j as f64 * s.closing_per_step).max(0.0))
                .sum();
            // The margin absorbs rounding in the bound; only subtrees that cannot win are cut.
            if c + lower - 1e-9 >= s.best_cost {
                continue;
            }
            self.expand(s, level + 1, b, c, first);
        }
    }
}

impl Controller for MpcController {
    fn act(&mut self, obs: &Observation) -> Action {
        let rv = [obs[7], obs[8]];
        let mut s = Search {
            target: [obs[2], obs[3]],
            target_v: rv,
            // Over the ground the buoy moves at most v_max relative to the water plus the water.
            closing_per_step: (self.buoy.vmax
                + self.water[0].hypot(self.water[1])
                + (rv[0] * rv[0] + rv[1] * rv[1]).sqrt())
                * self.dt_s,
            best_cost: f64::INFINITY,
            best_first: 0,
        };
        self.expand(&mut s, 1, buoy_of(obs), 0.0, 0);
        match self.space {
            ActionSpace::Discrete => Action::Discrete(s.best_first as u32),
            ActionSpace::Continuous => Action::Continuous(self.pushes[s.best_first]),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grids_hold_stay_and_evenly_spaced_pushes_on_the_disc() {
        let nine = ActionGrid::NINE.points();
        assert_eq!(nine.len(), 9);
        assert_eq!(nine[0], [0.0, 0.0]);
        assert_eq!(nine[1], [1.0, 0.0]);
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert!((nine[2][0] - h).abs() < 1e-15 && (nine[2][1] - h).abs() < 1e-15);
        let seventeen = ActionGrid::SEVENTEEN.points();
        assert_eq!(seventeen.len(), 17);
        assert_eq!(seventeen[1], [0.5, 0.0]);
        assert_eq!(seventeen[9], [1.0, 0.0]);
        assert_eq!(ActionGrid::THIRTY_THREE.points().len(), 33);
        for p in ActionGrid::THIRTY_THREE.points() {
            assert!(p[0].hypot(p[1]) <= 1.0 + 1e-12);
        }
    }

    #[test]
    fn in_a_continuous_world_the_five_action_search_answers_with_points_of_the_disc() {
        let discrete = EnvConfig::default();
        let continuous = EnvConfig {
            action_space: ActionSpace::Continuous,
            ..EnvConfig::default()
        };
        let mut obs = [0.0; 11];
        (obs[2], obs[3]) = (0.3, 0.0);
        let a = MpcController::new(&discrete, 3).act(&obs);
        let b = MpcController::new(&continuous, 3).act(&obs);
        assert_eq!(a, Action::Discrete(3), "east");
        assert_eq!(b, Action::Continuous([1.0, 0.0]));
    }
}
