//! `deploy/compose.yaml`: command lines, volumes, restart policies, published ports and the
//! Prometheus scrape list, as docker compose (v2) and docker-compose 1.29 both read them.

use super::{deploy, parses, strings, yaml_docs};

/// Compose's `${NAME:-default}` interpolation with every variable unset (what a user who sets
/// none of them runs).
fn with_defaults(s: &str) -> String {
    let mut out = String::new();
    let mut rest = s;
    while let Some(i) = rest.find("${") {
        out.push_str(&rest[..i]);
        let end = rest[i..].find('}').expect("closing brace") + i;
        let inner = &rest[i + 2..end];
        let (_, default) = inner
            .split_once(":-")
            .unwrap_or_else(|| panic!("`${{{inner}}}` has no default"));
        out.push_str(default);
        rest = &rest[end + 1..];
    }
    out.push_str(rest);
    out
}

#[test]
fn interpolation_takes_the_defaults() {
    assert_eq!(with_defaults("a ${X:-1} b ${Y:-c:d}"), "a 1 b c:d");
    assert_eq!(with_defaults("plain"), "plain");
}

#[test]
fn every_compose_command_is_a_valid_buoy_command_line() {
    let compose = &yaml_docs(&deploy().join("compose.yaml"))[0];
    // docker-compose 1.29 refuses a top-level `name:`; the project name lives in deploy/.env.
    assert!(compose.get("name").is_none(), "no top-level `name:`");
    let env = std::fs::read_to_string(deploy().join(".env")).expect("deploy/.env");
    assert!(
        env.lines().any(|l| l == "COMPOSE_PROJECT_NAME=buoy"),
        "{env}"
    );
    let services = compose["services"].as_mapping().expect("services");
    let mut buoy_services = 0;
    let mut metrics_ports = Vec::new();
    for (name, svc) in services {
        let name = name.as_str().expect("name");
        for p in strings(&svc["ports"]) {
            assert!(
                with_defaults(&p).starts_with("127.0.0.1:"),
                "{name} publishes {p} beyond loopback"
            );
        }
        let image = with_defaults(svc["image"].as_str().expect("image"));
        if image != "buoy:latest" {
            continue;
        }
        buoy_services += 1;
        let cmd: Vec<String> = strings(&svc["command"])
            .iter()
            .map(|a| with_defaults(a))
            .collect();
        assert!(!cmd.is_empty(), "{name} has a command");
        parses(&cmd, name);
        // Crashes restart; a learner or actor that finished its budget exits 0 and stays down.
        let restart = svc["restart"].as_str().expect("restart policy");
        match cmd[0].as_str() {
            "replay" => assert_eq!(restart, "unless-stopped", "{name}"),
            _ => assert_eq!(restart, "on-failure", "{name}"),
        }
        // First start on empty volumes: nothing to restore or resume is not an error.
        assert!(!cmd.contains(&"--restore".to_string()), "{name}: --restore");
        assert!(!cmd.contains(&"--resume".to_string()), "{name}: --resume");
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
            let mut parts = v.split(':');
            let src = parts.next().expect("source");
            let dst = parts.next().expect("target");
            if src.starts_with("./") {
                assert!(deploy().join(src).exists(), "{name} mounts missing {src}");
            } else {
                assert!(
                    compose["volumes"].get(src).is_some(),
                    "{name} uses undeclared volume {src}"
                );
                // Named volumes take the ownership of the image's mount point only when the
                // image has it (else Docker creates it root-owned).
                assert!(
                    dockerfile_makes(dst),
                    "{name}: the Dockerfile does not create {dst} for the volume {src}"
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

/// Whether the Dockerfile's runtime stage creates `dir` (a `mkdir -p` naming it or a folder
/// inside it).
fn dockerfile_makes(dir: &str) -> bool {
    let text = std::fs::read_to_string(deploy().join("Dockerfile")).expect("Dockerfile");
    let runtime = text.rsplit("\nFROM ").next().expect("a runtime stage");
    runtime.lines().filter(|l| l.contains("mkdir -p")).any(|l| {
        l.split_whitespace()
            .any(|w| w == dir || w.starts_with(&format!("{dir}/")))
    })
}

#[test]
fn the_docker_build_context_leaves_out_outputs_history_and_secrets() {
    let ignore =
        std::fs::read_to_string(deploy().join("..").join(".dockerignore")).expect(".dockerignore");
    for entry in ["target/", "runs/", ".git/", "deploy/k8s/auth-token"] {
        assert!(
            ignore.lines().any(|l| l == entry),
            "{entry} in .dockerignore"
        );
    }
}
