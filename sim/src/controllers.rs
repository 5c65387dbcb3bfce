//! Scripted reference controllers: the yardstick for learned policies.
//!
//! All see only the 11-value observation; `greedy` and `mpc` know the buoy's dynamics exactly
//! (the environment's own particle model, walls included) and predict the robot at constant
//! velocity.

use std::fmt;
use std::str::FromStr;

use rand_core::{RngCore, SeedableRng};
use rand_pcg::Pcg64;

use crate::SimError;
use crate::config::{EnvConfig, NUM_ACTIONS};
use crate::env::Observation;
use crate::particle::{ACTION_DIRS, Particle, ParticleParams};

/// Chooses a buoy action from an observation.
pub trait Controller: Send {
    /// The action (0..5) for observation `obs`.
    fn act(&mut self, obs: &Observation) -> u32;
}

/// Which scripted controller.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ControllerKind {
    /// Uniformly random actions.
    Random,
    /// Coast-predicting bang-bang.
    Greedy,
    /// Exhaustive receding-horizon search (branch and bound).
    Mpc,
}

impl ControllerKind {
    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Random => "random",
            Self::Greedy => "greedy",
            Self::Mpc => "mpc",
        }
    }

    /// Builds the controller; `seed` feeds `random` only.
    pub fn build(self, cfg: &EnvConfig, seed: u64) -> Box<dyn Controller> {
        match self {
            Self::Random => Box::new(RandomController::new(seed)),
            Self::Greedy => Box::new(GreedyController::new(cfg)),
            Self::Mpc => Box::new(MpcController::new(cfg, MpcController::DEFAULT_HORIZON)),
        }
    }
}

impl fmt::Display for ControllerKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for ControllerKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        [Self::Random, Self::Greedy, Self::Mpc]
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| format!("unknown controller `{s}` (expected random, greedy or mpc)"))
    }
}

/// Uniformly random actions from its own seeded stream.
#[derive(Clone, Debug)]
pub struct RandomController {
    rng: Pcg64,
}

impl RandomController {
    /// A random controller seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        Self {
            rng: Pcg64::seed_from_u64(seed),
        }
    }
}

impl Controller for RandomController {
    fn act(&mut self, _obs: &Observation) -> u32 {
        (self.rng.next_u64() % NUM_ACTIONS as u64) as u32
    }
}

fn buoy_of(obs: &Observation) -> Particle {
    Particle {
        p: [obs[0], obs[1]],
        v: [obs[5], obs[6]],
    }
}

/// Coast-predicting bang-bang: for each action, one step with it and then coasting with
/// action 0 until rest, whose stopping point is p₁ + v₁·dt·(1 − d)/d in closed form (walls
/// ignored while coasting). The robot is predicted at constant velocity over the same time
/// (one step plus the coast), so a buoy already moving with the robot sees zero error. The
/// action whose stopping point is nearest wins; ties go to the lowest index.
#[derive(Clone, Debug)]
pub struct GreedyController {
    buoy: ParticleParams,
    coast_s: f64,
    dt_s: f64,
}

impl GreedyController {
    /// A greedy controller for the buoy dynamics of `cfg`.
    pub fn new(cfg: &EnvConfig) -> Self {
        let d = cfg.damping;
        let coast_s = if d > 0.0 {
            cfg.dt_s * (1.0 - d) / d
        } else {
            0.0
        };
        Self {
            buoy: ParticleParams::buoy(cfg),
            coast_s,
            dt_s: cfg.dt_s,
        }
    }
}

impl Controller for GreedyController {
    fn act(&mut self, obs: &Observation) -> u32 {
        let horizon = self.dt_s + self.coast_s;
        let target = [obs[2] + obs[7] * horizon, obs[3] + obs[8] * horizon];
        let mut best = (f64::INFINITY, 0);
        for (a, dir) in ACTION_DIRS.iter().enumerate() {
            let mut b = buoy_of(obs);
            b.integrate(*dir, &self.buoy);
            let dx = b.p[0] + b.v[0] * self.coast_s - target[0];
            let dy = b.p[1] + b.v[1] * self.coast_s - target[1];
            let d2 = dx * dx + dy * dy;
            if d2 < best.0 {
                best = (d2, a as u32);
            }
        }
        best.1
    }
}

/// Receding-horizon search over all 5^H action sequences: cost of a sequence = Σ_{k=1..H} of
/// the distance between the predicted buoy and the robot extrapolated at constant velocity,
/// r + k·dt·v_r. The first action of the cheapest sequence is applied; ties go to the
/// lexicographically lowest sequence.
///
/// Depth-first branch and bound returns exactly the exhaustive search's answer: a subtree is
/// cut only when its cost so far plus an admissible bound on the rest (the distance can close
/// by at most (v_max + ‖v_r‖)·dt per step) cannot beat the best sequence found, so the visit
/// order and the strict comparison keep the exhaustive tie-breaking. Worst case 5^H leaves;
/// typically a few thousand nodes per decision at H = 8.
#[derive(Clone, Debug)]
pub struct MpcController {
    buoy: ParticleParams,
    horizon: usize,
    dt_s: f64,
    /// The water velocity its model integrates the buoy in (units/s; zero: still water).
    water: [f64; 2],
}

struct Search {
    target: [f64; 2],
    target_v: [f64; 2],
    closing_per_step: f64,
    best_cost: f64,
    best_first: u32,
}

impl MpcController {
    /// The spec's reference horizon (≈ 0.017 / 0.015 path tracking error).
    pub const DEFAULT_HORIZON: usize = 8;

    /// An MPC with the given horizon (clamped to 1..=12), planning in still water.
    pub fn new(cfg: &EnvConfig, horizon: usize) -> Self {
        Self {
            buoy: ParticleParams::buoy(cfg),
            horizon: horizon.clamp(1, 12),
            dt_s: cfg.dt_s,
            water: [0.0; 2],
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

    fn expand(&self, s: &mut Search, level: usize, state: Particle, cost: f64, first: u32) {
        let kdt = level as f64 * self.dt_s;
        let tx = s.target[0] + kdt * s.target_v[0];
        let ty = s.target[1] + kdt * s.target_v[1];
        for (a, dir) in ACTION_DIRS.iter().enumerate() {
            let mut b = state;
            if self.water == [0.0; 2] {
                b.integrate(*dir, &self.buoy);
            } else {
                b.integrate_in(*dir, &self.buoy, self.water);
            }
            let (dx, dy) = (b.p[0] - tx, b.p[1] - ty);
            let dist = (dx * dx + dy * dy).sqrt();
            let c = cost + dist;
            let first = if level == 1 { a as u32 } else { first };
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
    fn act(&mut self, obs: &Observation) -> u32 {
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
        s.best_first
    }
}

/// Checks an action coming from outside (a file, the network).
pub fn check_action(action: u32) -> Result<u32, SimError> {
    if (action as usize) < NUM_ACTIONS {
        Ok(action)
    } else {
        Err(SimError::InvalidAction { action })
    }
}
