//! `buoy bench learner`: discrete-SAC updates per second and policy inference latency, with
//! the networks of the reference comparison (2×256 MLPs, 5 actions).

use std::time::Instant;

use buoy_learner::{SacAgent, SacBatch, SacConfig};
use candle_core::{DType, Tensor};
use serde::Serialize;

use crate::cli::BenchLearnerArgs;

#[derive(Debug, Serialize)]
struct LearnerBench {
    bench: &'static str,
    batch: usize,
    obs_dim: usize,
    hidden: Vec<usize>,
    rayon_threads: usize,
    candle_threads: usize,
    updates_per_s: f64,
    update_reps: Vec<f64>,
    inference_batch1_us: f64,
}

use buoy_base::stats::median;

/// Runs `buoy bench learner`.
pub fn learner(args: &BenchLearnerArgs) -> anyhow::Result<()> {
    // As the learner's training thread runs.
    buoy_model::flush_denormals_to_zero();
    crate::bench::check_seconds(args.seconds)?;
    // candle's CPU kernels run on rayon's global pool; its split count follows RAYON_NUM_THREADS.
    let _ = rayon::ThreadPoolBuilder::new()
        .num_threads(usize::from(args.threads))
        .build_global();
    let (b, d) = (args.batch as usize, args.obs_dim as usize);
    let cfg = SacConfig {
        batch_size: b,
        ..SacConfig::default()
    };
    let hidden = cfg.hidden.clone();
    let mut agent = SacAgent::new(cfg, d, 5)?;
    let dev = agent.device().clone();
    let obs = Tensor::randn(0f32, 1.0, (b, d), &dev)?;
    let batch = SacBatch {
        next_obs: Tensor::randn(0f32, 1.0, (b, d), &dev)?,
        obs,
        actions: Tensor::from_vec((0..b as u32).map(|i| i % 5).collect::<Vec<_>>(), b, &dev)?,
        rewards: Tensor::randn(0f32, 1.0, b, &dev)?,
        terminated: Tensor::zeros(b, DType::F32, &dev)?,
    };
    for _ in 0..20 {
        agent.update(&batch)?;
    }
    let mut reps = Vec::new();
    for _ in 0..args.reps {
        let start = Instant::now();
        let mut n = 0u64;
        while start.elapsed().as_secs_f64() < args.seconds {
            agent.update(&batch)?;
            n += 1;
        }
        reps.push(n as f64 / start.elapsed().as_secs_f64());
    }
    let one = Tensor::randn(0f32, 1.0, (1, d), &dev)?;
    let n_inf = 5000;
    let start = Instant::now();
    for _ in 0..n_inf {
        std::hint::black_box(agent.policy().greedy(&one)?);
    }
    let inference_batch1_us = start.elapsed().as_secs_f64() * 1e6 / f64::from(n_inf);
    let out = LearnerBench {
        bench: "learner",
        batch: b,
        obs_dim: d,
        hidden,
        rayon_threads: rayon::current_num_threads(),
        candle_threads: candle_core::utils::get_num_threads(),
        updates_per_s: median(&reps),
        update_reps: reps,
        inference_batch1_us,
    };
    if args.json {
        println!("{}", serde_json::to_string(&out)?);
    } else {
        println!(
            "discrete SAC, batch {}, obs {}, hidden {:?}, threads {} (candle {}):",
            out.batch, out.obs_dim, out.hidden, out.rayon_threads, out.candle_threads
        );
        println!(
            "  {:.1} updates/s (median of {})",
            out.updates_per_s,
            out.update_reps.len()
        );
        println!(
            "  greedy policy inference, batch 1: {:.1} µs",
            out.inference_batch1_us
        );
    }
    Ok(())
}
