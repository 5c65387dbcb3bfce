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
    if !(args.swarm_rows_per_s.is_finite() && args.swarm_rows_per_s >= 0.0) {
        return Err(usage(format!(
            "--swarm-rows-per-s must be a number ≥ 0, got {}",
            args.swarm_rows_per_s
        )));
    }
    let r = loadtest(&LoadtestOptions {
        exe: std::env::current_exe().context("cannot find the buoy binary")?,
        actors: usize::from(args.actors),
        replay_shards: usize::from(args.replay_shards),
        seconds: args.seconds,
        capacity: args.capacity,
        envs_per_actor: args.envs_per_actor,
        swarm: args.swarm as usize,
        swarm_rows_per_s: args.swarm_rows_per_s,
        publish_dtype: args.publish_dtype.clone(),
        dir: args.run_dir.clone().unwrap_or_else(|| {
            std::env::temp_dir().join(format!("buoy-loadtest-{}", std::process::id()))
        }),
    })?;
    if args.json {
        println!("{}", serde_json::to_string(&r)?);
        return Ok(());
    }
    println!("{r}");
    Ok(())
}
