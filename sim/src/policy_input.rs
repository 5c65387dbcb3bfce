//! What a policy sees: the step's observation (Eq. 1, with the streak when that switch is on),
//! then, with `[env.policy_input]`, the robot relative to the buoy, the last actions one-hot and
//! the last observations, so that a policy can act on the offset it must close and tell a
//! current, a delay or its own inertia from what its recent actions did.
//!
//! With both counts 0 (the specification) the input is the observation alone.
//! [`PolicyInputs`] keeps each environment's recent past; the episode runner feeds it, so the
//! actor, the evaluator, collection and every experiment build the same inputs.

use std::collections::VecDeque;

use crate::action::Action;
use crate::config::policy_input::{PolicyInputConfig, RELATIVE_DIM, RELATIVE_POSITION_SCALE};
use crate::config::{ActionSpace, EnvConfig, Observation};
use crate::env::write_observation;

/// One environment's recent past.
#[derive(Clone, Debug, Default)]
struct Past {
    /// Newest first.
    actions: VecDeque<Action>,
    /// Newest first; each `observation_dim` values.
    observations: VecDeque<Vec<f32>>,
}

/// Every environment's recent past, and the policy inputs built from it. Cost per input row:
/// O(policy_obs_dim) writes.
#[derive(Clone, Debug)]
pub struct PolicyInputs {
    cfg: PolicyInputConfig,
    space: ActionSpace,
    obs_dim: usize,
    dim: usize,
    past: Vec<Past>,
}

impl PolicyInputs {
    /// The past of `envs` environments, each at an episode's start.
    pub fn new(env: &EnvConfig, envs: usize) -> Self {
        Self {
            cfg: env.policy_input,
            space: env.action_space,
            obs_dim: env.observation_dim(),
            dim: env.policy_obs_dim(),
            past: vec![Past::default(); envs],
        }
    }

    /// Values per input row (`EnvConfig::policy_obs_dim`).
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Writes environment `env`'s input for observation `obs` with bonus streak `streak` into
    /// `out` (`dim()` values): the observation part, then its past.
    pub fn write(
        &self,
        cfg: &EnvConfig,
        env: usize,
        obs: &Observation,
        streak: u32,
        out: &mut [f32],
    ) {
        let (now, rest) = out.split_at_mut(self.obs_dim);
        write_observation(cfg, obs, streak, now);
        if self.cfg.is_observation_only() {
            return;
        }
        let rest = if self.cfg.relative {
            let (rel, rest) = rest.split_at_mut(RELATIVE_DIM);
            let vmax = cfg.buoy_vmax;
            rel[0] = ((obs[2] - obs[0]) * RELATIVE_POSITION_SCALE) as f32;
            rel[1] = ((obs[3] - obs[1]) * RELATIVE_POSITION_SCALE) as f32;
            rel[2] = ((obs[7] - obs[5]) / vmax) as f32;
            rel[3] = ((obs[8] - obs[6]) / vmax) as f32;
            rest
        } else {
            rest
        };
        let past = &self.past[env];
        let width = self.space.history_width();
        let (actions, observations) = rest.split_at_mut(self.cfg.previous_actions as usize * width);
        actions.fill(0.0);
        for (slot, &a) in actions.chunks_exact_mut(width).zip(&past.actions) {
            match a {
                Action::Discrete(i) => {
                    if let Some(hot) = slot.get_mut(i as usize) {
                        *hot = 1.0;
                    }
                }
                Action::Continuous(_) => {
                    for (v, p) in slot.iter_mut().zip(self.space.push(a)) {
                        *v = p as f32;
                    }
                }
            }
        }
        for (j, slot) in observations.chunks_exact_mut(self.obs_dim).enumerate() {
            // Before the episode began: its first observation (the oldest kept, or this one).
            let src = past
                .observations
                .get(j)
                .or(past.observations.back())
                .map_or(&*now, Vec::as_slice);
            slot.copy_from_slice(src);
        }
    }

    /// Environment `env` took `action` on the input `acted_on` (a row `write` produced):
    /// both become its most recent past. O(policy_obs_dim).
    pub fn advance(&mut self, env: usize, acted_on: &[f32], action: Action) {
        let past = &mut self.past[env];
        if self.cfg.previous_actions > 0 {
            if past.actions.len() == self.cfg.previous_actions as usize {
                past.actions.pop_back();
            }
            past.actions.push_front(action);
        }
        if self.cfg.previous_observations > 0 {
            let mut row = if past.observations.len() == self.cfg.previous_observations as usize {
                past.observations.pop_back().unwrap_or_default()
            } else {
                Vec::with_capacity(self.obs_dim)
            };
            row.clear();
            row.extend_from_slice(&acted_on[..self.obs_dim]);
            past.observations.push_front(row);
        }
    }

