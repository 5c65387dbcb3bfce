//! The winch's reel and the cable it pays out (`[env.reel]`): the surface cable A → B as a
//! chain of `n_ab` nodes whose segments have rest length `L_paid / (n_ab − 1)` and pull only
//! when stretched past it (taut), never when shorter (slack). The winch commands the reel's
//! line speed; its drive ([`Drive`]) follows with a first-order lag within the motor's
//! speed and torque (acceleration) limits. The winch tension is the first segment's. The
//! cable's drag acts on its velocity relative to the water (`[env.disturbance]`'s mean
//! current).
//!
//! The reel is simulated beside the environment, driven by the buoy's positions, and never
//! acts on the buoy (the specification's cables do not either), so the environment's
//! trajectories are the same with or without it. The model, its units and why its defaults
//! are what they are: `docs/reel.md`.
//!
//! Integration is the specification's (section 6): per node, per substep h = dt / substeps,
//! `v ← (v + h·f/m + C·h·w)/(1 + C·h); x ← x + h·v` (w the water's velocity) with the forces
//! of the current positions (Jacobi), B's position interpolated linearly across the substeps
//! and `L_paid` advanced by the drive each substep.
//! Cost per environment step: `substeps × (n_ab − 1)` segments, one square root each.

use serde::{Deserialize, Serialize};

use crate::config::EnvConfig;
use crate::config::reel::ReelConfig;

/// The reel's drive: line speed in response to a commanded speed, within the motor's speed
/// and torque limits. Per substep h, with v* the command clamped to ±`reel_speed`: the lag's
/// exact step towards v*, Δv = (v* − v)·(1 − e^(−h/τ)), clamped to ±`max_accel`·h; then the
/// paid-out length moves by v·h (never below 0). With τ = 0 and no acceleration limit the
/// speed is the command's at once.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Drive {
    vmax: f64,
    accel_step: f64,
    lag: f64,
    h: f64,
}

impl Drive {
    /// The drive of `cfg` at substep `h` (s).
    pub fn new(cfg: &ReelConfig, h: f64) -> Self {
        Self {
            vmax: cfg.reel_speed,
            accel_step: cfg.max_accel * h,
            lag: if cfg.drive_tau_s > 0.0 {
                1.0 - (-h / cfg.drive_tau_s).exp()
            } else {
                1.0
            },
            h,
        }
    }

    /// One substep from line speed `v` and paid-out length `paid` under command `command`
    /// (units/s); returns the new (speed, paid).
    pub fn substep(&self, v: f64, paid: f64, command: f64) -> (f64, f64) {
        let target = command.clamp(-self.vmax, self.vmax);
        let dv = ((target - v) * self.lag).clamp(-self.accel_step, self.accel_step);
        let mut v = (v + dv).clamp(-self.vmax, self.vmax);
        let mut paid = paid + v * self.h;
        if paid < 0.0 {
            paid = 0.0;
            v = 0.0;
        }
        (v, paid)
    }
}

/// The reel and its cable after a step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ReelState {
    /// L_paid: cable paid out (world units).
    pub paid: f64,
    /// The reel's line speed dL_paid/dt (world units per s).
    #[serde(default)]
    pub speed: f64,
    /// Straight-line distance A → B (the least cable that reaches the buoy).
    pub span: f64,
    /// Winch tension: the first segment's, `stiffness × max(0, length − rest)` (what the
    /// winch's load cell measures).
    pub tension: f64,
    /// The largest segment tension along the cable (where it would part). Drag on the moving
    /// cable makes it larger towards the buoy than at the winch.
    pub peak: f64,
}

impl ReelState {
    /// Paid-out length beyond the span (negative when the cable is stretched).
    pub fn slack(&self) -> f64 {
        self.paid - self.span
    }
}

/// The paid-out surface cable of one environment.
#[derive(Clone, Debug)]
pub struct ReelCable {
    cfg: ReelConfig,
    /// Anchor A (x, y): the winch.
    a: [f64; 2],
    /// Node positions (x, y), A first, B last.
    x: Vec<[f64; 2]>,
    /// Node velocities.
    v: Vec<[f64; 2]>,
    /// Scratch: forces of the current positions.
    f: Vec<[f64; 2]>,
    paid: f64,
    /// Line speed (units/s).
    speed: f64,
    tension: f64,
    peak: f64,
    substeps: u32,
    h: f64,
    c_drag: f64,
    /// 1 / node mass.
    inv_mass: f64,
    dt: f64,
    drive: Drive,
    /// The water's velocity (units/s): the cable's drag acts on its velocity relative to it.
    water: [f64; 2],
}

