//! `buoy bench learner`: thread counts set, then `buoy_learner::bench`, printed.

use buoy::cli::BenchLearnerArgs;

/// Runs `buoy bench learner`.
pub fn learner(args: &BenchLearnerArgs) -> anyhow::Result<()> {
    crate::bench::check_seconds(args.seconds)?;
    // candle's CPU kernels run on rayon's global pool; its split count follows RAYON_NUM_THREADS.
    let _ = rayon::ThreadPoolBuilder::new()
        .num_threads(usize::from(args.threads))
        .build_global();
    let out = buoy_learner::bench::run(
        args.batch as usize,
        args.obs_dim as usize,
        args.reps,
        args.seconds,
    )?;
    if args.json {
        let mut v = serde_json::to_value(&out)?;
        v["rayon_threads"] = rayon::current_num_threads().into();
        println!("{v}");
        return Ok(());
    }
    println!(
        "discrete SAC, batch {}, obs {}, hidden {:?}, threads {} (candle {}):",
        out.batch,
        out.obs_dim,
        out.hidden,
        rayon::current_num_threads(),
        out.candle_threads
    );
    println!(
        "  {:.1} updates/s (median of {})",
        out.updates_per_s,
        out.update_reps.len()
    );
    println!(
        "  greedy policy inference, batch 1: {:.1} µs",
        out.inference_batch1_us
    );
    Ok(())
}
