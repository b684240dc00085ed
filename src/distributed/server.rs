//! A local nats-server for tests and `panodecomp bench --nats`: the Debian `nats-server`
//! binary started with JetStream on, its store in a given folder, a free loopback port,
//! and a user (password or nkey) whose credentials file the clients read. It can be killed and
//! restarted on the same port and store (the restart fault test).

use std::io::Write;
use std::net::TcpStream;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The nats-server binary: `$NATS_SERVER`, else `nats-server` on the PATH.
pub fn server_binary() -> Option<PathBuf> {
    if let Ok(p) = std::env::var("NATS_SERVER") {
        return Some(PathBuf::from(p));
    }
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|d| d.join("nats-server"))
        .find(|p| p.is_file())
}

/// A running nats-server owned by this process (killed on drop).
pub struct LocalServer {
    pub port: u16,
    pub dir: PathBuf,
    /// The credentials file (`user:password` or an nkey seed) clients connect with.
    pub creds: PathBuf,
    config: PathBuf,
    child: Option<Child>,
}

/// How the clients of a [`LocalServer`] authenticate.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Auth {
    /// A user with a random password; the credentials file holds `user:password`.
    UserPassword,
    /// An nkey user; the credentials file holds its seed (`SU...`), the server's config
    /// only its public key.
    NKey,
}

impl LocalServer {
    /// Starts a server with its config, store and user/password credentials under `dir`.
    pub fn start(dir: &Path) -> std::io::Result<LocalServer> {
        LocalServer::start_with(dir, Auth::UserPassword)
    }

    /// Starts a server with its config, store and credentials (of kind `auth`) under `dir`.
    pub fn start_with(dir: &Path, auth: Auth) -> std::io::Result<LocalServer> {
        std::fs::create_dir_all(dir)?;
        let port = free_port()?;
        let (secret, user) = match auth {
            Auth::UserPassword => {
                let password = format!("{:032x}", rand::random::<u128>());
                (
                    format!("panodecomp:{password}"),
                    format!("{{ user: panodecomp, password: \"{password}\" }}"),
                )
            }
            Auth::NKey => {
                let kp = nkeys::KeyPair::new_user();
                let seed = kp.seed().map_err(std::io::Error::other)?;
                (seed, format!("{{ nkey: \"{}\" }}", kp.public_key()))
            }
        };
        let creds = dir.join("client.creds");
        write_private(&creds, format!("{secret}\n").as_bytes())?;
        let store = dir.join("jetstream");
        let config = dir.join("nats-server.conf");
        let text = format!(
            "# written by panodecomp's LocalServer\nlisten: 127.0.0.1:{port}\nserver_name: local\njetstream {{\n  store_dir: \"{}\"\n  max_memory_store: 64MB\n  max_file_store: 4GB\n}}\nauthorization {{\n  users = [ {user} ]\n}}\n",
            store.display()
        );
        write_private(&config, text.as_bytes())?;
        let mut s = LocalServer {
            port,
            dir: dir.to_path_buf(),
            creds,
            config,
            child: None,
        };
        s.restart()?;
        Ok(s)
    }

    pub fn url(&self) -> String {
        format!("nats://127.0.0.1:{}", self.port)
    }

    /// Kills the server at once (SIGKILL), as a crash would.
    pub fn kill(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }

    /// Starts the server again (same port, store and users) and waits until it listens.
    pub fn restart(&mut self) -> std::io::Result<()> {
        self.kill();
        let bin = server_binary().ok_or_else(|| {
            std::io::Error::new(
                std::io::ErrorKind::NotFound,
                "nats-server not found (apt-get install nats-server, or set NATS_SERVER)",
            )
        })?;
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(self.dir.join("nats-server.log"))?;
        let child = Command::new(bin)
            .arg("-c")
            .arg(&self.config)
            .stdin(Stdio::null())
            .stdout(log.try_clone()?)
            .stderr(log)
            .spawn()?;
        self.child = Some(child);
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(20) {
            if TcpStream::connect(("127.0.0.1", self.port)).is_ok() {
                return Ok(());
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        Err(std::io::Error::new(
            std::io::ErrorKind::TimedOut,
            format!(
                "nats-server did not listen on port {} within 20 s",
                self.port
            ),
        ))
    }

    /// The server's resident memory in MiB (Linux), 0 when unknown.
    pub fn rss_mib(&self) -> f64 {
        self.child
            .as_ref()
            .map(|c| rss_mib_of(c.id()))
            .unwrap_or(0.0)
    }
}

impl Drop for LocalServer {
    fn drop(&mut self) {
        self.kill();
    }
}

/// Resident memory of a process in MiB (Linux `/proc`), 0 when unknown.
pub fn rss_mib_of(pid: u32) -> f64 {
    std::fs::read_to_string(format!("/proc/{pid}/statm"))
        .ok()
        .and_then(|s| {
            s.split_whitespace()
                .nth(1)
                .and_then(|v| v.parse::<f64>().ok())
        })
        .map(|pages| pages * 4096.0 / 1048576.0)
        .unwrap_or(0.0)
}

fn free_port() -> std::io::Result<u16> {
    let l = std::net::TcpListener::bind("127.0.0.1:0")?;
    Ok(l.local_addr()?.port())
}

fn write_private(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let mut opts = std::fs::OpenOptions::new();
    opts.create(true).write(true).truncate(true);
    #[cfg(unix)]
    {
        use std::os::unix::fs::OpenOptionsExt;
        opts.mode(0o600);
    }
    let mut f = opts.open(path)?;
    f.write_all(bytes)
}
