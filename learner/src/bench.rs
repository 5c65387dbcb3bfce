//! The learner's speed, measured (`buoy bench learner`): SAC updates per second on a fixed
//! random batch and greedy policy inference at batch 1, with the networks of the PyTorch
//! reference comparison (2×256 MLPs; 5 actions, or the 2-D continuous command), on `threads`
//! update threads (`sac.threads`); candle's own matrix-product threads are the caller's
//! (`RAYON_NUM_THREADS`).

use std::time::Instant;

use buoy_base::stats::median;
use candle_core::Tensor;
use serde::Serialize;

use buoy_model::PolicyHead;

use crate::{Sac, SacBatch, SacConfig, UpdateEngine};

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
    /// `fused` or `autograd` (`sac.engine`).
    pub engine: &'static str,
    /// `discrete` or `continuous`.
    pub action_space: &'static str,
    /// Floating-point operations of the matrix products in one update (the fused update's:
    /// discrete, six network forward passes and three backward passes; continuous, eight
    /// forward passes, three backward passes and two input-gradient passes).
    pub flops_per_update: f64,
    /// This machine's single-thread gemm rate on exactly those products, GFLOP/s.
    pub gemm_gflops: f64,
    /// The update rate if the products ran at that rate and nothing else took time, on
    /// `threads` cores: threads × gemm rate / FLOPs per update.
    pub bound_updates_per_s: f64,
    /// `updates_per_s / bound_updates_per_s`.
    pub fraction_of_bound: f64,
}

/// One and two update threads, measured in turns in one process (`buoy bench learner
/// --compare-threads`): the machine's drift from second to second falls on both alike.
#[derive(Debug, Serialize)]
pub struct ThreadScaling {
    /// Always `learner-threads`.
    pub bench: &'static str,
    /// Batch size.
    pub batch: usize,
    /// Observation size.
    pub obs_dim: usize,
    /// `fused` or `autograd` (`sac.engine`).
    pub engine: &'static str,
    /// The action set's name.
    pub action_space: &'static str,
    /// Seconds of one turn (one thread count's updates before the other's).
    pub turn_s: f64,
    /// Updates per second on one thread, per repetition.
    pub one_thread: Vec<f64>,
    /// Updates per second on two threads, per repetition.
    pub two_threads: Vec<f64>,
    /// Each repetition's two-thread rate over its one-thread rate.
    pub ratios: Vec<f64>,
    /// The median of `ratios`.
    pub ratio: f64,
}

/// How long one thread count updates before the other takes its turn.
pub const TURN_S: f64 = 0.05;

/// Two agents of `setup`, on one update thread and on two, updated in turns of [`TURN_S`]
/// for `seconds` per repetition, `reps` times, after a warm-up of each. O(reps · seconds).
pub fn thread_scaling(
    setup: BenchSetup,
    reps: u16,
    seconds: f64,
) -> Result<ThreadScaling, buoy_model::ModelError> {
    buoy_model::flush_denormals_to_zero();
    let (mut one, data) = agent_and_batch(BenchSetup {
        threads: 1,
        ..setup
    })?;
    let (mut two, _) = agent_and_batch(BenchSetup {
        threads: 2,
        ..setup
    })?;
    let turn = |agent: &mut Sac, clock: &mut (u64, f64)| -> candle_core::Result<()> {
        let start = Instant::now();
        while start.elapsed().as_secs_f64() < TURN_S {
            agent.update(&data)?;
            clock.0 += 1;
        }
        clock.1 += start.elapsed().as_secs_f64();
        Ok(())
    };
    for _ in 0..2 {
        turn(&mut one, &mut (0, 0.0))?;
        turn(&mut two, &mut (0, 0.0))?;
    }
    let (mut one_thread, mut two_threads, mut ratios) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..reps {
        let (mut a, mut b) = ((0u64, 0f64), (0u64, 0f64));
        while a.1 + b.1 < seconds {
            turn(&mut one, &mut a)?;
            turn(&mut two, &mut b)?;
        }
        let (ra, rb) = (a.0 as f64 / a.1, b.0 as f64 / b.1);
        one_thread.push(ra);
        two_threads.push(rb);
        ratios.push(rb / ra);
    }
    Ok(ThreadScaling {
        bench: "learner-threads",
        batch: setup.batch,
        obs_dim: setup.obs_dim,
        engine: engine_name(setup.engine),
        action_space: setup.actions.name(),
        turn_s: TURN_S,
        one_thread,
        two_threads,
        ratio: median(&ratios),
        ratios,
    })
}

