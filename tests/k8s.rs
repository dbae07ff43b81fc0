//! The Kubernetes manifests of `deploy/k8s/` validate against the Kubernetes schemas
//! (kubernetes-validate from PyPI, strict: unknown fields are errors), and keep the properties
//! the deployment depends on: one coordinator with a persistent volume, workers scaled by
//! `replicas` with a termination grace period long enough to hand leases back.

use std::process::Command;

use skate_system_tests::{prerequisite, repo_root, runs, skip_requested};

const MANIFESTS: [&str; 5] = [
    "namespace.yaml",
    "coordinator.yaml",
    "worker.yaml",
    "study-job.yaml",
    "secret.example.yaml",
];

fn validate(files: &[std::path::PathBuf]) -> std::process::Output {
    Command::new("kubernetes-validate")
        .arg("--strict")
        .args(files)
        .output()
        .expect("kubernetes-validate runs")
}

#[test]
fn k8s_manifests_validate_against_the_schemas() {
    if skip_requested("k8s manifest validation") {
        return;
    }
    if !prerequisite(
        "k8s manifest validation",
        runs("kubernetes-validate", &["--version"]),
        "kubernetes-validate",
        "install it with `pip install kubernetes-validate`",
    ) {
        return;
    }
    let dir = repo_root().join("deploy/k8s");
    let files: Vec<_> = MANIFESTS.iter().map(|f| dir.join(f)).collect();
    let out = validate(&files);
    let text =
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "manifests invalid:\n{text}");
    for kind in [
        "namespace/skate",
        "service/coordinator",
        "statefulset/coordinator",
        "deployment/worker",
        "job/create-study",
    ] {
        assert!(
            text.contains(&format!("passed for resource {kind}")),
            "{kind} not validated:\n{text}"
        );
    }

    // The validator really rejects a broken manifest (a misspelt field, a wrong type).
    let tmp = tempfile::tempdir().expect("temp dir");
    let worker = std::fs::read_to_string(dir.join("worker.yaml")).expect("worker.yaml");
    for (from, to) in [
        ("replicas: 4", "replicas: four"),
        (
            "terminationGracePeriodSeconds",
            "terminationGracePeriodSecs",
        ),
    ] {
        assert!(worker.contains(from), "worker.yaml has {from:?}");
        let bad = tmp.path().join("worker-bad.yaml");
        std::fs::write(&bad, worker.replace(from, to)).expect("write");
        let out = validate(&[bad]);
        assert!(
            !out.status.success(),
            "kubernetes-validate accepted a broken manifest ({to:?})"
        );
    }
}

#[test]
fn k8s_manifests_keep_the_deployment_invariants() {
    let dir = repo_root().join("deploy/k8s");
    let read = |f: &str| std::fs::read_to_string(dir.join(f)).expect("manifest readable");
    let coord = read("coordinator.yaml");
    assert!(coord.contains("kind: StatefulSet") && coord.contains("replicas: 1"));
    assert!(coord.contains("volumeClaimTemplates") && coord.contains("mountPath: /data"));
    assert!(coord.contains("kind: Service") && coord.contains("path: /healthz"));
    let worker = read("worker.yaml");
    assert!(worker.contains("kind: Deployment") && worker.contains("replicas:"));
    let grace: u64 = worker
        .lines()
        .find_map(|l| l.trim().strip_prefix("terminationGracePeriodSeconds:"))
        .and_then(|v| v.trim().parse().ok())
        .expect("worker grace period");
    assert!(
        grace >= 30,
        "workers get time to hand leases back: {grace} s"
    );
    let kust = read("kustomization.yaml");
    for f in MANIFESTS.iter().filter(|f| !f.contains("example")) {
        assert!(kust.contains(f), "kustomization lists {f}");
    }
}
