//! `buoy sim rollout`: flags to `buoy_sim::rollout` (controller or action file, CSV), the
//! episode's summary as text or JSON.

use std::io::{BufWriter, Write};
use std::sync::Arc;

use anyhow::Context;
use buoy_config::Config;
use buoy_sim::rollout::{Driver, RolloutError, csv_header, rollout};

use crate::{set, usage};
use buoy::cli::RolloutArgs;

/// Runs `buoy sim rollout`.
pub fn run(args: &RolloutArgs) -> anyhow::Result<()> {
    let mut cfg = Config::load_over(args.preset.config(), args.config.as_deref())?;
    set(&mut cfg.env.mu, args.mu);
    set(&mut cfg.env.action_space, args.action_space);
    cfg.validate()?;
    let env_cfg = Arc::new(cfg.env);
    let (driver, name) = match &args.actions {
        Some(path) => (
            Driver::actions_file(path, &env_cfg).map_err(|e| usage(e.to_string()))?,
            "actions".to_string(),
        ),
        None => Driver::scripted(
            args.controller,
            &env_cfg,
            args.seed,
            args.mpc_horizon.map(usize::from),
        )
        .map_err(|e| usage(e.to_string()))?,
    };
    let mut csv = match &args.csv {
        Some(path) => {
            let f = std::fs::File::create(path)
                .with_context(|| format!("cannot create {}", path.display()))?;
            let mut w = BufWriter::new(f);
            writeln!(w, "{}", csv_header(env_cfg.action_space))?;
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
    match args.json {
        true => println!("{}", serde_json::to_string(&summary)?),
        false => println!("{summary}"),
    }
    Ok(())
}
