//! The one episode runner every loop uses (the actor, the evaluator, dataset collection, the
//! collaborative run, the experiments' drives, `buoy sim rollout`), in Acme's shape: an
//! [`Agent`] chooses actions for a batch of environments and observes what each step did; the
//! runner does the rest — the acting observations as policy inputs, the step, the next
//! observation (the final one at a truncation, the one learning bootstraps from), the return
//! split into its reward parts, and each finished episode's tracking errors.
//!
//! An actor is an agent that sends its transitions to the replay (its adder); the evaluator is
//! an agent with no adder.

use crate::SimError;
use crate::action::Action;
use crate::config::EnvConfig;
use crate::env::{Observation, Step};
use crate::metrics::{EpisodeMetrics, Smoothness};
use crate::policy_input::PolicyInputs;
use crate::vec_env::VecEnv;

/// What the agent sees before a step: every environment's policy input and raw state.
#[derive(Clone, Copy, Debug)]
pub struct Acting<'a> {
    /// Policy inputs, row-major `[envs, dim]`.
    pub obs: &'a [f32],
    /// Values per row.
    pub dim: usize,
    /// Each environment's observation and bonus streak (for scripted controllers).
    pub raw: &'a [(Observation, u32)],
}

impl Acting<'_> {
    /// Environments.
    pub fn envs(&self) -> usize {
        self.raw.len()
    }
}

/// One environment's step, as the agent observes it.
#[derive(Clone, Copy, Debug)]
pub struct Transition<'a> {
    /// The policy input the action was chosen on.
    pub obs: &'a [f32],
    /// The action.
    pub action: Action,
    /// What the step did (reward parts, lengths, positions, flags).
    pub step: &'a Step,
    /// The policy input after the step (the final observation at a truncation).
    pub next_obs: &'a [f32],
}

/// A finished (or running) episode's totals.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Episode {
    /// Σ reward.
    pub ret: f64,
    /// Σ r_base, Σ r^B, Σ r_rope.
    pub parts: [f64; 3],
    /// The tracking error e_t of every step.
    pub errors: Vec<f64>,
    /// The push on the unit disc of every step's action.
    pub pushes: Vec<[f64; 2]>,
    /// The buoy's velocity before the first step and after every step.
    pub velocities: Vec<[f64; 2]>,
}

impl Episode {
    fn push(&mut self, s: &Step) {
        self.ret += s.reward.total;
        self.parts[0] += s.reward.base;
        self.parts[1] += s.reward.bonus;
        self.parts[2] += s.reward.rope;
        self.errors.push(s.error());
        if self.velocities.is_empty() {
            // Every start is at rest.
            self.velocities.push([0.0; 2]);
        }
        self.pushes.push(s.push);
        self.velocities.push(s.buoy.v);
    }

    /// Section 9's metrics of the episode, with its smoothness.
    pub fn metrics(&self, cfg: &EnvConfig) -> EpisodeMetrics {
        EpisodeMetrics::from_errors(&self.errors, cfg).with_smoothness(self.smoothness())
    }

    /// How smoothly the episode was driven.
    pub fn smoothness(&self) -> Smoothness {
        Smoothness::of(&self.pushes, &self.velocities)
    }
}

/// Chooses actions and observes their outcome.
pub trait Agent {
    /// What choosing an action or observing can fail with (the runner's own errors, the
    /// simulator's, convert into it).
    type Error: From<SimError>;

    /// Writes one action per environment, of the environments' action space, into `actions`
    /// (cleared, with capacity).
    fn act(&mut self, acting: &Acting<'_>, actions: &mut Vec<Action>) -> Result<(), Self::Error>;

    /// Environment `env` made `t` (called in ascending order of `env` after every step).
    fn observe(&mut self, _env: usize, _t: &Transition<'_>) -> Result<(), Self::Error> {
        Ok(())
    }

    /// Environment `env`'s episode ended (it truncated) with `episode`'s totals; the
    /// environment has been reset to a new episode.
    fn episode_end(&mut self, _env: usize, _episode: &Episode) -> Result<(), Self::Error> {
        Ok(())
    }
}

/// Steps a [`VecEnv`] with an [`Agent`].
#[derive(Debug)]
pub struct EpisodeRunner {
    envs: VecEnv,
    inputs: PolicyInputs,
    obs: Vec<f32>,
    next: Vec<f32>,
    actions: Vec<Action>,
    episodes: Vec<Episode>,
}

impl EpisodeRunner {
    /// A runner of `envs` (already reset).
    pub fn new(envs: VecEnv) -> Self {
        let n = envs.len();
        let inputs = PolicyInputs::new(envs.config(), n);
        let dim = inputs.dim();
        Self {
            envs,
            inputs,
            obs: vec![0.0; n * dim],
            next: vec![0.0; dim],
            actions: Vec::with_capacity(n),
            episodes: vec![Episode::default(); n],
        }
    }

    /// The environments.
    pub fn envs(&self) -> &VecEnv {
        &self.envs
    }

