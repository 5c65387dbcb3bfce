//! The learner's speed, measured (`buoy bench learner`): discrete-SAC updates per second on a
//! fixed random batch and greedy policy inference at batch 1, with the networks of the
//! PyTorch reference comparison (2×256 MLPs, 5 actions), on `threads` update threads
//! (`sac.threads`); candle's own matrix-product threads are the caller's (`RAYON_NUM_THREADS`).

use std::time::Instant;

use buoy_base::stats::median;
use candle_core::Tensor;
use serde::Serialize;

use crate::{SacAgent, SacBatch, SacConfig};

/// What the benchmark measured.
#[derive(Debug, Serialize)]
pub struct LearnerBench {
    /// Always `learner`.
    pub bench: &'static str,
    /// Batch size.
    pub batch: usize,
    /// Observation size.
    pub obs_dim: usize,
    /// Hidden widths.
    pub hidden: Vec<usize>,
    /// Threads of one update (`sac.threads`).
    pub threads: usize,
    /// candle's matrix-product threads.
    pub candle_threads: usize,
    /// Median updates per second.
    pub updates_per_s: f64,
    /// Updates per second of each repetition.
    pub update_reps: Vec<f64>,
    /// Greedy inference of one observation, µs.
    pub inference_batch1_us: f64,
}

/// Times `reps` repetitions of `seconds` of updates at `batch` × `obs_dim` on `threads`
/// update threads, after a warm-up.
pub fn run(
    batch: usize,
    obs_dim: usize,
    threads: usize,
    reps: u16,
    seconds: f64,
) -> Result<LearnerBench, buoy_model::ModelError> {
    buoy_model::flush_denormals_to_zero();
    let (b, d) = (batch, obs_dim);
    let cfg = SacConfig {
        batch_size: b,
        threads,
        ..SacConfig::default()
    };
    cfg.validate()
        .map_err(|e| buoy_model::ModelError::Weights(e.to_string()))?;
    let hidden = cfg.hidden.clone();
    let mut agent = SacAgent::new(cfg, d, 5)?;
    let dev = agent.device().clone();
    let obs = Tensor::randn(0f32, 1.0, (b, d), &dev)?;
    let data = SacBatch {
        next_obs: Tensor::randn(0f32, 1.0, (b, d), &dev)?,
        obs,
        actions: Tensor::from_vec((0..b as u32).map(|i| i % 5).collect::<Vec<_>>(), b, &dev)?,
        rewards: Tensor::randn(0f32, 1.0, b, &dev)?,
        discount: Tensor::full(0.99f32, b, &dev)?,
        weights: None,
    };
    for _ in 0..20 {
        agent.update(&data)?;
    }
    let mut rates = Vec::new();
    for _ in 0..reps {
        let start = Instant::now();
        let mut n = 0u64;
        while start.elapsed().as_secs_f64() < seconds {
            agent.update(&data)?;
            n += 1;
        }
        rates.push(n as f64 / start.elapsed().as_secs_f64());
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
        threads,
        candle_threads: candle_core::utils::get_num_threads(),
        updates_per_s: median(&rates),
        update_reps: rates,
        inference_batch1_us,
    };
    Ok(out)
}
