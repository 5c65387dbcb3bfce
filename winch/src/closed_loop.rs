//! The closed loop: winch controllers, each commanding the reel's paid-out length L_paid for
//! the next step, and what each does to the cable (tension, slack, reel travel).
//!
//! The buoy's trajectory does not depend on the winch (the reel never acts on it), so every
//! controller drives its own reel ([`buoy_sim::ReelCable`]) beside the others along the same
//! episode, each from the same start. At step t each knows what a real winch would: the
//! lengths and tension up to t (and, for `transformer`, the model's prediction of t + 1), except
//! `oracle`, which knows where the buoy will be at t + 1.

use buoy_sim::{EnvConfig, ReelCable, ReelConfig};
use serde::{Deserialize, Serialize};

/// A winch controller.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Controller {
    /// L_paid = L_AB(t) + margin: pay out what the cable needs now.
    Persistence,
    /// L_paid = 2·L_AB(t) − L_AB(t − 1) + margin.
    Linear,
    /// L_paid = the winch transformer's L_AB(t + 1) + margin.
    Transformer,
    /// A PI controller on the measured tension (the industrial baseline): pays out while the
    /// tension is above its set point, reels in while below.
    Tension,
    /// L_paid = |A − B(t + 1)| + margin: knows the next buoy position.
    Oracle,
}

impl Controller {
    /// Every controller, in report order.
    pub const ALL: [Self; 5] = [
        Self::Persistence,
        Self::Linear,
        Self::Transformer,
        Self::Tension,
        Self::Oracle,
    ];

    /// The name in reports and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Self::Persistence => "persistence",
            Self::Linear => "linear",
            Self::Transformer => "transformer",
            Self::Tension => "tension",
            Self::Oracle => "oracle",
        }
    }
}

/// What the controllers may know when they command step t + 1.
#[derive(Clone, Copy, Debug)]
pub struct Known {
    /// L_AB(t).
    pub l_ab: f64,
    /// L_AB(t − 1) (L_AB(0) at the first step).
    pub l_ab_prev: f64,
    /// The winch transformer's prediction of L_AB(t + 1).
    pub predicted: f64,
    /// |A − B(t + 1)| (the oracle's only).
    pub span_next: f64,
}

/// One controller's figures over one or more episodes.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct ControllerScore {
    /// The controller.
    pub controller: String,
    /// Largest cable tension (the largest segment's, anywhere along the cable).
    pub peak_tension: f64,
    /// Mean over steps of the cable tension.
    pub mean_tension: f64,
    /// Largest winch tension (the first segment's: what a load cell at the winch measures).
    #[serde(default)]
    pub peak_winch_tension: f64,
    /// Fraction of steps with the cable tension above the safe band.
    pub above_band: f64,
    /// Fraction of steps with more slack than the allowance.
    pub slack_beyond: f64,
    /// Reel travel Σ|ΔL_paid| per episode.
    pub reel_travel: f64,
    /// Steps scored.
    pub steps: usize,
    /// Episodes scored.
    pub episodes: usize,
}

impl ControllerScore {
    /// Merges `other` (more episodes of the same controller) into `self`.
    pub fn merge(&mut self, other: &Self) {
        let (a, b) = (self.steps as f64, other.steps as f64);
        let w = |x: f64, y: f64| {
            if a + b > 0.0 {
                (x * a + y * b) / (a + b)
            } else {
                0.0
            }
        };
        let (ea, eb) = (self.episodes as f64, other.episodes as f64);
        self.mean_tension = w(self.mean_tension, other.mean_tension);
        self.above_band = w(self.above_band, other.above_band);
        self.slack_beyond = w(self.slack_beyond, other.slack_beyond);
        self.reel_travel = if ea + eb > 0.0 {
            (self.reel_travel * ea + other.reel_travel * eb) / (ea + eb)
        } else {
            0.0
        };
        self.peak_tension = self.peak_tension.max(other.peak_tension);
        self.peak_winch_tension = self.peak_winch_tension.max(other.peak_winch_tension);
        self.steps += other.steps;
        self.episodes += other.episodes;
        if self.controller.is_empty() {
            self.controller.clone_from(&other.controller);
        }
    }
}

/// One controller driving one reel through an episode.
#[derive(Clone, Debug)]
pub struct Loop {
    controller: Controller,
    cfg: ReelConfig,
    dt: f64,
    cable: ReelCable,
    integral: f64,
    tension_sum: f64,
    peak: f64,
    peak_winch: f64,
    above: usize,
    slack: usize,
    travel: f64,
    steps: usize,
    /// Cable tension (the largest segment's) after each step.
    pub tension: Vec<f64>,
    /// Paid-out length after each step.
    pub paid: Vec<f64>,
}

impl Loop {
    /// `controller` on a fresh reel, the buoy at `b`.
    pub fn new(controller: Controller, env: &EnvConfig, b: [f64; 2]) -> Self {
        Self {
            controller,
            cfg: env.reel,
            dt: env.dt_s,
            cable: ReelCable::new(env, env.reel, b),
            integral: 0.0,
            tension_sum: 0.0,
            peak: 0.0,
            peak_winch: 0.0,
            above: 0,
            slack: 0,
            travel: 0.0,
            steps: 0,
            tension: Vec::new(),
            paid: Vec::new(),
        }
    }

