//! [`VecEnv`]: N environments stepped together, with auto-reset, on an explicit thread count.
//!
//! Environments are grouped in blocks of [`LANES`]; a block's cables advance as one
//! [`CableBlock`] (the lanes of each row are contiguous, so the cable kernel runs on SIMD
//! registers), and blocks are spread over the threads. Environment `i` is exactly
//! `Env::new(cfg, mode, VecEnv::env_seed(seed, i))`: same code, same arithmetic, bit-identical
//! trajectories whatever the thread count.
//!
//! **Auto-reset.** When a step truncates an episode, [`VecStep::step`] still describes the
//! final post-step state (its `obs` is the final observation, the one learning bootstraps
//! from), and the environment is reset at once: [`VecStep::reset_obs`] holds the new s_0, which
//! is also what [`VecEnv::acting_obs`] returns for choosing the next action.

use std::sync::Arc;

use rayon::prelude::*;

use crate::SimError;
use crate::action::Action;
use crate::cable::CableLengths;
use crate::cable::{CableBlock, CableEnds};
use crate::config::{EnvConfig, WINCH_INPUT_DIM};
use crate::env::{EnvCore, Mode, Observation, Step, path_for, winch_input, write_observation};

/// Environments per cable block (two AVX2 registers of f64 per row).
pub const LANES: usize = 8;

/// One environment's result of a [`VecEnv::step`].
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct VecStep {
    /// The step as [`crate::Env::step`] reports it (final observation on truncation).
    pub step: Step,
    /// On truncation, the observation of the new episode the environment was reset to.
    pub reset_obs: Option<Observation>,
}

impl VecStep {
    /// The observation to act on next: the reset observation after a truncation.
    pub fn acting_obs(&self) -> &Observation {
        self.reset_obs.as_ref().unwrap_or(&self.step.obs)
    }
}

#[derive(Clone, Debug)]
struct Block {
    cores: Vec<EnvCore>,
    cables: CableBlock<LANES>,
}

impl Block {
    fn step(
        &mut self,
        cfg: &EnvConfig,
        actions: &[Action],
        out: &mut [VecStep],
        acting: &mut [(Observation, u32)],
    ) {
        let mut from = [CableEnds::default(); LANES];
        let mut to = from;
        let mut prev_heading = [None; LANES];
        // Padding lanes of a partial last block keep all-zero ends and just relax.
        for (lane, (core, &a)) in self.cores.iter_mut().zip(actions).enumerate() {
            from[lane] = core.ends();
            prev_heading[lane] = core.advance(cfg, a);
            to[lane] = core.ends();
            if let Some(w) = core.water() {
                self.cables.set_water(lane, w);
            }
        }
        self.cables.step(&from, &to);
        let lengths = self.cables.lengths();
        for (lane, ((core, &a), (slot, act))) in self
            .cores
            .iter_mut()
            .zip(actions)
            .zip(out.iter_mut().zip(acting))
            .enumerate()
        {
            let step = core.finish(cfg, a, prev_heading[lane], lengths[lane]);
            let reset_obs = step.truncated.then(|| {
                let ends = core.reset(cfg);
                self.cables.reset_lane(lane, &ends);
                core.observation(cfg)
            });
            *act = match reset_obs {
                Some(o) => (o, 0),
                None => (step.obs, step.streak),
            };
            *slot = VecStep { step, reset_obs };
        }
    }
}

/// N environments of one mode with auto-reset.
#[derive(Debug)]
pub struct VecEnv {
    cfg: Arc<EnvConfig>,
    blocks: Vec<Block>,
    out: Vec<VecStep>,
    acting: Vec<(Observation, u32)>,
    actions: Vec<Action>,
    pool: Option<rayon::ThreadPool>,
    threads: usize,
}

impl VecEnv {
    /// The seed environment `index` of a `VecEnv` seeded with `seed` uses (SplitMix64 mixing,
    /// so neighbouring indices get unrelated streams).
    pub fn env_seed(seed: u64, index: usize) -> u64 {
        fn splitmix(mut z: u64) -> u64 {
            z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        }
        splitmix(seed ^ splitmix(index as u64))
    }

    /// `n` environments of `mode`, already reset, environment i seeded with
    /// [`env_seed`](Self::env_seed)`(seed, i)`, stepped on `threads` threads (1 = the caller's
    /// thread).
    pub fn new(
        cfg: impl Into<Arc<EnvConfig>>,
        mode: Mode,
        n: usize,
        seed: u64,
        threads: usize,
    ) -> Result<Self, SimError> {
        let specs: Vec<(Mode, u64)> = (0..n).map(|i| (mode, Self::env_seed(seed, i))).collect();
        Self::with_seeds(cfg, &specs, threads)
    }

