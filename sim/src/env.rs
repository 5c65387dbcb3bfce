//! One buoy–winch environment: the scalar state of sections 3–5 and 7, and [`Env`].
//!
//! Order of one `step(action)` (t − 1 → t):
//! 1. the buoy integrates under the action (MPE, then walls);
//! 2. the robot moves: fixed (Env1), sticky random walk then depth walk (Env2), or the path's
//!    r_t and h_r(t) (path1/path2, and the polyline the turning world drew at reset; velocity by
//!    finite difference);
//! 3. the cables advance 10 substeps with their end points interpolated from step t − 1 to t;
//! 4. observation, cable lengths and reward (streak counter) from the post-step state.
//!
//! RNG (Env1/Env2; paths draw nothing): one PCG-64 per instance, never re-seeded by `reset`.
//! `reset` draws 7 uniforms u: buoy p = −b + 2b·u[0..2], robot p = −b + 2b·u[2..4],
//! h_r = h_min + (h_max − h_min)·u[4], robot action ⌊5·u[5]⌋, depth direction ⌊3·u[6]⌋ − 1 (Env1
//! draws the same seven and ignores the last two, so a seed starts Env1 and Env2 alike). Each Env2
//! step draws 4 after the buoy has moved: if w[0] < p_a the robot action becomes ⌊5·w[1]⌋; if
//! w[2] < p_δ, δ becomes ⌊3·w[3]⌋ − 1. The turning world draws the same seven, then its polyline
//! (`PathTrack::turns`); its steps draw nothing.

use std::fmt;
use std::str::FromStr;
use std::sync::Arc;

use rand_core::SeedableRng;
use rand_pcg::Pcg64;
use serde::{Deserialize, Serialize};

use crate::SimError;
use crate::action::ACTION_DIRS;
use crate::action::{Action, ActionSpace};
use crate::cable::{CableBlock, CableEnds, CableLengths};
use crate::config::{EnvConfig, HeadingFeature, OBS_DIM, WINCH_INPUT_DIM};
use crate::disturbance::Disturbance;
use crate::particle::{Particle, ParticleParams};
use crate::paths::{PathKind, PathTrack};
use crate::reward::Reward;

pub use crate::config::Observation;

/// Which robot the environment has.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Training environment 1: the robot stays where it starts.
    Env1,
    /// Training environment 2: the robot random-walks (sticky actions, depth walk).
    Env2,
    /// The turning training world: the robot follows a random polyline drawn at each reset,
    /// turning as sharply as on path1 (`PathTrack::turns`).
    Turns,
    /// Evaluation path 1: waypoints, the target changes often.
    Path1,
    /// Evaluation path 2: a circle, the target changes slowly.
    Path2,
}

impl Mode {
    /// All modes, training first.
    pub const ALL: [Mode; 5] = [
        Mode::Env1,
        Mode::Env2,
        Mode::Turns,
        Mode::Path1,
        Mode::Path2,
    ];

    /// The worlds actors train in (the paths are held out).
    pub const TRAINING: [Mode; 3] = [Mode::Env1, Mode::Env2, Mode::Turns];

    /// The mode's name as used on the command line and in files.
    pub fn name(self) -> &'static str {
        match self {
            Mode::Env1 => "env1",
            Mode::Env2 => "env2",
            Mode::Turns => "turns",
            Mode::Path1 => "path1",
            Mode::Path2 => "path2",
        }
    }

    fn path_kind(self) -> Option<PathKind> {
        match self {
            Mode::Path1 => Some(PathKind::Path1),
            Mode::Path2 => Some(PathKind::Path2),
            _ => None,
        }
    }
}

impl fmt::Display for Mode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Mode {
    type Err = SimError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Mode::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| SimError::UnknownMode(s.to_string()))
    }
}

