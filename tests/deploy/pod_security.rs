//! The Kubernetes Pod Security Standards' "restricted" profile (the baseline controls plus the
//! restricted ones, as the built-in admission controller enforces them), checked on a Pod
//! spec, plus the two rules this deployment adds: a read-only root filesystem and
//! `imagePullPolicy: IfNotPresent`.

use serde_norway::Value;

/// Volume types the restricted profile allows.
const ALLOWED_VOLUMES: &[&str] = &[
    "configMap",
    "csi",
    "downwardAPI",
    "emptyDir",
    "ephemeral",
    "persistentVolumeClaim",
    "projected",
    "secret",
];

fn is_true(v: &Value) -> bool {
    v.as_bool() == Some(true)
}

/// Every way `pod` (a Pod spec: `spec.template.spec`) breaks the profile, one line each.
pub fn violations(pod: &Value) -> Vec<String> {
    let mut out = Vec::new();
    for host in ["hostNetwork", "hostPID", "hostIPC"] {
        if is_true(&pod[host]) {
            out.push(format!("{host} is true"));
        }
    }
    for v in pod["volumes"].as_sequence().into_iter().flatten() {
        let name = v["name"].as_str().unwrap_or("?");
        let kinds: Vec<&str> = v
            .as_mapping()
            .into_iter()
            .flatten()
            .filter_map(|(k, _)| k.as_str())
            .filter(|k| *k != "name")
            .collect();
        for k in kinds {
            if !ALLOWED_VOLUMES.contains(&k) {
                out.push(format!("volume {name} is of type {k}"));
            }
        }
    }
    let pod_sc = &pod["securityContext"];
    if pod_sc["runAsUser"].as_i64() == Some(0) {
        out.push("the pod runs as uid 0".into());
    }
    if pod_sc["seccompProfile"]["type"].as_str() == Some("Unconfined") {
        out.push("the pod's seccomp profile is Unconfined".into());
    }
    if pod_sc["sysctls"]
        .as_sequence()
        .is_some_and(|s| !s.is_empty())
    {
        out.push("the pod sets sysctls".into());
    }
    let pod_non_root = is_true(&pod_sc["runAsNonRoot"]);
    let pod_seccomp = matches!(
        pod_sc["seccompProfile"]["type"].as_str(),
        Some("RuntimeDefault" | "Localhost")
    );
    let containers = ["initContainers", "containers", "ephemeralContainers"]
        .into_iter()
        .flat_map(|k| pod[k].as_sequence().into_iter().flatten());
    for c in containers {
        let name = c["name"].as_str().unwrap_or("?");
        let sc = &c["securityContext"];
        let mut bad = |what: &str| out.push(format!("container {name}: {what}"));
        if is_true(&sc["privileged"]) {
            bad("privileged");
        }
        if sc["allowPrivilegeEscalation"].as_bool() != Some(false) {
            bad("allowPrivilegeEscalation is not false");
        }
        let non_root = match sc["runAsNonRoot"].as_bool() {
            Some(b) => b,
            None => pod_non_root,
        };
        if !non_root {
            bad("runAsNonRoot is not true (neither here nor on the pod)");
        }
        if sc["runAsUser"].as_i64() == Some(0) {
            bad("runs as uid 0");
        }
        let seccomp = match sc["seccompProfile"]["type"].as_str() {
            Some(t) => t == "RuntimeDefault" || t == "Localhost",
            None => pod_seccomp,
        };
        if !seccomp {
            bad("no RuntimeDefault or Localhost seccomp profile (neither here nor on the pod)");
        }
        let caps = &sc["capabilities"];
        let drops_all = caps["drop"]
            .as_sequence()
            .is_some_and(|d| d.iter().any(|x| x.as_str() == Some("ALL")));
        if !drops_all {
            bad("capabilities do not drop ALL");
        }
        for add in caps["add"].as_sequence().into_iter().flatten() {
            if add.as_str() != Some("NET_BIND_SERVICE") {
                bad(&format!("adds capability {add:?}"));
            }
        }
        if sc["procMount"].as_str().is_some_and(|p| p != "Default") {
            bad("custom procMount");
        }
        for p in c["ports"].as_sequence().into_iter().flatten() {
            if p["hostPort"].as_i64().is_some_and(|h| h != 0) {
                bad("uses a hostPort");
            }
        }
        // This deployment's own rules.
        if !is_true(&sc["readOnlyRootFilesystem"]) {
            bad("the root filesystem is writable");
        }
        if c["imagePullPolicy"].as_str() != Some("IfNotPresent") {
            bad("imagePullPolicy is not IfNotPresent");
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pod(yaml: &str) -> Value {
        serde_norway::from_str(yaml).expect("yaml")
    }

    const GOOD: &str = r#"
securityContext: {runAsNonRoot: true, runAsUser: 10001, seccompProfile: {type: RuntimeDefault}}
containers:
  - name: c
    imagePullPolicy: IfNotPresent
    securityContext:
      allowPrivilegeEscalation: false
      readOnlyRootFilesystem: true
      capabilities: {drop: [ALL]}
volumes:
  - {name: tmp, emptyDir: {}}
"#;

    #[test]
    fn a_compliant_pod_has_no_violations() {
        assert_eq!(violations(&pod(GOOD)), Vec::<String>::new());
    }

    #[test]
    fn each_broken_control_is_reported() {
        let cases = [
            (
                "drop: [ALL]",
                "drop: [NET_RAW]",
                "capabilities do not drop ALL",
            ),
            (
                "allowPrivilegeEscalation: false",
                "allowPrivilegeEscalation: true",
                "allowPrivilegeEscalation is not false",
            ),
            ("runAsNonRoot: true, ", "", "runAsNonRoot is not true"),
            (
                "seccompProfile: {type: RuntimeDefault}",
                "fsGroup: 1",
                "seccomp",
            ),
            (
                "readOnlyRootFilesystem: true",
                "readOnlyRootFilesystem: false",
                "root filesystem is writable",
            ),
            (
                "emptyDir: {}",
                "hostPath: {path: /}",
                "volume tmp is of type hostPath",
            ),
            (
                "imagePullPolicy: IfNotPresent",
                "imagePullPolicy: Always",
                "imagePullPolicy",
            ),
            ("runAsUser: 10001", "runAsUser: 0", "uid 0"),
        ];
        for (from, to, expect) in cases {
            let broken = GOOD.replace(from, to);
            assert_ne!(broken, GOOD, "{from}");
            let v = violations(&pod(&broken));
            assert!(
                v.iter().any(|l| l.contains(expect)),
                "{from} -> {to}: expected `{expect}` in {v:?}"
            );
        }
    }

    #[test]
    fn a_container_setting_overrides_the_pod() {
        let v = violations(&pod(&GOOD.replace(
            "allowPrivilegeEscalation: false",
            "allowPrivilegeEscalation: false\n      runAsNonRoot: false",
        )));
        assert_eq!(v.len(), 1, "{v:?}");
    }
}
