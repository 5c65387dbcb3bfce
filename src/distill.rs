//! `buoy distill`: trains the winch transformer on a collected dataset (the work is
//! `buoy_winch::distill`).

use buoy_cluster::progress::{Work, four_digits};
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
    // Every epoch's windows, the early stop aside; the bar learns the epoch's size from the
    // first report.
    let mut work = Work::on_stderr(0, "windows");
    let mut shown = (0u64, String::new());
    let max_epochs = cfg.max_epochs as u64;
    let report = distill(&cfg, &train, &heldout, &out, &mut |p| {
        let per_epoch = p.windows_per_epoch.max(1) as u64;
        work.set_total(max_epochs * per_epoch);
        let done = (p.epoch.saturating_sub(1) as u64) * per_epoch + p.windows as u64;
        let detail = match p.val_loss {
            Some(v) => {
                let d = format!(
                    "epoch {} train loss {} validation loss {}",
                    p.epoch,
                    four_digits(p.train_loss),
                    four_digits(v)
                );
                work.mark(done, &d);
                d
            }
            None => {
                let d = format!("epoch {} train loss {}", p.epoch, four_digits(p.train_loss));
                work.show(done, &d);
                d
            }
        };
        shown = (done, detail);
    })
    .map_err(anyhow::Error::new)?;
    work.finish(shown.0, &shown.1);
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
        return Ok(());
    }
    println!("{report}");
    Ok(())
}
