//! [`MpcController`]: receding-horizon search over a finite set of pushes — a [`DiscreteSet`]
//! (the paper's five, or a finer grid of the unit disc) — exact by branch and bound.

use crate::action::{Action, ActionSpace, DiscreteSet};
use crate::config::EnvConfig;
use crate::env::Observation;
use crate::particle::{Particle, ParticleParams};

use super::{Controller, buoy_of};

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
    /// Answers with the push's index (the environment's own discrete set) or the push itself
    /// (a continuous environment).
    answers_index: bool,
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

    /// The search over the environment's own discrete set (over the paper's five when its
    /// actions are continuous, answering with them as points of the disc) with the given
    /// horizon (clamped to 1..=12), planning in still water.
    pub fn new(cfg: &EnvConfig, horizon: usize) -> Self {
        let set = cfg
            .action_space
            .discrete_set()
            .unwrap_or(&crate::action::PAPER);
        Self::over(cfg, horizon, set)
    }

    /// The search over `set`'s points: answering with indices when `set` is the environment's
    /// own action set, with the points as continuous commands otherwise.
    pub fn over(cfg: &EnvConfig, horizon: usize, set: &'static DiscreteSet) -> Self {
        Self {
            buoy: ParticleParams::buoy(cfg),
            horizon: horizon.clamp(1, 12),
            dt_s: cfg.dt_s,
            water: [0.0; 2],
            pushes: set.points(),
            answers_index: cfg.action_space == ActionSpace::Discrete(set),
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
        if self.answers_index {
            Action::Discrete(s.best_first as u32)
        } else {
            Action::Continuous(self.pushes[s.best_first])
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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

    #[test]
    fn over_its_own_finer_set_the_search_answers_with_the_index_of_the_point() {
        let grid = EnvConfig {
            action_space: ActionSpace::Discrete(&crate::action::GRID17),
            ..EnvConfig::default()
        };
        // A robot 0.3 due north of a buoy at rest: a full push north, ring 2's heading 2.
        let mut obs = [0.0; 11];
        (obs[2], obs[3]) = (0.0, 0.3);
        assert_eq!(MpcController::new(&grid, 2).act(&obs), Action::Discrete(11));
        // 0.01 away, half a push (ring 1, heading 2) lands on it in one step; a full one
        // overshoots to 0.02.
        (obs[2], obs[3]) = (0.0, 0.01);
        assert_eq!(MpcController::new(&grid, 1).act(&obs), Action::Discrete(3));
    }
}
