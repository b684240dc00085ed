//! `panodecomp run`, `validate`, `status` and `cache`: jobs in-process against a state folder.

use anyhow::Context;
use panodecomp::job::{self, JobRecord, JobState};
use panodecomp::pipeline::Pipeline;
use panodecomp::runtime::{fair::FairShare, progress::JobProgress};
use panodecomp::store::Store;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;

/// Default state folder.
pub const DEFAULT_STATE: &str = ".panodecomp";

#[derive(clap::Args)]
pub struct RunArgs {
    /// Pipeline file.
    pub pipeline: PathBuf,
    /// Use this directory of images as the source instead of the pipeline's.
    #[arg(long)]
    pub input: Option<PathBuf>,
    /// Write outputs here instead of the sink's folder (one folder per item).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// State folder (sled database and artifacts).
    #[arg(long, default_value = DEFAULT_STATE)]
    pub state: PathBuf,
    /// Progress display: auto (a terminal only), always, never.
    #[arg(long, default_value = "auto")]
    pub progress: String,
}

#[derive(clap::Args)]
pub struct ValidateArgs {
    pub pipeline: PathBuf,
}

#[derive(clap::Args)]
pub struct StatusArgs {
    /// A job id (default: list the jobs).
    pub job: Option<String>,
    #[arg(long, default_value = DEFAULT_STATE)]
    pub state: PathBuf,
    /// Machine-readable output.
    #[arg(long)]
    pub json: bool,
    /// Ask a running pool instead of opening the state folder.
    #[arg(long)]
    pub server: bool,
    #[command(flatten)]
    pub nats: crate::commands::nats::NatsConn,
}

#[derive(clap::Args)]
pub struct CacheArgs {
    #[command(subcommand)]
    pub what: CacheWhat,
    #[arg(long, default_value = DEFAULT_STATE, global = true)]
    pub state: PathBuf,
}

#[derive(clap::Subcommand)]
pub enum CacheWhat {
    /// Counts and sizes of the cache and ledger.
    Stats,
    /// Remove artifacts no ledger refers to, unreferenced blobs and crash leftovers.
    Gc,
}

/// Loads a pipeline, applying `--input` / `--out`; validation errors exit with code 2.
pub fn load_pipeline(
    path: &std::path::Path,
    input: Option<&PathBuf>,
    out: Option<&PathBuf>,
) -> Result<(Pipeline, String), ExitCode> {
    let registry = panodecomp::registry::standard();
    let (mut p, yaml) = match Pipeline::load(path, &registry) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("{e}");
            return Err(ExitCode::from(2));
        }
    };
    if let Some(i) = input {
        if !i.is_dir() {
            eprintln!("--input {}: not a directory", i.display());
            return Err(ExitCode::from(2));
        }
        if let Err(e) = p.set_input_dir(i.clone(), &registry) {
            eprintln!("{}: --input: {e}", path.display());
            return Err(ExitCode::from(2));
        }
    }
    if let Some(o) = out {
        p.sink.dir = o.clone();
    }
    Ok((p, yaml))
}

pub fn validate(args: ValidateArgs) -> anyhow::Result<ExitCode> {
    let (p, _) = match load_pipeline(&args.pipeline, None, None) {
        Ok(p) => p,
        Err(code) => return Ok(code),
    };
    println!(
        "{}: ok: pipeline `{}`, job {}",
        args.pipeline.display(),
        p.name,
        job::job_id(&p)
    );
    for s in &p.stages {
        println!(
            "  {:<16} kind {:<14} workers {} threads {} inputs [{}]",
            s.id,
            s.kind,
            s.workers,
            s.threads,
            s.inputs.join(", ")
        );
    }
    Ok(ExitCode::SUCCESS)
}

pub fn run(args: RunArgs) -> anyhow::Result<ExitCode> {
    let (pipeline, yaml) =
        match load_pipeline(&args.pipeline, args.input.as_ref(), args.out.as_ref()) {
            Ok(p) => p,
            Err(code) => return Ok(code),
        };
    let store = Store::open(&args.state)
        .with_context(|| format!("opening state {}", args.state.display()))?;
    let registry = panodecomp::registry::standard();
    let mut record = JobRecord::new(pipeline, yaml);
    if let Some(old) = store.get_job::<JobRecord>(&record.id)? {
        record.created_ms = old.created_ms;
        tracing::info!(job = %record.id, state = ?old.state, "resuming job");
    }
    let stop = Arc::new(AtomicBool::new(false));
    install_ctrlc(stop.clone());
    let progress = JobProgress::new();
    let workers: usize = record.pipeline.stages.iter().map(|s| s.workers).sum();
    let display = crate::commands::progress_display::start(progress.clone(), &args.progress);
    let result = job::run(
        &store,
        &registry,
        &mut record,
        stop.clone(),
        FairShare::new(workers),
        progress.clone(),
    );
    drop(display);
    let summary = result.with_context(|| format!("job {}", record.id))?;
    let dead = store.dead_letters(&record.id)?;
    eprintln!(
        "job {}: {} done, {} already done, {} failed in this run ({} cached / {} computed stage results) in {:.2}s",
        record.id, summary.done, summary.skipped, summary.failed, summary.cached, summary.computed, summary.elapsed_s
    );
    if record.state == JobState::Interrupted {
        eprintln!(
            "interrupted: run the same command again to resume job {}",
            record.id
        );
        return Ok(ExitCode::from(1));
    }
    if !dead.is_empty() {
        for d in &dead {
            eprintln!("failed: {}", d.error);
        }
        eprintln!("completed with {} failed items", dead.len());
        return Ok(ExitCode::from(3));
    }
    Ok(ExitCode::SUCCESS)
}

