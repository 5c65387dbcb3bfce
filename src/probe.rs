//! `buoy health` and `buoy status`: one-shot questions to a running server (the work is
//! `buoy_cluster::probe`), for probes, operators and the deployment tests, printed as one line.

use std::time::Duration;

use buoy::cli::{HealthArgs, StatusArgs};
use buoy_cluster::probe::{block_on, health as check, learner_status, replay_info};
use buoy_cluster::roles::read_token;
use tonic_health::pb::health_check_response::ServingStatus;

use crate::usage;

/// Runs `buoy health`: exit 0 when the server reports SERVING.
pub fn health(args: &HealthArgs) -> anyhow::Result<()> {
    let timeout = Duration::from_secs(args.timeout_s);
    let status = block_on(check(&args.target, &args.service, timeout))?;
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
    let (token, timeout) = (token.as_deref(), Duration::from_secs(args.timeout_s));
    let line = match (&args.learner, &args.replay) {
        (Some(url), None) => {
            serde_json::to_string(&block_on(learner_status(url, token, timeout))?)?
        }
        (None, Some(url)) => serde_json::to_string(&block_on(replay_info(url, token, timeout))?)?,
        _ => return Err(usage("give exactly one of --learner URL and --replay URL")),
    };
    println!("{line}");
    Ok(())
}
