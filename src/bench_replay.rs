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
    println!(
        "replay server {} ({} clients, batch {}, obs_dim {}):",
        out.target, out.clients, out.batch, out.obs_dim
    );
    println!(
        "  insert {:>12.0} items/s   round trip p50 {:.3} ms  p99 {:.3} ms",
        out.insert_items_per_s, out.insert_p50_ms, out.insert_p99_ms
    );
    println!(
        "  sample {:>12.0} items/s   round trip p50 {:.3} ms  p99 {:.3} ms",
        out.sample_items_per_s, out.sample_p50_ms, out.sample_p99_ms
    );
    if let Some(b) = out.rss_bytes_per_item {
        println!(
            "  server memory {b:.0} bytes per item stored ({} items; raw {} bytes)",
            out.items_stored, out.raw_bytes_per_item
        );
    }
    Ok(())
}
