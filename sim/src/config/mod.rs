//! `EnvConfig`: every constant of the environment specification, TOML-loadable, validated.
//!
//! `EnvConfig::default()` is the specification (`docs/environment.md`) exactly; the
//! switches that depart from it (`bonus_cap`, `reward_scale`, `base_distance = "l2"`,
//! `base_weight`, `obs_include_streak`, the policy input's history, the heading rate,
//! PettingZoo's integration order) are off by default.

pub mod disturbance;
pub mod policy_input;
pub mod reel;

use serde::{Deserialize, Serialize};

use buoy_base::InvalidSetting;

use crate::SimError;
pub use crate::action::{ACTION_DIM, ActionSpace};

/// Which quantity gates the streak bonus of Eq. (3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BonusCondition {
    /// The paper's prose: buoy–robot horizontal distance `D_br <= hit_radius` (the default).
    Distance,
    /// Eq. (3) literally: buoy speed `‖v_b‖ <= hit_radius`.
    Speed,
}

/// Which distance r_base charges.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum BaseDistance {
    /// Eq. (2): the L1 distance |x_b − x_r| + |y_b − y_r| (the default).
    L1,
    /// The Euclidean distance D_br, the quantity the tracking error averages.
    L2,
}

/// What the last observation value `ag_b` carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HeadingFeature {
    /// `atan2(v_by, v_bx) / π` in (−1, 1]; 0 when the buoy is (nearly) at rest (the default).
    Angle,
    /// The heading's change over the step, wrapped to (−π, π] and divided by π; 0 when the
    /// buoy was (nearly) at rest before or after the step.
    Rate,
}

/// Order of the MPE particle update.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IntegrationOrder {
    /// The original MPE order: damp, accelerate, clamp speed, move, walls (the default).
    MpeOriginal,
    /// PettingZoo's later order: move with the old velocity first, then damp, accelerate, clamp.
    PositionFirst,
}

/// A depth profile `h(t) = mean + amplitude · sin(2π t / period_steps)`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DepthWave {
    /// Mean depth (world units, positive down).
    pub mean: f64,
    /// Amplitude of the sine (world units).
    pub amplitude: f64,
    /// Period in environment steps.
    pub period_steps: f64,
}

/// The two evaluation trajectories of section 5.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PathsConfig {
    /// Buoy start relative to the robot's r_0 in path modes (world units).
    pub start_offset: [f64; 2],
    /// path1 waypoints; r_0 is the first.
    pub path1_waypoints: Vec<[f64; 2]>,
    /// path1 robot speed (world units per step).
    pub path1_speed: f64,
    /// path1 steps per waypoint: at step t the target is waypoint min(⌊t/this⌋ + 1, last).
    pub path1_steps_per_waypoint: u32,
    /// path1 depth profile.
    pub path1_depth: DepthWave,
    /// path2 circle centre (world units).
    pub path2_center: [f64; 2],
    /// path2 circle radius (world units).
    pub path2_radius: f64,
    /// path2 steps per full circle.
    pub path2_period_steps: f64,
    /// path2 depth profile.
    pub path2_depth: DepthWave,
}

impl Default for PathsConfig {
    fn default() -> Self {
        Self {
            start_offset: [0.15, -0.10],
            path1_waypoints: vec![
                [0.0, 0.0],
                [0.3, 0.1],
                [0.1, 0.4],
                [-0.3, 0.3],
                [-0.2, -0.1],
                [0.2, -0.3],
                [0.4, 0.0],
                [0.0, 0.2],
                [-0.4, 0.0],
                [-0.1, -0.4],
                [0.0, 0.0],
            ],
            path1_speed: 0.02,
            path1_steps_per_waypoint: 10,
            path1_depth: DepthWave {
                mean: 0.6,
                amplitude: 0.2,
                period_steps: 50.0,
            },
            path2_center: [-0.4, 0.0],
            path2_radius: 0.4,
            path2_period_steps: 200.0,
            path2_depth: DepthWave {
                mean: 0.6,
                amplitude: 0.1,
                period_steps: 100.0,
            },
        }
    }
}

