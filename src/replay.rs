//! `buoy replay`: a replay-buffer server process. Flags override the config's `[replay]`
//! section; SIGINT and SIGTERM stop it gracefully (in-flight streams finish, then a final
//! checkpoint). On start it prints one JSON line to stdout with the bound addresses.

use buoy::cli::{ReplayArgs, SamplerArg};
use buoy_cluster::roles::{self, Restore};
use buoy_config::Config;
use buoy_replay::SamplerConfig;

use crate::{set, set_some};

/// Runs `buoy replay`.
pub fn run(args: &ReplayArgs) -> anyhow::Result<()> {
    let mut cfg = Config::load_over(args.preset.config(), args.config.as_deref())?;
    let r = &mut cfg.replay;
    set(&mut r.listen, args.listen);
    set(&mut r.capacity, args.capacity);
    match args.sampler {
        Some(SamplerArg::Uniform) => r.sampler = SamplerConfig::Uniform,
        Some(SamplerArg::Prioritized) => {
            r.sampler = SamplerConfig::prioritized(args.alpha, args.beta);
        }
        None => {}
    }
    set_some(
        &mut r.rate_limiter.samples_per_insert,
        args.samples_per_insert,
    );
    set(&mut r.rate_limiter.error_buffer, args.error_buffer);
    set(&mut r.rate_limiter.min_size, args.min_size);
    set_some(&mut r.checkpoint_dir, args.checkpoint_dir.clone());
    set(&mut r.checkpoint_every_s, args.checkpoint_every_s);
    set_some(&mut r.auth_token_file, args.auth_token_file.clone());
    set_some(&mut r.tls_cert, args.tls_cert.clone());
    set_some(&mut r.tls_key, args.tls_key.clone());
    set_some(&mut r.tls_client_ca, args.tls_client_ca.clone());
    set_some(&mut r.metrics_listen, args.metrics_listen);
    cfg.validate()?;
    let restore = match (args.restore, args.restore_if_present) {
        (true, _) => Restore::Required,
        (false, true) => Restore::IfPresent,
        (false, false) => Restore::No,
    };
    Ok(roles::replay(&cfg, restore, &mut |ready| {
        println!("{ready}")
    })?)
}
