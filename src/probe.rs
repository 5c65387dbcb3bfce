//! `buoy health` and `buoy status`: one-shot questions to a running server, for probes,
//! operators and the deployment tests (a health check; a learner's `Status` or a replay
//! shard's `Info` through `buoy_cluster::probe`), printed as one line.

use std::time::Duration;

use anyhow::Context;
use buoy_cluster::probe::{learner_status, replay_info};
use tonic::transport::Channel;

use crate::usage;
use buoy::cli::{HealthArgs, StatusArgs};
use buoy_cluster::roles::read_token;

fn current_thread() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("cannot start the async runtime")
}

async fn channel(target: &str, timeout: Duration) -> anyhow::Result<Channel> {
    tonic::transport::Endpoint::from_shared(target.to_string())
        .map_err(|e| usage(format!("{target}: {e}")))?
        .connect_timeout(timeout)
        .timeout(timeout)
        .connect()
        .await
        .with_context(|| format!("cannot reach {target}"))
}

/// Runs `buoy health`: exit 0 when the server reports SERVING.
pub fn health(args: &HealthArgs) -> anyhow::Result<()> {
    use tonic_health::pb::health_check_response::ServingStatus;
    let status = current_thread()?.block_on(async {
        let channel = channel(&args.target, Duration::from_secs(args.timeout_s)).await?;
        let mut client = tonic_health::pb::health_client::HealthClient::new(channel);
        let r = client
            .check(tonic_health::pb::HealthCheckRequest {
                service: args.service.clone(),
            })
            .await
            .with_context(|| format!("health check of {} failed", args.target))?;
        anyhow::Ok(r.into_inner().status())
    })?;
    println!("{}", status.as_str_name());
    if status == ServingStatus::Serving {
        Ok(())
    } else {
        anyhow::bail!("{} is {}", args.target, status.as_str_name())
    }
}

/// Runs `buoy status`: a learner's `Status` or a replay shard's `Info` as one JSON line.
pub fn status(args: &StatusArgs) -> anyhow::Result<()> {
    let token = args
        .auth_token_file
        .as_deref()
        .map(read_token)
        .transpose()?;
    let timeout = Duration::from_secs(args.timeout_s);
    let line = current_thread()?.block_on(async {
        anyhow::Ok(match (&args.learner, &args.replay) {
            (Some(url), None) => {
                serde_json::to_value(learner_status(url, token.as_deref(), timeout).await?)?
            }
            (None, Some(url)) => {
                serde_json::to_value(replay_info(url, token.as_deref(), timeout).await?)?
            }
            _ => return Err(usage("give exactly one of --learner URL and --replay URL")),
        })
    })?;
    println!("{line}");
    Ok(())
}
