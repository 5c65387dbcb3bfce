//! The evaluator: the greedy policy on the paper's two test paths and on a fixed set of seeded
//! Env1/Env2 episodes, all stepped together so each step is one batched forward pass. It is
//! an actor without an adder: an [`Agent`] of the simulator's [`EpisodeRunner`].

use std::sync::Arc;

use buoy_sim::controllers::Controller;
use buoy_sim::{
    Acting, Action, Agent, EnvConfig, Episode, EpisodeMetrics, EpisodeRunner, Mode, SimError,
    Transition, VecEnv,
};
use serde::{Deserialize, Serialize};

pub use buoy_artifacts::EvalConfig;

/// Mean figures over a mode's episodes.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ModeScore {
    /// Mean tracking error (mean e_t over the whole episode).
    pub tracking_error: f64,
    /// Mean e_t over t ≥ 21.
    pub steady_error: f64,
    /// Mean e_t over t ≥ 51.
    pub settled_error: f64,
    /// Fraction of settled steps within the hit radius.
    pub hit_rate: f64,
    /// Mean episode Σ r_base (Eq. 2).
    #[serde(default)]
    pub return_base: f64,
    /// Mean episode Σ r^B (Eq. 3).
    #[serde(default)]
    pub return_bonus: f64,
    /// Mean episode Σ r_rope (Eq. 4).
    #[serde(default)]
    pub return_rope: f64,
    /// Mean fraction of steps whose action differs from the previous step's.
    #[serde(default)]
    pub action_switch_rate: f64,
    /// Mean ‖Δv‖ of the buoy per step.
    #[serde(default)]
    pub mean_speed_change: f64,
    /// Mean ‖a_t − a_{t−1}‖ of the pushes on the unit disc.
    #[serde(default)]
    pub mean_action_change: f64,
}

/// One episode's metrics and its Σ r_base, Σ r^B, Σ r_rope.
type Scored = (EpisodeMetrics, [f64; 3]);

impl ModeScore {
    fn mean(ms: &[Scored]) -> Self {
        let n = ms.len().max(1) as f64;
        let avg = |f: &dyn Fn(&Scored) -> f64| ms.iter().map(f).sum::<f64>() / n;
        Self {
            tracking_error: avg(&|m| m.0.tracking_error),
            steady_error: avg(&|m| m.0.steady_error),
            settled_error: avg(&|m| m.0.settled_error),
            hit_rate: avg(&|m| m.0.hit_rate),
            return_base: avg(&|m| m.1[0]),
            return_bonus: avg(&|m| m.1[1]),
            return_rope: avg(&|m| m.1[2]),
            action_switch_rate: avg(&|m| m.0.action_switch_rate),
            mean_speed_change: avg(&|m| m.0.mean_speed_change),
            mean_action_change: avg(&|m| m.0.mean_action_change),
        }
    }
}

/// One evaluation.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// Path tracking error on path1 (the paper's figure).
    pub path1_error: f64,
    /// Path tracking error on path2.
    pub path2_error: f64,
    /// path1 in full.
    pub path1: ModeScore,
    /// path2 in full.
    pub path2: ModeScore,
    /// Seeded Env1 episodes.
    pub env1: ModeScore,
    /// Seeded Env2 episodes.
    pub env2: ModeScore,
    /// Seeded episodes of the turning world, when the run trains in it (`EvalConfig::turns`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub turns: Option<ModeScore>,
    /// Env1 settled error.
    pub env1_settled_error: f64,
    /// Env2 settled error.
    pub env2_settled_error: f64,
    /// Env2 hit rate.
    pub env2_hit_rate: f64,
    /// Per-step errors on path1 (for plots).
    pub path1_errors: Vec<f64>,
    /// Per-step errors on path2.
    pub path2_errors: Vec<f64>,
}