    /// Environment `env` starts a new episode: no past.
    pub fn reset(&mut self, env: usize) {
        let past = &mut self.past[env];
        past.actions.clear();
        past.observations.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::OBS_DIM;

    fn obs(x: f64) -> Observation {
        let mut o = [0.0; OBS_DIM];
        o[0] = x;
        o
    }

    #[test]
    fn the_past_is_newest_first_with_the_first_observation_before_the_start() {
        let cfg = EnvConfig {
            policy_input: PolicyInputConfig {
                previous_actions: 2,
                previous_observations: 2,
                relative: false,
            },
            ..EnvConfig::default()
        };
        assert_eq!(cfg.policy_obs_dim(), 11 + 2 * 5 + 2 * 11);
        let mut p = PolicyInputs::new(&cfg, 1);
        let mut row = vec![0f32; p.dim()];
        let first = |row: &[f32], k: usize| row[11 + 10 + 11 * k];
        // t = 0: no actions yet, every past observation is the current one.
        p.write(&cfg, 0, &obs(1.0), 0, &mut row);
        assert_eq!(&row[11..21], &[0.0; 10]);
        assert_eq!((first(&row, 0), first(&row, 1)), (1.0, 1.0));
        p.advance(0, &row.clone(), Action::Discrete(3));
        // t = 1: action 3 newest; the past is s_0, then s_0 again (before the start).
        p.write(&cfg, 0, &obs(2.0), 0, &mut row);
        assert_eq!(row[0], 2.0);
        assert_eq!(&row[11..21], &[0., 0., 0., 1., 0., 0., 0., 0., 0., 0.]);
        assert_eq!((first(&row, 0), first(&row, 1)), (1.0, 1.0));
        p.advance(0, &row.clone(), Action::Discrete(1));
        // t = 2: actions 1, 3; observations s_1, s_0.
        p.write(&cfg, 0, &obs(3.0), 0, &mut row);
        assert_eq!(&row[11..21], &[0., 1., 0., 0., 0., 0., 0., 0., 1., 0.]);
        assert_eq!((first(&row, 0), first(&row, 1)), (2.0, 1.0));
        p.advance(0, &row.clone(), Action::Discrete(4));
        // t = 3: the oldest fell out.
        p.write(&cfg, 0, &obs(4.0), 0, &mut row);
        assert_eq!(&row[11..21], &[0., 0., 0., 0., 1., 0., 1., 0., 0., 0.]);
        assert_eq!((first(&row, 0), first(&row, 1)), (3.0, 2.0));
        p.reset(0);
        p.write(&cfg, 0, &obs(9.0), 0, &mut row);
        assert_eq!(&row[11..21], &[0.0; 10]);
        assert_eq!((first(&row, 0), first(&row, 1)), (9.0, 9.0));
    }

    #[test]
    fn the_relative_features_are_the_robot_seen_from_the_buoy() {
        let cfg = EnvConfig {
            policy_input: PolicyInputConfig {
                relative: true,
                previous_actions: 1,
                ..PolicyInputConfig::default()
            },
            ..EnvConfig::default()
        };
        assert_eq!(cfg.policy_obs_dim(), 11 + 4 + 5);
        let p = PolicyInputs::new(&cfg, 1);
        // Buoy at (0.1, 0.2) moving (0.5, 0); robot at (0.13, 0.16) moving (0, 0.1).
        let mut o = [0.0; OBS_DIM];
        (o[0], o[1], o[2], o[3]) = (0.1, 0.2, 0.13, 0.16);
        (o[5], o[6], o[7], o[8]) = (0.5, 0.0, 0.0, 0.1);
        let mut row = vec![0f32; p.dim()];
        p.write(&cfg, 0, &o, 0, &mut row);
        let want = [0.3f32, -0.4, -1.0, 0.2];
        for (got, want) in row[11..15].iter().zip(want) {
            assert!((got - want).abs() < 1e-6, "{:?}", &row[11..15]);
        }
        assert_eq!(&row[15..20], &[0.0; 5], "then the (empty) past");
    }

    #[test]
    fn continuous_actions_enter_the_past_as_their_push_on_the_disc() {
        let cfg = EnvConfig {
            action_space: ActionSpace::Continuous,
            policy_input: PolicyInputConfig {
                previous_actions: 2,
                ..PolicyInputConfig::default()
            },
            ..EnvConfig::default()
        };
        assert_eq!(cfg.policy_obs_dim(), 11 + 2 * 2);
        let mut p = PolicyInputs::new(&cfg, 1);
        let mut row = vec![0f32; p.dim()];
        p.write(&cfg, 0, &obs(1.0), 0, &mut row);
        assert_eq!(&row[11..], &[0.0; 4]);
        p.advance(0, &row.clone(), Action::Continuous([0.25, -0.5]));
        p.advance(0, &row.clone(), Action::Continuous([3.0, 4.0]));
        p.write(&cfg, 0, &obs(2.0), 0, &mut row);
        assert_eq!(
            &row[11..],
            &[0.6, 0.8, 0.25, -0.5],
            "newest first, on the disc"
        );
    }

    #[test]
    fn with_no_past_the_input_is_the_observation() {
        let cfg = EnvConfig::default();
        let p = PolicyInputs::new(&cfg, 1);
        assert_eq!(p.dim(), OBS_DIM);
        let mut row = vec![0f32; OBS_DIM];
        p.write(&cfg, 0, &obs(0.25), 0, &mut row);
        assert_eq!(row[0], 0.25);
    }
}
