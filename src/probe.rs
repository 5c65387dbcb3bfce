//! `buoy health` and `buoy status`: one-shot questions to a running server, for probes,
//! operators and the deployment tests (a health check; a learner's `Status` or a replay
//! shard's `Info` through `buoy_cluster::probe`), printed as one line.

use std::time::Duration;

use anyhow::Context;
use buoy_cluster::probe::{learner_status, replay_info};
use buoy_proto::wire;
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

fn learner_json(s: &wire::LearnerStatus) -> serde_json::Value {
    serde_json::json!({
        "updates": s.updates,
        "policy_version": s.policy_version,
        "env_steps": s.env_steps,
        "episodes": s.episodes,
        "alpha": s.alpha,
        "last_path1_error": s.last_path1_error,
        "last_path2_error": s.last_path2_error,
        "finished": s.finished,
        "adoptions": s.adoptions,
        "adoption_latency_p50_ms": s.adoption_latency_p50_ms,
        "adoption_latency_p99_ms": s.adoption_latency_p99_ms,
        "actors": s.actors.iter().map(|a| serde_json::json!({
            "actor_id": a.actor_id,
            "policy_version": a.policy_version,
            "env_steps": a.env_steps,
            "episodes": a.episodes,
            "last_report_ms_ago": a.last_report_ms_ago,
        })).collect::<Vec<_>>(),
    })
}

fn replay_json(i: &wire::InfoResponse) -> serde_json::Value {
    let rl = i.rate_limiter.unwrap_or_default();
    serde_json::json!({
        "size": i.size,
        "capacity": i.capacity,
        "obs_dim": i.obs_dim,
        "sampler": i.sampler,
        "inserted_total": i.inserted_total,
        "sampled_total": i.sampled_total,
        "removed_total": i.removed_total,
        "rejected_batches": i.rejected_batches,
        "next_key": i.next_key,
        "rate_limiter": {
            "samples_per_insert": rl.samples_per_insert,
            "min_size": rl.min_size,
            "error_buffer": rl.error_buffer,
            "can_insert": rl.can_insert,
            "can_sample": rl.can_sample,
            "insert_waits": rl.insert_waits,
            "sample_waits": rl.sample_waits,
            "timeouts": rl.timeouts,
            "diff": rl.diff,
        },
    })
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
                learner_json(&learner_status(url, token.as_deref(), timeout).await?)
            }
            (None, Some(url)) => replay_json(&replay_info(url, token.as_deref(), timeout).await?),
            _ => return Err(usage("give exactly one of --learner URL and --replay URL")),
        })
    })?;
    println!("{line}");
    Ok(())
}