impl EvalReport {
    /// The report as `buoy eval` prints it (`episodes` seeded episodes per mode).
    pub fn text(&self, episodes: usize) -> String {
        format!(
            "path1             tracking error {:.4}  settled {:.4}  action switches {:.1} %  mean |Δa| {:.3}  mean |Δv| {:.4}\n\
             path2             tracking error {:.4}  settled {:.4}  action switches {:.1} %  mean |Δa| {:.3}  mean |Δv| {:.4}\n\
             env1 ({episodes} seeds)   settled error {:.4}  hit rate {:.3}  action switches {:.1} %\n\
             env2 ({episodes} seeds)   settled error {:.4}  hit rate {:.3}  action switches {:.1} %",
            self.path1_error,
            self.path1.settled_error,
            100.0 * self.path1.action_switch_rate,
            self.path1.mean_action_change,
            self.path1.mean_speed_change,
            self.path2_error,
            self.path2.settled_error,
            100.0 * self.path2.action_switch_rate,
            self.path2.mean_action_change,
            self.path2.mean_speed_change,
            self.env1_settled_error,
            self.env1.hit_rate,
            100.0 * self.env1.action_switch_rate,
            self.env2_settled_error,
            self.env2_hit_rate,
            100.0 * self.env2.action_switch_rate
        ) + &self.turns.as_ref().map_or(String::new(), |t| {
            format!(
                "\nturns ({episodes} seeds)  tracking error {:.4}  settled {:.4}  hit rate {:.3}  action switches {:.1} %",
                t.tracking_error,
                t.settled_error,
                t.hit_rate,
                100.0 * t.action_switch_rate
            )
        })
    }

    /// The validation score the best policy is chosen on: the largest of the seeded Env1,
    /// Env2 (and, when scored, turning-world) episodes' mean tracking errors. The paths are
    /// never used to choose, so their errors are held-out test figures.
    pub fn validation_error(&self) -> f64 {
        let worlds = self.env1.tracking_error.max(self.env2.tracking_error);
        self.turns
            .as_ref()
            .map_or(worlds, |t| worlds.max(t.tracking_error))
    }

    /// The larger of the two path errors (what "reaches the target" is judged on).
    pub fn worst_path_error(&self) -> f64 {
        self.path1_error.max(self.path2_error)
    }
}

