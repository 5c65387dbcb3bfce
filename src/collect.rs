//! `buoy collect`: greedy rollouts of a trained policy, recorded as the winch model's dataset
//! (the work is `buoy_winch::collect`).

use buoy_cluster::progress::Work;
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
    // Env1 and Env2 `episodes` each, then one episode of each path.
    let total = 2 * args.episodes as u64 + 2;
    let mut work = Work::on_stderr(total, "episodes");
    let (mut before, mut current, mut done) = (0u64, String::new(), 0u64);
    let report = collect(
        &policy,
        args.episodes,
        args.seed,
        &out,
        &mut |source, k, of| {
            if current != source {
                before = done;
                current = source.to_string();
            }
            done = before + k as u64;
            if k < of {
                work.show(done, source);
            }
        },
    )
    .map_err(anyhow::Error::new)?;
    work.finish(done, &format!("written to {}", out.display()));
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!("{report}");
    }
    Ok(())
}
