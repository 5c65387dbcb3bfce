//! The simulator's speed, measured (`buoy bench sim`): steps per second of one environment and
//! of a [`VecEnv`] (the full cable model), alternated within each repetition so drift on a
//! shared machine hits both alike; medians reported.

use std::time::Instant;

use buoy_base::stats::median;
use serde::Serialize;

use crate::{Env, EnvConfig, Mode, SimError, VecEnv};

/// Result of `buoy bench sim`.
#[derive(Debug, Serialize)]
pub struct SimBench {
    /// Always `sim`.
    pub bench: &'static str,
    /// The mode stepped.
    pub env: &'static str,
    /// Environments in the VecEnv.
    pub envs: u32,
    /// Its threads.
    pub threads: u16,
    /// Repetitions.
    pub reps: u16,
    /// Seconds per repetition.
    pub seconds_per_rep: f64,
    /// One environment, median steps per second.
    pub steps_per_s_single: f64,
    /// The VecEnv, median steps per second.
    pub steps_per_s_vec: f64,
    /// VecEnv on one thread, for the scaling ratio (equal to `steps_per_s_vec` at 1 thread).
    pub steps_per_s_vec_1thread: f64,
    /// `steps_per_s_vec` over the one-thread figure.
    pub vec_thread_scaling: f64,
    /// Each repetition, one environment.
    pub single_reps: Vec<f64>,
    /// Each repetition, the VecEnv.
    pub vec_reps: Vec<f64>,
    /// Cable nodes per environment.
    pub cable_nodes: usize,
    /// Cable substeps per step.
    pub substeps: u32,
}

impl std::fmt::Display for SimBench {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(
            f,
            "simulator ({}, {} cable nodes × {} substeps):",
            self.env, self.cable_nodes, self.substeps
        )?;
        writeln!(
            f,
            "  one env:           {:>12.0} steps/s (median of {})",
            self.steps_per_s_single, self.reps
        )?;
        write!(
            f,
            "  VecEnv n={} t={}: {:>12.0} steps/s",
            self.envs, self.threads, self.steps_per_s_vec
        )?;
        if self.threads > 1 {
            write!(
                f,
                "\n  VecEnv n={} t=1: {:>12.0} steps/s (scaling {:.2}×)",
                self.envs, self.steps_per_s_vec_1thread, self.vec_thread_scaling
            )?;
        }
        Ok(())
    }
}

/// A fixed, cheap pseudo-random action stream (xorshift), so the timed loop draws nothing
/// expensive and both figures step the same kind of trajectories.
struct Actions(u64);

impl Actions {
    fn next(&mut self) -> u32 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 % 5) as u32
    }
}

/// Steps per second of one environment for about `seconds`.
fn single_rate(cfg: &EnvConfig, mode: Mode, seconds: f64, seed: u64) -> Result<f64, SimError> {
    let mut env = Env::new(cfg.clone(), mode, seed)?;
    let mut acts = Actions(seed | 1);
    let start = Instant::now();
    let mut steps = 0u64;
    loop {
        for _ in 0..1000 {
            if env.t() >= cfg.horizon {
                env.reset();
            }
            std::hint::black_box(env.step(acts.next())?);
        }
        steps += 1000;
        let el = start.elapsed().as_secs_f64();
        if el >= seconds {
            return Ok(steps as f64 / el);
        }
    }
}

/// Steps per second of a VecEnv of `n` environments on `threads` threads.
fn vec_rate(
    cfg: &EnvConfig,
    mode: Mode,
    n: usize,
    threads: usize,
    seconds: f64,
    seed: u64,
) -> Result<f64, SimError> {
    let mut venv = VecEnv::new(cfg.clone(), mode, n, seed, threads)?;
    let mut acts = Actions(seed | 1);
    let mut actions = vec![crate::Action::Discrete(0); n];
    // Warm-up: one full episode.
    for _ in 0..cfg.horizon {
        actions
            .iter_mut()
            .for_each(|a| *a = crate::Action::Discrete(acts.next()));
        venv.step(&actions)?;
    }
    let start = Instant::now();
    let mut steps = 0u64;
    loop {
        actions
            .iter_mut()
            .for_each(|a| *a = crate::Action::Discrete(acts.next()));
        std::hint::black_box(venv.step(&actions)?);
        steps += n as u64;
        let el = start.elapsed().as_secs_f64();
        if el >= seconds {
            return Ok(steps as f64 / el);
        }
    }
}

/// Times `reps` repetitions of `seconds` for one environment and a VecEnv of `envs` on
/// `threads_arg` threads (and on one thread, for the scaling, when more).
pub fn run(
    mode: Mode,
    envs: u32,
    threads_arg: u16,
    reps: u16,
    seconds: f64,
) -> Result<SimBench, SimError> {
    let cfg = EnvConfig::default();
    let (n, threads) = (envs as usize, usize::from(threads_arg));
    let mut single = Vec::new();
    let mut vec = Vec::new();
    let mut vec1 = Vec::new();
    // Alternate the figures within each repetition so drift on a shared machine hits all alike.
    for rep in 0..u64::from(reps) {
        single.push(single_rate(&cfg, mode, seconds, rep + 1)?);
        vec.push(vec_rate(&cfg, mode, n, threads, seconds, rep + 1)?);
        if threads > 1 {
            vec1.push(vec_rate(&cfg, mode, n, 1, seconds, rep + 1)?);
        }
    }
    let steps_per_s_vec = median(&vec);
    let steps_per_s_vec_1thread = if threads > 1 {
        median(&vec1)
    } else {
        steps_per_s_vec
    };
    let out = SimBench {
        bench: "sim",
        env: mode.name(),
        envs,
        threads: threads_arg,
        reps,
        seconds_per_rep: seconds,
        steps_per_s_single: median(&single),
        steps_per_s_vec,
        steps_per_s_vec_1thread,
        vec_thread_scaling: steps_per_s_vec / steps_per_s_vec_1thread,
        single_reps: single,
        vec_reps: vec,
        cable_nodes: cfg.n_ab + cfg.n_bc,
        substeps: cfg.substeps,
    };
    Ok(out)
}
