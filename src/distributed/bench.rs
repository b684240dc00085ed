//! `panodecomp bench --nats`: throughput of the NATS backend with 1, 2, 4, 8 worker
//! processes on this machine, against a nats-server it starts itself ([`LocalServer`]):
//! the benchmark's trivial pipeline (the backend's own cost per item and stage, compared
//! with the in-process engine on the same pipeline) and the real main pipeline
//! (`pipelines/decompose.yaml` on its synthetic source). Optionally a long manifest run
//! samples the memory of every process (nats-server, pool, workers).

use super::coordinator::{cancel_job, job_status, submit_job};
use super::server::{rss_mib_of, LocalServer};
use super::{connect, Credentials, Delivery, Layout, PoolHandles};
use crate::job::JobState;
use crate::pipeline::{Pipeline, SourceSpec, SynthSource};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// What to measure.
pub struct NatsBenchOptions {
    /// The panodecomp binary (workers and the pool run as processes of it).
    pub bin: PathBuf,
    pub scratch: PathBuf,
    /// Items through the trivial pipeline per worker count.
    pub items: u64,
    /// Synthetic scenes through the main pipeline per worker count (0 skips it).
    pub real_items: u64,
    /// The main pipeline file.
    pub real_pipeline: PathBuf,
    pub workers: Vec<usize>,
    /// The memory run (skipped when `None`).
    pub memory: Option<MemoryRun>,
}

/// A long manifest through the trivial pipeline, sampling the resident memory of every
/// process (nats-server, the pool, each worker).
#[derive(Clone, Debug)]
pub struct MemoryRun {
    /// Items of the manifest.
    pub items: u64,
    /// Worker processes, and slots of each.
    pub workers: usize,
    pub slots: usize,
    /// Stop (cancel the job) after this long, when it has not ended by then.
    pub limit: Option<Duration>,
    /// Items settled before memory counts as warmed up (the reference sample).
    pub warmup_items: u64,
    /// Time between samples.
    pub every: Duration,
}

#[derive(Debug, Serialize)]
pub struct NatsRow {
    pub case: String,
    pub workers: usize,
    pub items: u64,
    pub stages: usize,
    pub seconds: f64,
    pub items_per_s: f64,
    /// Wall time per item and stage (trivial stages: the backend's cost).
    pub ms_per_item_per_stage: f64,
}

/// One process's resident memory over the memory run.
#[derive(Debug, Serialize)]
pub struct ProcessMemory {
    pub process: String,
    /// RSS at the warm-up sample.
    pub warm_mib: f64,
    /// Highest RSS after warm-up.
    pub max_mib: f64,
    /// RSS at the last sample.
    pub end_mib: f64,
    pub growth_after_warmup_mib: f64,
    /// Least-squares slope of RSS over items settled after warm-up.
    pub mib_per_100k_items: f64,
}

/// One memory sample: seconds since submission, items settled, RSS (MiB) per process, and
/// the records the server holds for the pool (from its stream info).
#[derive(Debug, Serialize)]
pub struct MemorySample {
    pub seconds: f64,
    pub settled: u64,
    pub rss_mib: Vec<f64>,
    /// Messages in the ledger bucket's stream (item records in flight).
    pub ledger_keys: u64,
    /// Messages in the settle map's bucket (its chunks).
    pub settled_keys: u64,
    /// Messages waiting or in progress in the work stream.
    pub work_messages: u64,
}

#[derive(Debug, Serialize)]
pub struct NatsMemory {
    /// Items of the manifest.
    pub items: u64,
    /// Items that ended before the job finished or the time limit stopped it.
    pub settled: u64,
    /// Whether the whole manifest went through (else the time limit stopped it).
    pub finished: bool,
    pub workers: usize,
    pub slots: usize,
    pub seconds: f64,
    pub items_per_s: f64,
    /// Items settled at the warm-up sample.
    pub warmup_items: u64,
    /// The most item records the ledger bucket held at a sample (bounded by the items in
    /// flight), and what it held at the end.
    pub max_ledger_keys: u64,
    pub end_ledger_keys: u64,
    /// Chunks of the settle map at the end.
    pub settled_keys: u64,
    pub processes: Vec<ProcessMemory>,
    pub samples: Vec<MemorySample>,
}

