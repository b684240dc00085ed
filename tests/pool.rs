//! The worker pool: token required, path escapes rejected, submit / status / cancel, and a
//! job that continues by itself after a pool restart.

mod common;
use common::pool::*;
use common::*;
use std::process::Command;
use std::time::Duration;

#[test]
fn pool_security_submit_status_cancel_and_restart() {
    let d = tmpdir("pool");
    let root = d.join("root");
    write_panoramas(&root.join("in"), 30, 256);
    let state = d.join("state");
    let server = start(&state, &root, 2);
    #[cfg(unix)]
    {
        use std::os::unix::fs::PermissionsExt;
        let mode = std::fs::metadata(state.join("token"))
            .expect("token")
            .permissions()
            .mode()
            & 0o777;
        assert_eq!(mode, 0o600, "token file must be private");
    }
    // No token, wrong token: refused.
    assert_eq!(get(&server, "/jobs", None).0, 401);
    assert_eq!(get(&server, "/jobs", Some("wrong")).0, 401);
    assert_eq!(get(&server, "/healthz", None).0, 200);
    // Path escapes are rejected with a clear error.
    let outside = d.join("outside");
    std::fs::create_dir_all(&outside).expect("dir");
    for (name, src, sink) in [
        (
            "dotdot",
            root.join("in/../../outside").display().to_string(),
            root.join("out").display().to_string(),
        ),
        (
            "absolute",
            outside.display().to_string(),
            root.join("out").display().to_string(),
        ),
        (
            "sink",
            root.join("in").display().to_string(),
            "/tmp/elsewhere".to_string(),
        ),
    ] {
        let p = d.join(format!("{name}.yaml"));
        std::fs::write(
            &p,
            format!("name: {name}\nsource:\n  dir: {src}\nstages: []\nsink:\n  dir: {sink}\n"),
        )
        .expect("w");
        let (code, _, err) = submit(&state, &p);
        assert_eq!(code, Some(2), "{name}: {err}");
        assert!(err.contains("is not allowed"), "{name}: {err}");
    }
    #[cfg(unix)]
    {
        std::os::unix::fs::symlink(&outside, root.join("link")).expect("symlink");
        let p = d.join("link.yaml");
        std::fs::write(
            &p,
            format!(
                "name: link\nsource:\n  dir: {}\nstages: []\nsink:\n  dir: {}\n",
                root.join("link").display(),
                root.join("out").display()
            ),
        )
        .expect("w");
        let (code, _, err) = submit(&state, &p);
        assert_eq!(code, Some(2), "symlink escape: {err}");
        assert!(err.contains("outside the pool's data roots"), "{err}");
    }
    // A stage parameter naming a file to read outside the roots (and the pool's models).
    {
        write_panoramas(&outside, 1, 32);
        let p = d.join("model.yaml");
        std::fs::write(
            &p,
            format!(
                "name: model\nsource:\n  dir: {}\nstages:\n  - id: hdr\n    kind: hdr\n    params: {{ model: {} }}\nsink:\n  dir: {}\n",
                root.join("in").display(),
                outside.join("pano_000.png").display(),
                root.join("out").display()
            ),
        )
        .expect("w");
        let (code, _, err) = submit(&state, &p);
        assert_eq!(code, Some(2), "model outside: {err}");
        assert!(
            err.contains("stage `hdr`, parameter `model`") && err.contains("is not allowed"),
            "{err}"
        );
    }
    // A manifest inside the roots whose lines point outside them: those entries fail with
    // the reason, the others complete; an id that would leave the sink fails too.
    {
        std::fs::write(
            root.join("list.txt"),
            format!(
                "in/pano_001.png\n{}\n../../escape\n",
                outside.join("pano_000.png").display()
            ),
        )
        .expect("manifest");
        let p = d.join("manifest.yaml");
        std::fs::write(
            &p,
            format!(
                "name: manifest\nsource:\n  manifest: {}\n  size: 64x128\nstages: []\nsink:\n  dir: {}\n",
                root.join("list.txt").display(),
                root.join("out-m").display()
            ),
        )
        .expect("w");
        let (code, id, err) = submit(&state, &p);
        assert_eq!(code, Some(0), "{err}");
        let v = wait_state(&server, &id, "done_with_failures", 60);
        assert_eq!(v["summary"]["done"], 1, "{v}");
        let failed = v["failed_items"].as_array().cloned().unwrap_or_default();
        assert_eq!(failed.len(), 2, "{v}");
        let errors: Vec<String> = failed
            .iter()
            .map(|f| f["error"].as_str().unwrap_or_default().to_string())
            .collect();
        assert!(
            errors
                .iter()
                .any(|e| e.contains("outside the pool's data roots")),
            "{errors:?}"
        );
        assert!(
            errors
                .iter()
                .any(|e| e.contains("cannot name an output folder")),
            "{errors:?}"
        );
        assert!(root.join("out-m/pano_001").is_dir());
        assert!(!root.join("out-m/pano_000").exists());
        assert!(!d.join("escape").exists());
        // With the bad lines removed, the same job runs again and ends clean: refused
        // entries are judged anew by every run.
        std::fs::write(root.join("list.txt"), "in/pano_001.png\n").expect("manifest");
        let (code, id_again, err) = submit(&state, &p);
        assert_eq!(code, Some(0), "{err}");
        assert_eq!(id_again, id);
        let v = wait_state(&server, &id, "done", 60);
        assert_eq!(
            v["failed_items"].as_array().map(|a| a.len()),
            Some(0),
            "{v}"
        );
    }
    // A real job: submit, see progress, let it finish.
    let p = d.join("job.yaml");
    write_pipeline(&p, &root.join("in"), &root.join("out"), 256, 1);
    let (code, id, err) = submit(&state, &p);
    assert_eq!(code, Some(0), "{err}");
    assert!(!id.is_empty());
    let v = wait_state(&server, &id, "done", 120);
    assert_eq!(v["summary"]["done"], 30);
    assert!(d.join("root/out/pano_000/preview.jpg").is_file());
    let (code, metrics) = get(&server, "/metrics", Some(&server.token));
    assert_eq!(code, 200);
    assert!(
        metrics.contains("panodecomp_items_total") && metrics.contains("panodecomp_stage_seconds"),
        "{metrics}"
    );
    // Cancel: a second job (other width) is cancelled while it runs.
    write_pipeline(&p, &root.join("in"), &root.join("out2"), 1024, 1);
    let (_, id2, _) = submit(&state, &p);
    let _ = wait_state(&server, &id2, "running", 30);
    let r = ureq::post(&format!("{}/jobs/{id2}/cancel", server.base))
        .set("Authorization", &format!("Bearer {}", server.token))
        .call();
    assert!(r.is_ok());
    let _ = wait_state(&server, &id2, "cancelled", 60);
    // Restart continuity: a third job is interrupted by a pool stop and resumes by itself.
    write_pipeline(&p, &root.join("in"), &root.join("out3"), 1536, 1);
    let (_, id3, _) = submit(&state, &p);
    let _ = wait_state(&server, &id3, "running", 30);
    std::thread::sleep(Duration::from_millis(300));
    drop(server); // kill -9 of the pool process
    let server = start(&state, &root, 2);
    let v = wait_state(&server, &id3, "done", 180);
    assert_eq!(v["failed_items"].as_array().map(|a| a.len()), Some(0));
    assert_eq!(
        std::fs::read_dir(root.join("out3"))
            .map(|r| r.count())
            .unwrap_or(0),
        30
    );
    // The cancelled job stays cancelled after the restart.
    let (_, body) = get(&server, &format!("/jobs/{id2}"), Some(&server.token));
    assert!(body.contains("\"cancelled\""), "{body}");
    // `status --server` talks to the pool.
    let out = Command::new(bin())
        .args(["status", "--server", "--state"])
        .arg(&state)
        .output()
        .expect("status");
    assert!(String::from_utf8_lossy(&out.stdout).contains(&id3));
}
