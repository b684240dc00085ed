//! The deploy/ files for NATS: the nats-server configs (the one for machines and the one in
//! the Kubernetes ConfigMap) pass `nats-server -t`, and one with an error does not.

mod common;

use common::nats::available;
use common::tmpdir;
use panodecomp::distributed::server::server_binary;
use std::path::Path;
use std::process::Command;

fn check(conf: &Path, env: &[(&str, &str)]) -> (bool, String) {
    let bin = server_binary().expect("nats-server");
    let o = Command::new(bin)
        .arg("-t")
        .arg("-c")
        .arg(conf)
        .envs(env.iter().copied())
        .output()
        .expect("nats-server -t");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    (o.status.success(), text)
}

#[test]
fn the_shipped_nats_server_configs_are_valid() {
    if !available() {
        return;
    }
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tmpdir("nats-deploy");
    // The machine config and its users file, side by side as in /etc/nats.
    let conf = std::fs::read_to_string(root.join("deploy/nats/nats-server.conf")).expect("conf");
    let conf = conf.replace(
        "/var/lib/nats/jetstream",
        &dir.join("js").display().to_string(),
    );
    std::fs::write(dir.join("nats-server.conf"), &conf).expect("w");
    std::fs::copy(
        root.join("deploy/nats/panodecomp-users.conf.example"),
        dir.join("panodecomp-users.conf"),
    )
    .expect("users");
    let (ok, text) = check(&dir.join("nats-server.conf"), &[]);
    assert!(ok, "deploy/nats/nats-server.conf: {text}");
    // A broken config is caught (the check can fail).
    std::fs::write(
        dir.join("broken.conf"),
        format!("{conf}\njetstream {{ store_dir: \n"),
    )
    .expect("w");
    assert!(!check(&dir.join("broken.conf"), &[]).0);

    // The config in the Kubernetes ConfigMap (`nats-server.conf: |` block).
    let k8s = std::fs::read_to_string(root.join("deploy/k8s/nats.yaml")).expect("k8s");
    let start = k8s.find("nats-server.conf: |").expect("configmap block") + 19;
    let block: Vec<&str> = k8s[start..]
        .lines()
        .skip(1)
        .take_while(|l| l.starts_with("    ") || l.trim().is_empty())
        .map(|l| l.get(4..).unwrap_or(""))
        .collect();
    let text = block
        .join("\n")
        .replace("/data/jetstream", &dir.join("js2").display().to_string());
    std::fs::write(dir.join("k8s.conf"), text).expect("w");
    let (ok, text) = check(
        &dir.join("k8s.conf"),
        &[("POD_NAME", "nats-0"), ("NATS_PASSWORD", "secret")],
    );
    assert!(ok, "deploy/k8s/nats.yaml ConfigMap: {text}");
}
