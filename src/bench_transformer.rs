//! `buoy bench transformer`: thread counts set, then `buoy_winch::bench`, printed.

use buoy::cli::BenchTransformerArgs;

/// Runs `buoy bench transformer`.
pub fn transformer(args: &BenchTransformerArgs) -> anyhow::Result<()> {
    crate::bench::check_seconds(args.seconds)?;
    let _ = rayon::ThreadPoolBuilder::new()
        .num_threads(usize::from(args.threads))
        .build_global();
    let out = buoy_winch::bench::run(args.batch as usize, args.reps, args.seconds)?;
    if args.json {
        let mut v = serde_json::to_value(&out)?;
        v["rayon_threads"] = rayon::current_num_threads().into();
        println!("{v}");
        return Ok(());
    }
    println!(
        "winch transformer ({} parameters), batch {}, context {}, threads {}:",
        out.params,
        out.batch,
        out.context,
        rayon::current_num_threads()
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
    Ok(())
}
