//! `buoy sim rollout`: flags to `buoy_sim::rollout` (controller or action file, CSV), the
//! episode's summary as text or JSON.

use std::io::{BufWriter, Write};
use std::sync::Arc;

use anyhow::Context;
use buoy_config::Config;
use buoy_sim::controllers::{ControllerKind, MpcController};
use buoy_sim::rollout::{CSV_HEADER, Driver, RolloutError, read_actions, rollout};

use crate::usage;
use buoy::cli::RolloutArgs;

/// Runs `buoy sim rollout`.
pub fn run(args: &RolloutArgs) -> anyhow::Result<()> {
    let mut cfg = Config::load(args.config.as_deref())?;
    if let Some(mu) = args.mu {
        cfg.env.mu = mu;
    }
    cfg.validate()?;
    let env_cfg = Arc::new(cfg.env);
    let (driver, name) = match &args.actions {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| usage(format!("cannot read actions {}: {e}", path.display())))?;
            let actions = read_actions(&text, env_cfg.horizon).map_err(|e| match e {
                RolloutError::Actions { line, problem } if line > 0 => {
                    usage(format!("{}:{line}: {problem}", path.display()))
                }
                RolloutError::Actions { problem, .. } => {
                    usage(format!("{}: {problem}", path.display()))
                }
                e => usage(format!("{}: {e}", path.display())),
            })?;
            (Driver::Actions(actions), "actions".to_string())
        }
        None => match ControllerKind::from(args.controller) {
            ControllerKind::Mpc => {
                let h = args.mpc_horizon;
                let name = if h == 8 {
                    "mpc".into()
                } else {
                    format!("mpc-h{h}")
                };
                let c = MpcController::new(&env_cfg, usize::from(h));
                (Driver::Controller(Box::new(c)), name)
            }
            other => (
                Driver::Controller(other.build(&env_cfg, args.seed)),
                other.name().to_string(),
            ),
        },
    };
    let mut csv = match &args.csv {
        Some(path) => {
            let f = std::fs::File::create(path)
                .with_context(|| format!("cannot create {}", path.display()))?;
            let mut w = BufWriter::new(f);
            writeln!(w, "{CSV_HEADER}")?;
            Some(w)
        }
        None => None,
    };
    let summary = rollout(
        env_cfg,
        args.env.into(),
        args.seed,
        driver,
        name,
        csv.as_mut().map(|w| w as &mut dyn Write),
    )
    .map_err(|e| match e {
        RolloutError::Sim(s) => usage(s.to_string()),
        e => anyhow::Error::new(e),
    })?;
    if let (Some(mut w), Some(path)) = (csv, &args.csv) {
        w.flush()
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
        return Ok(());
    }
    println!("{summary}");
    Ok(())
}
