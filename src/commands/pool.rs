//! `panodecomp serve`, `submit` and `status --server`: the worker pool and its clients.

use anyhow::{bail, Context};
use panodecomp::pool::{self, Pool, SubmitRequest, SERVER_FILE, TOKEN_FILE};
use panodecomp::store::Store;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

#[derive(clap::Args)]
pub struct ServeArgs {
    /// State folder (jobs, ledger, cache, token).
    #[arg(long, default_value = super::run::DEFAULT_STATE)]
    pub state: PathBuf,
    /// A folder submitted pipelines may read from and write to (repeatable; default: the
    /// current directory).
    #[arg(long = "root")]
    pub roots: Vec<PathBuf>,
    /// A folder whose files stage parameters (model weights, textures) may read
    /// (repeatable; default: `models` in the current directory, when it exists).
    #[arg(long = "models")]
    pub models: Vec<PathBuf>,
    /// Address to listen on (loopback only by default; port 0 picks a free port).
    #[arg(long, default_value = "127.0.0.1:7878")]
    pub addr: String,
    /// Worker slots shared by all jobs (default: the number of cores).
    #[arg(long)]
    pub workers: Option<usize>,
    /// Most workers one stage of a submitted pipeline may ask for.
    #[arg(long, default_value_t = pool::Limits::default().max_workers)]
    pub max_workers: usize,
    /// Most rayon threads one stage worker may ask for.
    #[arg(long, default_value_t = pool::Limits::default().max_threads)]
    pub max_threads: usize,
    /// Largest working height (synthetic scenes included) a submission may ask for.
    #[arg(long, default_value_t = pool::Limits::default().max_height)]
    pub max_height: usize,
    /// Most jobs running or queued at once; more submissions get 429.
    #[arg(long, default_value_t = pool::Limits::default().max_jobs)]
    pub max_jobs: usize,
    /// With --nats: items of one job in flight at most (fed but not ended) [default: 4096].
    /// Refused without --nats (the one-machine pool bounds its queues itself).
    #[arg(long)]
    pub max_in_flight: Option<u64>,
    #[command(flatten)]
    pub nats: super::nats::NatsConn,
}

#[derive(clap::Args)]
pub struct SubmitArgs {
    pub pipeline: PathBuf,
    /// The pool's state folder (holds its address and token).
    #[arg(long, default_value = super::run::DEFAULT_STATE)]
    pub state: PathBuf,
    #[arg(long)]
    pub input: Option<PathBuf>,
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// With --nats: the shared artifact folder every worker mounts (default: beside the
    /// output folder, `OUT.artifacts`).
    #[arg(long)]
    pub artifacts: Option<PathBuf>,
    /// With --nats: wait for the job's end and exit with its code (0 done, 3 failures).
    #[arg(long)]
    pub wait: bool,
    #[command(flatten)]
    pub nats: super::nats::NatsConn,
}

#[derive(serde::Serialize, serde::Deserialize)]
struct ServerInfo {
    addr: String,
    pid: u32,
}

/// The canonical forms of `dirs`, or of `default` when none are given.
fn canonical_dirs(
    dirs: &[PathBuf],
    default: Option<&Path>,
    what: &str,
) -> anyhow::Result<Vec<PathBuf>> {
    let given: Vec<&Path> = if dirs.is_empty() {
        default.into_iter().collect()
    } else {
        dirs.iter().map(PathBuf::as_path).collect()
    };
    given
        .into_iter()
        .map(|d| {
            d.canonicalize()
                .with_context(|| format!("{what} {}", d.display()))
        })
        .collect()
}

