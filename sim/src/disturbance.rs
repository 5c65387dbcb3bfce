//! `[env.disturbance]`: what the paper leaves out — a surface current, depth variation, sensor
//! noise and actuation delay. All off by default (still water is the specification), and with
//! all off no random number is drawn and no arithmetic changes, so trajectories stay
//! bit-identical to the specification's (the golden tests).
//!
//! - **Current.** The water at the surface moves at `current_speed` towards `current_heading`
//!   plus an Ornstein–Uhlenbeck part per axis (`current_sigma`, `current_tau`). The buoy's
//!   damping and the surface cable's drag act on their velocity relative to the water, so a
//!   buoy without thrust drifts to the water's velocity at the rate its damping sets. The
//!   robot and the underwater cable are below the current.
//! - **Depth variation.** Each episode draws an offset and a scale of the robot's depth law:
//!   h' = c + offset + scale · (h − c), c the law's centre (the path's mean depth, or the middle
//!   of `[depth_min, depth_max]`), at least `MIN_DEPTH`.
//! - **Observation noise.** Gaussian with `obs_noise_std` on the positions and velocities the
//!   controllers see (s indices 0–3 and 5–8); the distance s[4], the buoy's speed and heading,
//!   the reward and every metric use the true state.
//! - **Actuation delay.** The action chosen at step t is applied at step t + `action_delay_steps`
//!   (the buoy holds still, action 0, until the first chosen action arrives).
//!
//! Draws come from a stream of their own (seeded from the environment's seed), so switching a
//! disturbance on does not change the robot's random walk or the starts.

use std::collections::VecDeque;

use buoy_base::draw::normal;
use rand_core::{RngCore, SeedableRng};
use rand_pcg::Pcg64;

use crate::config::Observation;
use crate::config::disturbance::{DisturbanceConfig, RandomizeConfig};

/// The shallowest depth a varied depth law may reach.
pub const MIN_DEPTH: f64 = 0.05;

/// One environment's disturbance state.
#[derive(Clone, Debug)]
pub(crate) struct Disturbance {
    cfg: DisturbanceConfig,
    randomize: Option<RandomizeConfig>,
    rng: Pcg64,
    /// The varying part of the current (units per s).
    ou: [f64; 2],
    depth_offset: f64,
    depth_scale: f64,
    /// The pushes chosen but not yet applied (stay before the first).
    queue: VecDeque<[f64; 2]>,
}

impl Disturbance {
    pub(crate) fn new(
        cfg: DisturbanceConfig,
        randomize: Option<RandomizeConfig>,
        seed: u64,
    ) -> Self {
        Self {
            cfg,
            randomize,
            rng: Pcg64::seed_from_u64(seed ^ 0xD157_0B5E_ED00_0017),
            ou: [0.0; 2],
            depth_offset: 0.0,
            depth_scale: 1.0,
            queue: VecDeque::new(),
        }
    }

    fn uniform_in(&mut self, [lo, hi]: [f64; 2]) -> f64 {
        if lo == hi {
            return lo;
        }
        let u = ((self.rng.next_u64() >> 11) as f64) / (1u64 << 53) as f64;
        lo + (hi - lo) * u
    }

    /// A new episode: the depth law's offset and scale, the current's varying part from its
    /// stationary distribution, an empty actuation pipeline.
    pub(crate) fn reset(&mut self) {
        if let Some(r) = self.randomize {
            self.cfg.current_speed = self.uniform_in(r.current_speed);
            self.cfg.current_heading = self.uniform_in(r.current_heading);
            self.cfg.current_sigma = self.uniform_in(r.current_sigma);
            self.cfg.depth_offset_range = [self.uniform_in(r.depth_offset); 2];
            self.cfg.depth_scale_range = [self.uniform_in(r.depth_scale); 2];
            self.cfg.obs_noise_std = self.uniform_in(r.obs_noise_std);
            let [lo, hi] = r.action_delay_steps;
            let span = u64::from(hi - lo) + 1;
            self.cfg.action_delay_steps = lo + (self.rng.next_u64() % span) as u32;
        }
        self.depth_offset = self.uniform_in(self.cfg.depth_offset_range);
        self.depth_scale = self.uniform_in(self.cfg.depth_scale_range);
        self.ou = if self.cfg.current_sigma > 0.0 {
            [
                self.cfg.current_sigma * normal(&mut self.rng),
                self.cfg.current_sigma * normal(&mut self.rng),
            ]
        } else {
            [0.0; 2]
        };
        self.queue.clear();
        self.queue.extend(std::iter::repeat_n(
            [0.0; 2],
            self.cfg.action_delay_steps as usize,
        ));
    }

