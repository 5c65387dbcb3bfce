//! `buoy loadtest`: flags to `buoy_cluster::loadtest`, the report to stdout.

use anyhow::Context;
use buoy_cluster::loadtest::{LoadtestOptions, run as loadtest};

use crate::usage;
use buoy::cli::LoadtestArgs;

/// Runs `buoy loadtest`.
pub fn run(args: &LoadtestArgs) -> anyhow::Result<()> {
    if !(args.seconds.is_finite() && args.seconds >= 1.0 && args.seconds <= 3600.0) {
        return Err(usage(format!(
            "--seconds must be in [1, 3600], got {}",
            args.seconds
        )));
    }
    let r = loadtest(&LoadtestOptions {
        exe: std::env::current_exe().context("cannot find the buoy binary")?,
        actors: usize::from(args.actors),
        replay_shards: usize::from(args.replay_shards),
        seconds: args.seconds,
        capacity: args.capacity,
        envs_per_actor: args.envs_per_actor,
        dir: args.run_dir.clone().unwrap_or_else(|| {
            std::env::temp_dir().join(format!("buoy-loadtest-{}", std::process::id()))
        }),
    })?;
    if args.json {
        println!("{}", serde_json::to_string(&r)?);
        return Ok(());
    }
    println!(
        "{} actors, {} replay shard(s), {:.1} s under full load:",
        r.actors, r.replay_shards, r.seconds
    );
    println!(
        "  into replay   {:>10.0} transitions/s   ({} of {} items held at the end)",
        r.transitions_in_per_s, r.replay_items_at_end, r.replay_capacity
    );
    println!("  out of replay {:>10.0} samples/s", r.samples_out_per_s);
    println!(
        "  learner       {:>10.1} updates/s, {} versions published",
        r.learner_updates_per_s, r.policy_versions
    );
    println!(
        "  weights       publish → adoption p50 {:.2} ms, p99 {:.2} ms ({} adoptions)",
        r.adoption_latency_p50_ms, r.adoption_latency_p99_ms, r.adoptions
    );
    println!(
        "  errors        {} rejected batches, {} actor RPC errors",
        r.replay_rejected_batches, r.actor_rpc_errors
    );
    for (name, m) in &r.memory {
        println!(
            "  {name:<12} peak RSS {:>7.1} MiB; RSS at quarters {:?} MiB",
            m.peak_rss_bytes as f64 / 1048576.0,
            m.rss_bytes_at_quarters
                .iter()
                .map(|b| (*b as f64 / 1048576.0 * 10.0).round() / 10.0)
                .collect::<Vec<_>>()
        );
    }
    Ok(())
}
