//! `buoy bench replay`: flags to `buoy_cluster::replay_bench`, the figures printed.

use anyhow::Context;
use buoy_cluster::replay_bench::{ReplayBenchOptions, run};

use buoy::cli::BenchReplayArgs;

/// Runs `buoy bench replay`.
pub fn replay(args: &BenchReplayArgs) -> anyhow::Result<()> {
    crate::bench::check_seconds(args.seconds)?;
    let out = run(&ReplayBenchOptions {
        exe: std::env::current_exe().context("cannot find the buoy binary")?,
        target: args.target.clone(),
        clients: args.clients,
        batch: args.batch,
        obs_dim: args.obs_dim,
        capacity: args.capacity,
        seconds: args.seconds,
    })?;
    if args.json {
        println!("{}", serde_json::to_string(&out)?);
        return Ok(());
    }
    println!("{out}");
    Ok(())
}