fn install_ctrlc(stop: Arc<AtomicBool>) {
    let presses = Arc::new(AtomicUsize::new(0));
    let _ = ctrlc::set_handler(move || {
        if presses.fetch_add(1, Ordering::SeqCst) == 0 {
            eprintln!("\nstopping: finishing in-flight items (Ctrl-C again to abort now)");
            stop.store(true, Ordering::SeqCst);
        } else {
            std::process::exit(130);
        }
    });
}

pub fn status(args: StatusArgs) -> anyhow::Result<ExitCode> {
    if args.nats.nats.is_some() {
        return crate::commands::nats::status(&args.nats, args.job.as_deref(), args.json);
    }
    if args.server {
        return crate::commands::pool::remote_status(&args.state, args.job.as_deref(), args.json);
    }
    let Some(store) = open_existing(&args.state)? else {
        return Ok(ExitCode::from(2));
    };
    match &args.job {
        None => {
            let jobs: Vec<JobRecord> = store.jobs()?;
            if args.json {
                println!("{}", serde_json::to_string_pretty(&jobs_json(&jobs))?);
            } else {
                for j in jobs {
                    println!("{:<40} {:?}", j.id, j.state);
                }
            }
        }
        Some(id) => {
            let Some(job) = store.get_job::<JobRecord>(id)? else {
                eprintln!("no job `{id}` in {}", args.state.display());
                return Ok(ExitCode::from(2));
            };
            let items = store.job_items(id)?;
            let dead = store.dead_letters(id)?;
            let done = items
                .iter()
                .filter(|(_, l)| l.record.as_ref().is_some_and(|r| r.done))
                .count();
            if args.json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&job_json(&store, &job)?)?
                );
            } else {
                println!("job {} ({}): {:?}", job.id, job.name, job.state);
                println!("  items done: {done}, failed: {}", dead.len());
                for d in &dead {
                    println!(
                        "  failed {} at stage {} after {} attempt(s): {}",
                        d.item, d.stage, d.attempts, d.error
                    );
                }
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}

/// The job list of `status --json`.
pub fn jobs_json(jobs: &[JobRecord]) -> serde_json::Value {
    serde_json::Value::Array(
        jobs.iter()
            .map(|j| serde_json::json!({"id": j.id, "name": j.name, "state": j.state, "summary": j.summary}))
            .collect(),
    )
}

/// One job's ledger as `status JOB --json` prints it: state, counts, dead letters and
/// per-item, per-stage state, attempts, cache hits, latency and error.
pub fn job_json(store: &Store, job: &JobRecord) -> anyhow::Result<serde_json::Value> {
    let items = store.job_items(&job.id)?;
    let dead = store.dead_letters(&job.id)?;
    let done = items
        .iter()
        .filter(|(_, l)| l.record.as_ref().is_some_and(|r| r.done))
        .count();
    let per_item: Vec<_> = items
        .iter()
        .filter_map(|(item, l)| {
            let r = l.record.as_ref()?;
            Some(serde_json::json!({"item": item, "done": r.done, "error": r.error,
                "stages": l.stages.iter().map(|(s, e)| serde_json::json!({"stage": s, "state": e.state, "attempts": e.attempts, "cached": e.cached, "ms": e.duration_ms, "error": e.error})).collect::<Vec<_>>()}))
        })
        .collect();
    Ok(
        serde_json::json!({"id": job.id, "name": job.name, "state": job.state, "done": done, "failed": dead.len(), "summary": job.summary, "dead_letters": dead, "items": per_item}),
    )
}

/// Opens a state folder that must already exist (reading commands never create one).
pub fn open_existing(state: &std::path::Path) -> anyhow::Result<Option<Store>> {
    if !state.join("db").exists() {
        eprintln!("no panodecomp state in {}", state.display());
        return Ok(None);
    }
    Ok(Some(Store::open(state).with_context(|| {
        format!("opening state {}", state.display())
    })?))
}

pub fn cache(args: CacheArgs) -> anyhow::Result<ExitCode> {
    let Some(store) = open_existing(&args.state)? else {
        return Ok(ExitCode::from(2));
    };
    match args.what {
        CacheWhat::Stats => println!("{}", serde_json::to_string_pretty(&store.stats()?)?),
        CacheWhat::Gc => println!("{}", serde_json::to_string_pretty(&store.gc()?)?),
    }
    Ok(ExitCode::SUCCESS)
}
