//! `panodecomp worker`, and the `--nats` forms of `serve`, `submit`, `status` and `cancel`:
//! the pipelines on NATS JetStream.

use anyhow::Context;
use panodecomp::distributed::coordinator::{self, CoordinatorOptions, JobStatus};
use panodecomp::distributed::worker::{self, WorkerOptions};
use panodecomp::distributed::{connect, Credentials, Delivery, Layout, PoolHandles};
use panodecomp::job::JobState;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// Where the NATS pool is (shared by every `--nats` command).
#[derive(clap::Args, Clone, Debug)]
pub struct NatsConn {
    /// NATS server URL (e.g. nats://10.0.0.1:4222): use the NATS JetStream backend.
    #[arg(long, value_name = "URL")]
    pub nats: Option<String>,
    /// Credentials file: `user:password` or an nkey user seed on its first line.
    #[arg(long, value_name = "FILE")]
    pub creds: Option<PathBuf>,
    /// Pool name: the prefix of its streams and buckets (pools on one NATS never mix jobs).
    #[arg(long = "pool", default_value = "panodecomp")]
    pub pool: String,
    /// Ack wait of the stage consumers in seconds (fixed when a consumer is first created;
    /// workers send heartbeats every third of it).
    #[arg(long, default_value_t = 30.0)]
    pub ack_wait_s: f64,
    /// Deliveries of one work message at most (fixed when a consumer is first created).
    #[arg(long, default_value_t = 5)]
    pub max_deliver: i64,
}

impl NatsConn {
    fn delivery(&self) -> Delivery {
        Delivery {
            ack_wait: Duration::from_secs_f64(self.ack_wait_s.max(0.1)),
            max_deliver: self.max_deliver.max(2),
        }
    }

    async fn open(&self, url: &str, who: &str) -> anyhow::Result<PoolHandles> {
        let creds = self
            .creds
            .as_ref()
            .map(|p| Credentials::from_file(p))
            .transpose()?;
        let client = connect(url, creds.as_ref(), who).await?;
        let layout = Layout::new(&self.pool)?;
        Ok(PoolHandles::open(client, layout, self.delivery()).await?)
    }
}

fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    Ok(tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()?)
}

fn stop_on_signal() -> Arc<AtomicBool> {
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    let _ = ctrlc::set_handler(move || {
        eprintln!("stopping after the messages in hand");
        s.store(true, Ordering::SeqCst);
    });
    stop
}

#[derive(clap::Args)]
pub struct WorkerArgs {
    #[command(flatten)]
    pub conn: NatsConn,
    /// Stage ids to serve, comma-separated (default: every stage of every job).
    #[arg(long, value_delimiter = ',')]
    pub stages: Option<Vec<String>>,
    /// Items computed at once.
    #[arg(long, default_value_t = 1)]
    pub slots: usize,
    /// Most rayon threads one stage may use on this worker (default: as many as the
    /// pipeline's `threads:` asks for).
    #[arg(long)]
    pub max_threads: Option<usize>,
    /// This worker's local cache folder (one per worker process).
    #[arg(long, default_value = ".panodecomp-worker")]
    pub state: PathBuf,
    /// Also serve the trivial kinds of `panodecomp bench` (for `bench --nats`).
    #[arg(long, hide = true)]
    pub bench_kinds: bool,
}

pub fn worker(args: WorkerArgs) -> anyhow::Result<ExitCode> {
    let Some(url) = args.conn.nats.clone() else {
        anyhow::bail!("worker needs --nats URL");
    };
    let rt = runtime()?;
    let pool = rt.block_on(args.conn.open(&url, "panodecomp-worker"))?;
    let mut registry = panodecomp::registry::standard();
    if args.bench_kinds {
        panodecomp::bench::register_trivial(&mut registry)?;
    }
    eprintln!(
        "panodecomp worker on {url} (pool {}), {} slot(s), stages: {}",
        args.conn.pool,
        args.slots,
        args.stages
            .as_ref()
            .map(|s| s.join(","))
            .unwrap_or_else(|| "all".into())
    );
    let summary = worker::run_worker(
        &rt,
        pool,
        WorkerOptions {
            stages: args.stages,
            slots: args.slots,
            max_threads: args.max_threads,
            state: args.state,
            registry,
            stop: stop_on_signal(),
        },
    )?;
    eprintln!(
        "worker stopped: {} computed, {} cached, {} failed, {} dropped",
        summary.computed, summary.cached, summary.failed, summary.dropped
    );
    Ok(ExitCode::SUCCESS)
}

