//! The winch's reel and the cable it pays out (`[env.reel]`): the surface cable A → B as a
//! chain of `n_ab` nodes whose segments have rest length `L_paid / (n_ab − 1)` and pull only
//! when stretched past it (taut), never when shorter (slack). The winch sets `L_paid` each
//! step within a reel-speed limit; the winch tension is the first segment's.
//!
//! The reel is simulated beside the environment, driven by the buoy's positions, and never
//! acts on the buoy (the specification's cables do not either), so the environment's
//! trajectories are the same with or without it. The model, its units and why its defaults
//! are what they are: `docs/reel.md`.
//!
//! Integration is the specification's (section 6): per node, per substep h = dt / substeps,
//! `v ← (v + h·f/m)/(1 + C·h); x ← x + h·v` with the forces of the current
//! positions (Jacobi), B's position and `L_paid` interpolated linearly across the substeps.
//! Cost per environment step: `substeps × (n_ab − 1)` segments, one square root each.

use serde::{Deserialize, Serialize};

use crate::SimError;
use crate::config::EnvConfig;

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
    /// Largest reel speed |dL_paid/dt| (world units per s).
    pub reel_speed: f64,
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
    pub fn validate(&self, env: &EnvConfig) -> Result<(), SimError> {
        let bad =
            |field: &'static str, reason: String| Err(SimError::InvalidConfig { field, reason });
        for (field, v) in [
            ("reel.stiffness", self.stiffness),
            ("reel.cable_mass", self.cable_mass),
            ("reel.reel_speed", self.reel_speed),
            ("reel.max_tension", self.max_tension),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, format!("must be a finite number > 0, got {v}"));
            }
        }
        for (field, v) in [
            ("reel.drag", self.drag),
            ("reel.slack_allowance", self.slack_allowance),
            ("reel.margin", self.margin),
            ("reel.tension_target", self.tension_target),
            ("reel.tension_kp", self.tension_kp),
            ("reel.tension_ki", self.tension_ki),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, format!("must be a finite number >= 0, got {v}"));
            }
        }
        if self.tension_target > self.max_tension {
            return bad(
                "reel.tension_target",
                format!(
                    "must lie inside the safe band [0, {}], got {}",
                    self.max_tension, self.tension_target
                ),
            );
        }
        let h_omega = env.substep_s() * 2.0 * (self.stiffness / self.node_mass(env)).sqrt();
        if h_omega >= 2.0 {
            return bad(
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

/// The reel and its cable after a step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ReelState {
    /// L_paid: cable paid out (world units).
    pub paid: f64,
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
    tension: f64,
    peak: f64,
    substeps: u32,
    h: f64,
    c_drag: f64,
    /// 1 / node mass.
    inv_mass: f64,
    dt: f64,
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
            tension: 0.0,
            peak: 0.0,
            substeps: env.substeps,
            h: env.substep_s(),
            c_drag: cfg.drag,
            inv_mass: 1.0 / cfg.node_mass(env),
            dt: env.dt_s,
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
        self.tension = 0.0;
        self.peak = 0.0;
    }

    /// The state now.
    pub fn state(&self) -> ReelState {
        ReelState {
            paid: self.paid,
            span: dist(self.a, self.x[self.x.len() - 1]),
            tension: self.tension,
            peak: self.peak,
        }
    }

    /// The paid-out length the reel reaches this step when commanded `target`: `target`
    /// clamped to `reel_speed × dt` of the current length (and to ≥ 0).
    pub fn reachable(&self, target: f64) -> f64 {
        let step = self.cfg.reel_speed * self.dt;
        let t = if target.is_finite() {
            target
        } else {
            self.paid
        };
        t.clamp(self.paid - step, self.paid + step).max(0.0)
    }

    /// One environment step: the reel moves towards `command` (within its speed limit) while
    /// B moves from where it is to `b`. Returns the state after the step.
    pub fn step(&mut self, b: [f64; 2], command: f64) -> ReelState {
        let n = self.x.len();
        let (b0, p0) = (self.x[n - 1], self.paid);
        let p1 = self.reachable(command);
        let (k, h, im) = (self.cfg.stiffness, self.h, self.inv_mass);
        let inv = 1.0 / (1.0 + self.c_drag * h);
        let segs = (n - 1) as f64;
        for s in 1..=self.substeps {
            let frac = f64::from(s) / f64::from(self.substeps);
            let rest = ((1.0 - frac) * p0 + frac * p1) / segs;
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
                for j in 0..2 {
                    self.v[i][j] = (self.v[i][j] + h * im * self.f[i][j]) * inv;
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
        self.paid = p1;
        let rest = p1 / segs;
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

    fn env() -> EnvConfig {
        EnvConfig::default()
    }

    /// B held still at `b`, the reel commanded to `paid` (reachable at once: a fast reel).
    fn settle(b: [f64; 2], paid: f64, steps: usize) -> ReelCable {
        let cfg = ReelConfig {
            reel_speed: 100.0,
            ..ReelConfig::default()
        };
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
        let cfg = ReelConfig::default();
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
                Err(SimError::InvalidConfig { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{field}: {other:?}"),
            }
        }
    }
}
