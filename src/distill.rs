//! `buoy distill`: trains the winch transformer on a collected dataset.

use std::io::IsTerminal;
use std::path::PathBuf;

use buoy_dataset::Rollouts;
use buoy_learner::distill::distill;

use crate::cli::DistillArgs;
use crate::usage;

/// Runs `buoy distill`.
pub fn run(args: &DistillArgs) -> anyhow::Result<()> {
    buoy_model::flush_denormals_to_zero();
    let mut cfg = crate::config::Config::load(args.config.as_deref())?.distill;
    if let Some(n) = args.epochs {
        cfg.max_epochs = n;
    }
    if let Some(n) = args.windows_per_epoch {
        cfg.windows_per_epoch = Some(n);
    }
    cfg.validate().map_err(usage)?;
    let read = |name: &str| -> anyhow::Result<Option<Rollouts>> {
        let p = args.dataset.join(format!("{name}.safetensors"));
        if !p.exists() {
            return Ok(None);
        }
        Rollouts::read(&p)
            .map(Some)
            .map_err(|e| usage(e.to_string()))
    };
    let mut train = Vec::new();
    for name in ["env1", "env2"] {
        if let Some(r) = read(name)? {
            train.push(r);
        }
    }
    if train.is_empty() {
        return Err(usage(format!(
            "{}: no env1.safetensors or env2.safetensors (run `buoy collect` first)",
            args.dataset.display()
        )));
    }
    let mut heldout = Vec::new();
    for name in ["path1", "path2"] {
        if let Some(r) = read(name)? {
            heldout.push(r);
        }
    }
    let out: PathBuf = args.out.clone().unwrap_or_else(|| {
        args.dataset
            .parent()
            .map_or_else(|| PathBuf::from("winch"), |p| p.join("winch"))
    });
    let tty = std::io::stderr().is_terminal();
    let report = distill(&cfg, &train, &heldout, &out, |p| match p.val_loss {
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
    .map_err(|e| anyhow::anyhow!(e))?;
    let plots = out.join("plots");
    std::fs::create_dir_all(&plots)?;
    crate::collab::draw_loss(&report.curve, &plots.join("loss.png"))?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        let row = |name: &str, s: &buoy_learner::distill::Scores| {
            println!(
                "{name:<10} raw MSE {:.3e} (persistence {:.3e}, linear {:.3e})   std. Δl MSE {:.4} (persistence {:.4}, linear {:.4})",
                s.raw_mse,
                s.persistence_raw_mse,
                s.linear_raw_mse,
                s.dl_mse,
                s.persistence_dl_mse,
                s.linear_dl_mse
            );
        };
        row("train", &report.train);
        row("validation", &report.val);
        let mut names: Vec<_> = report.heldout.keys().cloned().collect();
        names.sort();
        for n in names {
            row(&n, &report.heldout[&n]);
        }
        println!(
            "best epoch {} of {}, {:.0} windows/s, model {}",
            report.best_epoch,
            report.epochs,
            report.windows_per_s,
            report.model_path.display()
        );
    }
    Ok(())
}