/// Every constant of the environment. `Default` is the specification.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvConfig {
    /// Environment step (s).
    pub dt_s: f64,
    /// MPE velocity damping per step, in [0, 1).
    pub damping: f64,
    /// Particle mass (buoy and robot).
    pub mass: f64,
    /// Which actions the buoy takes: a discrete set (`discrete`, the paper's five;
    /// `discrete9`, `discrete17`, `discrete33`, finer grids of the disc) or a command on the
    /// unit disc (`continuous`).
    pub action_space: ActionSpace,
    /// Buoy acceleration per unit action.
    pub buoy_accel: f64,
    /// Buoy speed limit (world units per s).
    pub buoy_vmax: f64,
    /// Half side of the buoy's box [−b, b]².
    pub buoy_box: f64,
    /// Half side of the robot's box [−b, b]².
    pub robot_box: f64,
    /// Env2 robot acceleration per unit action.
    pub robot_accel: f64,
    /// Env2 robot speed limit (world units per s).
    pub robot_vmax: f64,
    /// Half side of the reset box for buoy and robot positions.
    pub start_box: f64,
    /// Shallowest robot depth h_r.
    pub depth_min: f64,
    /// Deepest robot depth h_r.
    pub depth_max: f64,
    /// Env2: probability per step of redrawing the robot's action.
    pub robot_redraw_p: f64,
    /// Env2: probability per step of redrawing the depth direction δ.
    pub depth_redraw_p: f64,
    /// Env2: depth change per step per unit δ.
    pub depth_step: f64,
    /// Winch A, fixed on the shore (x, y, z).
    pub winch: [f64; 3],
    /// Episode length T in steps (truncation, never termination).
    pub horizon: u32,
    /// Surface cable R_AB node count (≥ 2), both ends pinned.
    pub n_ab: usize,
    /// Underwater cable R_BC node count (≥ 2), both ends pinned.
    pub n_bc: usize,
    /// Spring constant K of the zero-rest-length node springs (s⁻²).
    pub k_spring: f64,
    /// Linear drag C on cable nodes (s⁻¹), integrated implicitly.
    pub c_drag: f64,
    /// Net submerged weight per unit node mass on the vertical chain.
    pub g_w: f64,
    /// Cable substeps per environment step (h = dt / substeps).
    pub substeps: u32,
    /// Tolerance: the bonus gate and the metrics' hit radius (world units).
    pub hit_radius: f64,
    /// Bonus weight μ (the paper sweeps 1, 2, 3, 5).
    pub mu: f64,
    /// What gates the bonus.
    pub bonus_condition: BonusCondition,
    /// The distance r_base charges (L1 in the spec).
    pub base_distance: BaseDistance,
    /// Multiplies r_base (1 in the spec): how much closer matters beside the bonus.
    pub base_weight: f64,
    /// When set, the bonus is μ·min(n, cap) instead of μ·n (off in the faithful spec).
    pub bonus_cap: Option<u32>,
    /// Tapers the bonus by how close the buoy is, τ in [0, 1]: the bonus is multiplied by
    /// 1 − τ·min(D_br / hit_radius, 1), so being nearer the robot pays below the hit radius
    /// too (0, off, in the faithful spec).
    pub bonus_taper: f64,
    /// r_rope = −rope_coef · (L_AB + ‖R_BC‖).
    pub rope_coef: f64,
    /// Reward charged for changing the action from the previous step's (0: off, the spec):
    /// this much per change of a discrete action, this much times ‖a_t − a_{t−1}‖ (the
    /// commands on the disc) for a continuous one.
    pub switch_penalty: f64,
    /// Multiplies the total reward handed to learning (1 in the faithful spec).
    pub reward_scale: f64,
    /// Appends the streak n / horizon to the policy observation (off in the faithful spec).
    pub obs_include_streak: bool,
    /// What `ag_b` carries.
    pub heading: HeadingFeature,
    /// Below this buoy speed the heading is reported as 0.
    pub heading_eps: f64,
    /// Particle update order.
    pub integration_order: IntegrationOrder,
    /// First step (1-based) of the steady window of the path metrics.
    pub steady_from_step: u32,
    /// First step (1-based) of the settled window of the random-start metrics.
    pub settled_from_step: u32,
    /// The evaluation paths.
    pub paths: PathsConfig,
    /// The winch's reel and the cable it pays out (the closed-loop evaluation's; it never acts
    /// on the environment).
    pub reel: reel::ReelConfig,
    /// Current, depth variation, sensor noise and actuation delay (all off: still water).
    pub disturbance: disturbance::DisturbanceConfig,
    /// Domain randomisation of the disturbances per episode (training only; off).
    pub randomize: disturbance::RandomizeConfig,
    /// The recent past in the policy input (none: the specification's input).
    pub policy_input: policy_input::PolicyInputConfig,
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            dt_s: 0.1,
            damping: 0.25,
            mass: 1.0,
            action_space: ActionSpace::PAPER,
            buoy_accel: 2.0,
            buoy_vmax: 0.5,
            buoy_box: 1.0,
            robot_box: 0.9,
            robot_accel: 0.5,
            robot_vmax: 0.2,
            start_box: 0.9,
            depth_min: 0.3,
            depth_max: 1.0,
            robot_redraw_p: 0.1,
            depth_redraw_p: 0.1,
            depth_step: 0.01,
            winch: [0.0, -1.0, 0.0],
            horizon: 100,
            n_ab: 20,
            n_bc: 10,
            k_spring: 400.0,
            c_drag: 4.0,
            g_w: 0.5,
            substeps: 10,
            hit_radius: 0.05,
            mu: 1.0,
            bonus_condition: BonusCondition::Distance,
            base_distance: BaseDistance::L1,
            base_weight: 1.0,
            bonus_cap: None,
            bonus_taper: 0.0,
            rope_coef: 0.01,
            switch_penalty: 0.0,
            reward_scale: 1.0,
            obs_include_streak: false,
            heading: HeadingFeature::Angle,
            heading_eps: 1e-6,
            integration_order: IntegrationOrder::MpeOriginal,
            steady_from_step: 21,
            settled_from_step: 51,
            paths: PathsConfig::default(),
            reel: reel::ReelConfig::default(),
            disturbance: disturbance::DisturbanceConfig::default(),
            randomize: disturbance::RandomizeConfig::default(),
            policy_input: policy_input::PolicyInputConfig::default(),
        }
    }
}

