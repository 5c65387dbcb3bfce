//! MPE point-particle dynamics shared by the buoy, the Env2 robot and the controllers' models.

use crate::config::{EnvConfig, IntegrationOrder};

/// A point particle in the horizontal plane.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Particle {
    /// Position (x east, y north), world units.
    pub p: [f64; 2],
    /// Velocity, world units per second.
    pub v: [f64; 2],
}

/// The dynamics parameters of one kind of particle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParticleParams {
    /// Acceleration per unit action.
    pub accel: f64,
    /// Speed limit.
    pub vmax: f64,
    /// Half side of the box [−b, b]² it is confined to.
    pub half_box: f64,
    /// Velocity kept per step, 1 − damping.
    pub keep: f64,
    /// Step length (s).
    pub dt: f64,
    /// Mass.
    pub mass: f64,
    /// Update order.
    pub order: IntegrationOrder,
}

impl ParticleParams {
    /// The buoy's parameters.
    pub fn buoy(cfg: &EnvConfig) -> Self {
        Self::new(cfg, cfg.buoy_accel, cfg.buoy_vmax, cfg.buoy_box)
    }

    /// The Env2 robot's parameters.
    pub fn robot(cfg: &EnvConfig) -> Self {
        Self::new(cfg, cfg.robot_accel, cfg.robot_vmax, cfg.robot_box)
    }

    fn new(cfg: &EnvConfig, accel: f64, vmax: f64, half_box: f64) -> Self {
        Self {
            accel,
            vmax,
            half_box,
            keep: 1.0 - cfg.damping,
            dt: cfg.dt_s,
            mass: cfg.mass,
            order: cfg.integration_order,
        }
    }
}

impl Particle {
    /// One MPE step under the unit direction `dir` (section 2), then the walls.
    #[inline]
    pub fn integrate(&mut self, dir: [f64; 2], k: &ParticleParams) {
        if k.order == IntegrationOrder::PositionFirst {
            self.p[0] += self.v[0] * k.dt;
            self.p[1] += self.v[1] * k.dt;
        }
        let push = (k.accel / k.mass) * k.dt;
        let mut vx = self.v[0] * k.keep + dir[0] * push;
        let mut vy = self.v[1] * k.keep + dir[1] * push;
        let speed = (vx * vx + vy * vy).sqrt();
        if speed > k.vmax {
            let scale = k.vmax / speed;
            vx *= scale;
            vy *= scale;
        }
        self.v = [vx, vy];
        if k.order == IntegrationOrder::MpeOriginal {
            self.p[0] += vx * k.dt;
            self.p[1] += vy * k.dt;
        }
        self.walls(k);
    }

    /// [`Particle::integrate`] in water moving at `w`: the damping and the speed limit act on
    /// the velocity relative to the water, so with no thrust the velocity relaxes to `w`.
    #[inline]
    pub fn integrate_in(&mut self, dir: [f64; 2], k: &ParticleParams, w: [f64; 2]) {
        if k.order == IntegrationOrder::PositionFirst {
            self.p[0] += self.v[0] * k.dt;
            self.p[1] += self.v[1] * k.dt;
        }
        let push = (k.accel / k.mass) * k.dt;
        let mut rx = (self.v[0] - w[0]) * k.keep + dir[0] * push;
        let mut ry = (self.v[1] - w[1]) * k.keep + dir[1] * push;
        let speed = (rx * rx + ry * ry).sqrt();
        if speed > k.vmax {
            let scale = k.vmax / speed;
            rx *= scale;
            ry *= scale;
        }
        self.v = [rx + w[0], ry + w[1]];
        if k.order == IntegrationOrder::MpeOriginal {
            self.p[0] += self.v[0] * k.dt;
            self.p[1] += self.v[1] * k.dt;
        }
        self.walls(k);
    }

    /// The box: a particle past a wall is put back on it and loses its outward velocity.
    #[inline]
    fn walls(&mut self, k: &ParticleParams) {
        for c in 0..2 {
            if self.p[c] > k.half_box {
                self.p[c] = k.half_box;
                if self.v[c] > 0.0 {
                    self.v[c] = 0.0;
                }
            } else if self.p[c] < -k.half_box {
                self.p[c] = -k.half_box;
                if self.v[c] < 0.0 {
                    self.v[c] = 0.0;
                }
            }
        }
    }

    /// Speed ‖v‖.
    #[inline]
    pub fn speed(&self) -> f64 {
        (self.v[0] * self.v[0] + self.v[1] * self.v[1]).sqrt()
    }
}
