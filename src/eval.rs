//! `buoy eval`: the learner's evaluation for any saved policy, and with `--winch` the
//! collaborative run, open and closed loop, and with `--plots` the policy's figures (the work is
//! `buoy_learner::eval`, `buoy_winch::collab` and `buoy_cluster::figures`).

use buoy::cli::EvalArgs;
use buoy_learner::eval::evaluate_runner;
use buoy_learner::saved::SavedPolicy;

use crate::{set, usage};

/// Runs `buoy eval`.
pub fn run(args: &EvalArgs) -> anyhow::Result<()> {
    // Inference as the learner's evaluator runs it.
    buoy_model::flush_denormals_to_zero();
    let mut p =
        SavedPolicy::load(&args.checkpoint).map_err(|e| usage(buoy_base::Chain(&e).to_string()))?;
    if let Some(file) = &args.config {
        let text = std::fs::read_to_string(file)
            .map_err(|e| usage(format!("cannot read config {}: {e}", file.display())))?;
        let env = buoy_config::Config::env_over(&p.env, &text, &file.display().to_string())
            .map_err(|e| usage(e.to_string()))?;
        p.env = std::sync::Arc::new(env);
    }
    let mut eval = p.eval.clone();
    set(&mut eval.episodes, args.episodes);
    let r = evaluate_runner(&p.env, &eval, &p.runner)?;
    let plots = match &args.plots {
        Some(dir) => buoy_cluster::figures::draw(
            &p.env,
            &p.runner,
            buoy_cluster::figures::run_metrics(&p.files.dir).as_deref(),
            dir,
        )?,
        None => Vec::new(),
    };
    let collab = match &args.winch {
        None => None,
        Some(dir) => Some(buoy_winch::collab::run(
            &p.runner,
            &p.env,
            dir,
            args.plots.clone(),
            buoy_winch::collab::Seeded {
                episodes: eval.episodes,
                seed: eval.seed,
            },
        )?),
    };
    if args.json {
        let mut v = serde_json::to_value(&r)?;
        v["checkpoint"] = p.files.dir.display().to_string().into();
        v["policy_version"] = p.runner.version().into();
        v["episodes"] = eval.episodes.into();
        v["disturbance"] = serde_json::to_value(&p.env.disturbance)?;
        if let Some(c) = &collab {
            v["collaborative"] = serde_json::to_value(c)?;
        }
        v["plots"] = serde_json::to_value(&plots)?;
        println!("{v}");
        return Ok(());
    }
    let (dir, version) = (p.files.dir.display(), p.runner.version());
    println!("policy            {dir} (version {version})");
    if p.env.disturbance != buoy_sim::DisturbanceConfig::default() {
        println!("disturbance       {:?}", p.env.disturbance);
    }
    println!("{}", r.text(eval.episodes));
    if let Some(dir) = &args.plots {
        println!(
            "figures           {} ({} files)",
            dir.display(),
            plots.len()
        );
    }
    if let Some(c) = &collab {
        println!("{c}");
    }
    Ok(())
}