#[derive(Debug, Serialize)]
pub struct NatsBenchReport {
    /// The in-process engine on the same trivial pipeline and item count.
    pub in_process_items_per_s: f64,
    pub in_process_ms_per_item_per_stage: f64,
    pub rows: Vec<NatsRow>,
    pub memory: Option<NatsMemory>,
}

struct Procs(Vec<(String, Child)>);

impl Drop for Procs {
    fn drop(&mut self) {
        for (_, c) in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn spawn(bin: &Path, args: &[String], log: &Path) -> std::io::Result<Child> {
    let log = std::fs::File::create(log)?;
    Command::new(bin)
        .args(args)
        .env("RUST_LOG", "warn")
        .env("RAYON_NUM_THREADS", "1")
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()
}

type BoxError = Box<dyn std::error::Error>;

/// One job on a fresh server with `workers` worker processes of `slots` slots; returns its
/// wall time and, with `memory`, the memory figures of every process.
fn run_case(
    o: &NatsBenchOptions,
    name: &str,
    pipeline: Pipeline,
    (workers, slots): (usize, usize),
    memory: Option<&MemoryRun>,
) -> Result<(f64, Option<NatsMemory>), BoxError> {
    let dir = o.scratch.join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)?;
    let server = LocalServer::start(&dir.join("nats"))?;
    let conn = vec![
        "--nats".to_string(),
        server.url(),
        "--creds".into(),
        server.creds.display().to_string(),
        "--pool".into(),
        "bench".into(),
    ];
    let mut procs = Procs(Vec::new());
    let mut args = vec!["serve".to_string()];
    args.extend(conn.clone());
    args.extend([
        "--state".into(),
        dir.join("pool-state").display().to_string(),
        "--addr".into(),
        "127.0.0.1:0".into(),
        "--root".into(),
        dir.display().to_string(),
    ]);
    procs
        .0
        .push(("pool".into(), spawn(&o.bin, &args, &dir.join("pool.log"))?));
    for k in 0..workers {
        let mut args = vec!["worker".to_string(), "--bench-kinds".into()];
        args.extend(conn.clone());
        args.extend([
            "--slots".into(),
            slots.to_string(),
            "--state".into(),
            dir.join(format!("cache-{k}")).display().to_string(),
        ]);
        let log = dir.join(format!("worker-{k}.log"));
        procs
            .0
            .push((format!("worker-{k}"), spawn(&o.bin, &args, &log)?));
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(1)
        .enable_all()
        .build()?;
    let creds = Credentials::from_file(&server.creds)?;
    let pool = rt.block_on(async {
        let client = connect(&server.url(), Some(&creds), "bench").await?;
        PoolHandles::open(client, Layout::new("bench")?, Delivery::default()).await
    })?;
    let yaml = String::new();
    let artifacts = dir.join("artifacts");
    let t0 = Instant::now();
    let (id, _) = rt.block_on(submit_job(&pool, pipeline, yaml, artifacts))?;
    let mut samples: Vec<MemorySample> = Vec::new();
    let mut next_sample = Duration::ZERO;
    // The job record alone (one KV read) is polled: a full status lists the dead letters
    // and counts the waiting work, which would load the server being measured.
    let poll = Duration::from_millis(if memory.is_some() { 500 } else { 20 });
    let (settled, finished) = loop {
        std::thread::sleep(poll);
        let Some(s) = rt.block_on(pool.job(&id))? else {
            return Err("job disappeared".into());
        };
        if let Some(m) = memory {
            if t0.elapsed() >= next_sample {
                let mut rss = vec![server.rss_mib()];
                rss.extend(procs.0.iter().map(|(_, c)| rss_mib_of(c.id())));
                let (ledger_keys, settled_keys, work_messages) = rt.block_on(server_records(&pool));
                samples.push(MemorySample {
                    seconds: t0.elapsed().as_secs_f64(),
                    settled: s.settled,
                    rss_mib: rss,
                    ledger_keys,
                    settled_keys,
                    work_messages,
                });
                next_sample += m.every;
            }
            if m.limit.is_some_and(|l| t0.elapsed() >= l) {
                rt.block_on(cancel_job(&pool, &id))?;
                break (s.settled, false);
            }
        }
        if !s.record.state.resumable() {
            if s.record.state != JobState::Done {
                let status = rt.block_on(job_status(&pool, &id))?;
                return Err(format!("bench job ended {:?}: {status:?}", s.record.state).into());
            }
            break (s.settled, true);
        }
        if memory.is_none() && t0.elapsed() > Duration::from_secs(3600) {
            return Err("bench job did not finish within an hour".into());
        }
    };
    let secs = t0.elapsed().as_secs_f64();
    if memory.is_some() {
        // The end's records (the pool purges the last items' records after their events).
        std::thread::sleep(Duration::from_secs(2));
        let (ledger_keys, settled_keys, work_messages) = rt.block_on(server_records(&pool));
        samples.push(MemorySample {
            seconds: t0.elapsed().as_secs_f64(),
            settled,
            rss_mib: std::iter::once(server.rss_mib())
                .chain(procs.0.iter().map(|(_, c)| rss_mib_of(c.id())))
                .collect(),
            ledger_keys,
            settled_keys,
            work_messages,
        });
    }
    let memory = memory.map(|m| {
        let mut names = vec!["nats-server".to_string()];
        names.extend(procs.0.iter().map(|(n, _)| n.clone()));
        memory_figures(m, names, samples, settled, finished, secs)
    });
    drop(procs);
    drop(server);
    if memory.is_none() {
        // (A memory run's folder holds an artifact file per item and stage: the caller
        // removes the scratch folder after printing the report.)
        let _ = std::fs::remove_dir_all(&dir);
    }
    Ok((secs, memory))
}

/// Messages of the pool's ledger bucket, settle map bucket and work stream (0 when the
/// server does not answer).
async fn server_records(pool: &PoolHandles) -> (u64, u64, u64) {
    let count = |name: String| async move {
        match pool.js.get_stream(name).await {
            Ok(s) => s.get_info().await.map(|i| i.state.messages).unwrap_or(0),
            Err(_) => 0,
        }
    };
    (
        count(format!("KV_{}", pool.layout.ledger_bucket())).await,
        count(format!("KV_{}", pool.layout.settled_bucket())).await,
        count(pool.layout.work_stream()).await,
    )
}

/// Memory figures of every process from the samples of a run.
fn memory_figures(
    m: &MemoryRun,
    names: Vec<String>,
    samples: Vec<MemorySample>,
    settled: u64,
    finished: bool,
    secs: f64,
) -> NatsMemory {
    let warm_at = samples
        .iter()
        .position(|s| s.settled >= m.warmup_items)
        .unwrap_or(samples.len().saturating_sub(1));
    let after = samples.get(warm_at..).unwrap_or_default();
    let processes = names
        .into_iter()
        .enumerate()
        .map(|(k, process)| {
            let rss = |s: &MemorySample| s.rss_mib.get(k).copied().unwrap_or(0.0);
            let warm = after.first().map(rss).unwrap_or(0.0);
            let max = after.iter().map(rss).fold(warm, f64::max);
            let points: Vec<(f64, f64)> =
                after.iter().map(|s| (s.settled as f64, rss(s))).collect();
            ProcessMemory {
                process,
                warm_mib: warm,
                max_mib: max,
                end_mib: after.last().map(rss).unwrap_or(0.0),
                growth_after_warmup_mib: max - warm,
                mib_per_100k_items: slope(&points) * 1e5,
            }
        })
        .collect();
    NatsMemory {
        items: m.items,
        settled,
        finished,
        workers: m.workers,
        slots: m.slots,
        seconds: secs,
        items_per_s: settled as f64 / secs.max(1e-9),
        warmup_items: after.first().map(|s| s.settled).unwrap_or(0),
        max_ledger_keys: samples.iter().map(|s| s.ledger_keys).max().unwrap_or(0),
        end_ledger_keys: samples.last().map(|s| s.ledger_keys).unwrap_or(0),
        settled_keys: samples.last().map(|s| s.settled_keys).unwrap_or(0),
        processes,
        samples,
    }
}

/// Least-squares slope of `y` over `x` (0 with fewer than two distinct `x`).
fn slope(points: &[(f64, f64)]) -> f64 {
    let n = points.len() as f64;
    if n < 2.0 {
        return 0.0;
    }
    let (mx, my) = points
        .iter()
        .fold((0.0, 0.0), |(a, b), (x, y)| (a + x / n, b + y / n));
    let (sxy, sxx) = points.iter().fold((0.0, 0.0), |(a, b), (x, y)| {
        (a + (x - mx) * (y - my), b + (x - mx) * (x - mx))
    });
    if sxx > 0.0 {
        sxy / sxx
    } else {
        0.0
    }
}

/// Runs the benchmark.
pub fn run_nats_bench(o: &NatsBenchOptions) -> Result<NatsBenchReport, BoxError> {
    std::fs::create_dir_all(&o.scratch)?;
    let manifest = o.scratch.join("trivial.txt");
    crate::bench::write_manifest(&manifest, o.items)?;
    let inproc = crate::bench::run_bench(
        &o.scratch.join("in-process"),
        o.items,
        0,
        0,
        &o.real_pipeline,
    )?;
    let mut rows = Vec::new();
    for &w in &o.workers {
        let p = crate::bench::trivial_pipeline(&manifest, &o.scratch.join(format!("out-t{w}")));
        let stages = p.stages.len();
        let (secs, _) = run_case(o, &format!("trivial-{w}"), p, (w, 1), None)?;
        rows.push(NatsRow {
            case: "trivial stages (ingest + 3)".into(),
            workers: w,
            items: o.items,
            stages,
            seconds: secs,
            items_per_s: o.items as f64 / secs,
            ms_per_item_per_stage: secs * 1e3 / (o.items as f64 * stages as f64),
        });
    }
    if o.real_items > 0 {
        let registry = crate::registry::standard();
        let (mut p, _) =
            Pipeline::load(&o.real_pipeline, &registry).map_err(|e| format!("{}", e))?;
        p.source = SourceSpec::Synth(SynthSource {
            count: o.real_items,
            seed: 7,
            first: 0,
        });
        for &w in &o.workers {
            let mut p = p.clone();
            p.sink.dir = o.scratch.join(format!("out-real-{w}"));
            p.sink.stages = Some(vec![]);
            let stages = p.stages.len();
            let (secs, _) = run_case(o, &format!("real-{w}"), p, (w, 1), None)?;
            rows.push(NatsRow {
                case: format!("main pipeline ({})", o.real_pipeline.display()),
                workers: w,
                items: o.real_items,
                stages,
                seconds: secs,
                items_per_s: o.real_items as f64 / secs,
                ms_per_item_per_stage: secs * 1e3 / (o.real_items as f64 * stages as f64),
            });
        }
    }
    let memory = match &o.memory {
        Some(m) => {
            let manifest = o.scratch.join("memory.txt");
            crate::bench::write_manifest(&manifest, m.items)?;
            let p = crate::bench::trivial_pipeline(&manifest, &o.scratch.join("out-mem"));
            run_case(o, "memory", p, (m.workers, m.slots), Some(m))?.1
        }
        None => None,
    };
    Ok(NatsBenchReport {
        in_process_items_per_s: inproc.trivial.items_per_s,
        in_process_ms_per_item_per_stage: inproc.trivial.overhead_ms_per_item_per_stage,
        rows,
        memory,
    })
}
