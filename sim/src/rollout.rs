//! One episode as `buoy sim rollout` runs it: a scripted controller or a replayed action
//! sequence on the [`EpisodeRunner`], the trajectory streamed as CSV when asked, and the
//! episode's metrics (section 9), return parts and mean cable lengths.

use std::io::Write;
use std::sync::Arc;
use std::time::Instant;

use serde::Serialize;

use std::path::Path;

use crate::action::Action;
use crate::config::ActionSpace;
use crate::controllers::{Controller, ControllerKind};
use crate::runner::{Acting, Agent, EpisodeRunner, Transition};
use crate::{EnvConfig, Mode, SimError, Step, VecEnv};

/// What can stop a rollout.
#[derive(Debug, thiserror::Error)]
pub enum RolloutError {
    /// The environment refused a step.
    #[error(transparent)]
    Sim(#[from] SimError),
    /// The trajectory could not be written.
    #[error("writing the trajectory")]
    Csv(#[from] std::io::Error),
    /// An action file that cannot be read or replayed (`path:line: problem`).
    #[error("{}{}: {problem}", path.display(), if *line > 0 { format!(":{line}") } else { String::new() })]
    ActionsFile {
        /// The file.
        path: std::path::PathBuf,
        /// The line (from 1; 0 for the file as a whole).
        line: usize,
        /// What is wrong.
        problem: String,
    },
    /// An action sequence that cannot be replayed (a line that is not an action, none, too many).
    #[error("line {line}: {problem}")]
    Actions {
        /// The line (from 1; 0 for the file as a whole).
        line: usize,
        /// What is wrong.
        problem: String,
    },
}

/// Who chooses the actions.
pub enum Driver {
    /// A scripted controller, on each step's observation.
    Controller(Box<dyn Controller>),
    /// A recorded action sequence, replayed as it is.
    Actions(Vec<Action>),
}

impl Driver {
    /// A scripted controller (`kind`; a planner with a horizon of `horizon` steps, none: its
    /// default) for `cfg`'s action space, and its name in reports
    /// ([`ControllerKind::label`]).
    pub fn scripted(
        kind: ControllerKind,
        cfg: &EnvConfig,
        seed: u64,
        horizon: Option<usize>,
    ) -> Result<(Self, String), SimError> {
        let h = horizon.unwrap_or(kind.default_horizon());
        Ok((
            Self::Controller(kind.build(cfg, seed, Some(h))?),
            kind.label(h),
        ))
    }

    /// A recorded action file replayed (see [`read_actions`]); errors name the file and line.
    pub fn actions_file(path: &Path, cfg: &EnvConfig) -> Result<Self, RolloutError> {
        let in_file = |line, problem| RolloutError::ActionsFile {
            path: path.to_path_buf(),
            line,
            problem,
        };
        let text = std::fs::read_to_string(path).map_err(|e| in_file(0, e.to_string()))?;
        read_actions(&text, cfg.horizon, cfg.action_space)
            .map(Self::Actions)
            .map_err(|e| match e {
                RolloutError::Actions { line, problem } => in_file(line, problem),
                e => in_file(0, e.to_string()),
            })
    }
}

/// Parses an action file for `space`: one action per line — an index of the set (discrete),
/// or a pair `x y` (or `x,y`) of finite numbers (continuous; the environment takes it onto
/// the disc); blank lines and `#` comments skipped; at most `horizon` actions.
pub fn read_actions(
    text: &str,
    horizon: u32,
    space: ActionSpace,
) -> Result<Vec<Action>, RolloutError> {
    let mut actions = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let bad = |problem: String| RolloutError::Actions {
            line: i + 1,
            problem,
        };
        let a = match space {
            ActionSpace::Discrete(set) => {
                let a: u32 = line.parse().map_err(|_| {
                    bad(format!("`{line}` is not an action (0..={})", set.len() - 1))
                })?;
                Action::Discrete(a)
                    .check(space)
                    .map_err(|e| bad(e.to_string()))?
            }
            ActionSpace::Continuous => {
                let values: Vec<&str> = line
                    .split(|c: char| c == ',' || c.is_whitespace())
                    .filter(|v| !v.is_empty())
                    .collect();
                let pair = match values.as_slice() {
                    [x, y] => x.parse::<f64>().ok().zip(y.parse::<f64>().ok()),
                    _ => None,
                };
                let (x, y) = pair.ok_or_else(|| {
                    bad(format!(
                        "`{line}` is not a continuous action (two numbers `x y`)"
                    ))
                })?;
                Action::Continuous([x, y])
                    .check(space)
                    .map_err(|e| bad(e.to_string()))?
            }
        };
        actions.push(a);
    }
    if actions.is_empty() {
        return Err(RolloutError::Actions {
            line: 0,
            problem: "no actions".into(),
        });
    }
    if actions.len() > horizon as usize {
        return Err(RolloutError::Actions {
            line: 0,
            problem: format!(
                "{} actions, but an episode has {horizon} steps",
                actions.len()
            ),
        });
    }
    Ok(actions)
}

/// The JSON summary of one episode.
#[derive(Clone, Debug, Serialize)]
pub struct RolloutSummary {
    /// The environment.
    pub env: &'static str,
    /// The controller (or `actions`).
    pub controller: String,
    /// The seed.
    pub seed: u64,
    /// Bonus weight μ.
    pub mu: f64,
    /// Steps run.
    pub steps: usize,
    /// Mean e_t.
    pub tracking_error: f64,
    /// Mean e_t over t ≥ 21.
    pub steady_error: f64,
    /// Mean e_t over t ≥ 51.
    pub settled_error: f64,
    /// Fraction of settled steps within the hit radius.
    pub hit_rate: f64,
    /// The first step within the hit radius.
    pub steps_to_first_hit: Option<u32>,
    /// Fraction of steps whose action differs from the previous step's.
    pub action_switch_rate: f64,
    /// Mean ‖Δv‖ of the buoy per step.
    pub mean_speed_change: f64,
    /// Mean ‖a_t − a_{t−1}‖ of the pushes on the unit disc.
    pub mean_action_change: f64,
    /// The action space (`discrete` or `continuous`).
    pub action_space: &'static str,
    #[serde(rename = "return")]
    /// Σ reward.
    pub return_total: f64,
    /// Σ r_base.
    pub return_base: f64,
    /// Σ r^B.
    pub return_bonus: f64,
    /// Σ r_rope.
    pub return_rope: f64,
    /// Mean L_AB.
    pub mean_l_ab: f64,
    /// Mean L_BC(A).
    pub mean_l_bc_a: f64,
    /// Mean L_BC(L).
    pub mean_l_bc_l: f64,
    /// Mean |R_BC|.
    pub mean_r_bc_len: f64,
    /// Wall time of the episode, ms.
    pub wall_ms: f64,
}

impl std::fmt::Display for RolloutSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let first = self
            .steps_to_first_hit
            .map_or("never".to_string(), |t| format!("step {t}"));
        writeln!(
            f,
            "{} with {} (seed {}, μ = {}), {} steps:",
            self.env, self.controller, self.seed, self.mu, self.steps
        )?;
        writeln!(
            f,
            "  tracking error {:.5}   steady {:.5}   settled {:.5}",
            self.tracking_error, self.steady_error, self.settled_error
        )?;
        writeln!(
            f,
            "  hit rate {:.1} %   first hit {first}",
            100.0 * self.hit_rate
        )?;
        writeln!(
            f,
            "  {} actions: switches {:.1} % of steps   mean |Δa| {:.4}   mean |Δv| {:.4} per step",
            self.action_space,
            100.0 * self.action_switch_rate,
            self.mean_action_change,
            self.mean_speed_change
        )?;
        writeln!(
            f,
            "  return {:.3} (base {:.3}, bonus {:.3}, rope {:.3})",
            self.return_total, self.return_base, self.return_bonus, self.return_rope
        )?;
        write!(
            f,
            "  mean cable lengths: L_AB {:.4}  L_BC(A) {:.4}  L_BC(L) {:.4}  |R_BC| {:.4}",
            self.mean_l_ab, self.mean_l_bc_a, self.mean_l_bc_l, self.mean_r_bc_len
        )
    }
}