    /// Environment `env`'s episode so far (for runs shorter than an episode).
    pub fn episode(&self, env: usize) -> Option<&Episode> {
        self.episodes.get(env)
    }

    /// One step of every environment: the agent acts on the acting observations (each with
    /// its recent past when `[env.policy_input]` asks for one), the environments step, the
    /// agent observes each transition and each episode that ended. Returns the number of
    /// episodes that ended. Cost: one [`VecEnv::step`] plus two policy-input rows per
    /// environment.
    pub fn step<A: Agent>(&mut self, agent: &mut A) -> Result<usize, A::Error> {
        let cfg = self.envs.config().clone();
        let dim = self.inputs.dim();
        for (i, (row, (obs, streak))) in self
            .obs
            .chunks_exact_mut(dim)
            .zip(self.envs.acting())
            .enumerate()
        {
            self.inputs.write(&cfg, i, obs, *streak, row);
        }
        self.actions.clear();
        agent.act(
            &Acting {
                obs: &self.obs,
                dim,
                raw: self.envs.acting(),
            },
            &mut self.actions,
        )?;
        if self.actions.len() != self.envs.len() {
            return Err(SimError::WrongBatch {
                expected: self.envs.len(),
                got: self.actions.len(),
            }
            .into());
        }
        let steps = self.envs.step(&self.actions)?;
        let mut ended = 0;
        for (i, vs) in steps.iter().enumerate() {
            let st = &vs.step;
            let acted_on = &self.obs[i * dim..(i + 1) * dim];
            self.inputs.advance(i, acted_on, self.actions[i]);
            self.inputs
                .write(&cfg, i, &st.obs, st.streak, &mut self.next);
            self.episodes[i].push(st);
            agent.observe(
                i,
                &Transition {
                    obs: &self.obs[i * dim..(i + 1) * dim],
                    action: self.actions[i],
                    step: st,
                    next_obs: &self.next,
                },
            )?;
            if st.truncated || st.terminated {
                self.inputs.reset(i);
                ended += 1;
                let ep = std::mem::take(&mut self.episodes[i]);
                agent.episode_end(i, &ep)?;
            }
        }
        Ok(ended)
    }