/// `serve --nats`: the pool (feeds jobs, counts events, dead-letters given-up messages)
/// and its HTTP API (token in `STATE/token`, address in `STATE/server.json`).
pub fn serve(
    conn: &NatsConn,
    max_in_flight: u64,
    limits: panodecomp::pool::Limits,
    state: &std::path::Path,
    addr: &str,
    roots: Vec<PathBuf>,
    read_roots: Vec<PathBuf>,
) -> anyhow::Result<ExitCode> {
    let Some(url) = conn.nats.clone() else {
        anyhow::bail!("serve --nats needs a URL");
    };
    let token = panodecomp::pool::load_or_create_token(state)?;
    let rt = runtime()?;
    let stop = stop_on_signal();
    rt.block_on(async {
        let pool = conn.open(&url, "panodecomp-pool").await?;
        let listener = tokio::net::TcpListener::bind(addr)
            .await
            .with_context(|| format!("binding {addr}"))?;
        let local = listener.local_addr()?;
        std::fs::write(
            state.join(panodecomp::pool::SERVER_FILE),
            serde_json::to_vec(
                &serde_json::json!({"addr": local.to_string(), "pid": std::process::id()}),
            )?,
        )?;
        eprintln!(
            "panodecomp pool `{}` on {url}; HTTP API on http://{local}, token in {}",
            conn.pool,
            state.join(panodecomp::pool::TOKEN_FILE).display()
        );
        let api = Arc::new(panodecomp::distributed::http::Api {
            pool: pool.clone(),
            token,
            roots,
            read_roots,
            registry: panodecomp::registry::standard(),
            limits: limits.clone(),
        });
        let http = tokio::spawn(async move {
            axum::serve(listener, panodecomp::distributed::http::router(api)).await
        });
        coordinator::run_coordinator(
            pool,
            CoordinatorOptions {
                max_in_flight,
                limits,
                stop,
            },
        )
        .await?;
        http.abort();
        let _ = std::fs::remove_file(state.join(panodecomp::pool::SERVER_FILE));
        anyhow::Ok(())
    })?;
    Ok(ExitCode::SUCCESS)
}

/// `submit --nats`: puts the job on the pool; with `wait`, follows it to its end.
pub fn submit(
    conn: &NatsConn,
    pipeline: &std::path::Path,
    input: Option<&PathBuf>,
    out: Option<&PathBuf>,
    artifacts: Option<&PathBuf>,
    wait: bool,
) -> anyhow::Result<ExitCode> {
    let Some(url) = conn.nats.clone() else {
        anyhow::bail!("submit --nats needs a URL");
    };
    // Workers on other machines read these paths: make them absolute.
    let abs = |p: &PathBuf| std::path::absolute(p).with_context(|| p.display().to_string());
    let input = input.map(abs).transpose()?;
    let out = out.map(abs).transpose()?;
    let (mut p, yaml) = match super::run::load_pipeline(pipeline, input.as_ref(), out.as_ref()) {
        Ok(p) => p,
        Err(code) => return Ok(code),
    };
    p.sink.dir = std::path::absolute(&p.sink.dir)?;
    let artifacts = match artifacts {
        Some(a) => abs(a)?,
        None => {
            let mut name = p.sink.dir.file_name().unwrap_or_default().to_os_string();
            name.push(".artifacts");
            p.sink.dir.with_file_name(name)
        }
    };
    let rt = runtime()?;
    rt.block_on(async {
        let pool = conn.open(&url, "panodecomp-submit").await?;
        let (id, already) = coordinator::submit_job(&pool, p, yaml, artifacts).await?;
        if already {
            eprintln!("job {id} is already running on pool `{}`", conn.pool);
        }
        println!("{id}");
        if !wait {
            return Ok(ExitCode::SUCCESS);
        }
        loop {
            tokio::time::sleep(Duration::from_millis(200)).await;
            let Some(s) = coordinator::job_status(&pool, &id).await? else {
                anyhow::bail!("job {id} disappeared");
            };
            if !s.state.resumable() {
                print_status(&s);
                return Ok(exit_code(&s));
            }
        }
    })
}