fn engine_name(engine: UpdateEngine) -> &'static str {
    match engine {
        UpdateEngine::Fused => "fused",
        UpdateEngine::Autograd => "autograd",
    }
}

/// One matrix product of the update, `(m, n, k)`: an `[m, k]` by `[k, n]` product.
type Product = (usize, usize, usize);

/// The matrix products of one fused update with `batch` rows and layer widths `widths`
/// (input first): per forward pass one (batch, out, in) product per layer; per backward pass
/// the weight gradients (out, in, batch) and the input gradients (batch, in, out) of every
/// layer but the first.
pub fn update_products(batch: usize, widths: &[usize]) -> Vec<Product> {
    let layers: Vec<(usize, usize)> = widths.windows(2).map(|w| (w[0], w[1])).collect();
    let mut out = Vec::new();
    for _ in 0..6 {
        out.extend(layers.iter().map(|&(k, n)| (batch, n, k)));
    }
    for _ in 0..3 {
        for (i, &(k, n)) in layers.iter().enumerate() {
            out.push((n, k, batch));
            if i > 0 {
                out.push((batch, k, n));
            }
        }
    }
    out
}

/// The matrix products of one fused continuous update with `batch` rows, policy widths
/// `policy` and critic widths `critic` (inputs first): forward passes of the policy at s′ and s
/// and of the four critics (targets at (s′, a′), critics at (s, a) and at (s, ã)); weight and
/// input gradients of the two critics and the policy (every layer but the first for inputs);
/// input gradients of the two critics at (s, ã) through every layer, with no weight gradient.
pub fn continuous_products(batch: usize, policy: &[usize], critic: &[usize]) -> Vec<Product> {
    let layers =
        |w: &[usize]| -> Vec<(usize, usize)> { w.windows(2).map(|w| (w[0], w[1])).collect() };
    let (p, c) = (layers(policy), layers(critic));
    let forward = |ls: &[(usize, usize)], out: &mut Vec<Product>| {
        out.extend(ls.iter().map(|&(k, n)| (batch, n, k)));
    };
    let backward = |ls: &[(usize, usize)], out: &mut Vec<Product>| {
        for (i, &(k, n)) in ls.iter().enumerate() {
            out.push((n, k, batch));
            if i > 0 {
                out.push((batch, k, n));
            }
        }
    };
    let mut out = Vec::new();
    for _ in 0..2 {
        forward(&p, &mut out);
    }
    for _ in 0..6 {
        forward(&c, &mut out);
    }
    backward(&p, &mut out);
    for _ in 0..2 {
        backward(&c, &mut out);
        out.extend(c.iter().map(|&(k, n)| (batch, k, n)));
    }
    out
}

/// 2·m·n·k summed.
pub fn flops(products: &[Product]) -> f64 {
    products
        .iter()
        .map(|&(m, n, k)| 2.0 * (m * n * k) as f64)
        .sum()
}

/// GFLOP/s of `products` run back to back on this thread for about `seconds` (after a
/// warm-up), with the fused update's operand layouts.
pub fn gemm_rate(products: &[Product], seconds: f64) -> f64 {
    let size = |&(m, n, k): &Product| (m * n, m * k, k * n);
    let mut bufs: Vec<(Vec<f32>, Vec<f32>, Vec<f32>)> = products
        .iter()
        .map(|p| {
            let (d, a, b) = size(p);
            let fill = |n: usize| (0..n).map(|i| ((i % 97) as f32) * 0.01).collect();
            (vec![0.0; d], fill(a), fill(b))
        })
        .collect();
    let pass = |bufs: &mut Vec<(Vec<f32>, Vec<f32>, Vec<f32>)>| {
        for (&(m, n, k), (d, a, b)) in products.iter().zip(bufs.iter_mut()) {
            buoy_model::linalg::matmul((m, n, k), d, n, false, a, (k, 1), b, (1, k));
        }
    };
    for _ in 0..10 {
        pass(&mut bufs);
    }
    let start = Instant::now();
    let mut passes = 0u64;
    while start.elapsed().as_secs_f64() < seconds {
        pass(&mut bufs);
        passes += 1;
    }
    std::hint::black_box(&bufs);
    flops(products) * passes as f64 / start.elapsed().as_secs_f64() / 1e9
}

