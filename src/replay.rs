//! `buoy replay`: a replay-buffer server process. Flags override the config's `[replay]`
//! section; SIGINT and SIGTERM stop it gracefully (in-flight streams finish, then a final
//! checkpoint). On start it prints one JSON line to stdout with the bound addresses.

use anyhow::Context;
use buoy_replay::server::{ServerOptions, TlsFiles, serve};
use buoy_replay::service::{ReplayService, ServiceConfig};
use buoy_replay::{ReplayTable, SamplerConfig};

use crate::usage;
use buoy::cli::{ReplayArgs, SamplerArg};
use buoy_config::Config;

/// Reads a token file: its first line, trimmed; empty is an error.
pub fn read_token(path: &std::path::Path) -> anyhow::Result<String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| usage(format!("cannot read auth token {}: {e}", path.display())))?;
    let token = text.lines().next().unwrap_or("").trim().to_string();
    if token.is_empty() {
        return Err(usage(format!(
            "auth token file {} is empty",
            path.display()
        )));
    }
    Ok(token)
}

/// Runs `buoy replay`.
pub fn run(args: &ReplayArgs) -> anyhow::Result<()> {
    let mut cfg = Config::load(args.config.as_deref())?;
    let r = &mut cfg.replay;
    if let Some(v) = args.listen {
        r.listen = v;
    }
    if let Some(v) = args.capacity {
        r.capacity = v;
    }
    match args.sampler {
        Some(SamplerArg::Uniform) => r.sampler = SamplerConfig::Uniform,
        Some(SamplerArg::Prioritized) => {
            r.sampler = SamplerConfig::Prioritized {
                alpha: args.alpha,
                beta: args.beta,
                eps: 1e-6,
            };
        }
        None => {}
    }
    if let Some(v) = args.samples_per_insert {
        r.rate_limiter.samples_per_insert = Some(v);
    }
    if let Some(v) = args.error_buffer {
        r.rate_limiter.error_buffer = v;
    }
    if let Some(v) = args.min_size {
        r.rate_limiter.min_size = v;
    }
    if let Some(v) = &args.checkpoint_dir {
        r.checkpoint_dir = Some(v.clone());
    }
    if let Some(v) = args.checkpoint_every_s {
        r.checkpoint_every_s = v;
    }
    if let Some(v) = &args.auth_token_file {
        r.auth_token_file = Some(v.clone());
    }
    if let Some(v) = &args.tls_cert {
        r.tls_cert = Some(v.clone());
    }
    if let Some(v) = &args.tls_key {
        r.tls_key = Some(v.clone());
    }
    if let Some(v) = &args.tls_client_ca {
        r.tls_client_ca = Some(v.clone());
    }
    if let Some(v) = args.metrics_listen {
        r.metrics_listen = Some(v);
    }
    cfg.validate()?;
    let r = cfg.replay.clone();
    let table_cfg = r.table_config(cfg.env.policy_obs_dim(), buoy_sim::NUM_ACTIONS as u32);
    let auth_token = r.auth_token_file.as_deref().map(read_token).transpose()?;
    let tls = match (&r.tls_cert, &r.tls_key) {
        (Some(cert), Some(key)) => {
            let files = TlsFiles {
                cert: cert.clone(),
                key: key.clone(),
                client_ca: r.tls_client_ca.clone(),
            };
            // Read the PEM files now: a bad path is the user's mistake, reported before binding.
            buoy_net::server::server_tls(&files).map_err(|e| usage(e.to_string()))?;
            Some(files)
        }
        _ => None,
    };
    let ckpt = r.checkpoint_path();
    let present = ckpt.as_ref().is_some_and(|p| p.exists());
    if args.restore_if_present && ckpt.is_none() {
        return Err(usage("--restore-if-present needs --checkpoint-dir"));
    }
    let table = if args.restore || (args.restore_if_present && present) {
        let path = ckpt
            .as_ref()
            .ok_or_else(|| usage("--restore needs --checkpoint-dir"))?;
        let t = ReplayTable::restore(table_cfg, path)?;
        tracing::info!(items = t.size(), path = %path.display(), "restored");
        t
    } else {
        ReplayTable::new(table_cfg).map_err(|e| usage(e.to_string()))?
    };
    if let Some(dir) = &r.checkpoint_dir {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let svc = ReplayService::new(
        table,
        ServiceConfig {
            default_timeout: std::time::Duration::from_millis(r.timeout_ms),
            checkpoint_path: ckpt,
            ..ServiceConfig::default()
        },
    );
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(r.worker_threads)
        .thread_name("buoy-replay")
        .enable_all()
        .build()
        .context("cannot start the async runtime")?;
    rt.block_on(async move {
        let listener = tokio::net::TcpListener::bind(r.listen)
            .await
            .with_context(|| format!("cannot listen on {}", r.listen))?;
        let metrics = match r.metrics_listen {
            Some(a) => Some(
                tokio::net::TcpListener::bind(a)
                    .await
                    .with_context(|| format!("cannot listen on {a} for metrics"))?,
            ),
            None => None,
        };
        let ready = serde_json::json!({
            "listening": listener.local_addr()?.to_string(),
            "metrics": metrics.as_ref().and_then(|m| m.local_addr().ok()).map(|a| a.to_string()),
        });
        println!("{ready}");
        let opts = ServerOptions {
            auth_token,
            tls,
            checkpoint_every: r.checkpoint_every(),
            metrics,
        };
        serve(svc, listener, opts, buoy_net::stop::os_signal()).await?;
        anyhow::Ok(())
    })
}
