//! `buoy distill`: trains the winch transformer on a collected dataset (the work is
//! `buoy_winch::distill`).

use std::io::IsTerminal;

use buoy_winch::distill::{default_out, distill, read_dataset};

use crate::usage;
use buoy::cli::DistillArgs;

/// Runs `buoy distill`.
pub fn run(args: &DistillArgs) -> anyhow::Result<()> {
    buoy_model::flush_denormals_to_zero();
    // Every preset distils alike: the default one's `[distill]` is theirs.
    let base = buoy_config::Preset::Default.config();
    let mut cfg = buoy_config::Config::load_over(base, args.config.as_deref())?.distill;
    if let Some(n) = args.epochs {
        cfg.max_epochs = n;
    }
    if let Some(n) = args.windows_per_epoch {
        cfg.windows_per_epoch = Some(n);
    }
    cfg.validate()
        .map_err(|e| usage(buoy_base::Chain(&e).to_string()))?;
    let (train, heldout) = read_dataset(&args.dataset).map_err(anyhow::Error::new)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| default_out(&args.dataset));
    let tty = std::io::stderr().is_terminal();
    let report = distill(&cfg, &train, &heldout, &out, &mut |p| match p.val_loss {
        Some(v) => eprintln!(
            "{}epoch {:>3}  train loss {:.5}  validation loss {v:.5}",
            if tty { "\r\x1b[K" } else { "" },
            p.epoch,
            p.train_loss
        ),
        None if tty => eprint!(
            "\repoch {:>3}  {:>3.0} %  train loss {:.5}\x1b[K",
            p.epoch,
            100.0 * p.windows as f64 / p.windows_per_epoch.max(1) as f64,
            p.train_loss
        ),
        None => {}
    })
    .map_err(anyhow::Error::new)?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }
    println!("{report}");
    Ok(())
}