    /// `steps` steps of every environment (the horizon: one whole episode each).
    pub fn run<A: Agent>(&mut self, agent: &mut A, steps: u32) -> Result<(), A::Error> {
        for _ in 0..steps {
            self.step(agent)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Env, Mode};

    /// Acts with a fixed cycle of actions and records what it observes.
    #[derive(Default)]
    struct Recorder {
        t: u32,
        seen: Vec<(usize, Action, Step)>,
        ended: Vec<(usize, Episode)>,
    }

    impl Agent for Recorder {
        type Error = SimError;
        fn act(&mut self, a: &Acting<'_>, actions: &mut Vec<Action>) -> Result<(), SimError> {
            self.t += 1;
            actions.extend((0..a.envs()).map(|i| Action::Discrete((self.t + i as u32) % 5)));
            Ok(())
        }
        fn observe(&mut self, env: usize, t: &Transition<'_>) -> Result<(), SimError> {
            self.seen.push((env, t.action, *t.step));
            Ok(())
        }
        fn episode_end(&mut self, env: usize, e: &Episode) -> Result<(), SimError> {
            self.ended.push((env, e.clone()));
            Ok(())
        }
    }

    #[test]
    fn mixed_modes_and_seeds_step_exactly_like_single_environments() {
        let cfg = std::sync::Arc::new(EnvConfig::default());
        let specs = [
            (Mode::Path1, 0),
            (Mode::Path2, 0),
            (Mode::Env2, 11),
            (Mode::Env1, 5),
        ];
        let mut runner =
            EpisodeRunner::new(VecEnv::with_seeds(cfg.clone(), &specs, 1).expect("envs"));
        let mut rec = Recorder::default();
        runner.run(&mut rec, cfg.horizon).expect("run");
        assert_eq!(rec.ended.len(), specs.len(), "every episode ended once");
        for (i, &(mode, seed)) in specs.iter().enumerate() {
            let mut env = Env::new(cfg.clone(), mode, seed).expect("env");
            let mine: Vec<&(usize, Action, Step)> = rec.seen.iter().filter(|s| s.0 == i).collect();
            let mut ret = 0.0;
            for (_, a, st) in mine {
                let single = env.step(*a).expect("step");
                assert_eq!(&single, st, "{mode:?} step {}", single.t);
                ret += single.reward.total;
            }
            let (_, ep) = rec.ended.iter().find(|e| e.0 == i).expect("ended");
            assert_eq!(ep.ret, ret);
            assert_eq!(ep.errors.len(), cfg.horizon as usize);
        }
    }

    /// Records every acting input and every transition's inputs.
    #[derive(Default)]
    struct InputRecorder {
        t: u32,
        acting: Vec<Vec<f32>>,
        seen: Vec<(usize, Vec<f32>, u32, Vec<f32>)>,
    }

    impl Agent for InputRecorder {
        type Error = SimError;
        fn act(&mut self, a: &Acting<'_>, actions: &mut Vec<Action>) -> Result<(), SimError> {
            self.t += 1;
            self.acting.push(a.obs.to_vec());
            actions
                .extend((0..a.envs()).map(|i| Action::Discrete((self.t * 7 + i as u32 * 3) % 5)));
            Ok(())
        }
        fn observe(&mut self, env: usize, t: &Transition<'_>) -> Result<(), SimError> {
            let index = t.action.index().unwrap_or(u32::MAX);
            self.seen
                .push((env, t.obs.to_vec(), index, t.next_obs.to_vec()));
            Ok(())
        }
    }

    /// The input of `docs/environment.md` section 7 written out by hand: s_τ, the last `m`
    /// actions newest first (zero before the first), the last `k` observations newest first
    /// (s_0 before the start).
    fn expected_input(s: &[Observation], a: &[u32], tau: usize, m: usize, k: usize) -> Vec<f32> {
        let mut row: Vec<f32> = s[tau].iter().map(|&v| v as f32).collect();
        let o = &s[tau];
        row.extend([
            ((o[2] - o[0]) * 10.0) as f32,
            ((o[3] - o[1]) * 10.0) as f32,
            ((o[7] - o[5]) / 0.5) as f32,
            ((o[8] - o[6]) / 0.5) as f32,
        ]);
        for j in 1..=m {
            let mut hot = [0f32; 5];
            if tau >= j {
                hot[a[tau - j] as usize] = 1.0;
            }
            row.extend(hot);
        }
        for j in 1..=k {
            row.extend(s[tau.saturating_sub(j)].iter().map(|&v| v as f32));
        }
        row
    }

    #[test]
    fn the_recent_past_steps_through_a_vec_env_exactly_as_written_out_from_single_envs() {
        let (m, k) = (2, 3);
        let cfg = std::sync::Arc::new(EnvConfig {
            policy_input: crate::PolicyInputConfig {
                previous_actions: m as u32,
                previous_observations: k as u32,
                relative: true,
            },
            ..EnvConfig::default()
        });
        let dim = cfg.policy_obs_dim();
        assert_eq!(dim, 11 + 4 + 5 * m + 11 * k);
        let specs = [(Mode::Env2, 3), (Mode::Path1, 0), (Mode::Env1, 8)];
        let mut runner =
            EpisodeRunner::new(VecEnv::with_seeds(cfg.clone(), &specs, 1).expect("envs"));
        let mut rec = InputRecorder::default();
        // One whole episode and a few steps of the next: the past starts again at the reset.
        runner.run(&mut rec, cfg.horizon + 4).expect("run");
        for (i, &(mode, seed)) in specs.iter().enumerate() {
            let mine: Vec<_> = rec.seen.iter().filter(|s| s.0 == i).collect();
            let actions: Vec<u32> = mine.iter().map(|s| s.2).collect();
            let mut env = Env::new(cfg.clone(), mode, seed).expect("env");
            let mut states = vec![env.observation()];
            for &a in &actions[..cfg.horizon as usize] {
                states.push(env.step(a).expect("step").obs);
            }
            for (tau, seen) in mine.iter().enumerate().take(cfg.horizon as usize) {
                let want = expected_input(&states, &actions, tau, m, k);
                assert_eq!(seen.1, want, "{mode:?} acting input at {tau}");
                assert_eq!(rec.acting[tau][i * dim..(i + 1) * dim], want[..]);
                let next = expected_input(&states, &actions, tau + 1, m, k);
                assert_eq!(seen.3, next, "{mode:?} next input at {tau}");
            }
            // After the truncation the new episode's inputs carry no past.
            let t0 = cfg.horizon as usize;
            let fresh = &mine[t0].1;
            assert!(fresh[15..15 + 5 * m].iter().all(|&v| v == 0.0), "{mode:?}");
            for j in 0..k {
                assert_eq!(fresh[15 + 5 * m + 11 * j..][..11], fresh[..11], "{mode:?}");
            }
        }
    }

    #[test]
    fn a_wrong_number_of_actions_is_refused_and_nothing_steps() {
        struct Short;
        impl Agent for Short {
            type Error = SimError;
            fn act(&mut self, _: &Acting<'_>, actions: &mut Vec<Action>) -> Result<(), SimError> {
                actions.push(Action::Discrete(0));
                Ok(())
            }
        }
        let cfg = EnvConfig::default();
        let mut runner = EpisodeRunner::new(VecEnv::new(cfg, Mode::Env1, 2, 3, 1).expect("envs"));
        assert!(matches!(
            runner.step(&mut Short),
            Err(SimError::WrongBatch {
                expected: 2,
                got: 1
            })
        ));
        assert_eq!(runner.episode(0).map(|e| e.errors.len()), Some(0));
    }
}