    /// Whether the water moves this episode.
    pub(crate) fn has_current(&self) -> bool {
        self.cfg.has_current()
    }

    /// Whether the water may move in some episode (the cables then follow its velocity, zero
    /// included, every step).
    pub(crate) fn water_may_move(&self) -> bool {
        self.cfg.has_current() || self.randomize.is_some()
    }

    /// The water's velocity now.
    pub(crate) fn water(&self) -> [f64; 2] {
        let [x, y] = self.cfg.mean_current();
        [x + self.ou[0], y + self.ou[1]]
    }

    /// Advances the current's varying part by `dt` (exact OU transition).
    pub(crate) fn advance_current(&mut self, dt: f64) {
        if self.cfg.current_sigma > 0.0 {
            let a = (-dt / self.cfg.current_tau).exp();
            let s = self.cfg.current_sigma * (1.0 - a * a).sqrt();
            for k in 0..2 {
                self.ou[k] = a * self.ou[k] + s * normal(&mut self.rng);
            }
        }
    }

    /// The push applied now when the push `chosen` is chosen.
    pub(crate) fn delay(&mut self, chosen: [f64; 2]) -> [f64; 2] {
        if self.cfg.action_delay_steps == 0 {
            return chosen;
        }
        self.queue.push_back(chosen);
        self.queue.pop_front().unwrap_or([0.0; 2])
    }

    /// The depth law varied: `centre + offset + scale · (depth − centre)`.
    pub(crate) fn depth(&self, depth: f64, centre: f64) -> f64 {
        (centre + self.depth_offset + self.depth_scale * (depth - centre)).max(MIN_DEPTH)
    }

    /// Adds the sensor noise to `obs`'s positions and velocities.
    pub(crate) fn sense(&mut self, obs: &mut Observation) {
        if self.cfg.obs_noise_std > 0.0 {
            for i in [0, 1, 2, 3, 5, 6, 7, 8] {
                obs[i] += self.cfg.obs_noise_std * normal(&mut self.rng);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use buoy_base::InvalidSetting;

    #[test]
    fn the_varying_current_has_the_configured_spread_and_correlation_time() {
        let cfg = DisturbanceConfig {
            current_speed: 0.1,
            current_heading: 0.0,
            current_sigma: 0.05,
            current_tau: 2.0,
            ..DisturbanceConfig::default()
        };
        let mut d = Disturbance::new(cfg, None, 11);
        d.reset();
        let dt = 0.1;
        let (mut xs, mut n) = (Vec::new(), 0);
        while n < 200_000 {
            d.advance_current(dt);
            let w = d.water();
            xs.push(w[0] - 0.1);
            n += 1;
        }
        let mean = xs.iter().sum::<f64>() / xs.len() as f64;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / xs.len() as f64;
        let lag1 = xs
            .windows(2)
            .map(|w| (w[0] - mean) * (w[1] - mean))
            .sum::<f64>()
            / (xs.len() - 1) as f64
            / var;
        assert!(mean.abs() < 0.005, "mean {mean}");
        assert!((var.sqrt() - 0.05).abs() < 0.0025, "std {}", var.sqrt());
        assert!((lag1 - (-dt / 2.0f64).exp()).abs() < 0.01, "lag-1 {lag1}");
    }

    #[test]
    fn bad_disturbances_are_refused_with_the_field_named() {
        assert!(DisturbanceConfig::default().validate().is_ok());
        assert!(!DisturbanceConfig::default().any());
        for (cfg, field) in [
            (
                DisturbanceConfig {
                    current_speed: -1.0,
                    ..DisturbanceConfig::default()
                },
                "disturbance.current_speed",
            ),
            (
                DisturbanceConfig {
                    current_tau: 0.0,
                    ..DisturbanceConfig::default()
                },
                "disturbance.current_tau",
            ),
            (
                DisturbanceConfig {
                    depth_scale_range: [1.5, 0.5],
                    ..DisturbanceConfig::default()
                },
                "disturbance.depth_scale_range",
            ),
            (
                DisturbanceConfig {
                    obs_noise_std: f64::NAN,
                    ..DisturbanceConfig::default()
                },
                "disturbance.obs_noise_std",
            ),
        ] {
            match cfg.validate() {
                Err(InvalidSetting { key, .. }) => assert_eq!(key, field),
                other => panic!("{field}: {other:?}"),
            }
        }
    }
}