/// The CSV header of a trajectory (`buoy sim rollout --csv`) of discrete actions; a
/// continuous one has `action_x,action_y` for `action` ([`csv_header`]).
pub const CSV_HEADER: &str = "step,action,obs_0,obs_1,obs_2,obs_3,obs_4,obs_5,obs_6,obs_7,obs_8,obs_9,obs_10,\
l_ab,l_bc_a,l_bc_l,r_bc_len,r_base,r_bonus,r_rope,reward,buoy_x,buoy_y,buoy_vx,buoy_vy,\
robot_x,robot_y,robot_vx,robot_vy,depth,winch_tension,streak";

/// The CSV header of a trajectory in `space`.
pub fn csv_header(space: ActionSpace) -> String {
    match space {
        ActionSpace::Discrete(_) => CSV_HEADER.to_string(),
        ActionSpace::Continuous => CSV_HEADER.replacen(",action,", ",action_x,action_y,", 1),
    }
}

/// One trajectory row: the values after the step, floats in shortest round-trip form (a
/// continuous action as the command given, before the environment takes it onto the disc).
pub fn csv_row(w: &mut impl Write, s: &Step) -> std::io::Result<()> {
    match s.action {
        Action::Discrete(a) => write!(w, "{},{a}", s.t)?,
        Action::Continuous([x, y]) => write!(w, "{},{x},{y}", s.t)?,
    }
    for v in s.obs {
        write!(w, ",{v}")?;
    }
    let l = &s.lengths;
    let r = &s.reward;
    let (b, c) = (&s.buoy, &s.robot);
    writeln!(
        w,
        ",{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
        l.ab,
        l.bc_a,
        l.bc_l,
        l.bc_3d,
        r.base,
        r.bonus,
        r.rope,
        r.total,
        b.p[0],
        b.p[1],
        b.v[0],
        b.v[1],
        c.p[0],
        c.p[1],
        c.v[0],
        c.v[1],
        s.depth,
        l.winch_tension,
        s.streak
    )
}

