//! The deployment files against the command line: every `buoy` command line in the compose file and
//! in the Kubernetes manifests as kustomize renders them is accepted by this CLI, the files they
//! reference exist, Prometheus scrapes the metrics ports the processes open, and every rendered
//! Pod template meets the Pod Security "restricted" profile. (The schemas themselves are checked
//! in CI with check-jsonschema and kubernetes-validate; `deploy/compose-test.sh` runs the
//! compose file on a real engine.)

mod compose;
mod kubernetes;
mod pod_security;

use std::path::{Path, PathBuf};

use clap::Parser;
use serde::Deserialize;
use serde_norway::Value;

use buoy::cli::Cli;

fn deploy() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy")
}

fn yaml_docs(path: &Path) -> Vec<Value> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    parse_docs(&text)
}

/// Every document of a multi-document YAML stream, merge keys applied.
fn parse_docs(text: &str) -> Vec<Value> {
    serde_norway::Deserializer::from_str(text)
        .map(|d| {
            let mut v = Value::deserialize(d).expect("yaml");
            v.apply_merge().expect("merge keys");
            v
        })
        .collect()
}

fn strings(v: &Value) -> Vec<String> {
    v.as_sequence()
        .map(|s| {
            s.iter()
                .map(|x| x.as_str().expect("string").to_string())
                .collect()
        })
        .unwrap_or_default()
}

fn parses(args: &[String], what: &str) {
    let mut argv = vec!["buoy".to_string()];
    argv.extend(args.iter().cloned());
    if let Err(e) = Cli::try_parse_from(&argv) {
        panic!("{what}: `{}` is refused by the CLI:\n{e}", argv.join(" "));
    }
}

#[test]
fn the_deployed_rate_limiter_is_the_one_buoy_train_derives() {
    // Every deployed role starts from the default preset and reads deploy/config/buoy.toml.
    let cfg = buoy_config::Config::load_over(
        buoy_config::Preset::Default.config(),
        Some(&deploy().join("config/buoy.toml")),
    )
    .expect("the deployment's config");
    assert_eq!(
        cfg.replay.rate_limiter,
        cfg.train_rate_limiter(),
        "[replay.rate_limiter] must say what [train] and [sac] imply"
    );
}