fn exit_code(s: &JobStatus) -> ExitCode {
    match s.state {
        JobState::Done => ExitCode::SUCCESS,
        JobState::DoneWithFailures => ExitCode::from(3),
        _ => ExitCode::from(1),
    }
}

fn print_status(s: &JobStatus) {
    println!(
        "{} {:?}: {} done, {} failed, {} skipped; feed {} of {}{}",
        s.id,
        s.state,
        s.done,
        s.failed,
        s.skipped,
        s.settled,
        s.fed,
        if s.source_done { "" } else { "+" }
    );
    for (stage, n) in &s.pending {
        println!("  {stage:<16} waiting {n}");
    }
    for d in &s.dead_letters {
        println!("  failed: {}", d.error);
    }
    if let Some(e) = &s.error {
        println!("  error: {e}");
    }
}

/// `status --nats [JOB] [--json]`.
pub fn status(conn: &NatsConn, job: Option<&str>, json: bool) -> anyhow::Result<ExitCode> {
    let Some(url) = conn.nats.clone() else {
        anyhow::bail!("status --nats needs a URL");
    };
    let rt = runtime()?;
    rt.block_on(async {
        let pool = conn.open(&url, "panodecomp-status").await?;
        let ids: Vec<String> = match job {
            Some(j) => vec![j.to_string()],
            None => pool
                .jobs()
                .await?
                .into_iter()
                .map(|j| j.record.id)
                .collect(),
        };
        let mut all = Vec::new();
        for id in &ids {
            match coordinator::job_status(&pool, id).await? {
                Some(s) => all.push(s),
                None => {
                    eprintln!("no job {id} on pool `{}`", conn.pool);
                    return Ok(ExitCode::from(2));
                }
            }
        }
        if json {
            let v = if job.is_some() {
                serde_json::to_value(&all[0])?
            } else {
                serde_json::to_value(&all)?
            };
            println!("{}", serde_json::to_string_pretty(&v)?);
        } else {
            all.iter().for_each(print_status);
        }
        Ok(ExitCode::SUCCESS)
    })
}

/// `cancel --nats JOB`.
pub fn cancel(conn: &NatsConn, job: &str) -> anyhow::Result<ExitCode> {
    let Some(url) = conn.nats.clone() else {
        anyhow::bail!("cancel --nats needs a URL");
    };
    let rt = runtime()?;
    rt.block_on(async {
        let pool = conn.open(&url, "panodecomp-cancel").await?;
        if coordinator::cancel_job(&pool, job).await? {
            eprintln!("job {job} cancelled");
            Ok(ExitCode::SUCCESS)
        } else {
            eprintln!("no job {job} on pool `{}`", conn.pool);
            Ok(ExitCode::from(2))
        }
    })
}

#[derive(clap::Args)]
pub struct CancelArgs {
    pub job: String,
    /// The HTTP pool's state folder (without --nats).
    #[arg(long, default_value = super::run::DEFAULT_STATE)]
    pub state: PathBuf,
    #[command(flatten)]
    pub conn: NatsConn,
}

pub fn cancel_command(args: CancelArgs) -> anyhow::Result<ExitCode> {
    if args.conn.nats.is_some() {
        cancel(&args.conn, &args.job)
    } else {
        super::pool::remote_cancel(&args.state, &args.job)
    }
}
