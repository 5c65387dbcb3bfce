//! `buoy learner` and `buoy actor`: the distributed roles as separate processes. Each prints
//! one JSON line with its bound addresses when ready, and stops cleanly on SIGINT/SIGTERM
//! (the learner writes a checkpoint first).

use buoy::cli::{ActorArgs, LearnerArgs};
use buoy_cluster::roles::{self, LearnerProcess};
use buoy_config::Config;

use crate::{set, set_some};

/// Prints a result line; a closed stdout (the reader only wanted the ready line) is not an
/// error worth failing a finished run for.
fn print_line(line: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stdout(), "{line}");
}

/// Runs `buoy learner`.
pub fn run_learner(args: &LearnerArgs) -> anyhow::Result<()> {
    let mut cfg = Config::load_over(args.preset.config(), args.config.as_deref())?;
    let l = &mut cfg.learner;
    set(&mut l.listen, args.listen);
    if !args.replay.is_empty() {
        l.replay = args.replay.clone();
    }
    set_some(&mut l.max_updates, args.max_updates);
    set_some(&mut l.max_env_steps, args.max_env_steps);
    set_some(&mut l.metrics_listen, args.metrics_listen);
    set_some(&mut l.auth_token_file, args.auth_token_file.clone());
    cfg.validate()?;
    let process = LearnerProcess {
        run_dir: args.run_dir.clone(),
        resume: args.resume.clone(),
        auto_resume: args.auto_resume,
        tls: args.tls_cert.clone().zip(args.tls_key.clone()),
        tls_ca: args.tls_ca.clone(),
    };
    let summary = roles::learner(&cfg, &process, &mut |ready| println!("{ready}"))?;
    print_line(&serde_json::to_string(&summary)?);
    Ok(())
}

/// Runs `buoy actor`.
pub fn run_actor(args: &ActorArgs) -> anyhow::Result<()> {
    let mut cfg = Config::load_over(args.preset.config(), args.config.as_deref())?;
    let a = &mut cfg.actor;
    if !args.replay.is_empty() {
        a.replay = args.replay.clone();
    }
    set(&mut a.learner, args.learner.clone());
    set(&mut a.actor_id, args.actor_id);
    set(&mut a.envs, args.envs);
    if let Some(v) = args.env {
        a.env = v.name().into();
    }
    set(&mut a.seed, args.seed);
    if args.greedy {
        a.greedy = true;
    }
    set_some(&mut a.max_env_steps, args.max_env_steps);
    set_some(&mut a.auth_token_file, args.auth_token_file.clone());
    cfg.validate()?;
    let s = roles::actor(&cfg, args.tls_ca.clone(), &mut |ready| println!("{ready}"))?;
    print_line(&serde_json::to_string(&s)?);
    Ok(())
}
