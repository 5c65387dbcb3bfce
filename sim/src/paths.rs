//! The robot's precomputed trajectories: the two evaluation paths of section 5, and the
//! turning training world's random polylines (section 4), as robot positions r_t and depths
//! h_r(t).

use std::f64::consts::PI;

use buoy_base::draw::uniform;
use rand_core::RngCore;

use crate::config::{DepthWave, EnvConfig};

/// Which scripted path.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PathKind {
    /// Waypoints, target changes often.
    Path1,
    /// A circle, target changes slowly.
    Path2,
}

/// A precomputed path: `positions[t]` and `depths[t]` for t = 0..=horizon.
#[derive(Clone, Debug, PartialEq)]
pub struct PathTrack {
    /// Robot horizontal positions r_t, t = 0..=T.
    pub positions: Vec<[f64; 2]>,
    /// Robot depths h_r(t), t = 0..=T.
    pub depths: Vec<f64>,
}

fn depth_wave(w: &DepthWave, t: f64) -> f64 {
    w.mean + w.amplitude * (2.0 * PI * t / w.period_steps).sin()
}

/// One step of path1's rule: `speed` from `prev` toward `w`, snapping onto it when closer.
fn toward(prev: [f64; 2], w: [f64; 2], speed: f64) -> [f64; 2] {
    let d = [w[0] - prev[0], w[1] - prev[1]];
    let dist = d[0].hypot(d[1]);
    if dist < speed {
        w
    } else {
        [prev[0] + speed * d[0] / dist, prev[1] + speed * d[1] / dist]
    }
}

/// The turning world's draws (section 4, "Turns"): the ranges a random polyline is drawn
/// from. Speeds and dwell times bracket path1's (0.02 per step, 10 steps per waypoint) so the
/// robot turns as sharply as on path1, but no draw reproduces path1 or path2.
pub mod turns {
    /// Robot speed per episode, as a multiple of `paths.path1_speed`: U(0.5, 1.5).
    pub const SPEED: (f64, f64) = (0.5, 1.5);
    /// Steps spent on each leg before the next waypoint becomes the target: 5..=15.
    pub const DWELL: (u32, u32) = (5, 15);
    /// Distance from one waypoint to the next (world units): U(0.15, 0.5).
    pub const LEG: (f64, f64) = (0.15, 0.5);
    /// Depth wave amplitude (world units): U(0, 0.2), kept inside [depth_min, depth_max].
    pub const DEPTH_AMPLITUDE: f64 = 0.2;
    /// Depth wave period (steps): U(40, 200).
    pub const DEPTH_PERIOD: (f64, f64) = (40.0, 200.0);
}

impl PathTrack {
    /// Computes the path for steps 0..=`cfg.horizon`.
    ///
    /// path1: at step t the robot moves `path1_speed` toward waypoint
    /// min(⌊t / steps_per_waypoint⌋ + 1, last), snapping onto it when closer than one step.
    /// path2: r(t) = centre + radius · (cos 2πt/P, sin 2πt/P).
    pub fn new(kind: PathKind, cfg: &EnvConfig) -> Self {
        let p = &cfg.paths;
        let n = cfg.horizon as usize + 1;
        let mut positions = Vec::with_capacity(n);
        let mut depths = Vec::with_capacity(n);
        match kind {
            PathKind::Path1 => {
                let wps = &p.path1_waypoints;
                positions.push(wps[0]);
                for t in 1..n {
                    let idx = (t / p.path1_steps_per_waypoint as usize + 1).min(wps.len() - 1);
                    positions.push(toward(positions[t - 1], wps[idx], p.path1_speed));
                }
                depths.extend((0..n).map(|t| depth_wave(&p.path1_depth, t as f64)));
            }
            PathKind::Path2 => {
                for t in 0..n {
                    let ang = 2.0 * PI * t as f64 / p.path2_period_steps;
                    positions.push([
                        p.path2_radius * ang.cos() + p.path2_center[0],
                        p.path2_radius * ang.sin() + p.path2_center[1],
                    ]);
                }
                depths.extend((0..n).map(|t| depth_wave(&p.path2_depth, t as f64)));
            }
        }
        Self { positions, depths }
    }

    /// A random polyline of the turning world from `start` (depth `depth` at t = 0), drawn
    /// from `rng` in this order: the speed, the depth wave (amplitude, period, phase), then per
    /// leg its dwell, heading and length. The robot follows path1's rule: at `speed` per step
    /// toward the current waypoint, snapping onto it; a waypoint that would leave the start box
    /// is reflected back into it.
    pub fn turns(cfg: &EnvConfig, start: [f64; 2], depth: f64, rng: &mut impl RngCore) -> Self {
        use turns::*;
        let n = cfg.horizon as usize + 1;
        let between = |(lo, hi): (f64, f64), u: f64| lo + (hi - lo) * u;
        let speed = cfg.paths.path1_speed * between(SPEED, uniform(rng));
        // The wave stays inside the depth range and passes through `depth` at t = 0.
        let room = (depth - cfg.depth_min).min(cfg.depth_max - depth).max(0.0);
        let amplitude = DEPTH_AMPLITUDE.min(room) * uniform(rng);
        let period = between(DEPTH_PERIOD, uniform(rng));
        let phase = 2.0 * PI * uniform(rng);
        let b = cfg.start_box;
        let reflect = |x: f64| {
            if x > b {
                2.0 * b - x
            } else if x < -b {
                -2.0 * b - x
            } else {
                x
            }
        };
        let mut positions = Vec::with_capacity(n);
        positions.push(start);
        let mut waypoint = start;
        let mut left = 0u32;
        for t in 1..n {
            if left == 0 {
                let span = DWELL.1 - DWELL.0 + 1;
                left = DWELL.0 + ((f64::from(span) * uniform(rng)) as u32).min(span - 1);
                let heading = 2.0 * PI * uniform(rng);
                let leg = between(LEG, uniform(rng));
                waypoint = [
                    reflect(waypoint[0] + leg * heading.cos()),
                    reflect(waypoint[1] + leg * heading.sin()),
                ];
            }
            left -= 1;
            positions.push(toward(positions[t - 1], waypoint, speed));
        }
        let depths = (0..n)
            .map(|t| {
                let a = 2.0 * PI * t as f64 / period + phase;
                depth + amplitude * (a.sin() - phase.sin())
            })
            .map(|h| h.clamp(cfg.depth_min, cfg.depth_max))
            .collect();
        Self { positions, depths }
    }
}
