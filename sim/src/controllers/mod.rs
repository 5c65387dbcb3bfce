//! Scripted reference controllers: the yardstick for learned policies, in every action space.
//!
//! All see only the 11-value observation; `greedy` and the MPCs know the buoy's dynamics exactly
//! (the environment's own particle model, walls included) and predict the robot at constant
//! velocity. [`ControllerKind`] is the one list: the command line, the experiments and the
//! Python package build them through it.
//!
//! | name | action space | what |
//! | --- | --- | --- |
//! | `random` | every | uniform actions (an index, or a point of the disc) |
//! | `greedy` | every | coast-predicting: the action whose stopping point is nearest the robot |
//! | `mpc` | every | exhaustive search over the environment's discrete set (the five as points of the disc when continuous) |
//! | `mpc9`, `mpc17`, `mpc33` | continuous, or that set | the same search over a finer set ([`DiscreteSet`]) |
//! | `cem` | continuous | a sampling MPC over the whole disc (cross-entropy method) |

mod cem;
mod mpc;

use std::fmt;
use std::str::FromStr;

use rand_core::{RngCore, SeedableRng};
use rand_pcg::Pcg64;

pub use cem::CemController;
pub use mpc::MpcController;

use crate::SimError;
use crate::action::{Action, ActionSpace, DiscreteSet, onto_disc};
use crate::config::EnvConfig;
use crate::env::Observation;
use crate::particle::{Particle, ParticleParams};

/// Chooses a buoy action from an observation.
pub trait Controller: Send {
    /// The action, of the action space the controller was built for, for observation `obs`.
    fn act(&mut self, obs: &Observation) -> Action;
}

/// Which scripted controller.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ControllerKind {
    /// Uniformly random actions.
    Random,
    /// Coast-predicting: bang-bang over a discrete set, or the disc's nearest point.
    Greedy,
    /// Exhaustive receding-horizon search over the environment's discrete set (the paper's
    /// five in a continuous environment).
    Mpc,
    /// The search over another discrete set's points (a continuous environment, or one whose
    /// action set it is).
    Grid(&'static DiscreteSet),
    /// Cross-entropy sampling MPC over the disc (continuous only).
    Cem,
}

impl ControllerKind {
    /// Every kind, as the command line lists them: one grid search per discrete set beyond
    /// the paper's ([`DiscreteSet::ALL`]).
    pub fn all() -> Vec<Self> {
        let grids = DiscreteSet::ALL
            .into_iter()
            .filter(|s| s.layout() != crate::action::Layout::Paper)
            .map(Self::Grid);
        [Self::Random, Self::Greedy, Self::Mpc]
            .into_iter()
            .chain(grids)
            .chain([Self::Cem])
            .collect()
    }

    /// The strongest scripted controller over `space` at its best horizon on the held-out
    /// paths (`docs/experiments/continuous/report.md` §1): CEM over the disc at horizon 2,
    /// the exhaustive search over a discrete set at its [`DiscreteSet::best_horizon`]. The fair
    /// bound a learned policy over the same actions is reported beside.
    pub fn strongest(space: ActionSpace) -> (Self, usize) {
        match space {
            ActionSpace::Continuous => (Self::Cem, CemController::DEFAULT_HORIZON),
            ActionSpace::Discrete(set) => (Self::Mpc, set.best_horizon()),
        }
    }

