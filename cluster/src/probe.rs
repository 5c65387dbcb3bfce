//! One-shot questions to running servers: a health check, a learner's `Status` and a replay
//! shard's `Info` (with a token where the server needs one), each bounded by a timeout.

use std::time::Duration;

use buoy_net::channel::{ChannelOptions, Channels};
use buoy_proto::wire;

use crate::ClusterError;

fn channels(token: Option<&str>) -> Result<Channels, ClusterError> {
    Ok(Channels::new(&ChannelOptions {
        auth_token: token.map(str::to_string),
        ..ChannelOptions::default()
    })?)
}

fn rpc(url: &str) -> impl FnOnce(tonic::Status) -> ClusterError + '_ {
    move |status| ClusterError::Rpc {
        url: url.to_string(),
        status,
    }
}

/// A replay shard's `Info`.
pub async fn replay_info(
    url: &str,
    token: Option<&str>,
    timeout: Duration,
) -> Result<wire::InfoResponse, ClusterError> {
    let ch = channels(token)?.connect(url, timeout).await?;
    let mut c = wire::replay_client::ReplayClient::new(ch);
    Ok(c.info(wire::InfoRequest {})
        .await
        .map_err(rpc(url))?
        .into_inner())
}

/// A learner's `Status`.
pub async fn learner_status(
    url: &str,
    token: Option<&str>,
    timeout: Duration,
) -> Result<wire::LearnerStatus, ClusterError> {
    let ch = channels(token)?.connect(url, timeout).await?;
    let mut c = wire::policy_client::PolicyClient::new(ch);
    Ok(c.status(wire::LearnerStatusRequest {})
        .await
        .map_err(rpc(url))?
        .into_inner())
}

/// What the server's gRPC health service says about `service` ("" = the server as a whole).
pub async fn health(
    url: &str,
    service: &str,
    timeout: Duration,
) -> Result<tonic_health::pb::health_check_response::ServingStatus, ClusterError> {
    let ch = channels(None)?.connect(url, timeout).await?;
    let mut c = tonic_health::pb::health_client::HealthClient::new(ch);
    let r = c
        .check(tonic_health::pb::HealthCheckRequest {
            service: service.to_string(),
        })
        .await
        .map_err(rpc(url))?;
    Ok(r.into_inner().status())
}

/// Runs one probe to completion on a small runtime of its own (one-shot commands).
pub fn block_on<T>(
    probe: impl Future<Output = Result<T, ClusterError>>,
) -> Result<T, ClusterError> {
    tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .map_err(crate::io(std::path::Path::new("tokio runtime")))?
        .block_on(probe)
}