/// What one benchmark run measures.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BenchSetup {
    /// Rows per update.
    pub batch: usize,
    /// Observation size.
    pub obs_dim: usize,
    /// Update threads (`sac.threads`).
    pub threads: usize,
    /// The update engine.
    pub engine: UpdateEngine,
    /// The action space: a discrete set (one logit per action) or the 2-D command.
    pub actions: buoy_sim::ActionSpace,
}

/// An agent for `setup` and the fixed random batch it updates on.
fn agent_and_batch(setup: BenchSetup) -> Result<(Sac, SacBatch), buoy_model::ModelError> {
    let BenchSetup {
        batch: b,
        obs_dim: d,
        threads,
        engine,
        actions: space,
    } = setup;
    let head = PolicyHead::for_space(space);
    let cfg = SacConfig {
        batch_size: b,
        threads,
        engine,
        ..SacConfig::default()
    };
    cfg.validate()
        .map_err(|e| buoy_model::ModelError::Weights(e.to_string()))?;
    let agent = Sac::new(cfg, d, head)?;
    let dev = agent.device().clone();
    let obs = Tensor::randn(0f32, 1.0, (b, d), &dev)?;
    let actions = match head {
        PolicyHead::Categorical(n) => Tensor::from_vec(
            (0..b as u32).map(|i| i % n as u32).collect::<Vec<_>>(),
            b,
            &dev,
        )?,
        PolicyHead::Gaussian(k) => Tensor::rand(-0.7f32, 0.7, (b, k), &dev)?,
    };
    let data = SacBatch {
        next_obs: Tensor::randn(0f32, 1.0, (b, d), &dev)?,
        obs,
        actions,
        rewards: Tensor::randn(0f32, 1.0, b, &dev)?,
        discount: Tensor::full(0.99f32, b, &dev)?,
        weights: None,
    };
    Ok((agent, data))
}

/// Times `reps` repetitions of `seconds` of updates of `setup`, after a warm-up.
pub fn run(
    setup: BenchSetup,
    reps: u16,
    seconds: f64,
) -> Result<LearnerBench, buoy_model::ModelError> {
    buoy_model::flush_denormals_to_zero();
    let (b, d, threads, engine, space) = (
        setup.batch,
        setup.obs_dim,
        setup.threads,
        setup.engine,
        setup.actions,
    );
    let head = PolicyHead::for_space(space);
    let hidden = SacConfig::default().hidden;
    let (mut agent, data) = agent_and_batch(setup)?;
    let dev = agent.device().clone();
    let rates = (|| {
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
        Ok::<_, candle_core::Error>(rates)
    })()?;
    let one = Tensor::randn(0f32, 1.0, (1, d), &dev)?;
    let n_inf = 5000;
    let start = Instant::now();
    for _ in 0..n_inf {
        let out = agent
            .policy()
            .logits(&one)?
            .flatten_all()?
            .to_vec1::<f32>()?;
        std::hint::black_box(head.greedy(&out));
    }
    let inference_batch1_us = start.elapsed().as_secs_f64() * 1e6 / f64::from(n_inf);
    let widths = |input: usize, output: usize| -> Vec<usize> {
        std::iter::once(input)
            .chain(hidden.iter().copied())
            .chain(std::iter::once(output))
            .collect()
    };
    let products = match head {
        PolicyHead::Categorical(n) => update_products(b, &widths(d, n)),
        PolicyHead::Gaussian(_) => continuous_products(
            b,
            &widths(d, head.outputs()),
            &widths(head.critic_input(d), head.critic_output()),
        ),
    };
    let flops_per_update = flops(&products);
    let gemm_gflops = gemm_rate(&products, seconds.min(1.0));
    let bound_updates_per_s = threads as f64 * gemm_gflops * 1e9 / flops_per_update;
    let updates_per_s = median(&rates);
    let out = LearnerBench {
        bench: "learner",
        batch: b,
        obs_dim: d,
        hidden,
        threads,
        candle_threads: candle_core::utils::get_num_threads(),
        updates_per_s,
        update_reps: rates,
        inference_batch1_us,
        engine: engine_name(engine),
        action_space: space.name(),
        flops_per_update,
        gemm_gflops,
        bound_updates_per_s,
        fraction_of_bound: updates_per_s / bound_updates_per_s,
    };
    Ok(out)
}