/// Length of the specification's observation s (Eq. 1).
pub const OBS_DIM: usize = 11;

/// The policy observation s of Eq. (1):
/// `[x_b, y_b, x_r, y_r, D_br, v_bx, v_by, v_rx, v_ry, ‖v_b‖, ag_b]`.
pub type Observation = [f64; OBS_DIM];
/// Length of the winch input u_t: s_t followed by h_r.
pub const WINCH_INPUT_DIM: usize = 12;

impl EnvConfig {
    /// Parses a TOML document (unknown keys are errors) and validates it.
    pub fn from_toml_str(text: &str) -> Result<Self, SimError> {
        let cfg: Self = toml::from_str(text).map_err(|e| SimError::ConfigParse(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The config as a TOML document (round-trips through `from_toml_str`).
    pub fn to_toml_string(&self) -> String {
        // Serialising plain data with only string-keyed tables cannot fail.
        toml::to_string_pretty(self).unwrap_or_default()
    }

    /// Whether `other` builds policy inputs as this config does (same length and meaning).
    pub fn same_policy_input(&self, other: &Self) -> bool {
        self.policy_input == other.policy_input
            && self.action_space == other.action_space
            && self.obs_include_streak == other.obs_include_streak
            && self.heading == other.heading
            && self.heading_eps == other.heading_eps
    }

    /// Length of the observation part of a policy input: 11, or 12 with the streak.
    pub fn observation_dim(&self) -> usize {
        policy_input::observation_dim(self)
    }

    /// Length of the policy input handed to learning: the observation part, then
    /// `[env.policy_input]`'s past (5 per previous discrete action, 2 per continuous one,
    /// `observation_dim` per previous observation).
    pub fn policy_obs_dim(&self) -> usize {
        let obs = self.observation_dim();
        obs + self
            .policy_input
            .extra_dim(obs, self.action_space.history_width())
    }

    /// Cable substep h (s).
    pub fn substep_s(&self) -> f64 {
        self.dt_s / f64::from(self.substeps)
    }

    /// Every magnitude positive, non-negative or finite as its physics needs.
    fn check_magnitudes(&self) -> Result<(), InvalidSetting> {
        let positive = [
            ("dt_s", self.dt_s),
            ("mass", self.mass),
            ("buoy_vmax", self.buoy_vmax),
            ("buoy_box", self.buoy_box),
            ("robot_box", self.robot_box),
            ("robot_vmax", self.robot_vmax),
            ("hit_radius", self.hit_radius),
            ("reward_scale", self.reward_scale),
            ("heading_eps", self.heading_eps),
            ("paths.path1_speed", self.paths.path1_speed),
            ("paths.path2_period_steps", self.paths.path2_period_steps),
            (
                "paths.path1_depth.period_steps",
                self.paths.path1_depth.period_steps,
            ),
            (
                "paths.path2_depth.period_steps",
                self.paths.path2_depth.period_steps,
            ),
        ];
        for (field, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return InvalidSetting::err(field, format!("must be a finite number > 0, got {v}"));
            }
        }
        let non_negative = [
            ("buoy_accel", self.buoy_accel),
            ("robot_accel", self.robot_accel),
            ("start_box", self.start_box),
            ("depth_min", self.depth_min),
            ("depth_step", self.depth_step),
            ("k_spring", self.k_spring),
            ("c_drag", self.c_drag),
            ("mu", self.mu),
            ("switch_penalty", self.switch_penalty),
            ("base_weight", self.base_weight),
            ("paths.path2_radius", self.paths.path2_radius),
        ];
        for (field, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return InvalidSetting::err(
                    field,
                    format!("must be a finite number >= 0, got {v}"),
                );
            }
        }
        let finite = [
            ("g_w", self.g_w),
            ("rope_coef", self.rope_coef),
            ("paths.path1_depth.mean", self.paths.path1_depth.mean),
            (
                "paths.path1_depth.amplitude",
                self.paths.path1_depth.amplitude,
            ),
            ("paths.path2_depth.mean", self.paths.path2_depth.mean),
            (
                "paths.path2_depth.amplitude",
                self.paths.path2_depth.amplitude,
            ),
        ];
        for (field, v) in finite {
            if !v.is_finite() {
                return InvalidSetting::err(field, format!("must be finite, got {v}"));
            }
        }
        let finite_vecs: [(&'static str, &[f64]); 4] = [
            ("winch", &self.winch),
            ("paths.start_offset", &self.paths.start_offset),
            ("paths.path2_center", &self.paths.path2_center),
            (
                "paths.path1_waypoints",
                self.paths.path1_waypoints.as_flattened(),
            ),
        ];
        for (field, v) in finite_vecs {
            if let Some(x) = v.iter().find(|x| !x.is_finite()) {
                return InvalidSetting::err(field, format!("must be finite, got {x}"));
            }
        }
        Ok(())
    }

    /// Damping, boxes and depths that describe a world.
    fn check_geometry(&self) -> Result<(), InvalidSetting> {
        if !(0.0..1.0).contains(&self.damping) {
            return InvalidSetting::err(
                "damping",
                format!("must be in [0, 1), got {}", self.damping),
            );
        }
        for (field, p) in [
            ("robot_redraw_p", self.robot_redraw_p),
            ("depth_redraw_p", self.depth_redraw_p),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return InvalidSetting::err(
                    field,
                    format!("a probability must be in [0, 1], got {p}"),
                );
            }
        }
        if self.depth_max <= self.depth_min || !self.depth_max.is_finite() {
            return InvalidSetting::err(
                "depth_max",
                format!(
                    "must be finite and > depth_min ({}), got {}",
                    self.depth_min, self.depth_max
                ),
            );
        }
        if self.start_box > self.robot_box.min(self.buoy_box) {
            return InvalidSetting::err(
                "start_box",
                format!(
                    "must fit inside both boxes (<= {}), got {}",
                    self.robot_box.min(self.buoy_box),
                    self.start_box
                ),
            );
        }
        Ok(())
    }

    /// Horizon, cable nodes and a stable substep.
    fn check_discretisation(&self) -> Result<(), InvalidSetting> {
        if self.horizon == 0 {
            return InvalidSetting::err("horizon", "must be at least 1 step");
        }
        if self.n_ab < 2 {
            return InvalidSetting::err(
                "n_ab",
                format!("a cable needs at least 2 nodes, got {}", self.n_ab),
            );
        }
        if self.n_bc < 2 {
            return InvalidSetting::err(
                "n_bc",
                format!("a cable needs at least 2 nodes, got {}", self.n_bc),
            );
        }
        if self.n_ab > 10_000 || self.n_bc > 10_000 {
            return InvalidSetting::err("n_ab", "cables are limited to 10000 nodes");
        }
        if self.substeps == 0 {
            return InvalidSetting::err("substeps", "must be at least 1");
        }
        // Symplectic Euler on the stiffest chain mode (ω = 2√K) is stable for h·ω < 2.
        let h_omega = self.substep_s() * 2.0 * self.k_spring.sqrt();
        if h_omega >= 2.0 {
            return InvalidSetting::err(
                "substeps",
                format!(
                    "h·2√K = {h_omega:.3} >= 2: the cable integrator would be unstable; use more substeps"
                ),
            );
        }
        Ok(())
    }

    /// The bonus cap, the evaluation paths and the metric windows.
    fn check_reward_and_paths(&self) -> Result<(), InvalidSetting> {
        if self.bonus_cap == Some(0) {
            return InvalidSetting::err("bonus_cap", "must be at least 1 when set");
        }
        if !(0.0..=1.0).contains(&self.bonus_taper) {
            return InvalidSetting::err(
                "bonus_taper",
                format!("must be in [0, 1], got {}", self.bonus_taper),
            );
        }
        if self.paths.path1_waypoints.len() < 2 {
            return InvalidSetting::err("paths.path1_waypoints", "needs at least 2 waypoints");
        }
        if self.paths.path1_steps_per_waypoint == 0 {
            return InvalidSetting::err("paths.path1_steps_per_waypoint", "must be at least 1");
        }
        // Windows may start past a short horizon: their means are then undefined (NaN).
        for (field, step) in [
            ("steady_from_step", self.steady_from_step),
            ("settled_from_step", self.settled_from_step),
        ] {
            if step == 0 {
                return InvalidSetting::err(field, "steps are numbered from 1");
            }
        }
        let max = policy_input::PolicyInputConfig::MAX;
        for (field, n) in [
            (
                "policy_input.previous_actions",
                self.policy_input.previous_actions,
            ),
            (
                "policy_input.previous_observations",
                self.policy_input.previous_observations,
            ),
        ] {
            if n > max {
                return InvalidSetting::err(field, format!("must be at most {max}, got {n}"));
            }
        }
        Ok(())
    }

    /// Checks every field; the first violation is returned with the field's name.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        self.check_magnitudes()?;
        self.check_geometry()?;
        self.check_discretisation()?;
        self.check_reward_and_paths()?;
        self.reel.validate(self)?;
        self.disturbance.validate()?;
        self.randomize.validate()
    }

    /// The config with domain randomisation off (what evaluations run on).
    pub fn without_randomization(&self) -> Self {
        let mut c = self.clone();
        c.randomize.enabled = false;
        c
    }
}