/// Everything one step produced, read from the post-step state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Step {
    /// Step index t = 1..=T that produced this state.
    pub t: u32,
    /// The action taken.
    pub action: Action,
    /// The push on the unit disc it resolved to (`ActionSpace::push`), before any actuation
    /// delay.
    pub push: [f64; 2],
    /// The post-step observation s_t.
    pub obs: Observation,
    /// Reward components.
    pub reward: Reward,
    /// Always false: the task has no terminal states.
    pub terminated: bool,
    /// True at t = T: the episode ends by truncation and learning must bootstrap through it.
    pub truncated: bool,
    /// The buoy B.
    pub buoy: Particle,
    /// The robot C (horizontal).
    pub robot: Particle,
    /// Robot depth h_r (positive down; C is at z = −h_r).
    pub depth: f64,
    /// Cable lengths and the winch tension.
    pub lengths: CableLengths,
    /// The bonus streak counter n after this step.
    pub streak: u32,
}

impl Step {
    /// Tracking error e_t: horizontal buoy–robot distance after the step.
    pub fn error(&self) -> f64 {
        self.obs[4]
    }

    /// The winch input u_t: s_t followed by h_r.
    pub fn winch_input(&self) -> [f64; WINCH_INPUT_DIM] {
        winch_input(&self.obs, self.depth)
    }

    /// Cable lengths l_t = [L_AB, L_BC(A), L_BC(L)].
    pub fn l(&self) -> [f64; 3] {
        self.lengths.l()
    }
}

/// u = s followed by h_r.
pub fn winch_input(obs: &Observation, depth: f64) -> [f64; WINCH_INPUT_DIM] {
    std::array::from_fn(|i| if i < OBS_DIM { obs[i] } else { depth })
}

/// Writes the observation part of a policy input (f32, `cfg.observation_dim()` values): s,
/// then n / T when `obs_include_streak` is on. The rest of the input is
/// [`PolicyInputs`](crate::PolicyInputs)'.
pub fn write_observation(cfg: &EnvConfig, obs: &Observation, streak: u32, out: &mut [f32]) {
    for (o, &v) in out.iter_mut().zip(obs) {
        *o = v as f32;
    }
    if cfg.obs_include_streak
        && let Some(slot) = out.get_mut(OBS_DIM)
    {
        *slot = (f64::from(streak) / f64::from(cfg.horizon)) as f32;
    }
}

/// Heading of a velocity in radians, or `None` when (nearly) at rest.
fn heading_angle(v: [f64; 2], speed: f64, eps: f64) -> Option<f64> {
    (speed >= eps).then(|| v[1].atan2(v[0]))
}

/// Eq. (1) from the post-step state. `prev_heading` is the buoy's heading before the step
/// (used only by the heading-rate switch).
fn observe(
    cfg: &EnvConfig,
    buoy: &Particle,
    robot: &Particle,
    prev_heading: Option<f64>,
) -> Observation {
    let dx = buoy.p[0] - robot.p[0];
    let dy = buoy.p[1] - robot.p[1];
    let dist = (dx * dx + dy * dy).sqrt();
    let speed = buoy.speed();
    let heading = heading_angle(buoy.v, speed, cfg.heading_eps);
    let ag = match (cfg.heading, heading) {
        (_, None) => 0.0,
        (HeadingFeature::Angle, Some(a)) => {
            let ag = a / std::f64::consts::PI;
            // Reported in (−1, 1]: an exact −1 (v_by = −0.0, v_bx < 0) is the same direction as +1.
            if ag == -1.0 { 1.0 } else { ag }
        }
        (HeadingFeature::Rate, Some(a)) => match prev_heading {
            None => 0.0,
            Some(p) => {
                let mut d = a - p;
                let two_pi = 2.0 * std::f64::consts::PI;
                while d > std::f64::consts::PI {
                    d -= two_pi;
                }
                while d <= -std::f64::consts::PI {
                    d += two_pi;
                }
                d / std::f64::consts::PI
            }
        },
    };
    [
        buoy.p[0], buoy.p[1], robot.p[0], robot.p[1], dist, buoy.v[0], buoy.v[1], robot.v[0],
        robot.v[1], speed, ag,
    ]
}

use buoy_base::draw::uniform;

/// The scalar (non-cable) state of one environment. [`Env`] pairs it with a one-lane cable
/// block; [`crate::VecEnv`] with a lane of a wider one.
#[derive(Clone, Debug)]
pub(crate) struct EnvCore {
    mode: Mode,
    rng: Pcg64,
    t: u32,
    buoy: Particle,
    robot: Particle,
    pub(crate) depth: f64,
    robot_action: u8,
    depth_dir: i8,
    streak: u32,
    path: Option<Arc<PathTrack>>,
    buoy_k: ParticleParams,
    robot_k: ParticleParams,
    /// The disturbances, when any is on.
    dist: Option<Disturbance>,
    /// The action chosen at the previous step of this episode.
    last_action: Option<Action>,
    /// The centre the depth law is scaled about (depth variation only).
    depth_centre: f64,
}