    /// The command for the next step.
    fn command(&mut self, k: &Known) -> f64 {
        let m = self.cfg.margin;
        match self.controller {
            Controller::Persistence => k.l_ab + m,
            Controller::Linear => 2.0 * k.l_ab - k.l_ab_prev + m,
            Controller::Transformer => k.predicted + m,
            Controller::Oracle => k.span_next + m,
            Controller::Tension => {
                let s = self.cable.state();
                let e = s.tension - self.cfg.tension_target;
                // Anti-windup: the integral stops growing while the reel is at its speed limit.
                let proportional = s.paid + self.cfg.tension_kp * e;
                let cmd = proportional + self.cfg.tension_ki * self.integral;
                if (self.cable.reachable(cmd) - cmd).abs() < 1e-12 {
                    self.integral += e * self.dt;
                }
                proportional + self.cfg.tension_ki * self.integral
            }
        }
    }

    /// Commands and advances the reel while the buoy moves to `b`.
    pub fn step(&mut self, b: [f64; 2], known: &Known) {
        let before = self.cable.state().paid;
        let cmd = self.command(known);
        let s = self.cable.step(b, cmd);
        self.travel += (s.paid - before).abs();
        self.tension_sum += s.peak;
        self.peak = self.peak.max(s.peak);
        self.peak_winch = self.peak_winch.max(s.tension);
        self.above += usize::from(s.peak > self.cfg.max_tension);
        self.slack += usize::from(s.slack() > self.cfg.slack_allowance);
        self.steps += 1;
        self.tension.push(s.peak);
        self.paid.push(s.paid);
    }

    /// The episode's figures.
    pub fn score(&self) -> ControllerScore {
        let n = self.steps.max(1) as f64;
        ControllerScore {
            controller: self.controller.name().into(),
            peak_tension: self.peak,
            mean_tension: self.tension_sum / n,
            peak_winch_tension: self.peak_winch,
            above_band: self.above as f64 / n,
            slack_beyond: self.slack as f64 / n,
            reel_travel: self.travel,
            steps: self.steps,
            episodes: 1,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The buoy runs straight away from the winch at 0.3 units/s for 2 s, then stops.
    fn run(controller: Controller, margin: f64) -> Loop {
        let mut env = EnvConfig::default();
        env.reel.margin = margin;
        let a = [env.winch[0], env.winch[1]];
        let b = |t: usize| [0.0, -0.5 + 0.03 * t.min(20) as f64];
        let span = |t: usize| (b(t)[1] - a[1]).abs();
        let mut l = Loop::new(controller, &env, b(0));
        for t in 0..60 {
            let known = Known {
                l_ab: span(t),
                l_ab_prev: span(t.saturating_sub(1)),
                predicted: span(t + 1),
                span_next: span(t + 1),
            };
            l.step(b(t + 1), &known);
        }
        l
    }

    #[test]
    fn knowing_the_next_span_keeps_the_cable_in_the_band_and_lagging_a_step_pulls_harder() {
        let oracle = run(Controller::Oracle, 0.0).score();
        let persistence = run(Controller::Persistence, 0.0).score();
        let linear = run(Controller::Linear, 0.0).score();
        assert_eq!(oracle.above_band, 0.0, "{oracle:?}");
        assert_eq!(oracle.slack_beyond, 0.0, "{oracle:?}");
        // Persistence pays out a step late, 0.03 short of the need while the buoy runs: the
        // cable pulls harder on top of the drag of moving it through the water.
        assert!(
            persistence.mean_tension > 1.05 * oracle.mean_tension
                && persistence.peak_tension > oracle.peak_tension,
            "{persistence:?} vs {oracle:?}"
        );
        // Both pay out exactly the buoy's run; linear extrapolation overshoots when it stops.
        for s in [&oracle, &persistence] {
            assert!((s.reel_travel - 0.6).abs() < 1e-9, "{s:?}");
        }
        assert!(linear.reel_travel > 0.6 + 0.02, "{linear:?}");
    }

    #[test]
    fn the_tension_controller_pays_out_under_load_and_settles_at_its_set_point() {
        let env = EnvConfig::default();
        let l = run(Controller::Tension, 0.02);
        let s = l.score();
        assert!(s.reel_travel > 0.55, "it paid out as the buoy left: {s:?}");
        // Once the buoy has stopped the cable comes to rest at about the set point, inside
        // the band (the winch measures the first segment; at rest every segment pulls alike).
        let last = *l.tension.last().expect("stepped");
        assert!(
            (last - env.reel.tension_target).abs() < 0.2 && last < env.reel.max_tension,
            "{:?}",
            &l.tension[40..]
        );
    }

    #[test]
    fn scores_merge_weighted_by_steps_and_episodes() {
        let mut a = ControllerScore {
            controller: "linear".into(),
            peak_tension: 2.0,
            mean_tension: 1.0,
            peak_winch_tension: 1.0,
            above_band: 0.5,
            slack_beyond: 0.0,
            reel_travel: 4.0,
            steps: 100,
            episodes: 1,
        };
        let b = ControllerScore {
            controller: "linear".into(),
            peak_tension: 3.0,
            mean_tension: 4.0,
            peak_winch_tension: 0.5,
            above_band: 0.0,
            slack_beyond: 1.0,
            reel_travel: 2.0,
            steps: 300,
            episodes: 1,
        };
        a.merge(&b);
        assert_eq!((a.peak_tension, a.peak_winch_tension), (3.0, 1.0));
        assert!((a.mean_tension - 3.25).abs() < 1e-12);
        assert!((a.above_band - 0.125).abs() < 1e-12);
        assert!((a.slack_beyond - 0.75).abs() < 1e-12);
        assert!((a.reel_travel - 3.0).abs() < 1e-12);
        assert_eq!((a.steps, a.episodes), (400, 2));
    }
}
