//! The winch transformer's speed, measured (`buoy bench transformer`): training sequences per
//! second (the distillation step: forward, masked MSE, backward, AdamW) and the latency of one
//! winch decision (batch 1, a full τ-step context), at the sizes of the PyTorch reference
//! (d 70, 7 heads, FFN 100, context 50). The caller sets the thread counts.

use std::time::Instant;

use buoy_base::stats::median;
use buoy_dataset::{L_DIM, Standardizer, TOKEN_DIM};
use buoy_model::WinchConfig;
use serde::Serialize;

use crate::{Batch, WinchError, WinchModel, WinchTrainer};

/// What the benchmark measured.
#[derive(Debug, Serialize)]
pub struct TransformerBench {
    /// Always `winch_transformer`.
    pub bench: &'static str,
    /// Sequences per step.
    pub batch: usize,
    /// Context length.
    pub context: usize,
    /// Trainable values.
    pub params: usize,
    /// Median training sequences per second.
    pub train_sequences_per_s: f64,
    /// Of each repetition.
    pub train_sequences_per_s_runs: Vec<f64>,
    /// Median latency of one decision, µs.
    pub decision_latency_us: f64,
    /// Of each repetition.
    pub decision_latency_us_runs: Vec<f64>,
}

/// Runs `iter` repeatedly for `seconds`; returns calls per second.
fn timed(
    seconds: f64,
    mut iter: impl FnMut() -> Result<(), WinchError>,
) -> Result<f64, WinchError> {
    let start = Instant::now();
    let mut n = 0u64;
    while start.elapsed().as_secs_f64() < seconds {
        iter()?;
        n += 1;
    }
    Ok(n as f64 / start.elapsed().as_secs_f64())
}

/// Times `reps` repetitions of `seconds` of training steps at `batch` windows of 50 steps,
/// then of single decisions.
pub fn run(batch: usize, reps: u16, seconds: f64) -> Result<TransformerBench, WinchError> {
    buoy_model::flush_denormals_to_zero();
    let (b, t) = (batch, 50usize);
    let cfg = WinchConfig::default();
    let identity = |dim: usize| Standardizer {
        mean: vec![0.0; dim],
        std: vec![1.0; dim],
    };
    let model = WinchModel::fresh(&cfg, identity(TOKEN_DIM), identity(L_DIM), t, 0)?;
    let params = model.parameter_count();
    let mut trainer = WinchTrainer::new(model, 1e-4, 0.01)?;
    let wave = |n: usize, f: f32| (0..n).map(|i| (i as f32 * f).sin()).collect::<Vec<f32>>();
    let batch = Batch {
        b,
        t,
        x: wave(b * t * TOKEN_DIM, 0.37),
        mask: vec![1.0; b * t],
        y: wave(b * t * L_DIM, 0.11),
        base: vec![0.0; b * t * L_DIM],
        target_mask: vec![1.0; b * t],
    };
    let history: Vec<[f32; TOKEN_DIM]> = (0..t)
        .map(|i| std::array::from_fn(|j| ((i * TOKEN_DIM + j) as f32 * 0.37).sin()))
        .collect();
    let mut step = || -> Result<(), WinchError> {
        trainer.step(&batch)?;
        Ok(())
    };
    for _ in 0..5 {
        step()?;
    }
    let mut train = Vec::new();
    for _ in 0..reps {
        train.push(timed(seconds, &mut step)? * b as f64);
    }
    let model = &mut trainer.model;
    let mut decide = || -> Result<(), WinchError> {
        std::hint::black_box(model.predict_next(&history)?);
        Ok(())
    };
    for _ in 0..20 {
        decide()?;
    }
    let mut infer = Vec::new();
    for _ in 0..reps {
        infer.push(1e6 / timed(seconds, &mut decide)?);
    }
    let out = TransformerBench {
        bench: "winch_transformer",
        batch: b,
        context: t,
        params,
        train_sequences_per_s: median(&train),
        train_sequences_per_s_runs: train,
        decision_latency_us: median(&infer),
        decision_latency_us_runs: infer,
    };
    Ok(out)
}