    /// The name used on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Random => "random",
            Self::Greedy => "greedy",
            Self::Mpc => "mpc",
            Self::Grid(g) => g.planner_name(),
            Self::Cem => "cem",
        }
    }

    /// Its planning horizon when none is given: 8 for `mpc` (the spec's reference for the
    /// five; in a finer discrete environment too, clamped by the search's cost only through
    /// branch and bound, so pass a horizon there), 3 for the grids (their trees grow as 17^H),
    /// 2 for CEM (the best of the horizons 1–10 on the paths); none for the others.
    pub fn default_horizon(self) -> usize {
        match self {
            Self::Mpc => MpcController::DEFAULT_HORIZON,
            Self::Grid(_) => 3,
            Self::Cem => CemController::DEFAULT_HORIZON,
            Self::Random | Self::Greedy => 0,
        }
    }

    /// Whether it plans over a horizon.
    pub fn plans(self) -> bool {
        self.default_horizon() > 0
    }

    /// Whether it can act in `space`.
    pub fn supports(self, space: ActionSpace) -> bool {
        match self {
            Self::Random | Self::Greedy | Self::Mpc => true,
            Self::Grid(set) => {
                space == ActionSpace::Continuous || space == ActionSpace::Discrete(set)
            }
            Self::Cem => space == ActionSpace::Continuous,
        }
    }

    /// Its name in reports: the name, with `-h<H>` for a planner at another horizon than its
    /// default.
    pub fn label(self, horizon: usize) -> String {
        if self.plans() && horizon != self.default_horizon() {
            format!("{}-h{horizon}", self.name())
        } else {
            self.name().to_string()
        }
    }

    /// `base` in the action space the controller acts in: `base` itself where it can act in
    /// it, else the continuous one (CEM, or a grid over another set, answers with points of
    /// the disc). Experiments build each controller's environment with it.
    pub fn config(self, base: &EnvConfig) -> EnvConfig {
        let mut cfg = base.clone();
        if !self.supports(cfg.action_space) {
            cfg.action_space = ActionSpace::Continuous;
        }
        cfg
    }

    /// What it is, for reports' tables: e.g. `MPC (exhaustive search over the paper's five
    /// actions, horizon 8)`.
    pub fn describe(self, horizon: usize) -> String {
        match self {
            Self::Random => "random (uniform over the actions)".into(),
            Self::Greedy => "greedy (scripted bang-bang)".into(),
            Self::Mpc => {
                format!("MPC (exhaustive search over the discrete set, horizon {horizon})")
            }
            Self::Grid(set) => format!("MPC over {} (horizon {horizon})", set.summary()),
            Self::Cem => format!("CEM over the disc (horizon {horizon})"),
        }
    }

    /// Builds the controller for `cfg`'s action space; `seed` feeds `random` and `cem`,
    /// `horizon` the planners (none: [`ControllerKind::default_horizon`]). A controller that
    /// cannot answer in the environment's actions (CEM, or a grid of another set, in a
    /// discrete environment) is refused.
    pub fn build(
        self,
        cfg: &EnvConfig,
        seed: u64,
        horizon: Option<usize>,
    ) -> Result<Box<dyn Controller>, SimError> {
        let space = cfg.action_space;
        if !self.supports(space) {
            return Err(SimError::ControllerSpace {
                controller: self.name(),
                space: space.name(),
            });
        }
        let horizon = horizon.unwrap_or(self.default_horizon());
        Ok(match self {
            Self::Random => Box::new(RandomController::new(space, seed)),
            Self::Greedy => Box::new(GreedyController::new(cfg)),
            Self::Mpc => Box::new(MpcController::new(cfg, horizon)),
            Self::Grid(set) => Box::new(MpcController::over(cfg, horizon, set)),
            Self::Cem => Box::new(CemController::new(cfg, horizon, seed)),
        })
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
        Self::all()
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| {
                let names: Vec<&str> = Self::all().iter().map(|k| k.name()).collect();
                format!(
                    "unknown controller `{s}` (expected one of {})",
                    names.join(", ")
                )
            })
    }
}

/// Uniformly random actions from its own seeded stream: an index of the set, or a point drawn
/// uniformly from the unit disc.
#[derive(Clone, Debug)]
pub struct RandomController {
    space: ActionSpace,
    rng: Pcg64,
}

impl RandomController {
    /// A random controller for `space` seeded with `seed`.
    pub fn new(space: ActionSpace, seed: u64) -> Self {
        Self {
            space,
            rng: Pcg64::seed_from_u64(seed),
        }
    }
}

