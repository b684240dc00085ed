//! A NATS cluster for the integration tests: a real nats-server (JetStream on, store in a
//! temporary folder, a free loopback port, user/password from a credentials file), the pool
//! (`serve --nats`) and worker processes of the built binary.

use panodecomp::distributed::server::{server_binary, LocalServer};
use panodecomp::distributed::{connect, Credentials, Delivery, Layout, PoolHandles};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Whether the tests can run: nats-server must be installed (`.ci/run` installs it; on CI
/// a missing server fails the test instead of skipping it).
pub fn available() -> bool {
    if server_binary().is_some() {
        return true;
    }
    assert!(
        std::env::var("CI").is_err(),
        "nats-server is not installed on CI (.ci/run installs it with apt-get)"
    );
    eprintln!("skipping: nats-server is not installed (apt-get install nats-server)");
    false
}

pub struct Cluster {
    pub server: LocalServer,
    pub dir: PathBuf,
    children: Vec<Child>,
}

/// Ack wait of the tests' consumers: a killed worker's message comes back after this.
pub const ACK_WAIT_S: &str = "2";
/// Max-deliver of the tests' consumers.
pub const MAX_DELIVER: &str = "4";

impl Cluster {
    pub fn start(dir: &Path) -> Cluster {
        let server = LocalServer::start(&dir.join("nats")).expect("start nats-server");
        Cluster {
            server,
            dir: dir.to_path_buf(),
            children: Vec::new(),
        }
    }

    /// A test client's handles on pool `pool` of this server (the server's credentials).
    pub async fn handles(&self, pool: &str) -> PoolHandles {
        let creds = Credentials::from_file(&self.server.creds).expect("creds");
        let client = connect(&self.server.url(), Some(&creds), "test")
            .await
            .expect("connect");
        PoolHandles::open(
            client,
            Layout::new(pool).expect("layout"),
            Delivery::default(),
        )
        .await
        .expect("pool handles")
    }

    /// The connection flags of every command, for pool `pool`.
    pub fn conn(&self, pool: &str) -> Vec<String> {
        vec![
            "--nats".into(),
            self.server.url(),
            "--creds".into(),
            self.server.creds.display().to_string(),
            "--pool".into(),
            pool.into(),
            "--ack-wait-s".into(),
            ACK_WAIT_S.into(),
            "--max-deliver".into(),
            MAX_DELIVER.into(),
        ]
    }

    fn spawn(&mut self, args: &[String], env: &[(&str, &str)], log: &str) -> usize {
        let log = std::fs::File::create(self.dir.join(log)).expect("log");
        let mut cmd = Command::new(super::bin());
        cmd.args(args)
            .env("RUST_LOG", "warn")
            .stdin(Stdio::null())
            .stdout(log.try_clone().expect("log"))
            .stderr(log);
        for (k, v) in env {
            cmd.env(k, v);
        }
        self.children.push(cmd.spawn().expect("spawn"));
        self.children.len() - 1
    }

    /// Starts the pool process of `pool`; returns its handle index.
    pub fn pool(&mut self, pool: &str) -> usize {
        self.pool_with(pool, &[])
    }

    /// [`Cluster::pool`] with extra `serve` flags.
    pub fn pool_with(&mut self, pool: &str, extra: &[&str]) -> usize {
        let mut args = vec!["serve".to_string()];
        args.extend(extra.iter().map(|a| a.to_string()));
        args.extend(self.conn(pool));
        let state = self.dir.join(format!("pool-{pool}"));
        args.extend([
            "--state".into(),
            state.display().to_string(),
            "--addr".into(),
            "127.0.0.1:0".into(),
            "--root".into(),
            self.dir.display().to_string(),
        ]);
        self.spawn(&args, &[], &format!("pool-{pool}.log"))
    }

    /// Starts a worker process of `pool` with its own cache folder `name`.
    pub fn worker(&mut self, pool: &str, name: &str, env: &[(&str, &str)]) -> usize {
        self.worker_with(pool, name, env, &[])
    }

    /// [`Cluster::worker`] with extra `worker` flags.
    pub fn worker_with(
        &mut self,
        pool: &str,
        name: &str,
        env: &[(&str, &str)],
        extra: &[&str],
    ) -> usize {
        let mut args = vec!["worker".to_string()];
        args.extend(extra.iter().map(|a| a.to_string()));
        args.extend(self.conn(pool));
        args.extend([
            "--state".into(),
            self.dir.join(format!("cache-{name}")).display().to_string(),
        ]);
        self.spawn(&args, env, &format!("worker-{name}.log"))
    }

    /// Whether child `k` is still running.
    pub fn alive(&mut self, k: usize) -> bool {
        matches!(self.children[k].try_wait(), Ok(None))
    }

    /// kill -9 of child `k`.
    pub fn kill(&mut self, k: usize) {
        let _ = self.children[k].kill();
        let _ = self.children[k].wait();
    }

    /// Runs a client command (`submit`, `status`, `cancel`) against `pool`.
    pub fn client(&self, pool: &str, args: &[&str]) -> std::process::Output {
        let mut all: Vec<String> = args.iter().map(|s| s.to_string()).collect();
        all.extend(self.conn(pool));
        Command::new(super::bin())
            .args(&all)
            .output()
            .expect("client")
    }

    /// Submits a pipeline; returns the job id.
    pub fn submit(&self, pool: &str, pipeline: &Path, input: &Path, out: &Path) -> String {
        let o = self.client(
            pool,
            &[
                "submit",
                &pipeline.display().to_string(),
                "--input",
                &input.display().to_string(),
                "--out",
                &out.display().to_string(),
            ],
        );
        assert!(
            o.status.success(),
            "submit: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        String::from_utf8_lossy(&o.stdout).trim().to_string()
    }

    pub fn status(&self, pool: &str, job: &str) -> serde_json::Value {
        let o = self.client(pool, &["status", job, "--json"]);
        assert!(
            o.status.success(),
            "status: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        serde_json::from_slice(&o.stdout).expect("status json")
    }

    /// Polls the job until `done(status)` or the timeout (then panics with the last status
    /// and the logs).
    pub fn wait_for(
        &self,
        pool: &str,
        job: &str,
        timeout: Duration,
        done: impl Fn(&serde_json::Value) -> bool,
    ) -> serde_json::Value {
        let t0 = Instant::now();
        loop {
            let s = self.status(pool, job);
            if done(&s) {
                return s;
            }
            if t0.elapsed() > timeout {
                panic!("timed out; last status {s:#}\nlogs:\n{}", self.logs());
            }
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    /// Waits for the job's end.
    pub fn wait_end(&self, pool: &str, job: &str, timeout: Duration) -> serde_json::Value {
        self.wait_for(pool, job, timeout, |s| {
            !matches!(s["state"].as_str(), Some("queued" | "running"))
        })
    }

    /// Every log of the cluster, for failure messages.
    pub fn logs(&self) -> String {
        let mut out = String::new();
        for e in std::fs::read_dir(&self.dir).into_iter().flatten().flatten() {
            let p = e.path();
            if p.extension().is_some_and(|x| x == "log") {
                let text = std::fs::read_to_string(&p).unwrap_or_default();
                let tail: String = text
                    .lines()
                    .rev()
                    .take(30)
                    .collect::<Vec<_>>()
                    .into_iter()
                    .rev()
                    .collect::<Vec<_>>()
                    .join("\n");
                out.push_str(&format!("--- {}\n{tail}\n", p.display()));
            }
        }
        out
    }
}

impl Drop for Cluster {
    fn drop(&mut self) {
        for c in &mut self.children {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// `panodecomp run` of a pipeline into `out` (the reference outputs).
pub fn run_in_process(pipeline: &Path, input: &Path, out: &Path, state: &Path) {
    let o = Command::new(super::bin())
        .args([
            "run",
            &pipeline.display().to_string(),
            "--input",
            &input.display().to_string(),
            "--out",
            &out.display().to_string(),
            "--state",
            &state.display().to_string(),
        ])
        .output()
        .expect("run");
    assert!(
        o.status.code() == Some(0) || o.status.code() == Some(3),
        "run: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}