fn dist(p: [f64; 2], q: [f64; 2]) -> f64 {
    (q[0] - p[0]).hypot(q[1] - p[1])
}

/// Tension of a segment from `p` to `q` of rest length `rest`: `k · stretch`, 0 when slack.
fn pull(k: f64, rest: f64, p: [f64; 2], q: [f64; 2]) -> f64 {
    k * (dist(p, q) - rest).max(0.0)
}

impl ReelCable {
    /// A cable of `env.n_ab` nodes from the winch to `b`, laid straight at rest with exactly
    /// the span paid out (neither taut nor slack).
    pub fn new(env: &EnvConfig, cfg: ReelConfig, b: [f64; 2]) -> Self {
        let n = env.n_ab;
        let a = [env.winch[0], env.winch[1]];
        let mut c = Self {
            cfg,
            a,
            x: vec![[0.0; 2]; n],
            v: vec![[0.0; 2]; n],
            f: vec![[0.0; 2]; n],
            paid: 0.0,
            speed: 0.0,
            tension: 0.0,
            peak: 0.0,
            substeps: env.substeps,
            h: env.substep_s(),
            c_drag: cfg.drag,
            inv_mass: 1.0 / cfg.node_mass(env),
            dt: env.dt_s,
            drive: Drive::new(&cfg, env.substep_s()),
            water: env.disturbance.mean_current(),
        };
        c.reset(b);
        c
    }

    /// Lays the cable straight from A to `b` at rest, paid out to the span.
    pub fn reset(&mut self, b: [f64; 2]) {
        let n = self.x.len();
        for (i, (x, v)) in self.x.iter_mut().zip(&mut self.v).enumerate() {
            let s = i as f64 / (n - 1) as f64;
            *x = [
                (1.0 - s) * self.a[0] + s * b[0],
                (1.0 - s) * self.a[1] + s * b[1],
            ];
            *v = [0.0; 2];
        }
        self.paid = dist(self.a, b);
        self.speed = 0.0;
        self.tension = 0.0;
        self.peak = 0.0;
    }

    /// The drive (to plan with).
    pub fn drive(&self) -> &Drive {
        &self.drive
    }

    /// The state now.
    pub fn state(&self) -> ReelState {
        ReelState {
            paid: self.paid,
            speed: self.speed,
            span: dist(self.a, self.x[self.x.len() - 1]),
            tension: self.tension,
            peak: self.peak,
        }
    }

    /// One environment step commanding the paid-out length `target` for the end of the step
    /// (a position reference): the speed command that would reach it within the step,
    /// (target − L_paid)/dt, through the drive. A NaN target commands speed 0.
    pub fn step(&mut self, b: [f64; 2], target: f64) -> ReelState {
        let command = if target.is_finite() {
            (target - self.paid) / self.dt
        } else {
            0.0
        };
        self.step_speed(b, command)
    }

    /// One environment step: the drive follows the speed `command` (units/s) while B moves
    /// from where it is to `b`. Returns the state after the step.
    pub fn step_speed(&mut self, b: [f64; 2], command: f64) -> ReelState {
        let n = self.x.len();
        let b0 = self.x[n - 1];
        let command = if command.is_finite() { command } else { 0.0 };
        let (k, h, im) = (self.cfg.stiffness, self.h, self.inv_mass);
        let inv = 1.0 / (1.0 + self.c_drag * h);
        // Implicit drag against the water: m·v̇ = f − C·m·(v − w).
        let pull_w = [
            self.c_drag * h * self.water[0],
            self.c_drag * h * self.water[1],
        ];
        let segs = (n - 1) as f64;
        for s in 1..=self.substeps {
            let frac = f64::from(s) / f64::from(self.substeps);
            (self.speed, self.paid) = self.drive.substep(self.speed, self.paid, command);
            let rest = self.paid / segs;
            self.f.fill([0.0; 2]);
            for i in 0..n - 1 {
                let d = [
                    self.x[i + 1][0] - self.x[i][0],
                    self.x[i + 1][1] - self.x[i][1],
                ];
                let len = d[0].hypot(d[1]);
                if len > rest {
                    let pull = k * (len - rest) / len;
                    for (j, dj) in d.iter().enumerate() {
                        self.f[i][j] += pull * dj;
                        self.f[i + 1][j] -= pull * dj;
                    }
                }
            }
            for i in 1..n - 1 {
                for (j, w) in pull_w.iter().enumerate() {
                    self.v[i][j] = (self.v[i][j] + h * im * self.f[i][j] + w) * inv;
                    self.x[i][j] += h * self.v[i][j];
                }
            }
            // The ends are placed, not integrated: A is fixed, B follows the buoy.
            self.x[n - 1] = [
                (1.0 - frac) * b0[0] + frac * b[0],
                (1.0 - frac) * b0[1] + frac * b[1],
            ];
            self.x[0] = self.a;
        }
        let rest = self.paid / segs;
        self.tension = pull(k, rest, self.x[0], self.x[1]);
        self.peak = self
            .x
            .windows(2)
            .map(|w| pull(k, rest, w[0], w[1]))
            .fold(0.0, f64::max);
        self.state()
    }