struct Rollout<'a> {
    driver: Driver,
    t: usize,
    csv: Option<&'a mut dyn Write>,
    steps: Vec<Step>,
}

impl Agent for Rollout<'_> {
    type Error = RolloutError;

    fn act(&mut self, acting: &Acting<'_>, actions: &mut Vec<Action>) -> Result<(), RolloutError> {
        actions.push(match &mut self.driver {
            Driver::Actions(a) => a[self.t],
            Driver::Controller(c) => c.act(&acting.raw[0].0),
        });
        self.t += 1;
        Ok(())
    }

    fn observe(&mut self, _env: usize, t: &Transition<'_>) -> Result<(), RolloutError> {
        if let Some(w) = self.csv.as_mut() {
            csv_row(w, t.step)?;
        }
        self.steps.push(*t.step);
        Ok(())
    }
}

/// Runs one episode of `mode` (seed `seed`) with `driver`: the whole horizon, or as many
/// steps as a replayed sequence has; every step's row goes to `csv` when given.
pub fn rollout(
    cfg: Arc<EnvConfig>,
    mode: Mode,
    seed: u64,
    driver: Driver,
    controller: String,
    csv: Option<&mut dyn Write>,
) -> Result<RolloutSummary, RolloutError> {
    let steps_to_run = match &driver {
        Driver::Actions(a) => a.len() as u32,
        Driver::Controller(_) => cfg.horizon,
    };
    let started = Instant::now();
    let mut runner = EpisodeRunner::new(VecEnv::with_seeds(cfg.clone(), &[(mode, seed)], 1)?);
    let mut r = Rollout {
        driver,
        t: 0,
        csv,
        steps: Vec::with_capacity(steps_to_run as usize),
    };
    runner.run(&mut r, steps_to_run)?;
    let wall_ms = started.elapsed().as_secs_f64() * 1e3;
    let steps = r.steps;
    let errors: Vec<f64> = steps.iter().map(Step::error).collect();
    let pushes: Vec<[f64; 2]> = steps.iter().map(|s| s.push).collect();
    let velocities: Vec<[f64; 2]> = std::iter::once([0.0; 2])
        .chain(steps.iter().map(|s| s.buoy.v))
        .collect();
    let smooth = crate::Smoothness::of(&pushes, &velocities);
    let m = crate::EpisodeMetrics::from_errors(&errors, &cfg);
    let sum = |f: fn(&Step) -> f64| steps.iter().map(f).sum::<f64>();
    let mean =
        |f: fn(&Step) -> f64| buoy_base::stats::mean(&steps.iter().map(f).collect::<Vec<_>>());
    Ok(RolloutSummary {
        env: mode.name(),
        controller,
        seed,
        mu: cfg.mu,
        steps: steps.len(),
        tracking_error: m.tracking_error,
        steady_error: m.steady_error,
        settled_error: m.settled_error,
        hit_rate: m.hit_rate,
        steps_to_first_hit: m.steps_to_first_hit,
        action_switch_rate: smooth.action_switch_rate,
        mean_speed_change: smooth.mean_speed_change,
        mean_action_change: smooth.mean_action_change,
        action_space: cfg.action_space.name(),
        return_total: sum(|s| s.reward.total),
        return_base: sum(|s| s.reward.base),
        return_bonus: sum(|s| s.reward.bonus),
        return_rope: sum(|s| s.reward.rope),
        mean_l_ab: mean(|s| s.lengths.ab),
        mean_l_bc_a: mean(|s| s.lengths.bc_a),
        mean_l_bc_l: mean(|s| s.lengths.bc_l),
        mean_r_bc_len: mean(|s| s.lengths.bc_3d),
        wall_ms,
    })
}