impl EnvCore {
    pub(crate) fn new(
        cfg: &EnvConfig,
        mode: Mode,
        seed: u64,
        path: Option<Arc<PathTrack>>,
    ) -> Self {
        Self {
            mode,
            rng: Pcg64::seed_from_u64(seed),
            t: 0,
            buoy: Particle::default(),
            robot: Particle::default(),
            depth: cfg.depth_min,
            robot_action: 0,
            depth_dir: 0,
            streak: 0,
            path,
            buoy_k: ParticleParams::buoy(cfg),
            robot_k: ParticleParams::robot(cfg),
            last_action: None,
            dist: (cfg.disturbance.any() || cfg.randomize.enabled).then(|| {
                Disturbance::new(
                    cfg.disturbance,
                    cfg.randomize.enabled.then_some(cfg.randomize),
                    seed,
                )
            }),
            depth_centre: match mode {
                Mode::Path1 => cfg.paths.path1_depth.mean,
                Mode::Path2 => cfg.paths.path2_depth.mean,
                Mode::Env1 | Mode::Env2 | Mode::Turns => 0.5 * (cfg.depth_min + cfg.depth_max),
            },
        }
    }

    /// The robot's depth as the cables and the winch see it: the depth law, varied when depth
    /// variation is on.
    pub(crate) fn depth_now(&self) -> f64 {
        match &self.dist {
            Some(d) => d.depth(self.depth, self.depth_centre),
            None => self.depth,
        }
    }

    /// The surface water's velocity (zero in still water).
    pub(crate) fn water(&self) -> Option<[f64; 2]> {
        self.dist
            .as_ref()
            .filter(|d| d.water_may_move())
            .map(Disturbance::water)
    }

    pub(crate) fn mode(&self) -> Mode {
        self.mode
    }

    pub(crate) fn t(&self) -> u32 {
        self.t
    }

    pub(crate) fn ends(&self) -> CableEnds {
        CableEnds {
            b: self.buoy.p,
            c: [self.robot.p[0], self.robot.p[1], -self.depth_now()],
        }
    }

    /// Draws a new start (section 4, or the path's start) and returns the cable end points.
    pub(crate) fn reset(&mut self, cfg: &EnvConfig) -> CableEnds {
        if let (Some(path), true) = (&self.path, self.mode.path_kind().is_some()) {
            let r0 = path.positions[0];
            let off = cfg.paths.start_offset;
            self.robot = Particle { p: r0, v: [0.0; 2] };
            self.depth = path.depths[0];
            self.buoy = Particle {
                p: [r0[0] + off[0], r0[1] + off[1]],
                v: [0.0; 2],
            };
        } else {
            let u: [f64; 7] = std::array::from_fn(|_| uniform(&mut self.rng));
            let (lo, span) = (-cfg.start_box, 2.0 * cfg.start_box);
            self.buoy = Particle {
                p: [lo + span * u[0], lo + span * u[1]],
                v: [0.0; 2],
            };
            self.robot = Particle {
                p: [lo + span * u[2], lo + span * u[3]],
                v: [0.0; 2],
            };
            self.depth = cfg.depth_min + (cfg.depth_max - cfg.depth_min) * u[4];
            self.robot_action = (5.0 * u[5]) as u8;
            self.depth_dir = (3.0 * u[6]) as i8 - 1;
            if self.mode == Mode::Turns {
                self.path = Some(Arc::new(PathTrack::turns(
                    cfg,
                    self.robot.p,
                    self.depth,
                    &mut self.rng,
                )));
            }
        }
        self.t = 0;
        self.streak = 0;
        self.last_action = None;
        if let Some(d) = &mut self.dist {
            d.reset();
        }
        self.ends()
    }