impl Controller for RandomController {
    fn act(&mut self, _obs: &Observation) -> Action {
        match self.space {
            ActionSpace::Discrete(set) => {
                Action::Discrete((self.rng.next_u64() % set.len() as u64) as u32)
            }
            ActionSpace::Continuous => Action::Continuous(uniform_on_disc(&mut self.rng)),
        }
    }
}

/// A point drawn uniformly from the unit disc: radius √u₁, angle 2πu₂.
pub fn uniform_on_disc(rng: &mut impl RngCore) -> [f64; 2] {
    let r = buoy_base::draw::uniform(rng).sqrt();
    let theta = std::f64::consts::TAU * buoy_base::draw::uniform(rng);
    [r * theta.cos(), r * theta.sin()]
}

fn buoy_of(obs: &Observation) -> Particle {
    Particle {
        p: [obs[0], obs[1]],
        v: [obs[5], obs[6]],
    }
}

/// Coast-predicting control: one step with an action and then coasting with no push until
/// rest, whose stopping point is p₁ + v₁·dt·(1 − d)/d in closed form (walls ignored while
/// coasting). The robot is predicted at constant velocity over the same time (one step plus
/// the coast), so a buoy already moving with the robot sees zero error.
///
/// Discrete: the set's point whose stopping point is nearest wins; ties go to the lowest index.
/// Continuous: the stopping point is affine in the command with an isotropic coefficient,
/// S(a) = p + (k·v + c·a)(dt + coast) with k = 1 − d and c = accel·dt / mass, so the command
/// that puts it on the target, taken onto the disc, is the nearest one (the speed limit and
/// the walls aside).
#[derive(Clone, Debug)]
pub struct GreedyController {
    space: ActionSpace,
    /// The discrete set's points (empty when continuous).
    pushes: Vec<[f64; 2]>,
    buoy: ParticleParams,
    coast_s: f64,
    dt_s: f64,
}

impl GreedyController {
    /// A greedy controller for the buoy dynamics and action space of `cfg`.
    pub fn new(cfg: &EnvConfig) -> Self {
        let d = cfg.damping;
        let coast_s = if d > 0.0 {
            cfg.dt_s * (1.0 - d) / d
        } else {
            0.0
        };
        Self {
            space: cfg.action_space,
            pushes: cfg
                .action_space
                .discrete_set()
                .map(DiscreteSet::points)
                .unwrap_or_default(),
            buoy: ParticleParams::buoy(cfg),
            coast_s,
            dt_s: cfg.dt_s,
        }
    }

    fn discrete(&self, obs: &Observation, target: [f64; 2]) -> Action {
        let mut best = (f64::INFINITY, 0);
        for (a, dir) in self.pushes.iter().enumerate() {
            let mut b = buoy_of(obs);
            b.integrate(*dir, &self.buoy);
            let dx = b.p[0] + b.v[0] * self.coast_s - target[0];
            let dy = b.p[1] + b.v[1] * self.coast_s - target[1];
            let d2 = dx * dx + dy * dy;
            if d2 < best.0 {
                best = (d2, a as u32);
            }
        }
        Action::Discrete(best.1)
    }

    fn continuous(&self, obs: &Observation, target: [f64; 2]) -> Action {
        let k = &self.buoy;
        let c = (k.accel / k.mass) * k.dt;
        if c == 0.0 {
            return Action::Continuous([0.0; 2]);
        }
        let span = self.dt_s + self.coast_s;
        let b = buoy_of(obs);
        let want = |i: usize| ((target[i] - b.p[i]) / span - k.keep * b.v[i]) / c;
        Action::Continuous(onto_disc([want(0), want(1)]))
    }
}

impl Controller for GreedyController {
    fn act(&mut self, obs: &Observation) -> Action {
        let horizon = self.dt_s + self.coast_s;
        let target = [obs[2] + obs[7] * horizon, obs[3] + obs[8] * horizon];
        match self.space {
            ActionSpace::Discrete(_) => self.discrete(obs, target),
            ActionSpace::Continuous => self.continuous(obs, target),
        }
    }
}
