//! `buoy bench transformer`: winch-transformer training sequences per second (the distillation
//! step: forward, masked MSE, backward, AdamW) and the latency of one winch decision (batch 1,
//! a full τ-step context), with the sizes of the PyTorch reference (d 70, 7 heads, FFN 100,
//! context 50, batch 50).

use std::time::Instant;

use buoy_dataset::{L_DIM, Standardizer, TOKEN_DIM};
use buoy_model::WinchConfig;
use buoy_winch::{Batch, WinchModel, WinchTrainer};
use serde::Serialize;

use crate::cli::BenchTransformerArgs;

#[derive(Debug, Serialize)]
struct TransformerBench {
    bench: &'static str,
    batch: usize,
    context: usize,
    params: usize,
    rayon_threads: usize,
    train_sequences_per_s: f64,
    train_sequences_per_s_runs: Vec<f64>,
    decision_latency_us: f64,
    decision_latency_us_runs: Vec<f64>,
}

use buoy_base::stats::median;

/// Runs `iter` repeatedly for `seconds`; returns calls per second.
fn timed(seconds: f64, mut iter: impl FnMut() -> anyhow::Result<()>) -> anyhow::Result<f64> {
    let start = Instant::now();
    let mut n = 0u64;
    while start.elapsed().as_secs_f64() < seconds {
        iter()?;
        n += 1;
    }
    Ok(n as f64 / start.elapsed().as_secs_f64())
}

/// Runs `buoy bench transformer`.
pub fn transformer(args: &BenchTransformerArgs) -> anyhow::Result<()> {
    buoy_model::flush_denormals_to_zero();
    crate::bench::check_seconds(args.seconds)?;
    let _ = rayon::ThreadPoolBuilder::new()
        .num_threads(usize::from(args.threads))
        .build_global();
    let (b, t) = (args.batch as usize, 50usize);
    let cfg = WinchConfig::default();
    let identity = |dim: usize| Standardizer {
        mean: vec![0.0; dim],
        std: vec![1.0; dim],
    };
    let model = WinchModel::fresh(&cfg, identity(TOKEN_DIM), identity(L_DIM), t, 0)
        .map_err(anyhow::Error::msg)?;
    let params = model.parameter_count();
    let mut trainer = WinchTrainer::new(model, 1e-4, 0.01).map_err(anyhow::Error::msg)?;
    let wave = |n: usize, f: f32| (0..n).map(|i| (i as f32 * f).sin()).collect::<Vec<f32>>();
    let batch = Batch {
        b,
        t,
        x: wave(b * t * TOKEN_DIM, 0.37),
        mask: vec![1.0; b * t],
        y: wave(b * t * L_DIM, 0.11),
    };
    let history: Vec<[f32; TOKEN_DIM]> = (0..t)
        .map(|i| std::array::from_fn(|j| ((i * TOKEN_DIM + j) as f32 * 0.37).sin()))
        .collect();
    let mut step = || -> anyhow::Result<()> {
        trainer.step(&batch).map_err(anyhow::Error::msg)?;
        Ok(())
    };
    for _ in 0..5 {
        step()?;
    }
    let mut train = Vec::new();
    for _ in 0..args.reps {
        train.push(timed(args.seconds, &mut step)? * b as f64);
    }
    let model = &mut trainer.model;
    let mut decide = || -> anyhow::Result<()> {
        std::hint::black_box(model.predict_next(&history).map_err(anyhow::Error::msg)?);
        Ok(())
    };
    for _ in 0..20 {
        decide()?;
    }
    let mut infer = Vec::new();
    for _ in 0..args.reps {
        infer.push(1e6 / timed(args.seconds, &mut decide)?);
    }
    let out = TransformerBench {
        bench: "winch_transformer",
        batch: b,
        context: t,
        params,
        rayon_threads: rayon::current_num_threads(),
        train_sequences_per_s: median(&train),
        train_sequences_per_s_runs: train,
        decision_latency_us: median(&infer),
        decision_latency_us_runs: infer,
    };
    if args.json {
        println!("{}", serde_json::to_string(&out)?);
    } else {
        println!(
            "winch transformer ({} parameters), batch {}, context {}, threads {}:",
            out.params, out.batch, out.context, out.rayon_threads
        );
        println!(
            "  training: {:.1} sequences/s (median of {})",
            out.train_sequences_per_s,
            out.train_sequences_per_s_runs.len()
        );
        println!(
            "  one winch decision (batch 1, context {}): {:.1} µs",
            out.context, out.decision_latency_us
        );
    }
    Ok(())
}