/// What an evaluation can fail with.
#[derive(Debug, thiserror::Error)]
pub enum EvalError<E: std::fmt::Display> {
    /// The environment refused a step.
    #[error("environment")]
    Sim(#[from] SimError),
    /// The policy failed.
    #[error("policy failed: {0}")]
    Policy(E),
    /// The policy answered with another number of actions than rows.
    #[error("policy gave {got} actions for {rows} rows")]
    Actions {
        /// Actions given.
        got: usize,
        /// Rows asked about.
        rows: usize,
    },
}

/// One action per row from `choose`, checked for count, appended to `actions`.
fn choose_rows<E: std::fmt::Display>(
    choose: &mut impl FnMut(&Acting<'_>) -> Result<Vec<Action>, E>,
    acting: &Acting<'_>,
    actions: &mut Vec<Action>,
) -> Result<(), EvalError<E>> {
    let rows = acting.envs();
    let a = choose(acting).map_err(EvalError::Policy)?;
    if a.len() != rows {
        return Err(EvalError::Actions { got: a.len(), rows });
    }
    actions.extend(a);
    Ok(())
}

/// The evaluator as an agent: a greedy chooser of one action per row, no adder; it keeps each
/// episode's totals.
struct Evaluator<F> {
    choose: F,
    episodes: Vec<Option<Episode>>,
}

impl<E, F> Agent for Evaluator<F>
where
    E: std::fmt::Display,
    F: FnMut(&Acting<'_>) -> Result<Vec<Action>, E>,
{
    type Error = EvalError<E>;

    fn act(&mut self, acting: &Acting<'_>, actions: &mut Vec<Action>) -> Result<(), Self::Error> {
        choose_rows(&mut self.choose, acting, actions)
    }

    fn episode_end(&mut self, env: usize, episode: &Episode) -> Result<(), Self::Error> {
        self.episodes[env] = Some(episode.clone());
        Ok(())
    }
}

/// Runs the evaluation with `greedy(obs, rows)`, which maps row-major policy observations
/// `[rows, policy_obs_dim]` to one action per row: path1, path2 and the seeded Env1 and Env2
/// episodes, one episode each, all in one [`EpisodeRunner`] (one forward pass per step).
pub fn evaluate<E: std::fmt::Display>(
    env_cfg: &Arc<EnvConfig>,
    cfg: &EvalConfig,
    mut greedy: impl FnMut(&[f32], usize) -> Result<Vec<Action>, E>,
) -> Result<EvalReport, EvalError<E>> {
    evaluate_with(env_cfg, cfg, |a| greedy(a.obs, a.envs()))
}

/// [`evaluate`] of a saved or loaded policy's greedy actions (what `buoy eval` and the
/// robustness experiment score), compiled here once rather than in every caller.
pub fn evaluate_runner(
    env_cfg: &Arc<EnvConfig>,
    cfg: &EvalConfig,
    runner: &buoy_model::PolicyRunner,
) -> Result<EvalReport, EvalError<buoy_model::ModelError>> {
    evaluate(env_cfg, cfg, |obs, rows| runner.greedy(obs, rows))
}

/// The same evaluation of a scripted controller, which acts on each environment's own
/// observation (the `f64` one, not the policy input).
pub fn evaluate_controller(
    env_cfg: &Arc<EnvConfig>,
    cfg: &EvalConfig,
    controller: &mut dyn Controller,
) -> Result<EvalReport, EvalError<std::convert::Infallible>> {
    evaluate_with(env_cfg, cfg, |a| {
        Ok(a.raw.iter().map(|(obs, _)| controller.act(obs)).collect())
    })
}

fn evaluate_with<E: std::fmt::Display>(
    env_cfg: &Arc<EnvConfig>,
    cfg: &EvalConfig,
    choose: impl FnMut(&Acting<'_>) -> Result<Vec<Action>, E>,
) -> Result<EvalReport, EvalError<E>> {
    // Domain randomisation is for training: every evaluation runs on the same episodes.
    let env_cfg = &if env_cfg.randomize.enabled {
        Arc::new(env_cfg.without_randomization())
    } else {
        env_cfg.clone()
    };
    let mut modes = vec![(Mode::Path1, 0u64), (Mode::Path2, 0)];
    let worlds: &[Mode] = if cfg.turns {
        &[Mode::Env1, Mode::Env2, Mode::Turns]
    } else {
        &[Mode::Env1, Mode::Env2]
    };
    for &mode in worlds {
        modes.extend((0..cfg.episodes as u64).map(|k| (mode, cfg.seed + k)));
    }
    let mut runner = EpisodeRunner::new(VecEnv::with_seeds(env_cfg.clone(), &modes, 1)?);
    let mut agent = Evaluator {
        choose,
        episodes: vec![None; modes.len()],
    };
    runner.run(&mut agent, env_cfg.horizon)?;
    let episodes: Vec<Episode> = agent
        .episodes
        .into_iter()
        .map(Option::unwrap_or_default)
        .collect();
    let of = |mode: Mode| -> Vec<Scored> {
        modes
            .iter()
            .zip(&episodes)
            .filter(|((m, _), _)| *m == mode)
            .map(|(_, e)| (e.metrics(env_cfg), e.parts))
            .collect()
    };
    let (p1, p2, e1, e2) = (
        ModeScore::mean(&of(Mode::Path1)),
        ModeScore::mean(&of(Mode::Path2)),
        ModeScore::mean(&of(Mode::Env1)),
        ModeScore::mean(&of(Mode::Env2)),
    );
    Ok(EvalReport {
        path1_error: p1.tracking_error,
        path2_error: p2.tracking_error,
        env1_settled_error: e1.settled_error,
        env2_settled_error: e2.settled_error,
        env2_hit_rate: e2.hit_rate,
        path1: p1,
        path2: p2,
        env1: e1,
        env2: e2,
        turns: cfg.turns.then(|| ModeScore::mean(&of(Mode::Turns))),
        path1_errors: episodes[0].errors.clone(),
        path2_errors: episodes[1].errors.clone(),
    })
}

/// One greedy episode step by step, what the run's figures draw.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trace {
    /// The buoy's position after each step.
    pub buoy: Vec<[f64; 2]>,
    /// The robot's position after each step.
    pub robot: Vec<[f64; 2]>,
    /// The push commanded at each step (a point of the unit disc).
    pub push: Vec<[f64; 2]>,
    /// The buoy's speed after each step.
    pub buoy_speed: Vec<f64>,
    /// The buoy–robot distance after each step (the error the metrics average).
    pub error: Vec<f64>,
}

/// A robot heading change above this (radians) between consecutive moves is a turn.
pub const TURN_ANGLE: f64 = std::f64::consts::PI / 6.0;

/// Steps after a turn that still count as the turn (the step itself and the two after it:
/// the planner recovers in two, the policies studied in three to four).
pub const TURN_STEPS: usize = 3;

/// Mean error over one class of steps.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SegmentError {
    /// Steps in the class.
    pub steps: usize,
    /// Their mean error (0 when there are none).
    pub error: f64,
}

/// Where an episode's error is ([`segments`]): the approach, the turns of the robot's course,
/// and the steady tracking in between.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Segments {
    /// Steps 1..=`approach` (the buoy closing in from its start).
    pub approach: SegmentError,
    /// Later steps within [`TURN_STEPS`] of a robot heading change above [`TURN_ANGLE`].
    pub turns: SegmentError,
    /// Every other later step (straight stretches, path2's steady circle).
    pub steady: SegmentError,
}

/// Splits a trace's per-step errors into [`Segments`]: step t (1-based) is the approach when
/// t ≤ `approach`; otherwise a turn when the robot's move into step s, for some s in
/// t − TURN_STEPS + 1..=t, points more than [`TURN_ANGLE`] away from its move into s − 1
/// (moves of length zero have no heading and never turn); otherwise steady. O(T).
pub fn segments(trace: &Trace, approach: usize) -> Segments {
    let r = &trace.robot;
    let turned_at = |s: usize| -> bool {
        // Step s (1-based) moves the robot from r[s − 2] to r[s − 1].
        if s < 3 || s > r.len() {
            return false;
        }
        let a = [r[s - 2][0] - r[s - 3][0], r[s - 2][1] - r[s - 3][1]];
        let b = [r[s - 1][0] - r[s - 2][0], r[s - 1][1] - r[s - 2][1]];
        let (na, nb) = (a[0].hypot(a[1]), b[0].hypot(b[1]));
        na > 0.0 && nb > 0.0 && ((a[0] * b[0] + a[1] * b[1]) / (na * nb)) < TURN_ANGLE.cos()
    };
    let mut sums = [(0usize, 0.0f64); 3];
    for (i, &e) in trace.error.iter().enumerate() {
        let t = i + 1;
        let class = if t <= approach {
            0
        } else if (t.saturating_sub(TURN_STEPS - 1)..=t).any(turned_at) {
            1
        } else {
            2
        };
        sums[class].0 += 1;
        sums[class].1 += e;
    }
    let mean = |(steps, sum): (usize, f64)| SegmentError {
        steps,
        error: if steps == 0 { 0.0 } else { sum / steps as f64 },
    };
    Segments {
        approach: mean(sums[0]),
        turns: mean(sums[1]),
        steady: mean(sums[2]),
    }
}

/// The tracer as an agent: a greedy chooser that records every step of environment 0.
struct Tracer<F> {
    choose: F,
    trace: Trace,
}

impl<E, F> Agent for Tracer<F>
where
    E: std::fmt::Display,
    F: FnMut(&Acting<'_>) -> Result<Vec<Action>, E>,
{
    type Error = EvalError<E>;

    fn act(&mut self, acting: &Acting<'_>, actions: &mut Vec<Action>) -> Result<(), Self::Error> {
        choose_rows(&mut self.choose, acting, actions)
    }

    fn observe(&mut self, _env: usize, t: &Transition<'_>) -> Result<(), Self::Error> {
        let (s, tr) = (t.step, &mut self.trace);
        tr.buoy.push(s.buoy.p);
        tr.robot.push(s.robot.p);
        tr.push.push(s.push);
        tr.buoy_speed.push(s.buoy.v[0].hypot(s.buoy.v[1]));
        tr.error.push(s.error());
        Ok(())
    }
}

/// One episode of `mode` (seed 0, the config's own water) under `choose`, step by step.
pub fn trace<E: std::fmt::Display>(
    env_cfg: &Arc<EnvConfig>,
    mode: Mode,
    choose: impl FnMut(&Acting<'_>) -> Result<Vec<Action>, E>,
) -> Result<Trace, EvalError<E>> {
    let env_cfg = Arc::new(env_cfg.without_randomization());
    let mut runner = EpisodeRunner::new(VecEnv::with_seeds(env_cfg.clone(), &[(mode, 0)], 1)?);
    let mut agent = Tracer {
        choose,
        trace: Trace::default(),
    };
    runner.run(&mut agent, env_cfg.horizon)?;
    Ok(agent.trace)
}

/// [`trace`] of a saved or loaded policy's greedy actions.
pub fn trace_runner(
    env_cfg: &Arc<EnvConfig>,
    mode: Mode,
    runner: &buoy_model::PolicyRunner,
) -> Result<Trace, EvalError<buoy_model::ModelError>> {
    trace(env_cfg, mode, |a| runner.greedy(a.obs, a.envs()))
}

/// [`trace`] of a scripted controller.
pub fn trace_controller(
    env_cfg: &Arc<EnvConfig>,
    mode: Mode,
    controller: &mut dyn Controller,
) -> Result<Trace, EvalError<std::convert::Infallible>> {
    trace(env_cfg, mode, |a| {
        Ok(a.raw.iter().map(|(obs, _)| controller.act(obs)).collect())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use buoy_sim::Env;
    use buoy_sim::controllers::{Controller, GreedyController};

    /// One episode of `mode` (seed `seed`) with the buoy idle, stepped by hand.
    fn idle_episode(env_cfg: &Arc<EnvConfig>, mode: Mode, seed: u64) -> EpisodeMetrics {
        let mut env = Env::new(env_cfg.clone(), mode, seed).expect("env");
        let errs: Vec<f64> = (0..env_cfg.horizon)
            .map(|_| env.step(0).expect("step").error())
            .collect();
        EpisodeMetrics::from_errors(&errs, env_cfg)
    }

    #[test]
    fn a_constant_policy_scores_what_the_simulator_says() {
        let env_cfg = Arc::new(EnvConfig::default());
        let cfg = EvalConfig {
            episodes: 2,
            seed: 5,
            ..EvalConfig::default()
        };
        let r = evaluate(&env_cfg, &cfg, |_, rows| {
            Ok::<_, String>(vec![Action::Discrete(0); rows])
        })
        .expect("eval");
        // The same episode stepped by hand.
        let mut env = Env::new(env_cfg.clone(), Mode::Path1, 0).expect("env");
        let mut parts = [0.0f64; 3];
        let errs: Vec<f64> = (0..env_cfg.horizon)
            .map(|_| {
                let st = env.step(0).expect("step");
                parts[0] += st.reward.base;
                parts[1] += st.reward.bonus;
                parts[2] += st.reward.rope;
                st.error()
            })
            .collect();
        let m = EpisodeMetrics::from_errors(&errs, &env_cfg);
        assert_eq!(r.path1_error, m.tracking_error);
        assert_eq!(r.path1_errors, errs);
        // The return split into the reward's parts, as the simulator computed them.
        assert_eq!(
            [
                r.path1.return_base,
                r.path1.return_bonus,
                r.path1.return_rope
            ],
            parts
        );
        assert!(parts[0] < 0.0 && parts[2] < 0.0, "{parts:?}");
        let (m5, m6) = (
            idle_episode(&env_cfg, Mode::Env2, 5),
            idle_episode(&env_cfg, Mode::Env2, 6),
        );
        let want = (m5.settled_error + m6.settled_error) / 2.0;
        assert!((r.env2_settled_error - want).abs() < 1e-15);
        // Idle buoy: nowhere near the target, and it never switches.
        assert!(r.worst_path_error() > 0.1, "{r:?}");
        assert_eq!(r.path1.action_switch_rate, 0.0);
        assert_eq!(r.env2.mean_speed_change, 0.0);
    }

    #[test]
    fn segments_split_the_errors_into_approach_turns_and_steady_by_the_robots_course() {
        // The robot goes east for steps 1–6, turns north at step 7 (90°), then north; errors
        // are the step numbers, so each class's mean is the mean of its steps.
        let mut robot = Vec::new();
        let mut p = [0.0, 0.0];
        for t in 1..=12 {
            if t <= 6 {
                p[0] += 0.02
            } else {
                p[1] += 0.02
            }
            robot.push(p);
        }
        let trace = Trace {
            robot,
            error: (1..=12).map(f64::from).collect(),
            ..Trace::default()
        };
        let s = segments(&trace, 3);
        assert_eq!(
            s.approach,
            SegmentError {
                steps: 3,
                error: 2.0
            }
        );
        // Step 7 moves north after steps of east: steps 7, 8 and 9 are the turn.
        assert_eq!(
            s.turns,
            SegmentError {
                steps: 3,
                error: 8.0
            }
        );
        // Steps 4–6 and 10–12.
        assert_eq!(
            s.steady,
            SegmentError {
                steps: 6,
                error: 8.0
            }
        );
        // A gentle bend (20° per step) is never a turn, and a robot at rest never turns.
        let bend: Vec<[f64; 2]> = (0..12)
            .map(|i| {
                let a = 20f64.to_radians() * f64::from(i);
                [a.cos(), a.sin()]
            })
            .collect();
        let still = Trace {
            robot: bend,
            error: vec![1.0; 12],
            ..Trace::default()
        };
        assert_eq!(segments(&still, 0).turns.steps, 0);
        let rest = Trace {
            robot: vec![[0.3, 0.3]; 12],
            error: vec![1.0; 12],
            ..Trace::default()
        };
        assert_eq!(
            segments(&rest, 0).steady,
            SegmentError {
                steps: 12,
                error: 1.0
            }
        );
    }

    #[test]
    fn a_run_in_the_turning_world_is_validated_on_its_seeded_episodes_too() {
        let env_cfg = Arc::new(EnvConfig::default());
        let base = EvalConfig {
            episodes: 2,
            seed: 5,
            ..EvalConfig::default()
        };
        let idle = |_: &[f32], rows: usize| Ok::<_, String>(vec![Action::Discrete(0); rows]);
        let without = evaluate(&env_cfg, &base, idle).expect("eval");
        assert_eq!(without.turns, None);
        let with = evaluate(
            &env_cfg,
            &EvalConfig {
                turns: true,
                ..base
            },
            idle,
        )
        .expect("eval");
        // The other worlds' episodes are the same ones.
        assert_eq!((with.env1, with.env2), (without.env1, without.env2));
        let turns = with.turns.expect("scored");
        let want: f64 = [5u64, 6]
            .map(|seed| idle_episode(&env_cfg, Mode::Turns, seed).tracking_error)
            .iter()
            .sum::<f64>()
            / 2.0;
        assert!((turns.tracking_error - want).abs() < 1e-15);
        assert_eq!(
            with.validation_error(),
            without.validation_error().max(want)
        );
        assert!(with.text(2).contains("turns (2 seeds)"), "{}", with.text(2));
    }

    #[test]
    fn evaluations_run_without_domain_randomisation() {
        let plain = Arc::new(EnvConfig::default());
        let mut randomised = EnvConfig::default();
        randomised.randomize.enabled = true;
        randomised.randomize.current_speed = [0.3, 0.3];
        let cfg = EvalConfig {
            episodes: 2,
            seed: 5,
            ..EvalConfig::default()
        };
        let policy = |_: &[f32], rows: usize| Ok::<_, String>(vec![Action::Discrete(3); rows]);
        let a = evaluate(&plain, &cfg, policy).expect("eval");
        let b = evaluate(&Arc::new(randomised), &cfg, policy).expect("eval");
        assert_eq!(a, b);
    }

    #[test]
    fn the_scripted_greedy_controller_scores_well_through_the_evaluator() {
        let env_cfg = Arc::new(EnvConfig::default());
        let mut ctl = GreedyController::new(&env_cfg);
        let r = evaluate(&env_cfg, &EvalConfig::default(), |obs, rows| {
            Ok::<_, String>(
                obs.chunks(obs.len() / rows)
                    .map(|row| {
                        let o: buoy_sim::Observation = std::array::from_fn(|i| f64::from(row[i]));
                        ctl.act(&o)
                    })
                    .collect(),
            )
        })
        .expect("eval");
        assert!(r.worst_path_error() < 0.04, "{r:?}");
        assert!(r.env2_hit_rate > 0.9, "{r:?}");
    }

    #[test]
    fn a_scripted_controller_is_scored_on_its_own_observations() {
        let env_cfg = Arc::new(EnvConfig::default());
        let cfg = EvalConfig {
            episodes: 2,
            seed: 9,
            ..EvalConfig::default()
        };
        let r = evaluate_controller(&env_cfg, &cfg, &mut GreedyController::new(&env_cfg))
            .expect("eval");
        assert!(r.worst_path_error() < 0.04, "{r:?}");
        // What it acts on is the environment's own observation, not one rebuilt from f32.
        struct Recorder(Vec<buoy_sim::Observation>);
        impl Controller for Recorder {
            fn act(&mut self, obs: &buoy_sim::Observation) -> Action {
                self.0.push(*obs);
                Action::Discrete(0)
            }
        }
        let mut rec = Recorder(Vec::new());
        evaluate_controller(&env_cfg, &cfg, &mut rec).expect("eval");
        let first = Env::new(env_cfg.clone(), Mode::Path1, 0)
            .expect("env")
            .observation();
        assert_eq!(rec.0[0], first);
        assert!(first.iter().any(|&v| f64::from(v as f32) != v), "{first:?}");
    }

    #[test]
    fn a_wrong_number_of_actions_is_an_error() {
        let env_cfg = Arc::new(EnvConfig::default());
        let err = evaluate(&env_cfg, &EvalConfig::default(), |_, _| {
            Ok::<_, String>(vec![Action::Discrete(0); 3])
        })
        .expect_err("refused")
        .to_string();
        assert!(err.contains("3 actions"), "{err}");
    }
}
