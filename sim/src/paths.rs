//! The two evaluation trajectories of section 5: robot positions r_t and depths h_r(t).

use std::f64::consts::PI;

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
                    let w = wps[idx];
                    let prev: [f64; 2] = positions[t - 1];
                    let d = [w[0] - prev[0], w[1] - prev[1]];
                    let dist = d[0].hypot(d[1]);
                    positions.push(if dist < p.path1_speed {
                        w
                    } else {
                        [
                            prev[0] + p.path1_speed * d[0] / dist,
                            prev[1] + p.path1_speed * d[1] / dist,
                        ]
                    });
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
}