pub fn serve(args: ServeArgs) -> anyhow::Result<ExitCode> {
    let limits = pool::Limits {
        max_workers: args.max_workers.max(1),
        max_threads: args.max_threads.max(1),
        max_height: args.max_height.max(16),
        max_jobs: args.max_jobs.max(1),
    };
    if args.nats.nats.is_some() {
        if let Some(n) = args.workers {
            bail!(
                "serve --nats computes nothing itself, so --workers {n} has no meaning there: start `panodecomp worker --nats URL --slots N` processes instead"
            );
        }
        std::fs::create_dir_all(&args.state)
            .with_context(|| format!("creating state {}", args.state.display()))?;
        let roots = canonical_dirs(&args.roots, Some(Path::new(".")), "data root")?;
        let models_default = Path::new("models");
        let read_roots = canonical_dirs(
            &args.models,
            models_default.is_dir().then_some(models_default),
            "models folder",
        )?;
        return super::nats::serve(
            &args.nats,
            args.max_in_flight.unwrap_or(4096),
            limits,
            &args.state,
            &args.addr,
            roots,
            read_roots,
        );
    }
    let store = Store::open(&args.state)
        .with_context(|| format!("opening state {}", args.state.display()))?;
    let roots = canonical_dirs(&args.roots, Some(Path::new(".")), "data root")?;
    let workers = args.workers.unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(2)
    });
    let handle = metrics_exporter_prometheus::PrometheusBuilder::new()
        .install_recorder()
        .ok();
    // The default models folder is optional: a pool may serve pipelines without models.
    let models_default = Path::new("models");
    let read_roots = canonical_dirs(
        &args.models,
        models_default.is_dir().then_some(models_default),
        "models folder",
    )?;
    if args.max_in_flight.is_some() {
        bail!("--max-in-flight applies to serve --nats only (the one-machine pool bounds its queues itself)");
    }
    let pool = Pool::new(store, roots.clone(), read_roots, workers, limits, handle)?;
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?;
    let state = args.state.clone();
    rt.block_on(async move {
        let listener = tokio::net::TcpListener::bind(&args.addr).await.with_context(|| format!("binding {}", args.addr))?;
        let addr = listener.local_addr()?;
        let info = ServerInfo {
            addr: addr.to_string(),
            pid: std::process::id(),
        };
        std::fs::write(state.join(SERVER_FILE), serde_json::to_vec(&info)?)?;
        eprintln!(
            "panodecomp pool listening on http://{addr} with {workers} worker slots; data roots: {}; token in {}",
            roots.iter().map(|r| r.display().to_string()).collect::<Vec<_>>().join(", "),
            state.join(TOKEN_FILE).display()
        );
        pool.resume_all();
        let p2 = pool.clone();
        let stopping = Arc::new(AtomicBool::new(false));
        let shutdown = async move {
            let _ = tokio::signal::ctrl_c().await;
            stopping.store(true, Ordering::SeqCst);
            eprintln!("stopping the pool: jobs will resume at the next start");
            p2.stop_all();
        };
        axum::serve(listener, pool::router(pool.clone())).with_graceful_shutdown(shutdown).await?;
        let p3 = pool.clone();
        tokio::task::spawn_blocking(move || p3.wait_idle()).await?;
        let _ = std::fs::remove_file(state.join(SERVER_FILE));
        anyhow::Ok(())
    })?;
    Ok(ExitCode::SUCCESS)
}

/// The address and token of the pool owning a state folder.
fn connection(state: &Path) -> anyhow::Result<(String, String)> {
    let info: ServerInfo =
        serde_json::from_slice(&std::fs::read(state.join(SERVER_FILE)).with_context(|| {
            format!(
                "no running pool found in {} (start one with `panodecomp serve`)",
                state.display()
            )
        })?)?;
    let token = std::fs::read_to_string(state.join(TOKEN_FILE))
        .with_context(|| format!("reading the pool token in {}", state.display()))?;
    Ok((format!("http://{}", info.addr), token.trim().to_string()))
}

