//! Helpers of the pool tests: a `serve` process on a free port, its API, `submit`.

use super::bin;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

pub struct Server {
    pub child: Child,
    pub base: String,
    pub token: String,
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

#[allow(clippy::zombie_processes)] // the child is killed and waited for in `Drop`
pub fn start(state: &std::path::Path, root: &std::path::Path, workers: usize) -> Server {
    let _ = std::fs::remove_file(state.join("server.json"));
    let child = Command::new(bin())
        .args([
            "serve",
            "--addr",
            "127.0.0.1:0",
            "--workers",
            &workers.to_string(),
            "--state",
        ])
        .arg(state)
        .arg("--root")
        .arg(root)
        .stderr(Stdio::null())
        .spawn()
        .expect("serve");
    let t0 = Instant::now();
    loop {
        if let Ok(b) = std::fs::read(state.join("server.json")) {
            let v: serde_json::Value = serde_json::from_slice(&b).expect("server.json");
            let token = std::fs::read_to_string(state.join("token"))
                .expect("token")
                .trim()
                .to_string();
            return Server {
                child,
                base: format!("http://{}", v["addr"].as_str().expect("addr")),
                token,
            };
        }
        assert!(t0.elapsed() < Duration::from_secs(20), "pool did not start");
        std::thread::sleep(Duration::from_millis(50));
    }
}

pub fn get(s: &Server, path: &str, token: Option<&str>) -> (u16, String) {
    let mut r = ureq::get(&format!("{}{path}", s.base));
    if let Some(t) = token {
        r = r.set("Authorization", &format!("Bearer {t}"));
    }
    match r.call() {
        Ok(resp) => (resp.status(), resp.into_string().unwrap_or_default()),
        Err(ureq::Error::Status(c, resp)) => (c, resp.into_string().unwrap_or_default()),
        Err(e) => panic!("{e}"),
    }
}

pub fn submit(
    state: &std::path::Path,
    pipeline: &std::path::Path,
) -> (Option<i32>, String, String) {
    submit_with(state, pipeline, &[])
}

/// `submit` with extra arguments (`--input DIR`, `--out DIR`).
pub fn submit_with(
    state: &std::path::Path,
    pipeline: &std::path::Path,
    extra: &[&std::ffi::OsStr],
) -> (Option<i32>, String, String) {
    let out = Command::new(bin())
        .arg("submit")
        .arg(pipeline)
        .arg("--state")
        .arg(state)
        .args(extra)
        .output()
        .expect("submit");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).trim().to_string(),
        String::from_utf8_lossy(&out.stderr).to_string(),
    )
}

pub fn wait_state(s: &Server, id: &str, want: &str, secs: u64) -> serde_json::Value {
    let t0 = Instant::now();
    loop {
        let (_, body) = get(s, &format!("/jobs/{id}"), Some(&s.token));
        let v: serde_json::Value = serde_json::from_str(&body).unwrap_or_default();
        if v["state"] == want {
            return v;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(secs),
            "job {id} never reached {want}: {v}"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}
