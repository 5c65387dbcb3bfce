//! The deployment files against the binary: every `buoy` command line in the compose file and
//! the Kubernetes manifests is accepted by this CLI, the files they reference exist, and
//! Prometheus scrapes the metrics ports the processes open. (The schemas themselves are
//! checked in CI with check-jsonschema and kubernetes-validate.)

use std::path::{Path, PathBuf};

use clap::Parser;
use serde_yaml::Value;

use crate::cli::Cli;

fn deploy() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy")
}

fn yaml_docs(path: &Path) -> Vec<Value> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_yaml::Deserializer::from_str(&text)
        .map(|d| {
            let mut v = Value::deserialize(d).expect("yaml");
            v.apply_merge().expect("merge keys");
            v
        })
        .collect()
}

use serde::Deserialize;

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
fn every_compose_command_is_a_valid_buoy_command_line() {
    let compose = &yaml_docs(&deploy().join("compose.yaml"))[0];
    let services = compose["services"].as_mapping().expect("services");
    let mut buoy_services = 0;
    let mut metrics_ports = Vec::new();
    for (name, svc) in services {
        let name = name.as_str().expect("name");
        let is_buoy = svc["image"].as_str() == Some("buoy:latest");
        if !is_buoy {
            continue;
        }
        buoy_services += 1;
        let cmd = strings(&svc["command"]);
        assert!(!cmd.is_empty(), "{name} has a command");
        parses(&cmd, name);
        if let Some(i) = cmd.iter().position(|a| a == "--metrics-listen") {
            let port = cmd[i + 1].rsplit(':').next().expect("port").to_string();
            metrics_ports.push(format!("{name}:{port}"));
        }
        let health = strings(&svc["healthcheck"]["test"]);
        if !health.is_empty() {
            assert_eq!(health[..2], ["CMD".to_string(), "buoy".to_string()]);
            parses(&health[2..], &format!("{name} healthcheck"));
        }
        for v in strings(&svc["volumes"]) {
            let src = v.split(':').next().expect("source");
            if src.starts_with("./") {
                assert!(deploy().join(src).exists(), "{name} mounts missing {src}");
            } else {
                assert!(
                    compose["volumes"].get(src).is_some(),
                    "{name} uses undeclared volume {src}"
                );
            }
        }
    }
    assert_eq!(buoy_services, 4, "replay, learner and two actors");
    let dockerfile = compose["x-buoy"]["build"]["dockerfile"]
        .as_str()
        .expect("dockerfile");
    assert!(
        deploy().join("..").join(dockerfile).is_file(),
        "{dockerfile}"
    );
    let prom = &yaml_docs(&deploy().join("prometheus.yml"))[0];
    let mut targets: Vec<String> = prom["scrape_configs"]
        .as_sequence()
        .expect("scrape configs")
        .iter()
        .flat_map(|c| strings(&c["static_configs"][0]["targets"]))
        .collect();
    targets.sort();
    metrics_ports.sort();
    assert_eq!(
        targets, metrics_ports,
        "Prometheus scrapes every metrics endpoint"
    );
}

#[test]
fn every_kubernetes_container_runs_a_valid_buoy_command_line() {
    let dir = deploy().join("k8s");
    let kustomization = &yaml_docs(&dir.join("kustomization.yaml"))[0];
    let mut containers = 0;
    for res in strings(&kustomization["resources"]) {
        for doc in yaml_docs(&dir.join(&res)) {
            let kind = doc["kind"].as_str().unwrap_or_default().to_string();
            for c in doc["spec"]["template"]["spec"]["containers"]
                .as_sequence()
                .into_iter()
                .flatten()
            {
                let what = format!("{res}: {kind} container {:?}", c["name"]);
                let args = strings(&c["args"]);
                let argv = if strings(&c["command"]).first().map(String::as_str) == Some("/bin/sh")
                {
                    // The actor's launch script: substitute its shell arithmetic, keep the
                    // `exec buoy …` command line.
                    let script = args.join(" ");
                    let line = script
                        .split("exec buoy ")
                        .nth(1)
                        .unwrap_or_else(|| panic!("{what}: no `exec buoy` in the script"));
                    line.replace("\"$id\"", "7")
                        .replace("$((id % REPLAY_SHARDS))", "1")
                        .split_whitespace()
                        .map(|w| w.trim_matches('"').to_string())
                        .collect()
                } else {
                    args
                };
                parses(&argv, &what);
                containers += 1;
            }
        }
    }
    assert_eq!(containers, 3, "replay, learner, actor");
    for generator in ["configMapGenerator", "secretGenerator"] {
        for g in kustomization[generator].as_sequence().expect(generator) {
            for f in strings(&g["files"]) {
                let path = f.split('=').next_back().expect("file");
                assert!(dir.join(path).is_file(), "{generator} file {path} exists");
            }
        }
    }
}
