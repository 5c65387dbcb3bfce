//! `buoy bench …`: the `--seconds` check and thread counts every benchmark shares, then the
//! measurement where the measured code lives (`buoy_sim::bench`, `buoy_learner::bench`,
//! `buoy_winch::bench`, `buoy_cluster::replay_bench`), printed as text or one JSON object.

use anyhow::Context;
use buoy::cli::{BenchCommand, BenchLearnerArgs, BenchTransformerArgs};
use serde::Serialize;

use crate::usage;

/// Refuses a `--seconds` outside (0, 600].
fn check_seconds(seconds: f64) -> anyhow::Result<()> {
    if seconds.is_finite() && seconds > 0.0 && seconds <= 600.0 {
        Ok(())
    } else {
        Err(usage(format!(
            "--seconds must be in (0, 600], got {seconds}"
        )))
    }
}

/// Sets the size of rayon's global pool, which candle's CPU kernels split their work over.
fn tensor_threads(threads: u16) {
    let _ = rayon::ThreadPoolBuilder::new()
        .num_threads(usize::from(threads))
        .build_global();
}

/// The report as one JSON object with the tensor thread count beside it.
fn json_with_threads(report: &impl Serialize) -> anyhow::Result<String> {
    let mut v = serde_json::to_value(report)?;
    v["rayon_threads"] = rayon::current_num_threads().into();
    Ok(v.to_string())
}

/// Runs `buoy bench …`.
pub fn run(command: &BenchCommand) -> anyhow::Result<()> {
    match command {
        BenchCommand::Sim(a) => {
            check_seconds(a.seconds)?;
            let out = buoy_sim::bench::run(a.env.into(), a.envs, a.threads, a.reps, a.seconds)?;
            print(a.json, serde_json::to_string(&out)?, out.to_string());
        }
        BenchCommand::Learner(a) => learner(a)?,
        BenchCommand::Transformer(a) => transformer(a)?,
        BenchCommand::Replay(a) if a.checkpoint => {
            let exe = std::env::current_exe().context("cannot find the buoy binary")?;
            let out = buoy_cluster::replay_bench::checkpoint::run(&exe, a.capacity, a.obs_dim)?;
            print(a.json, serde_json::to_string(&out)?, out.to_string());
        }
        BenchCommand::Replay(a) => {
            check_seconds(a.seconds)?;
            let out =
                buoy_cluster::replay_bench::run(&buoy_cluster::replay_bench::ReplayBenchOptions {
                    exe: std::env::current_exe().context("cannot find the buoy binary")?,
                    target: a.target.clone(),
                    clients: a.clients,
                    batch: a.batch,
                    obs_dim: a.obs_dim,
                    capacity: a.capacity,
                    seconds: a.seconds,
                })?;
            print(a.json, serde_json::to_string(&out)?, out.to_string());
        }
    }
    Ok(())
}

fn print(json: bool, as_json: String, as_text: String) {
    println!("{}", if json { as_json } else { as_text });
}

fn learner(a: &BenchLearnerArgs) -> anyhow::Result<()> {
    check_seconds(a.seconds)?;
    let engine = match a.engine.as_str() {
        "autograd" => buoy_learner::UpdateEngine::Autograd,
        _ => buoy_learner::UpdateEngine::Fused,
    };
    let setup = buoy_learner::bench::BenchSetup {
        batch: a.batch as usize,
        obs_dim: a.obs_dim as usize,
        threads: usize::from(a.threads),
        engine,
        actions: a.action_space,
    };
    if a.compare_threads {
        let out = buoy_learner::bench::thread_scaling(setup, a.reps, a.seconds)?;
        let list = |v: &[f64], digits: usize| {
            v.iter()
                .map(|x| format!("{x:.digits$}"))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let text = format!(
            "{} SAC ({} update), batch {}, obs {}, one and two update threads in turns of \
             {:.0} ms:\n  two over one: {:.2}x (median of {}; {})\n  \
             one thread: {} updates/s\n  two threads: {} updates/s",
            out.action_space,
            out.engine,
            out.batch,
            out.obs_dim,
            out.turn_s * 1e3,
            out.ratio,
            out.ratios.len(),
            list(&out.ratios, 2),
            list(&out.one_thread, 1),
            list(&out.two_threads, 1),
        );
        print(a.json, serde_json::to_string(&out)?, text);
        return Ok(());
    }
    let out = buoy_learner::bench::run(setup, a.reps, a.seconds)?;
    let text = format!(
        "{} SAC ({} update), batch {}, obs {}, hidden {:?}, update threads {} (candle {}):\n  \
         {:.1} updates/s (median of {})\n  \
         bound: {:.1} MFLOP per update at {:.1} GFLOP/s gemm per thread = {:.1} updates/s; \
         reached {:.0} %\n  greedy policy inference, batch 1: {:.1} µs",
        out.action_space,
        out.engine,
        out.batch,
        out.obs_dim,
        out.hidden,
        out.threads,
        out.candle_threads,
        out.updates_per_s,
        out.update_reps.len(),
        out.flops_per_update / 1e6,
        out.gemm_gflops,
        out.bound_updates_per_s,
        100.0 * out.fraction_of_bound,
        out.inference_batch1_us
    );
    print(a.json, serde_json::to_string(&out)?, text);
    Ok(())
}

fn transformer(a: &BenchTransformerArgs) -> anyhow::Result<()> {
    check_seconds(a.seconds)?;
    tensor_threads(a.threads);
    let out = buoy_winch::bench::run(a.batch as usize, a.reps, a.seconds)?;
    let text = format!(
        "winch transformer ({} parameters), batch {}, context {}, threads {}:\n  \
         training: {:.1} sequences/s (median of {})\n  \
         one winch decision (batch 1, context {}): {:.1} µs",
        out.params,
        out.batch,
        out.context,
        rayon::current_num_threads(),
        out.train_sequences_per_s,
        out.train_sequences_per_s_runs.len(),
        out.context,
        out.decision_latency_us
    );
    print(a.json, json_with_threads(&out)?, text);
    Ok(())
}