    /// One environment per `(mode, seed)` of `specs`, environment i exactly
    /// `Env::new(cfg, specs[i].0, specs[i].1)` (the evaluator's mixed paths and seeded
    /// episodes, a dataset's episodes, a single rollout).
    pub fn with_seeds(
        cfg: impl Into<Arc<EnvConfig>>,
        specs: &[(Mode, u64)],
        threads: usize,
    ) -> Result<Self, SimError> {
        let cfg = cfg.into();
        cfg.validate()?;
        let n = specs.len();
        if n == 0 {
            return Err(SimError::WrongBatch {
                expected: 1,
                got: 0,
            });
        }
        let threads = threads.max(1);
        let pool = if threads > 1 {
            Some(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .thread_name(|i| format!("buoy-sim-{i}"))
                    .build()
                    .map_err(|e| SimError::ThreadPool(e.to_string()))?,
            )
        } else {
            None
        };
        // One path per mode, shared by its environments.
        let mut paths: Vec<(Mode, _)> = Vec::new();
        for &(mode, _) in specs {
            if !paths.iter().any(|(m, _)| *m == mode) {
                paths.push((mode, path_for(&cfg, mode)));
            }
        }
        let path_of = |mode: Mode| {
            paths
                .iter()
                .find(|(m, _)| *m == mode)
                .map(|(_, p)| p.clone())
                .unwrap_or_default()
        };
        let mut acting = Vec::with_capacity(n);
        let blocks = (0..n.div_ceil(LANES))
            .map(|b| {
                let mut cables = CableBlock::new(&cfg);
                let cores = (b * LANES..n.min((b + 1) * LANES))
                    .enumerate()
                    .map(|(lane, i)| {
                        let (mode, seed) = specs[i];
                        let mut core = EnvCore::new(&cfg, mode, seed, path_of(mode));
                        let ends = core.reset(&cfg);
                        cables.reset_lane(lane, &ends);
                        acting.push((core.observation(&cfg), 0));
                        core
                    })
                    .collect();
                Block { cores, cables }
            })
            .collect();
        let stay = cfg.action_space.stay();
        Ok(Self {
            cfg,
            blocks,
            out: vec![VecStep::default(); n],
            acting,
            actions: vec![stay; n],
            pool,
            threads,
        })
    }

    /// Number of environments.
    pub fn len(&self) -> usize {
        self.out.len()
    }

    /// Always false: a `VecEnv` has at least one environment.
    pub fn is_empty(&self) -> bool {
        self.out.is_empty()
    }

    /// Threads it steps on.
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// The config.
    pub fn config(&self) -> &Arc<EnvConfig> {
        &self.cfg
    }

    /// Steps every environment with its action (`actions.len() == len()`), each of the
    /// config's action space; truncated ones are reset (see the module docs). On a wrong length
    /// or an invalid action nothing moves.
    pub fn step(&mut self, actions: &[Action]) -> Result<&[VecStep], SimError> {
        if actions.len() != self.len() {
            return Err(SimError::WrongBatch {
                expected: self.len(),
                got: actions.len(),
            });
        }
        let space = self.cfg.action_space;
        for (slot, &a) in self.actions.iter_mut().zip(actions) {
            *slot = a.check(space)?;
        }
        let cfg = &*self.cfg;
        let (blocks, actions) = (&mut self.blocks, &self.actions);
        let (out, acting) = (&mut self.out, &mut self.acting);
        match &self.pool {
            None => blocks
                .iter_mut()
                .zip(actions.chunks(LANES))
                .zip(out.chunks_mut(LANES).zip(acting.chunks_mut(LANES)))
                .for_each(|((b, a), (o, act))| b.step(cfg, a, o, act)),
            Some(pool) => {
                pool.install(|| {
                    blocks
                        .par_iter_mut()
                        .zip(actions.par_chunks(LANES))
                        .zip(out.par_chunks_mut(LANES).zip(acting.par_chunks_mut(LANES)))
                        .for_each(|((b, a), (o, act))| b.step(cfg, a, o, act));
                });
            }
        }
        Ok(&self.out)
    }

    /// Every environment's next observation and bonus streak, in order.
    pub fn acting(&self) -> &[(Observation, u32)] {
        &self.acting
    }

    /// Environment `index`'s winch input and cable lengths now (at a reset: of s_0).
    pub fn state(&self, index: usize) -> Option<([f64; WINCH_INPUT_DIM], CableLengths)> {
        let block = self.blocks.get(index / LANES)?;
        let core = block.cores.get(index % LANES)?;
        let obs = &self.acting.get(index)?.0;
        Some((
            winch_input(obs, core.depth_now()),
            block.cables.lengths()[index % LANES],
        ))
    }

    /// The observation each environment acts on next.
    pub fn acting_obs(&self, index: usize) -> Option<&Observation> {
        self.acting.get(index).map(|(o, _)| o)
    }

    /// Writes every environment's next observation as policy inputs see it, row-major
    /// `[len, observation_dim]` f32, into `out` (which must hold exactly that many values).
    /// (The recent past that `[env.policy_input]` adds is the episode runner's.)
    pub fn write_observations(&self, out: &mut [f32]) -> Result<(), SimError> {
        let dim = self.cfg.observation_dim();
        if out.len() != self.len() * dim {
            return Err(SimError::WrongBatch {
                expected: self.len() * dim,
                got: out.len(),
            });
        }
        for (row, (obs, streak)) in out.chunks_mut(dim).zip(&self.acting) {
            write_observation(&self.cfg, obs, *streak, row);
        }
        Ok(())
    }
}
