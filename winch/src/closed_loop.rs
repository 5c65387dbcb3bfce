//! The closed loop: winch controllers, each commanding the reel's paid-out length L_paid for
//! the next step, and what each does to the cable (tension, slack, reel travel).
//!
//! The buoy's trajectory does not depend on the winch (the reel never acts on it), so every
//! controller drives its own reel ([`buoy_sim::ReelCable`]) beside the others along the same
//! episode, each from the same start. At step t each knows what a real winch would: the
//! lengths and tension up to t (and, for `transformer`, the model's prediction of t + 1), except
//! `oracle`, which knows where the buoy will be at t + 1.

use buoy_sim::{Drive, EnvConfig, ReelCable, ReelConfig};
use serde::{Deserialize, Serialize};

/// A winch controller.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WinchController {
    /// Reactive: commands the paid-out length L_AB(t) + margin for the next step (the need
    /// now).
    Persistence,
    /// Reactive: L_AB(t) + (L_AB(t) − L_AB(t − 1)) + margin.
    Linear,
    /// The winch transformer's next-step L_AB(t + 1) + margin, commanded for the next step as
    /// the reactive ones are.
    Transformer,
    /// A PI controller on the measured tension (the industrial baseline, gains tuned on
    /// training episodes): commands line speed kp·e + ki·∫e, e = tension − set point.
    Tension,
    /// Feed-forward + PI: the line speed the need grew at over the last step,
    /// (L_AB(t) − L_AB(t − 1))/dt, plus the PI on the tension (its own tuned gains).
    FeedForward,
    /// Predictive: plans the line speed over the horizon against the winch transformer's
    /// predicted L_AB(t + 1 … t + H) + margin, through the reel drive's model ([`plan`]).
    Predictive,
    /// The same planner told the true spans |A − B(t + 1 … t + H)| + margin: the bound.
    Oracle,
}

impl WinchController {
    /// Every controller, in report order.
    pub const ALL: [Self; 7] = [
        Self::Persistence,
        Self::Linear,
        Self::Transformer,
        Self::Tension,
        Self::FeedForward,
        Self::Predictive,
        Self::Oracle,
    ];

    /// The reactive ones (no prediction, no knowledge of the future): what a predictive
    /// controller must beat.
    pub const REACTIVE: [Self; 4] = [
        Self::Persistence,
        Self::Linear,
        Self::Tension,
        Self::FeedForward,
    ];

    /// The name in reports and JSON.
    pub fn name(self) -> &'static str {
        match self {
            Self::Persistence => "persistence",
            Self::Linear => "linear",
            Self::Transformer => "transformer",
            Self::Tension => "tension",
            Self::FeedForward => "feedforward",
            Self::Predictive => "predictive",
            Self::Oracle => "oracle",
        }
    }
}

/// A PI controller's gains: line speed (units/s) per unit tension above the set point, and
/// per unit tension-second of its integral.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Gains {
    /// Proportional gain.
    pub kp: f64,
    /// Integral gain.
    pub ki: f64,
}

/// The tension controllers' gains (see [`tune`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct TensionGains {
    /// [`WinchController::Tension`]'s.
    pub tension: Gains,
    /// [`WinchController::FeedForward`]'s PI.
    pub feedforward: Gains,
}

impl TensionGains {
    /// The untuned gains of `[env.reel]` for both.
    pub fn of(cfg: &ReelConfig) -> Self {
        let g = Gains {
            kp: cfg.tension_kp,
            ki: cfg.tension_ki,
        };
        Self {
            tension: g,
            feedforward: g,
        }
    }
}

/// What the controllers may know when they command the step t → t + 1.
#[derive(Clone, Copy, Debug)]
pub struct Known<'a> {
    /// L_AB(t).
    pub l_ab: f64,
    /// L_AB(t − 1) (L_AB(0) at the first step).
    pub l_ab_prev: f64,
    /// The winch transformer's predictions of L_AB(t + 1 … t + H).
    pub predicted: &'a [f64],
    /// |A − B(t + 1 … t + H)| (the oracle's only).
    pub spans_ahead: &'a [f64],
}

