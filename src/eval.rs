//! `buoy eval`: the learner's evaluation for any saved policy, and with `--winch` the
//! collaborative run (the work is `buoy_learner::eval` and `buoy_winch::collab`).

use buoy_learner::eval::{EvalConfig, evaluate};
use buoy_learner::saved::SavedPolicy;
use buoy_winch::collab;

use crate::usage;
use buoy::cli::EvalArgs;

/// Runs `buoy eval`.
pub fn run(args: &EvalArgs) -> anyhow::Result<()> {
    // Inference as the learner's evaluator runs it.
    buoy_model::flush_denormals_to_zero();
    let SavedPolicy {
        files,
        runner,
        env,
        eval,
    } = SavedPolicy::load(&args.checkpoint).map_err(|e| usage(e.to_string()))?;
    let mut eval = eval;
    if let Some(n) = args.episodes {
        eval.episodes = n;
    }
    let eval: EvalConfig = eval;
    let r = evaluate(&env, &eval, |obs, rows| runner.greedy(obs, rows))
        .map_err(|e| anyhow::anyhow!(e))?;
    let collab = match &args.winch {
        None => None,
        Some(dir) => {
            let (mut winch, model_file) = buoy_winch::load_model(dir)
                .map_err(|e| usage(format!("winch model {}: {e}", dir.display())))?;
            let plots = args.plots.clone().unwrap_or_else(|| dir.join("plots"));
            std::fs::create_dir_all(&plots)
                .map_err(|e| anyhow::anyhow!("cannot create {}: {e}", plots.display()))?;
            let paths = collab::evaluate(&runner, &mut winch, &env, Some(&plots))
                .map_err(anyhow::Error::new)?;
            // The distillation's loss curve beside the drives (Fig. 14), when its report is there.
            if let Ok(text) = std::fs::read_to_string(dir.join("report.json"))
                && let Ok(v) = serde_json::from_str::<serde_json::Value>(&text)
                && let Some(curve) = v
                    .get("curve")
                    .and_then(|c| serde_json::from_value::<Vec<(usize, f64, f64)>>(c.clone()).ok())
            {
                collab::draw_loss(&curve, &plots.join("loss.png")).map_err(anyhow::Error::new)?;
            }
            Some((paths, model_file, plots))
        }
    };
    if args.json {
        let mut v = serde_json::to_value(&r)?;
        if let Some(o) = v.as_object_mut() {
            o.insert("checkpoint".into(), files.dir.display().to_string().into());
            o.insert("policy_version".into(), runner.version().into());
            o.insert("episodes".into(), eval.episodes.into());
            if let Some((paths, model, plots)) = &collab {
                o.insert(
                    "collaborative".into(),
                    serde_json::json!({
                        "winch_model": model.display().to_string(),
                        "plots": plots.display().to_string(),
                        "paths": paths,
                    }),
                );
            }
        }
        println!("{v}");
    } else {
        println!(
            "policy            {} (version {})",
            files.dir.display(),
            runner.version()
        );
        println!(
            "path1             tracking error {:.4}  settled {:.4}",
            r.path1_error, r.path1.settled_error
        );
        println!(
            "path2             tracking error {:.4}  settled {:.4}",
            r.path2_error, r.path2.settled_error
        );
        println!(
            "env1 ({} seeds)   settled error {:.4}  hit rate {:.3}",
            eval.episodes, r.env1_settled_error, r.env1.hit_rate
        );
        println!(
            "env2 ({} seeds)   settled error {:.4}  hit rate {:.3}",
            eval.episodes, r.env2_settled_error, r.env2_hit_rate
        );
        if let Some((paths, model, plots)) = &collab {
            println!("winch model       {}", model.display());
            for p in paths {
                println!(
                    "{:<6} collaborative: tracking error {:.4}; winch |error| mean / max",
                    p.path, p.tracking_error
                );
                for (name, e) in [
                    ("transformer", &p.winch),
                    ("persistence", &p.persistence),
                    ("linear", &p.linear),
                ] {
                    println!(
                        "  {name:<12} L_AB {:.2e} / {:.2e}   L_BC(A) {:.2e} / {:.2e}   L_BC(L) {:.2e} / {:.2e}",
                        e.l_ab.mean,
                        e.l_ab.max,
                        e.l_bc_h.mean,
                        e.l_bc_h.max,
                        e.l_bc_v.mean,
                        e.l_bc_v.max
                    );
                }
            }
            println!("figures           {}", plots.display());
        }
    }
    Ok(())
}