    /// Puts the environment in a hand-made state at t = 0 and returns the cable end points.
    pub(crate) fn place(&mut self, buoy: Particle, robot: Particle, depth: f64) -> CableEnds {
        self.buoy = buoy;
        self.robot = robot;
        self.depth = depth;
        self.t = 0;
        self.streak = 0;
        self.last_action = None;
        if let Some(d) = &mut self.dist {
            d.reset();
        }
        self.ends()
    }

    pub(crate) fn observation(&self, cfg: &EnvConfig) -> Observation {
        observe(cfg, &self.buoy, &self.robot, None)
    }

    pub(crate) fn check_action(&self, cfg: &EnvConfig, action: Action) -> Result<Action, SimError> {
        if self.t >= cfg.horizon {
            return Err(SimError::EpisodeOver {
                horizon: cfg.horizon,
            });
        }
        action.check(cfg.action_space)
    }

    /// Moves the buoy and the robot (steps 1–2); returns the buoy's heading before the move.
    /// The action must have passed `check_action`.
    pub(crate) fn advance(&mut self, cfg: &EnvConfig, action: Action) -> Option<f64> {
        let prev_heading = heading_angle(self.buoy.v, self.buoy.speed(), cfg.heading_eps);
        let push = cfg.action_space.push(action);
        match &mut self.dist {
            None => self.buoy.integrate(push, &self.buoy_k),
            Some(d) => {
                let applied = d.delay(push);
                if d.has_current() {
                    // The water of this step (the cables see the same).
                    d.advance_current(cfg.dt_s);
                    self.buoy.integrate_in(applied, &self.buoy_k, d.water());
                } else {
                    self.buoy.integrate(applied, &self.buoy_k);
                }
            }
        }
        let t = self.t + 1;
        match self.mode {
            Mode::Env1 => {}
            Mode::Env2 => {
                let w: [f64; 4] = std::array::from_fn(|_| uniform(&mut self.rng));
                if w[0] < cfg.robot_redraw_p {
                    self.robot_action = (5.0 * w[1]) as u8;
                }
                if w[2] < cfg.depth_redraw_p {
                    self.depth_dir = (3.0 * w[3]) as i8 - 1;
                }
                self.robot
                    .integrate(ACTION_DIRS[self.robot_action as usize], &self.robot_k);
                self.depth = (self.depth + cfg.depth_step * f64::from(self.depth_dir))
                    .clamp(cfg.depth_min, cfg.depth_max);
            }
            Mode::Turns | Mode::Path1 | Mode::Path2 => {
                if let Some(path) = &self.path {
                    let (now, before) =
                        (path.positions[t as usize], path.positions[t as usize - 1]);
                    self.robot = Particle {
                        p: now,
                        v: [
                            (now[0] - before[0]) / cfg.dt_s,
                            (now[1] - before[1]) / cfg.dt_s,
                        ],
                    };
                    self.depth = path.depths[t as usize];
                }
            }
        }
        self.t = t;
        prev_heading
    }

    /// Observation and reward after the cables have moved (step 4).
    pub(crate) fn finish(
        &mut self,
        cfg: &EnvConfig,
        action: Action,
        prev_heading: Option<f64>,
        lengths: CableLengths,
    ) -> Step {
        let mut obs = observe(cfg, &self.buoy, &self.robot, prev_heading);
        let mut reward = Reward::compute(cfg, &obs, &lengths, &mut self.streak);
        if let Some(last) = self.last_action {
            reward.charge_switch(cfg, action_change(cfg.action_space, last, action));
        }
        self.last_action = Some(action);
        // The reward has seen the true state; the controllers see the sensors.
        if let Some(d) = &mut self.dist {
            d.sense(&mut obs);
        }
        Step {
            t: self.t,
            action,
            push: cfg.action_space.push(action),
            obs,
            reward,
            terminated: false,
            truncated: self.t >= cfg.horizon,
            buoy: self.buoy,
            robot: self.robot,
            depth: self.depth_now(),
            lengths,
            streak: self.streak,
        }
    }
}

/// How much `now` differs from `before`: 1 or 0 for discrete actions (changed or not), the
/// distance ‖a_t − a_{t−1}‖ between continuous commands on the disc.
pub(crate) fn action_change(space: ActionSpace, before: Action, now: Action) -> f64 {
    match (before, now) {
        (Action::Discrete(a), Action::Discrete(b)) => f64::from(u8::from(a != b)),
        _ => {
            let (p, q) = (space.push(before), space.push(now));
            (q[0] - p[0]).hypot(q[1] - p[1])
        }
    }
}