/// The line-speed command (units/s) that best keeps the paid-out length at or above
/// `needs[k]` (the length wanted after k + 1 steps) without paying out past it, holding one
/// command over the horizon through `drive` from line speed `speed` and length `paid`
/// (move blocking: a small MPC). Cost of a command: Σ_k w·short_k² + long_k², short_k and
/// long_k how far the length falls below or rises above `needs[k]`, with w = 4 (a short
/// cable is stretched and pulls; a long one only lies slack). A grid of 41 commands over
/// ±`vmax`, then a golden-section search around the best. O(41 · H · substeps).
pub fn plan(drive: &Drive, substeps: u32, speed: f64, paid: f64, needs: &[f64], vmax: f64) -> f64 {
    const SHORT_WEIGHT: f64 = 4.0;
    let cost = |command: f64| {
        let (mut v, mut l, mut c) = (speed, paid, 0.0);
        for &need in needs {
            for _ in 0..substeps {
                (v, l) = drive.substep(v, l, command);
            }
            let e = l - need;
            c += if e < 0.0 { SHORT_WEIGHT * e * e } else { e * e };
        }
        c
    };
    if needs.is_empty() {
        return 0.0;
    }
    let grid = 40;
    let at = |i: usize| -vmax + 2.0 * vmax * i as f64 / grid as f64;
    let best = (0..=grid)
        .min_by(|&a, &b| cost(at(a)).total_cmp(&cost(at(b))))
        .unwrap_or(grid / 2);
    let step = 2.0 * vmax / grid as f64;
    let (mut lo, mut hi) = (at(best) - step, at(best) + step);
    let phi = (5f64.sqrt() - 1.0) / 2.0;
    for _ in 0..24 {
        let (a, b) = (hi - phi * (hi - lo), lo + phi * (hi - lo));
        if cost(a) <= cost(b) {
            hi = b;
        } else {
            lo = a;
        }
    }
    (0.5 * (lo + hi)).clamp(-vmax, vmax)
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
    controller: WinchController,
    cfg: ReelConfig,
    dt: f64,
    substeps: u32,
    gains: Gains,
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
    /// `controller` on a fresh reel, the buoy at `b`; `gains` for the tension controllers.
    pub fn new(
        controller: WinchController,
        env: &EnvConfig,
        b: [f64; 2],
        gains: TensionGains,
    ) -> Self {
        Self {
            controller,
            cfg: env.reel,
            dt: env.dt_s,
            substeps: env.substeps,
            gains: match controller {
                WinchController::FeedForward => gains.feedforward,
                _ => gains.tension,
            },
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

    /// The PI term on the measured tension; the integral stops growing while the command is
    /// pinned at the speed limit (anti-windup).
    fn pi(&mut self, feed_forward: f64) -> f64 {
        let e = self.cable.state().tension - self.cfg.tension_target;
        let v = feed_forward + self.gains.kp * e + self.gains.ki * self.integral;
        if v.abs() < self.cfg.reel_speed || v.signum() != e.signum() {
            self.integral += e * self.dt;
        }
        feed_forward + self.gains.kp * e + self.gains.ki * self.integral
    }

    /// The line-speed command for the next step.
    fn command(&mut self, k: &Known<'_>) -> f64 {
        let m = self.cfg.margin;
        let s = self.cable.state();
        // A length reference for the end of the step, reached through the drive.
        let toward = |target: f64| (target - s.paid) / self.dt;
        match self.controller {
            WinchController::Persistence => toward(k.l_ab + m),
            WinchController::Linear => toward(2.0 * k.l_ab - k.l_ab_prev + m),
            WinchController::Transformer => {
                toward(k.predicted.first().copied().unwrap_or(k.l_ab) + m)
            }
            WinchController::Tension => self.pi(0.0),
            WinchController::FeedForward => self.pi((k.l_ab - k.l_ab_prev) / self.dt),
            WinchController::Predictive | WinchController::Oracle => {
                let ahead = match self.controller {
                    WinchController::Oracle => k.spans_ahead,
                    _ => k.predicted,
                };
                let needs: Vec<f64> = ahead.iter().map(|x| x + m).collect();
                plan(
                    self.cable.drive(),
                    self.substeps,
                    s.speed,
                    s.paid,
                    &needs,
                    self.cfg.reel_speed,
                )
            }
        }
    }

    /// Commands and advances the reel while the buoy moves to `b`.
    pub fn step(&mut self, b: [f64; 2], known: &Known<'_>) {
        let before = self.cable.state().paid;
        let cmd = self.command(known);
        let s = self.cable.step_speed(b, cmd);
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

/// A recorded course: where the buoy went and what the environment's surface cable and the
/// winch model said at every step. The buoy's course does not depend on the winch, so every
/// controller is run over it afterwards, each on its own reel from the same start.
#[derive(Clone, Debug, Default)]
pub struct Course {
    /// B(t) (x, y), t = 0 … T.
    pub buoy: Vec<[f64; 2]>,
    /// L_AB(t), t = 0 … T: the environment's surface cable.
    pub l_ab: Vec<f64>,
    /// At t = 0 … T − 1: the winch model's L_AB(t + 1 … t + H).
    pub predicted: Vec<Vec<f64>>,
}

impl Course {
    /// |A − B(t)|, t = 0 … T: the least cable that reaches the buoy.
    pub fn spans(&self, env: &EnvConfig) -> Vec<f64> {
        let a = [env.winch[0], env.winch[1]];
        self.buoy
            .iter()
            .map(|b| (b[0] - a[0]).hypot(b[1] - a[1]))
            .collect()
    }

    /// `controller` over the course: the oracle sees the true spans as far ahead as the model
    /// predicts (fewer near the end).
    pub fn run(&self, env: &EnvConfig, controller: WinchController, gains: TensionGains) -> Loop {
        let spans = self.spans(env);
        let mut l = Loop::new(controller, env, self.buoy[0], gains);
        let steps = self.buoy.len().saturating_sub(1);
        for t in 0..steps {
            let predicted = self.predicted.get(t).map_or(&[][..], Vec::as_slice);
            let h = predicted.len().max(1);
            let known = Known {
                l_ab: self.l_ab[t],
                l_ab_prev: self.l_ab[t.saturating_sub(1)],
                predicted,
                spans_ahead: &spans[t + 1..(t + 1 + h).min(spans.len())],
            };
            l.step(self.buoy[t + 1], &known);
        }
        l
    }
}

/// How bad a controller's figures are for tuning: the fraction of steps outside the band
/// (above it or slack beyond the allowance), with reel travel as a small tie-breaker.
fn tuning_cost(s: &ControllerScore) -> f64 {
    s.above_band + s.slack_beyond + 1e-3 * s.reel_travel
}

/// The tension controllers' gains tuned on `courses` (training episodes, never the ones
/// reported): every (kp, ki) of a grid — kp 0.05 … 4 units/s per unit tension, ki 0 … 4 — for
/// [`WinchController::Tension`] and [`WinchController::FeedForward`] each, keeping the pair whose mean
/// [`tuning_cost`] over the courses is lowest. 90 closed-loop runs per course and controller.
pub fn tune(env: &EnvConfig, courses: &[Course]) -> TensionGains {
    const KP: [f64; 10] = [0.05, 0.1, 0.2, 0.3, 0.5, 0.8, 1.2, 2.0, 3.0, 4.0];
    const KI: [f64; 9] = [0.0, 0.05, 0.1, 0.2, 0.4, 0.8, 1.5, 2.5, 4.0];
    let untuned = TensionGains::of(&env.reel);
    let best = |c: WinchController| {
        let mut best = (f64::INFINITY, untuned.tension);
        for kp in KP {
            for ki in KI {
                let g = Gains { kp, ki };
                let gains = TensionGains {
                    tension: g,
                    feedforward: g,
                };
                let cost: f64 = courses
                    .iter()
                    .map(|course| tuning_cost(&course.run(env, c, gains).score()))
                    .sum::<f64>()
                    / courses.len().max(1) as f64;
                if cost < best.0 {
                    best = (cost, g);
                }
            }
        }
        best.1
    };
    TensionGains {
        tension: best(WinchController::Tension),
        feedforward: best(WinchController::FeedForward),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The buoy runs straight away from the winch at 0.3 units/s for 2 s, then stops; the
    /// environment's cable is taken as straight (L_AB = span) and the model as perfect (its
    /// predictions the true spans ahead).
    fn course(env: &EnvConfig, horizon: usize) -> Course {
        let b = |t: usize| [0.0, -0.5 + 0.03 * t.min(20) as f64];
        let buoy: Vec<[f64; 2]> = (0..=60).map(b).collect();
        let c = Course {
            buoy,
            ..Course::default()
        };
        let spans = c.spans(env);
        Course {
            l_ab: spans.clone(),
            predicted: (0..60)
                .map(|t| spans[t + 1..(t + 1 + horizon).min(spans.len())].to_vec())
                .collect(),
            ..c
        }
    }

    fn score(env: &EnvConfig, c: WinchController) -> ControllerScore {
        course(env, 5)
            .run(env, c, TensionGains::of(&env.reel))
            .score()
    }

    #[test]
    fn with_a_lagging_drive_a_reactive_winch_is_late_and_the_one_that_plans_ahead_is_not() {
        let env = EnvConfig::default();
        let oracle = score(&env, WinchController::Oracle);
        let persistence = score(&env, WinchController::Persistence);
        let predictive = score(&env, WinchController::Predictive);
        assert_eq!(oracle.above_band, 0.0, "{oracle:?}");
        assert_eq!(oracle.slack_beyond, 0.0, "{oracle:?}");
        // Persistence asks for the need of now; the drive takes its time to get there, so
        // the buoy stretches the cable while it runs (the load cell at the winch feels it
        // most), and it overshoots when the buoy stops.
        assert!(
            persistence.peak_winch_tension > 1.4 * oracle.peak_winch_tension
                && persistence.mean_tension > 1.1 * oracle.mean_tension,
            "{persistence:?} vs {oracle:?}"
        );
        assert!(persistence.reel_travel > oracle.reel_travel + 0.1);
        // A perfect model's predictions are the oracle's knowledge.
        assert_eq!(predictive.peak_tension, oracle.peak_tension);
        // The oracle pays out the buoy's run (0.6) and stops.
        assert!((oracle.reel_travel - 0.6).abs() < 0.05, "{oracle:?}");
    }

    #[test]
    fn the_tension_controller_pays_out_under_load_and_settles_at_its_set_point() {
        let env = EnvConfig::default();
        let gains = TensionGains {
            tension: Gains { kp: 0.2, ki: 0.1 },
            feedforward: Gains { kp: 0.2, ki: 0.1 },
        };
        let l = course(&env, 1).run(&env, WinchController::Tension, gains);
        let s = l.score();
        assert!(s.reel_travel > 0.55, "it paid out as the buoy left: {s:?}");
        // Once the buoy has stopped the cable comes to rest at about the set point.
        let last = *l.tension.last().expect("stepped");
        assert!(
            (last - env.reel.tension_target).abs() < 0.2 && last < env.reel.max_tension,
            "{:?}",
            &l.tension[40..]
        );
    }

    #[test]
    fn the_planner_commands_the_speed_a_steady_need_grows_at() {
        let env = EnvConfig::default();
        let drive = Drive::new(&env.reel, env.substep_s());
        // Already moving at 0.3 units/s, the need growing 0.03 a step: hold 0.3.
        let needs: Vec<f64> = (1..=5).map(|k| 1.0 + 0.03 * f64::from(k)).collect();
        let v = plan(&drive, env.substeps, 0.3, 1.0, &needs, env.reel.reel_speed);
        assert!((v - 0.3).abs() < 0.05, "{v}");
        // At rest with the need already met and not moving: stay.
        let v = plan(
            &drive,
            env.substeps,
            0.0,
            1.0,
            &[1.0; 5],
            env.reel.reel_speed,
        );
        assert!(v.abs() < 0.02, "{v}");
    }

    #[test]
    fn tuned_gains_do_at_least_as_well_as_the_untuned_ones_on_their_courses() {
        let env = EnvConfig::default();
        let courses = [course(&env, 1)];
        let tuned = tune(&env, &courses);
        for c in [WinchController::Tension, WinchController::FeedForward] {
            let cost = |g| tuning_cost(&courses[0].run(&env, c, g).score());
            assert!(
                cost(tuned) <= cost(TensionGains::of(&env.reel)),
                "{c:?}: {tuned:?}"
            );
        }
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