fn call(
    req: ureq::Request,
    token: &str,
    body: Option<serde_json::Value>,
) -> anyhow::Result<(u16, serde_json::Value)> {
    let req = req.set("Authorization", &format!("Bearer {token}"));
    let resp = match body {
        Some(b) => req.send_json(b),
        None => req.call(),
    };
    let resp = match resp {
        Ok(r) => r,
        Err(ureq::Error::Status(_, r)) => r,
        Err(e) => bail!("cannot reach the pool: {e}"),
    };
    let code = resp.status();
    let text = resp.into_string()?;
    let v = serde_json::from_str(&text).unwrap_or(serde_json::Value::String(text));
    Ok((code, v))
}

pub fn submit(args: SubmitArgs) -> anyhow::Result<ExitCode> {
    if args.nats.nats.is_some() {
        return super::nats::submit(
            &args.nats,
            &args.pipeline,
            args.input.as_ref(),
            args.out.as_ref(),
            args.artifacts.as_ref(),
            args.wait,
        );
    }
    let (base, token) = connection(&args.state)?;
    let yaml = std::fs::read_to_string(&args.pipeline)
        .with_context(|| format!("reading {}", args.pipeline.display()))?;
    let abs = |p: &PathBuf| std::path::absolute(p).map(|p| p.display().to_string()).ok();
    let req = SubmitRequest {
        pipeline_yaml: yaml,
        file: Some(args.pipeline.display().to_string()),
        input: args.input.as_ref().and_then(abs),
        out: args.out.as_ref().and_then(abs),
    };
    let (code, v) = call(
        ureq::post(&format!("{base}/jobs")),
        &token,
        Some(serde_json::to_value(req)?),
    )?;
    match code {
        201 => {
            println!("{}", v["id"].as_str().unwrap_or_default());
            Ok(ExitCode::SUCCESS)
        }
        422 | 403 => {
            eprintln!("{}", v["error"].as_str().unwrap_or(&v.to_string()));
            Ok(ExitCode::from(2))
        }
        _ => bail!("pool answered {code}: {v}"),
    }
}

pub fn remote_status(state: &Path, job: Option<&str>, json: bool) -> anyhow::Result<ExitCode> {
    let (base, token) = connection(state)?;
    let url = match job {
        Some(j) => format!("{base}/jobs/{j}"),
        None => format!("{base}/jobs"),
    };
    let (code, v) = call(ureq::get(&url), &token, None)?;
    if code != 200 {
        eprintln!("pool answered {code}: {v}");
        return Ok(ExitCode::from(if code == 404 { 2 } else { 1 }));
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(ExitCode::SUCCESS);
    }
    let jobs = if v.is_array() {
        v.as_array().cloned().unwrap_or_default()
    } else {
        vec![v]
    };
    for j in jobs {
        println!("{} {}", j["id"].as_str().unwrap_or("?"), j["state"]);
        if let Some(stages) = j["progress"]["stages"].as_array() {
            for s in stages {
                println!(
                    "  {:<14} queued {} active {} done {} cached {} failed {}",
                    s["stage"].as_str().unwrap_or("?"),
                    s["queued"],
                    s["active"],
                    s["done"],
                    s["cached"],
                    s["failed"]
                );
            }
        }
        for f in j["failed_items"].as_array().cloned().unwrap_or_default() {
            println!("  failed: {}", f["error"].as_str().unwrap_or("?"));
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// `cancel JOB`: cancels a job of the running pool.
pub fn remote_cancel(state: &Path, job: &str) -> anyhow::Result<ExitCode> {
    let (base, token) = connection(state)?;
    let (code, v) = call(
        ureq::post(&format!("{base}/jobs/{job}/cancel")),
        &token,
        None,
    )?;
    match code {
        200 | 202 | 204 => {
            eprintln!("job {job} cancelled");
            Ok(ExitCode::SUCCESS)
        }
        404 => {
            eprintln!("no job {job}");
            Ok(ExitCode::from(2))
        }
        _ => bail!("pool answered {code}: {v}"),
    }
}
