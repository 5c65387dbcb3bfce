//! `[env.reel]`: the reel and the cable it pays out, as configured (the simulation is
//! [`crate::reel`]).

use serde::{Deserialize, Serialize};

use super::EnvConfig;
use buoy_base::InvalidSetting;

/// `[env.reel]`: the reel, the paid-out cable and the limits that say whether it is safe.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReelConfig {
    /// Spring constant of a stretched segment (force per unit stretch): tension is
    /// `stiffness × stretch`, in the units of the specification's winch tension.
    pub stiffness: f64,
    /// Mass of the whole cable (the buoy's is 1), spread evenly over its interior nodes.
    pub cable_mass: f64,
    /// Linear drag on the cable's nodes (s⁻¹, per unit mass), integrated implicitly as the
    /// specification's.
    pub drag: f64,
    /// Largest reel speed |dL_paid/dt| (world units per s): the motor's speed limit.
    pub reel_speed: f64,
    /// Time constant of the drive (s): the line speed follows the commanded speed as a
    /// first-order lag, v̇ = (v_cmd − v)/τ (the speed loop of the motor's drive with the drum's
    /// inertia). 0: the speed changes at once.
    pub drive_tau_s: f64,
    /// Largest change of line speed (world units per s²): the motor's torque limit over the
    /// drum's inertia.
    pub max_accel: f64,
    /// Upper edge of the safe tension band (the lower edge is 0: a slack cable pulls nothing).
    pub max_tension: f64,
    /// Paid-out length beyond the straight span that still counts as safe (world units);
    /// more slack risks fouling the cable.
    pub slack_allowance: f64,
    /// Length the predictive controllers (persistence, linear, transformer, oracle) add to
    /// their predicted need (world units).
    pub margin: f64,
    /// The tension controller's set point (inside the band).
    pub tension_target: f64,
    /// The tension controller's proportional gain (world units per unit tension).
    pub tension_kp: f64,
    /// The tension controller's integral gain (world units per unit tension per s).
    pub tension_ki: f64,
}

impl Default for ReelConfig {
    fn default() -> Self {
        Self {
            stiffness: 400.0,
            cable_mass: 1.0,
            drag: 4.0,
            reel_speed: 1.0,
            drive_tau_s: 0.3,
            max_accel: 1.0,
            max_tension: 2.5,
            slack_allowance: 0.1,
            margin: 0.02,
            tension_target: 1.0,
            tension_kp: 0.02,
            tension_ki: 0.05,
        }
    }
}

impl ReelConfig {
    /// Every field finite and of the sign its physics needs; the segment spring stable at the
    /// environment's substep.
    pub fn validate(&self, env: &EnvConfig) -> Result<(), InvalidSetting> {
        for (field, v) in [
            ("reel.stiffness", self.stiffness),
            ("reel.cable_mass", self.cable_mass),
            ("reel.reel_speed", self.reel_speed),
            ("reel.max_accel", self.max_accel),
            ("reel.max_tension", self.max_tension),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return InvalidSetting::err(field, format!("must be a finite number > 0, got {v}"));
            }
        }
        for (field, v) in [
            ("reel.drag", self.drag),
            ("reel.drive_tau_s", self.drive_tau_s),
            ("reel.slack_allowance", self.slack_allowance),
            ("reel.margin", self.margin),
            ("reel.tension_target", self.tension_target),
            ("reel.tension_kp", self.tension_kp),
            ("reel.tension_ki", self.tension_ki),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return InvalidSetting::err(
                    field,
                    format!("must be a finite number >= 0, got {v}"),
                );
            }
        }
        if self.tension_target > self.max_tension {
            return InvalidSetting::err(
                "reel.tension_target",
                format!(
                    "must lie inside the safe band [0, {}], got {}",
                    self.max_tension, self.tension_target
                ),
            );
        }
        let h_omega = env.substep_s() * 2.0 * (self.stiffness / self.node_mass(env)).sqrt();
        if h_omega >= 2.0 {
            return InvalidSetting::err(
                "reel.stiffness",
                format!("h·2√K = {h_omega:.3} >= 2: the reel's cable would be unstable"),
            );
        }
        Ok(())
    }
}

impl ReelConfig {
    /// Mass of one interior node: the cable's mass over its `n_ab − 2` interior nodes.
    pub fn node_mass(&self, env: &EnvConfig) -> f64 {
        self.cable_mass / (env.n_ab.saturating_sub(2).max(1)) as f64
    }
}
