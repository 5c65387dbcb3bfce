//! The evaluation grid: still water, then one disturbance at a time (currents of several speeds
//! from four headings, depth variation, sensor noise, actuation delay), and the controllers
//! scored under each.

use buoy_sim::DisturbanceConfig;
use buoy_sim::controllers::ControllerKind;
use serde::Serialize;

use super::plan::Variant;

/// The current speeds of the grid (units per s; 0 is still water).
pub const SPEEDS: [f64; 5] = [0.0, 0.05, 0.1, 0.2, 0.3];
/// The current headings of the grid (rad: east, north, west, south).
pub const HEADINGS: [f64; 4] = [
    0.0,
    std::f64::consts::FRAC_PI_2,
    std::f64::consts::PI,
    3.0 * std::f64::consts::FRAC_PI_2,
];
/// Sensor noise levels.
pub const NOISE: [f64; 3] = [0.0, 0.01, 0.03];
/// Actuation delays (steps).
pub const DELAYS: [u32; 3] = [0, 1, 2];

/// Which disturbance a condition turns on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Factor {
    /// None: still water.
    Still,
    /// A steady current.
    Current,
    /// Depth variation (the level is 1).
    Depth,
    /// Sensor noise (the level is σ).
    Noise,
    /// Actuation delay (the level is steps).
    Delay,
}

impl Factor {
    /// Its name in the tables and files.
    pub fn name(self) -> &'static str {
        match self {
            Factor::Still => "still",
            Factor::Current => "current",
            Factor::Depth => "depth",
            Factor::Noise => "noise",
            Factor::Delay => "delay",
        }
    }
}

impl std::fmt::Display for Factor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Every controller the grid scores, in report order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Group {
    /// π₂ trained in still water.
    StillPi2,
    /// π₂ trained with domain randomisation.
    RandomisedPi2,
    /// π₂ over continuous actions (the `continuous` preset's changes), trained in still water.
    ContinuousStillPi2,
    /// π₂ over continuous actions, trained with domain randomisation.
    ContinuousRandomisedPi2,
    /// MPC planning with the still-water model.
    Mpc,
    /// MPC planning with the current it is told (the bound on what adapting to it can buy).
    MpcTold,
    /// The coast-predicting bang-bang controller.
    Greedy,
    /// CEM over the unit disc planning with the still-water model (the strongest scripted
    /// controller over continuous actions).
    Cem,
}

impl Group {
    /// Every group, in report order.
    pub const ALL: [Group; 8] = [
        Group::StillPi2,
        Group::RandomisedPi2,
        Group::ContinuousStillPi2,
        Group::ContinuousRandomisedPi2,
        Group::Mpc,
        Group::MpcTold,
        Group::Greedy,
        Group::Cem,
    ];

    /// The learned groups, each with the variant it is trained as.
    pub const LEARNED: [(Group, Variant); 4] = [
        (Group::StillPi2, Variant::Still),
        (Group::RandomisedPi2, Variant::Randomised),
        (Group::ContinuousStillPi2, Variant::ContinuousStill),
        (
            Group::ContinuousRandomisedPi2,
            Variant::ContinuousRandomised,
        ),
    ];

    /// Its name in the tables, files and `results.json`.
    pub fn label(self) -> &'static str {
        match self {
            Group::StillPi2 => "still-water π₂",
            Group::RandomisedPi2 => "randomised π₂",
            Group::ContinuousStillPi2 => "still-water continuous π₂",
            Group::ContinuousRandomisedPi2 => "randomised continuous π₂",
            Group::MpcTold => "mpc told the current",
            Group::Mpc | Group::Greedy | Group::Cem => self.kind().map_or("", ControllerKind::name),
        }
    }

    /// The scripted controller a group is, built as every command builds it (the MPC told
    /// the current is built from [`ControllerKind::Mpc`] with the current added).
    pub fn kind(self) -> Option<ControllerKind> {
        match self {
            Group::Mpc | Group::MpcTold => Some(ControllerKind::Mpc),
            Group::Greedy => Some(ControllerKind::Greedy),
            Group::Cem => Some(ControllerKind::Cem),
            _ => None,
        }
    }
}

