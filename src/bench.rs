//! `buoy bench …`: speed measurements that print numbers (JSON with `--json`).

use buoy_base::stats::median;
use std::time::Instant;

use buoy_sim::{Env, EnvConfig, Mode, VecEnv};
use serde::Serialize;

use crate::cli::BenchSimArgs;
use crate::usage;

/// Result of `buoy bench sim`.
#[derive(Debug, Serialize)]
struct SimBench {
    bench: &'static str,
    env: &'static str,
    envs: u32,
    threads: u16,
    reps: u16,
    seconds_per_rep: f64,
    steps_per_s_single: f64,
    steps_per_s_vec: f64,
    /// VecEnv on one thread, for the scaling ratio (equal to `steps_per_s_vec` at 1 thread).
    steps_per_s_vec_1thread: f64,
    vec_thread_scaling: f64,
    single_reps: Vec<f64>,
    vec_reps: Vec<f64>,
    cable_nodes: usize,
    substeps: u32,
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
fn single_rate(cfg: &EnvConfig, mode: Mode, seconds: f64, seed: u64) -> anyhow::Result<f64> {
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
) -> anyhow::Result<f64> {
    let mut venv = VecEnv::new(cfg.clone(), mode, n, seed, threads)?;
    let mut acts = Actions(seed | 1);
    let mut actions = vec![0u32; n];
    // Warm-up: one full episode.
    for _ in 0..cfg.horizon {
        actions.iter_mut().for_each(|a| *a = acts.next());
        venv.step(&actions)?;
    }
    let start = Instant::now();
    let mut steps = 0u64;
    loop {
        actions.iter_mut().for_each(|a| *a = acts.next());
        std::hint::black_box(venv.step(&actions)?);
        steps += n as u64;
        let el = start.elapsed().as_secs_f64();
        if el >= seconds {
            return Ok(steps as f64 / el);
        }
    }
}

/// Refuses a `--seconds` outside (0, 600].
pub(crate) fn check_seconds(seconds: f64) -> anyhow::Result<()> {
    if seconds.is_finite() && seconds > 0.0 && seconds <= 600.0 {
        Ok(())
    } else {
        Err(usage(format!(
            "--seconds must be in (0, 600], got {seconds}"
        )))
    }
}

/// A `/proc/<pid>/status` size field (`VmRSS:`, `VmHWM:`…) in bytes.
pub(crate) fn proc_status_bytes(pid: u32, field: &str) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with(field))?;
    line.split_whitespace()
        .nth(1)?
        .parse::<u64>()
        .ok()
        .map(|kb| kb * 1024)
}

/// Runs `buoy bench sim`.
pub fn sim(args: &BenchSimArgs) -> anyhow::Result<()> {
    check_seconds(args.seconds)?;
    let cfg = EnvConfig::default();
    let mode: Mode = args.env.into();
    let (n, threads) = (args.envs as usize, usize::from(args.threads));
    tracing::info!(mode = %mode, n, threads, reps = args.reps, "benchmarking the simulator");
    let mut single = Vec::new();
    let mut vec = Vec::new();
    let mut vec1 = Vec::new();
    // Alternate the figures within each repetition so drift on a shared machine hits all alike.
    for rep in 0..u64::from(args.reps) {
        single.push(single_rate(&cfg, mode, args.seconds, rep + 1)?);
        vec.push(vec_rate(&cfg, mode, n, threads, args.seconds, rep + 1)?);
        if threads > 1 {
            vec1.push(vec_rate(&cfg, mode, n, 1, args.seconds, rep + 1)?);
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
        envs: args.envs,
        threads: args.threads,
        reps: args.reps,
        seconds_per_rep: args.seconds,
        steps_per_s_single: median(&single),
        steps_per_s_vec,
        steps_per_s_vec_1thread,
        vec_thread_scaling: steps_per_s_vec / steps_per_s_vec_1thread,
        single_reps: single,
        vec_reps: vec,
        cable_nodes: cfg.n_ab + cfg.n_bc,
        substeps: cfg.substeps,
    };
    if args.json {
        println!("{}", serde_json::to_string(&out)?);
    } else {
        println!(
            "simulator ({}, {} cable nodes × {} substeps):",
            out.env, out.cable_nodes, out.substeps
        );
        println!(
            "  one env:           {:>12.0} steps/s (median of {})",
            out.steps_per_s_single, out.reps
        );
        println!(
            "  VecEnv n={} t={}: {:>12.0} steps/s",
            out.envs, out.threads, out.steps_per_s_vec
        );
        if threads > 1 {
            println!(
                "  VecEnv n={} t=1: {:>12.0} steps/s (scaling {:.2}×)",
                out.envs, out.steps_per_s_vec_1thread, out.vec_thread_scaling
            );
        }
    }
    Ok(())
}
