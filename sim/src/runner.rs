//! The one episode runner every loop uses (the actor, the evaluator, dataset collection, the
//! collaborative run, the experiments' drives, `buoy sim rollout`), in Acme's shape: an
//! [`Agent`] chooses actions for a batch of environments and observes what each step did; the
//! runner does the rest — the acting observations as policy inputs, the step, the next
//! observation (the final one at a truncation, the one learning bootstraps from), the return
//! split into its reward parts, and each finished episode's tracking errors.
//!
//! An actor is an agent that sends its transitions to the replay (its adder); the evaluator is
//! an agent with no adder.

use crate::config::EnvConfig;
use crate::env::{Observation, Step};
use crate::metrics::{EpisodeMetrics, Smoothness};
use crate::vec_env::VecEnv;
use crate::{SimError, env::write_policy_obs};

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
    pub action: u32,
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
    /// The action of every step.
    pub actions: Vec<u8>,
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
        self.actions.push(s.action);
        self.velocities.push(s.buoy.v);
    }

    /// Section 9's metrics of the episode, with its smoothness.
    pub fn metrics(&self, cfg: &EnvConfig) -> EpisodeMetrics {
        EpisodeMetrics::from_errors(&self.errors, cfg).with_smoothness(self.smoothness())
    }

    /// How smoothly the episode was driven.
    pub fn smoothness(&self) -> Smoothness {
        Smoothness::of(&self.actions, &self.velocities)
    }
}

/// Chooses actions and observes their outcome.
pub trait Agent {
    /// What choosing an action or observing can fail with (the runner's own errors, the
    /// simulator's, convert into it).
    type Error: From<SimError>;

    /// Writes one action per environment into `actions` (cleared, with capacity).
    fn act(&mut self, acting: &Acting<'_>, actions: &mut Vec<u32>) -> Result<(), Self::Error>;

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
    obs: Vec<f32>,
    next: Vec<f32>,
    actions: Vec<u32>,
    episodes: Vec<Episode>,
}

impl EpisodeRunner {
    /// A runner of `envs` (already reset).
    pub fn new(envs: VecEnv) -> Self {
        let n = envs.len();
        let dim = envs.config().policy_obs_dim();
        Self {
            envs,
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

    /// One step of every environment: the agent acts on the acting observations, the
    /// environments step, the agent observes each transition and each episode that ended.
    /// Returns the number of episodes that ended. Cost: one [`VecEnv::step`] plus one
    /// policy-input row per environment.
    pub fn step<A: Agent>(&mut self, agent: &mut A) -> Result<usize, A::Error> {
        let cfg = self.envs.config().clone();
        let dim = cfg.policy_obs_dim();
        self.envs.write_policy_obs(&mut self.obs)?;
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
            write_policy_obs(&cfg, &st.obs, st.streak, &mut self.next);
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
        seen: Vec<(usize, u32, Step)>,
        ended: Vec<(usize, Episode)>,
    }

    impl Agent for Recorder {
        type Error = SimError;
        fn act(&mut self, a: &Acting<'_>, actions: &mut Vec<u32>) -> Result<(), SimError> {
            self.t += 1;
            actions.extend((0..a.envs()).map(|i| (self.t + i as u32) % 5));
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
            let mine: Vec<&(usize, u32, Step)> = rec.seen.iter().filter(|s| s.0 == i).collect();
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

    #[test]
    fn a_wrong_number_of_actions_is_refused_and_nothing_steps() {
        struct Short;
        impl Agent for Short {
            type Error = SimError;
            fn act(&mut self, _: &Acting<'_>, actions: &mut Vec<u32>) -> Result<(), SimError> {
                actions.push(0);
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