    /// Node positions (x, y), A first.
    pub fn nodes(&self) -> &[[f64; 2]] {
        &self.x
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use buoy_base::InvalidSetting;

    fn env() -> EnvConfig {
        EnvConfig::default()
    }

    /// A reel whose drive reaches any commanded length within a step.
    fn fast() -> ReelConfig {
        ReelConfig {
            reel_speed: 100.0,
            drive_tau_s: 0.0,
            max_accel: 1e9,
            ..ReelConfig::default()
        }
    }

    /// B held still at `b`, the reel commanded to `paid` (reachable at once: a fast reel).
    fn settle(b: [f64; 2], paid: f64, steps: usize) -> ReelCable {
        let cfg = fast();
        let mut c = ReelCable::new(&env(), cfg, b);
        for _ in 0..steps {
            c.step(b, paid);
        }
        c
    }

    #[test]
    fn a_cable_paid_out_shorter_than_its_span_goes_taut_with_the_spring_laws_tension() {
        // Span from A = (0, −1) to B = (0.6, −0.2): 1.0. Paid out 0.9: every one of the 19
        // segments stretched by 0.1 / 19, so T = 400 · 0.1 / 19 = 2.1053 once at rest.
        let c = settle([0.6, -0.2], 0.9, 600);
        let s = c.state();
        assert!((s.span - 1.0).abs() < 1e-12, "{s:?}");
        assert!((s.tension - 400.0 * 0.1 / 19.0).abs() < 1e-6, "{s:?}");
        assert!((s.slack() + 0.1).abs() < 1e-12);
        // Straight: every node on the line A–B.
        for p in c.nodes() {
            let cross = (p[0] - 0.0) * (-0.2 + 1.0) - (p[1] + 1.0) * 0.6;
            assert!(cross.abs() < 1e-9, "{p:?}");
        }
    }

    #[test]
    fn a_cable_paid_out_longer_than_its_span_goes_slack_at_zero_tension() {
        // Taut first, then paid out past the span: the tension falls to exactly 0 and stays.
        let mut c = settle([0.6, -0.2], 0.9, 100);
        assert!(c.state().tension > 1.0);
        for _ in 0..200 {
            c.step([0.6, -0.2], 1.2);
        }
        let s = c.state();
        assert_eq!(s.tension, 0.0, "{s:?}");
        assert!((s.slack() - 0.2).abs() < 1e-12, "{s:?}");
        // Laid straight at rest with the span paid out, it pulls nothing either.
        let fresh = ReelCable::new(&env(), ReelConfig::default(), [0.6, -0.2]);
        assert_eq!(fresh.state().tension, 0.0);
        assert!(fresh.state().slack().abs() < 1e-12);
    }

    #[test]
    fn the_reel_moves_at_most_its_speed_limit_per_step() {
        // An instant drive (no lag, no torque limit): the speed limit alone.
        let cfg = ReelConfig {
            drive_tau_s: 0.0,
            max_accel: 1e9,
            ..ReelConfig::default()
        };
        let mut c = ReelCable::new(&env(), cfg, [0.0, 0.0]);
        let step = cfg.reel_speed * env().dt_s;
        let mut last = c.state().paid;
        for _ in 0..5 {
            let s = c.step([0.0, 0.0], 10.0);
            assert!(
                (s.paid - last - step).abs() < 1e-12,
                "{} -> {}",
                last,
                s.paid
            );
            last = s.paid;
        }
        for _ in 0..3 {
            let s = c.step([0.0, 0.0], -10.0);
            assert!((last - s.paid - step).abs() < 1e-12);
            last = s.paid;
        }
        // A command it can reach is reached exactly; a NaN command holds the length.
        let s = c.step([0.0, 0.0], last + 0.01);
        assert!((s.paid - last - 0.01).abs() < 1e-12);
        assert_eq!(c.step([0.0, 0.0], f64::NAN).paid, s.paid);
    }

    #[test]
    fn a_step_in_the_commanded_speed_gives_the_first_order_lag_s_response() {
        // Below the torque limit the line speed is v(t) = v*·(1 − e^(−t/τ)), exactly at every
        // substep, and the paid-out length its sum.
        let cfg = ReelConfig {
            drive_tau_s: 0.3,
            max_accel: 1e9,
            ..ReelConfig::default()
        };
        let e = env();
        let mut c = ReelCable::new(&e, cfg, [0.0, 0.0]);
        let (paid0, target) = (c.state().paid, 0.4);
        let h = e.substep_s();
        let mut want_paid = paid0;
        for step in 1..=12 {
            let s = c.step_speed([0.0, 0.0], target);
            let t = f64::from(step) * e.dt_s;
            let want = target * (1.0 - (-t / 0.3).exp());
            assert!(
                (s.speed - want).abs() < 1e-12,
                "t {t}: {} vs {want}",
                s.speed
            );
            for k in 1..=e.substeps {
                let tk = (f64::from(step - 1) * e.dt_s) + f64::from(k) * h;
                want_paid += h * target * (1.0 - (-tk / 0.3).exp());
            }
            assert!((s.paid - want_paid).abs() < 1e-12, "t {t}");
        }
    }

    #[test]
    fn the_torque_and_speed_limits_hold() {
        // A fast drive asked for 5 units/s: the speed rises by at most max_accel per second and
        // never passes reel_speed; asked to stop, it decelerates at the same limit.
        let cfg = ReelConfig {
            drive_tau_s: 0.01,
            max_accel: 1.0,
            ..ReelConfig::default()
        };
        let e = env();
        let mut c = ReelCable::new(&e, cfg, [0.0, 0.0]);
        let mut last = 0.0;
        for step in 1..=15 {
            let s = c.step_speed([0.0, 0.0], 5.0);
            let t = f64::from(step) * e.dt_s;
            assert!(
                s.speed <= (cfg.max_accel * t).min(cfg.reel_speed) + 1e-12,
                "t {t}"
            );
            assert!(s.speed - last <= cfg.max_accel * e.dt_s + 1e-12);
            last = s.speed;
        }
        assert!(
            (last - cfg.reel_speed).abs() < 1e-12,
            "at its speed limit: {last}"
        );
        let s = c.step_speed([0.0, 0.0], 0.0);
        assert!((last - s.speed - cfg.max_accel * e.dt_s).abs() < 1e-12);
    }

    #[test]
    fn a_cross_current_carries_the_reels_cable_downstream() {
        // Water moving east at 0.2: a cable held at its span bows east, deepest mid-span;
        // still water leaves it on the line A–B.
        let bow = |w: f64| {
            let mut e = env();
            e.disturbance.current_speed = w;
            let b = [0.0, 0.0];
            let mut c = ReelCable::new(&e, fast(), b);
            let paid = c.state().paid + 0.05;
            for _ in 0..300 {
                c.step(b, paid);
            }
            c.nodes().iter().map(|p| p[0]).collect::<Vec<f64>>()
        };
        let still = bow(0.0);
        assert!(still.iter().all(|x| x.abs() < 1e-9), "{still:?}");
        let moving = bow(0.2);
        let mid = moving.len() / 2;
        assert!(moving[mid] > 0.01, "{moving:?}");
        assert!(moving[mid] > moving[1] && moving[mid] > moving[moving.len() - 2]);
    }

    #[test]
    fn a_buoy_running_away_from_a_held_reel_stretches_the_cable() {
        // The buoy leaves at its top speed while the reel holds: the stretch, and so the
        // tension, grows step by step.
        let e = env();
        let mut c = ReelCable::new(&e, ReelConfig::default(), [0.0, 0.0]);
        let paid = c.state().paid;
        let v = e.buoy_vmax * e.dt_s;
        let mut last = 0.0;
        for k in 1..=10 {
            let s = c.step([0.0, f64::from(k) * v], paid);
            assert!(s.tension > last, "step {k}: {s:?}");
            last = s.tension;
        }
    }

    #[test]
    fn bad_reel_constants_are_refused_with_the_field_named() {
        let e = env();
        assert!(ReelConfig::default().validate(&e).is_ok());
        for (cfg, field) in [
            (
                ReelConfig {
                    stiffness: f64::NAN,
                    ..ReelConfig::default()
                },
                "reel.stiffness",
            ),
            (
                ReelConfig {
                    stiffness: 1e6,
                    ..ReelConfig::default()
                },
                "reel.stiffness",
            ),
            (
                ReelConfig {
                    reel_speed: 0.0,
                    ..ReelConfig::default()
                },
                "reel.reel_speed",
            ),
            (
                ReelConfig {
                    tension_target: 5.0,
                    ..ReelConfig::default()
                },
                "reel.tension_target",
            ),
        ] {
            match cfg.validate(&e) {
                Err(InvalidSetting { key, .. }) => assert_eq!(key, field),
                other => panic!("{field}: {other:?}"),
            }
        }
    }
}
