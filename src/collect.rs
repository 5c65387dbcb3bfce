//! `buoy collect`: greedy rollouts of a trained policy, recorded as the winch model's dataset
//! (the work is `buoy_winch::collect`).

use std::io::IsTerminal;

use buoy_learner::saved::SavedPolicy;
use buoy_winch::collect::{collect, default_out};

use crate::usage;
use buoy::cli::CollectArgs;

/// Runs `buoy collect`.
pub fn run(args: &CollectArgs) -> anyhow::Result<()> {
    buoy_model::flush_denormals_to_zero();
    let policy =
        SavedPolicy::load(&args.checkpoint).map_err(|e| usage(buoy_base::Chain(&e).to_string()))?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| default_out(&args.checkpoint));
    let tty = std::io::stderr().is_terminal();
    let mut current = String::new();
    let report = collect(
        &policy,
        args.episodes,
        args.seed,
        &out,
        &mut |source, done, of| {
            if tty {
                if current != source && !current.is_empty() {
                    eprintln!();
                }
                current = source.to_string();
                eprint!("\r{source:>5}: {done}/{of} episodes\x1b[K");
            }
        },
    )
    .map_err(anyhow::Error::new)?;
    if tty {
        eprintln!();
    }
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!("{report}");
    }
    Ok(())
}
