//! `buoy bench sim` (the work is `buoy_sim::bench`) and the `--seconds` check every bench
//! shares.

use crate::usage;
use buoy::cli::BenchSimArgs;

/// Refuses a `--seconds` outside (0, 600].
pub(crate) fn check_seconds(seconds: f64) -> anyhow::Result<()> {
    if seconds.is_finite() && seconds > 0.0 && seconds <= 600.0 {
        Ok(())
    } else {
        Err(usage(format!(
            "--seconds must be in (0, 600], got {seconds}"
        )))
    }
}

/// Runs `buoy bench sim`.
pub fn sim(args: &BenchSimArgs) -> anyhow::Result<()> {
    check_seconds(args.seconds)?;
    let mode: buoy_sim::Mode = args.env.into();
    tracing::info!(mode = %mode, n = args.envs, threads = args.threads, reps = args.reps, "benchmarking the simulator");
    let out = buoy_sim::bench::run(mode, args.envs, args.threads, args.reps, args.seconds)?;
    if args.json {
        println!("{}", serde_json::to_string(&out)?);
        return Ok(());
    }
    println!("{out}");
    Ok(())
}