// Both are written as their names: one spelling for the tables, the files and `results.json`.
impl Serialize for Factor {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl Serialize for Group {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.label())
    }
}

/// One disturbance setting of the grid.
#[derive(Clone, Debug, Serialize)]
pub struct Condition {
    /// Which disturbance.
    pub factor: Factor,
    /// The factor's level (speed, 1 for depth, σ, steps).
    pub level: f64,
    /// The current's heading (rad; 0 unless `factor` is `current`).
    pub heading: f64,
    /// The disturbance itself.
    #[serde(skip)]
    pub disturbance: DisturbanceConfig,
}

impl Condition {
    fn new(factor: Factor, level: f64, heading: f64, disturbance: DisturbanceConfig) -> Self {
        Self {
            factor,
            level,
            heading,
            disturbance,
        }
    }

    /// The condition in words, for errors and progress.
    pub fn describe(&self) -> String {
        match self.factor {
            Factor::Still => "still water".into(),
            Factor::Current => format!(
                "a {} units/s current towards {:.0}°",
                self.level,
                self.heading.to_degrees()
            ),
            f => format!("{f} {}", self.level),
        }
    }
}

/// The grid: still water, then one factor at a time.
pub fn conditions() -> Vec<Condition> {
    let d = DisturbanceConfig::default();
    let mut out = vec![Condition::new(Factor::Still, 0.0, 0.0, d)];
    for &speed in &SPEEDS[1..] {
        for &heading in &HEADINGS {
            let dist = DisturbanceConfig {
                current_speed: speed,
                current_heading: heading,
                ..d
            };
            out.push(Condition::new(Factor::Current, speed, heading, dist));
        }
    }
    let depth = DisturbanceConfig {
        depth_offset_range: [-0.1, 0.1],
        depth_scale_range: [0.8, 1.2],
        ..d
    };
    out.push(Condition::new(Factor::Depth, 1.0, 0.0, depth));
    for &s in &NOISE[1..] {
        let dist = DisturbanceConfig {
            obs_noise_std: s,
            ..d
        };
        out.push(Condition::new(Factor::Noise, s, 0.0, dist));
    }
    for &k in &DELAYS[1..] {
        let dist = DisturbanceConfig {
            action_delay_steps: k,
            ..d
        };
        out.push(Condition::new(Factor::Delay, f64::from(k), 0.0, dist));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_is_still_water_then_one_factor_at_a_time() {
        let g = conditions();
        assert_eq!(g.len(), 1 + 4 * 4 + 1 + 2 + 2);
        assert_eq!(g[0].factor, Factor::Still);
        assert!(!g[0].disturbance.any());
        for c in &g[1..] {
            let d = &c.disturbance;
            let on = [
                d.has_current(),
                d.depth_scale_range != [1.0, 1.0],
                d.obs_noise_std > 0.0,
                d.action_delay_steps > 0,
            ];
            assert_eq!(on.iter().filter(|&&x| x).count(), 1, "{c:?}");
            match c.factor {
                Factor::Current => {
                    assert_eq!((d.current_speed, d.current_heading), (c.level, c.heading))
                }
                Factor::Noise => assert_eq!(d.obs_noise_std, c.level),
                Factor::Delay => assert_eq!(f64::from(d.action_delay_steps), c.level),
                Factor::Depth => assert_eq!(d.depth_offset_range, [-0.1, 0.1]),
                Factor::Still => panic!("still water twice"),
            }
        }
        let json = serde_json::to_value(&g[5]).expect("json");
        assert_eq!(json["factor"], "current");
        assert_eq!(
            serde_json::to_value(Group::MpcTold).expect("json"),
            "mpc told the current"
        );
        assert_eq!(g[5].describe(), "a 0.1 units/s current towards 0°");
    }
}
