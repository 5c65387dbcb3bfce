//! `deploy/k8s`: every container's command line (launch scripts run for real under `sh` with
//! a recording `buoy`), the shard count's one place, the image and Secret set up for a real
//! cluster, and every Pod template against the restricted profile.

use std::path::Path;
use std::process::Command;

use serde_yaml::Value;

use super::pod_security::violations;
use super::{deploy, parses, strings, yaml_docs};

/// Every resource the kustomization applies, with the file it came from.
fn resources() -> Vec<(String, Value)> {
    let dir = deploy().join("k8s");
    let kustomization = &yaml_docs(&dir.join("kustomization.yaml"))[0];
    strings(&kustomization["resources"])
        .into_iter()
        .flat_map(|res| {
            yaml_docs(&dir.join(&res))
                .into_iter()
                .map(move |d| (res.clone(), d))
        })
        .collect()
}

fn kustomization() -> Value {
    yaml_docs(&deploy().join("k8s").join("kustomization.yaml")).remove(0)
}

fn containers(doc: &Value) -> impl Iterator<Item = &Value> {
    doc["spec"]["template"]["spec"]["containers"]
        .as_sequence()
        .into_iter()
        .flatten()
}

/// Runs a container's `/bin/sh -c` launch script with `env`, a `buoy` on PATH that records
/// its arguments; returns (exit status, recorded argv, stderr).
fn run_script(script: &str, env: &[(&str, &str)], scratch: &Path) -> (i32, Vec<String>, String) {
    std::fs::create_dir_all(scratch).expect("scratch dir");
    let fake = scratch.join("buoy");
    let record = scratch.join("argv");
    let _ = std::fs::remove_file(&record);
    std::fs::write(
        &fake,
        format!(
            "#!/bin/sh\nfor a in \"$@\"; do printf '%s\\n' \"$a\"; done > '{}'\n",
            record.display()
        ),
    )
    .expect("fake buoy");
    {
        use std::os::unix::fs::PermissionsExt;
        std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).expect("chmod");
    }
    let path = format!(
        "{}:{}",
        scratch.display(),
        std::env::var("PATH").unwrap_or_default()
    );
    let out = Command::new("/bin/sh")
        .arg("-c")
        .arg(script)
        .env_clear()
        .env("PATH", path)
        .envs(env.iter().copied())
        .output()
        .expect("sh");
    let argv = std::fs::read_to_string(&record)
        .map(|s| s.lines().map(str::to_string).collect())
        .unwrap_or_default();
    (
        out.status.code().unwrap_or(-1),
        argv,
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn every_kubernetes_container_runs_a_valid_buoy_command_line() {
    let scratch = std::env::temp_dir().join(format!("buoy-k8s-scripts-{}", std::process::id()));
    let mut seen = Vec::new();
    for (res, doc) in resources() {
        for c in containers(&doc) {
            let name = c["name"].as_str().expect("name").to_string();
            let what = format!("{res}: container {name}");
            let command = strings(&c["command"]);
            if command.is_empty() {
                parses(&strings(&c["args"]), &what);
                seen.push(name);
                continue;
            }
            assert_eq!(command, ["/bin/sh", "-c"], "{what}");
            let script = strings(&c["args"]).join(" ");
            let env = [("REPLAY_SHARDS", "3"), ("POD_NAME", "actor-5d8f9-x2k7q")];
            let (code, argv, err) = run_script(&script, &env, &scratch);
            assert_eq!(code, 0, "{what}: {err}");
            parses(&argv, &what);
            let replays: Vec<&String> = argv
                .iter()
                .zip(argv.iter().skip(1))
                .filter(|(flag, _)| *flag == "--replay")
                .map(|(_, url)| url)
                .collect();
            match argv[0].as_str() {
                // The learner samples from every shard.
                "learner" => assert_eq!(
                    replays,
                    [
                        "http://replay-0.replay:50051",
                        "http://replay-1.replay:50051",
                        "http://replay-2.replay:50051"
                    ],
                    "{what}"
                ),
                // An actor inserts into one shard, chosen from its id.
                "actor" => {
                    let id: u64 = argv
                        [argv.iter().position(|a| a == "--actor-id").expect("id") + 1]
                        .parse()
                        .expect("numeric id");
                    assert_eq!(
                        replays,
                        [&format!("http://replay-{}.replay:50051", id % 3)],
                        "{what}"
                    );
                }
                other => panic!("{what}: unexpected role {other}"),
            }
            // Applied without kustomize, the placeholder stops the pod with a clear message.
            let env = [
                ("REPLAY_SHARDS", "set by kustomization.yaml"),
                ("POD_NAME", "a"),
            ];
            let (code, argv, err) = run_script(&script, &env, &scratch);
            assert_eq!(code, 64, "{what}");
            assert!(argv.is_empty(), "{what}: buoy ran anyway");
            assert!(err.contains("kubectl apply -k"), "{what}: {err}");
            seen.push(name);
        }
    }
    let _ = std::fs::remove_dir_all(&scratch);
    seen.sort();
    assert_eq!(seen, ["actor", "learner", "replay"]);
}

#[test]
fn the_replay_shard_count_is_set_in_one_place() {
    let k = kustomization();
    let reps = k["replacements"].as_sequence().expect("replacements");
    assert_eq!(reps.len(), 1);
    let source = &reps[0]["source"];
    assert_eq!(source["kind"].as_str(), Some("StatefulSet"));
    assert_eq!(source["name"].as_str(), Some("replay"));
    assert_eq!(source["fieldPath"].as_str(), Some("spec.replicas"));
    let docs = resources();
    let replay = docs
        .iter()
        .find(|(_, d)| d["kind"] == "StatefulSet" && d["metadata"]["name"] == "replay")
        .expect("replay StatefulSet");
    assert!(
        replay.1["spec"]["replicas"]
            .as_u64()
            .is_some_and(|n| n >= 1)
    );
    // Each target names a container's REPLAY_SHARDS variable that exists, and every
    // REPLAY_SHARDS in the manifests is such a target.
    let mut targeted = Vec::new();
    for t in reps[0]["targets"].as_sequence().expect("targets") {
        let (kind, name) = (&t["select"]["kind"], &t["select"]["name"]);
        for path in strings(&t["fieldPaths"]) {
            let container = path
                .split("[name=")
                .nth(1)
                .and_then(|s| s.split(']').next())
                .expect("container selector");
            assert!(path.ends_with(".env.[name=REPLAY_SHARDS].value"), "{path}");
            let doc = docs
                .iter()
                .find(|(_, d)| &d["kind"] == kind && &d["metadata"]["name"] == name)
                .unwrap_or_else(|| panic!("no {kind:?} {name:?}"));
            let c = containers(&doc.1)
                .find(|c| c["name"].as_str() == Some(container))
                .unwrap_or_else(|| panic!("no container {container}"));
            assert!(
                c["env"]
                    .as_sequence()
                    .into_iter()
                    .flatten()
                    .any(|e| e["name"] == "REPLAY_SHARDS"),
                "{container} has REPLAY_SHARDS"
            );
            targeted.push(container.to_string());
        }
    }
    for (res, doc) in &docs {
        for c in containers(doc) {
            let name = c["name"].as_str().expect("name");
            let uses = c["env"]
                .as_sequence()
                .into_iter()
                .flatten()
                .any(|e| e["name"] == "REPLAY_SHARDS");
            assert_eq!(
                uses,
                targeted.iter().any(|t| t == name),
                "{res}: {name}'s REPLAY_SHARDS comes from the replacement"
            );
            // No shard address written out by hand.
            let text = serde_yaml::to_string(c).expect("yaml");
            assert!(!text.contains("replay-0."), "{res}: {name} names a shard");
        }
    }
}

#[test]
fn every_pod_template_meets_the_restricted_profile() {
    let mut pods = 0;
    for (res, doc) in resources() {
        let spec = &doc["spec"]["template"]["spec"];
        if spec.is_null() {
            continue;
        }
        pods += 1;
        let v = violations(spec);
        assert!(v.is_empty(), "{res} {:?}: {v:#?}", doc["metadata"]["name"]);
    }
    assert_eq!(pods, 3, "replay, learner, actor");
}

#[test]
fn the_image_and_the_secret_are_set_up_for_a_real_cluster() {
    let k = kustomization();
    let images = k["images"].as_sequence().expect("images");
    assert_eq!(images.len(), 1);
    let name = images[0]["name"].as_str().expect("name");
    assert!(
        images[0]["newName"]
            .as_str()
            .is_some_and(|n| n.contains('/'))
    );
    assert!(images[0]["newTag"].as_str().is_some_and(|t| t != "latest"));
    for (res, doc) in resources() {
        for c in containers(&doc) {
            assert_eq!(
                c["image"].as_str(),
                Some(name),
                "{res}: kustomize sets the image"
            );
        }
    }
    let dir = deploy().join("k8s");
    for g in k["configMapGenerator"]
        .as_sequence()
        .expect("configMapGenerator")
    {
        for f in strings(&g["files"]) {
            let path = f.split('=').next_back().expect("file");
            assert!(
                dir.join(path).is_file(),
                "configMapGenerator file {path} exists"
            );
        }
    }
    // The token comes from a file the user creates and git ignores; nothing committed stands
    // in for it.
    let secrets = k["secretGenerator"].as_sequence().expect("secretGenerator");
    let files: Vec<String> = secrets.iter().flat_map(|g| strings(&g["files"])).collect();
    assert_eq!(files, ["token=auth-token"]);
    let gitignore =
        std::fs::read_to_string(deploy().join("..").join(".gitignore")).expect(".gitignore");
    assert!(gitignore.lines().any(|l| l == "/deploy/k8s/auth-token"));
    let readme = std::fs::read_to_string(deploy().join("README.md")).expect("deploy/README.md");
    assert!(
        readme.contains("deploy/k8s/auth-token"),
        "the README says how to make it"
    );
}
