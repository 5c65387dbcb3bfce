//! `[env.disturbance]` and `[env.randomize]`: the disturbances as configured (their state and
//! draws are [`crate::disturbance`]).

use serde::{Deserialize, Serialize};

use buoy_base::InvalidSetting;

/// `[env.disturbance]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DisturbanceConfig {
    /// Mean surface current speed (world units per s).
    pub current_speed: f64,
    /// Direction the current flows towards (rad, 0 = east, π/2 = north).
    pub current_heading: f64,
    /// Stationary standard deviation of the current's varying part, per axis (units per s).
    pub current_sigma: f64,
    /// Correlation time of the varying part (s).
    pub current_tau: f64,
    /// Per-episode depth offset drawn uniformly from [lo, hi] (world units).
    pub depth_offset_range: [f64; 2],
    /// Per-episode depth-law scale drawn uniformly from [lo, hi] (1 = the law as specified).
    pub depth_scale_range: [f64; 2],
    /// Standard deviation of the Gaussian noise on observed positions and velocities.
    pub obs_noise_std: f64,
    /// Steps between choosing an action and applying it (0 = none).
    pub action_delay_steps: u32,
}

impl Default for DisturbanceConfig {
    fn default() -> Self {
        Self {
            current_speed: 0.0,
            current_heading: 0.0,
            current_sigma: 0.0,
            current_tau: 10.0,
            depth_offset_range: [0.0, 0.0],
            depth_scale_range: [1.0, 1.0],
            obs_noise_std: 0.0,
            action_delay_steps: 0,
        }
    }
}

impl DisturbanceConfig {
    /// Whether the water moves.
    pub fn has_current(&self) -> bool {
        self.current_speed != 0.0 || self.current_sigma > 0.0
    }

    /// The current's mean velocity over the ground (x east, y north; units/s), without its
    /// Ornstein–Uhlenbeck part.
    pub fn mean_current(&self) -> [f64; 2] {
        let (s, h) = (self.current_speed, self.current_heading);
        [s * h.cos(), s * h.sin()]
    }

    /// Whether any disturbance is on.
    pub fn any(&self) -> bool {
        self.has_current()
            || self.depth_offset_range != [0.0, 0.0]
            || self.depth_scale_range != [1.0, 1.0]
            || self.obs_noise_std > 0.0
            || self.action_delay_steps > 0
    }

    /// Every field finite and in range, the first violation named.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        for (field, v) in [
            ("disturbance.current_speed", self.current_speed),
            ("disturbance.current_sigma", self.current_sigma),
            ("disturbance.obs_noise_std", self.obs_noise_std),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return InvalidSetting::err(
                    field,
                    format!("must be a finite number >= 0, got {v}"),
                );
            }
        }
        if !self.current_heading.is_finite() {
            return InvalidSetting::err(
                "disturbance.current_heading",
                format!("must be finite, got {}", self.current_heading),
            );
        }
        if !(self.current_tau.is_finite() && self.current_tau > 0.0) {
            return InvalidSetting::err(
                "disturbance.current_tau",
                format!("must be a finite number > 0, got {}", self.current_tau),
            );
        }
        for (field, [lo, hi]) in [
            ("disturbance.depth_offset_range", self.depth_offset_range),
            ("disturbance.depth_scale_range", self.depth_scale_range),
        ] {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
                return InvalidSetting::err(
                    field,
                    format!("must be finite with lo <= hi, got [{lo}, {hi}]"),
                );
            }
        }
        if self.depth_scale_range[0] < 0.0 {
            return InvalidSetting::err(
                "disturbance.depth_scale_range",
                format!("must be >= 0, got {}", self.depth_scale_range[0]),
            );
        }
        if self.action_delay_steps > 1000 {
            return InvalidSetting::err(
                "disturbance.action_delay_steps",
                format!("at most 1000, got {}", self.action_delay_steps),
            );
        }
        Ok(())
    }
}

/// `[env.randomize]`: domain randomisation for training. When `enabled`, every episode draws
/// its disturbance uniformly from these ranges (over `[env.disturbance]`'s fixed values);
/// `buoy train --randomize` turns it on. The evaluator always runs without it, so a randomised
/// policy is scored on the same episodes as any other.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RandomizeConfig {
    /// Draw each episode's disturbance from the ranges below.
    pub enabled: bool,
    /// Mean current speed (units per s).
    pub current_speed: [f64; 2],
    /// Current heading (rad).
    pub current_heading: [f64; 2],
    /// The current's varying part (units per s).
    pub current_sigma: [f64; 2],
    /// Depth-law offset (units).
    pub depth_offset: [f64; 2],
    /// Depth-law scale.
    pub depth_scale: [f64; 2],
    /// Sensor noise (units, units per s).
    pub obs_noise_std: [f64; 2],
    /// Actuation delay (steps, inclusive).
    pub action_delay_steps: [u32; 2],
}

impl Default for RandomizeConfig {
    /// The robustness experiment's grid, end to end: currents to 0.3 units/s from any
    /// direction, depth laws ±0.1 and ±20 %, noise to 0.03, delays to 2 steps.
    fn default() -> Self {
        Self {
            enabled: false,
            current_speed: [0.0, 0.3],
            current_heading: [0.0, std::f64::consts::TAU],
            current_sigma: [0.0, 0.05],
            depth_offset: [-0.1, 0.1],
            depth_scale: [0.8, 1.2],
            obs_noise_std: [0.0, 0.03],
            action_delay_steps: [0, 2],
        }
    }
}

impl RandomizeConfig {
    /// Every range finite, ordered and of the sign its field needs.
    pub fn validate(&self) -> Result<(), InvalidSetting> {
        for (field, [lo, hi], min) in [
            ("randomize.current_speed", self.current_speed, 0.0),
            ("randomize.current_heading", self.current_heading, f64::MIN),
            ("randomize.current_sigma", self.current_sigma, 0.0),
            ("randomize.depth_offset", self.depth_offset, f64::MIN),
            ("randomize.depth_scale", self.depth_scale, 0.0),
            ("randomize.obs_noise_std", self.obs_noise_std, 0.0),
        ] {
            if !(lo.is_finite() && hi.is_finite() && lo <= hi && lo >= min) {
                return InvalidSetting::err(
                    field,
                    format!("must be finite with {min} <= lo <= hi, got [{lo}, {hi}]"),
                );
            }
        }
        let [lo, hi] = self.action_delay_steps;
        if lo > hi || hi > 1000 {
            return InvalidSetting::err(
                "randomize.action_delay_steps",
                format!("must have lo <= hi <= 1000, got [{lo}, {hi}]"),
            );
        }
        Ok(())
    }
}