/// The path a mode follows, if any.
pub(crate) fn path_for(cfg: &EnvConfig, mode: Mode) -> Option<Arc<PathTrack>> {
    mode.path_kind().map(|k| Arc::new(PathTrack::new(k, cfg)))
}

/// One buoy–winch environment.
#[derive(Clone, Debug)]
pub struct Env {
    cfg: Arc<EnvConfig>,
    core: EnvCore,
    cables: CableBlock<1>,
    lengths: CableLengths,
}

impl Env {
    /// A validated environment, already reset (its first start drawn from `seed`).
    pub fn new(cfg: impl Into<Arc<EnvConfig>>, mode: Mode, seed: u64) -> Result<Self, SimError> {
        let cfg = cfg.into();
        cfg.validate()?;
        let path = path_for(&cfg, mode);
        let core = EnvCore::new(&cfg, mode, seed, path);
        let cables = CableBlock::new(&cfg);
        let mut env = Self {
            cfg,
            core,
            cables,
            lengths: CableLengths::default(),
        };
        env.reset();
        Ok(env)
    }

    /// Starts a new episode (continuing the RNG stream) and returns s_0.
    pub fn reset(&mut self) -> Observation {
        let ends = self.core.reset(&self.cfg);
        self.relay_cables(&ends)
    }

    /// Puts the environment in a hand-made state at t = 0 with straight cables at rest; returns
    /// the observation. For tests and controllers' what-ifs.
    pub fn place(&mut self, buoy: Particle, robot: Particle, depth: f64) -> Observation {
        let ends = self.core.place(buoy, robot, depth);
        self.relay_cables(&ends)
    }

    fn relay_cables(&mut self, ends: &CableEnds) -> Observation {
        self.cables.reset_lane(0, ends);
        self.lengths = self.cables.lengths()[0];
        self.core.observation(&self.cfg)
    }

    /// Advances one step with an action of the config's action space (a plain index is a
    /// discrete action). Fails, changing nothing, on an invalid action or after truncation.
    pub fn step(&mut self, action: impl Into<Action>) -> Result<Step, SimError> {
        let action = self.core.check_action(&self.cfg, action.into())?;
        let from = self.core.ends();
        let prev_heading = self.core.advance(&self.cfg, action);
        let to = self.core.ends();
        if let Some(w) = self.core.water() {
            self.cables.set_water(0, w);
        }
        self.cables.step(&[from], &[to]);
        self.lengths = self.cables.lengths()[0];
        Ok(self
            .core
            .finish(&self.cfg, action, prev_heading, self.lengths))
    }

    /// The current observation (s_0 right after a reset).
    pub fn observation(&self) -> Observation {
        self.core.observation(&self.cfg)
    }

    /// The current winch input u = [s, h_r].
    pub fn winch_input(&self) -> [f64; WINCH_INPUT_DIM] {
        winch_input(&self.observation(), self.core.depth_now())
    }

    /// The current cable lengths.
    pub fn lengths(&self) -> CableLengths {
        self.lengths
    }

    /// Steps taken in this episode.
    pub fn t(&self) -> u32 {
        self.core.t()
    }

    /// The environment's mode.
    pub fn mode(&self) -> Mode {
        self.core.mode()
    }

    /// The config it runs with.
    pub fn config(&self) -> &Arc<EnvConfig> {
        &self.cfg
    }

    /// The robot depth h_r now.
    pub fn depth(&self) -> f64 {
        self.core.depth_now()
    }

    /// The surface cable's nodes (x, y), A first.
    pub fn surface_nodes(&self) -> Vec<[f64; 2]> {
        self.cables.surface_nodes(0)
    }

    /// The underwater cable's nodes (x, y, z), B first.
    pub fn underwater_nodes(&self) -> Vec<[f64; 3]> {
        self.cables.underwater_nodes(0)
    }

    /// Largest cable node coordinate speed (world units per second).
    pub fn max_cable_node_speed(&self) -> f64 {
        self.cables.max_node_speed(0, self.cfg.substep_s())
    }
}
