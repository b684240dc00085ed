//! `panodecomp bench --nats`: throughput of the NATS backend with 1, 2, 4, 8 worker
//! processes on this machine, against a nats-server it starts itself ([`LocalServer`]):
//! the benchmark's trivial pipeline (the backend's own cost per item and stage, compared
//! with the in-process engine on the same pipeline) and the real main pipeline
//! (`pipelines/decompose.yaml` on its synthetic source). Optionally a long manifest run
//! samples the memory of every process (nats-server, pool, workers).

use super::coordinator::{job_status, submit_job};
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
    /// Items of the memory run (0 skips it), with 2 workers.
    pub memory_items: u64,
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

#[derive(Debug, Serialize)]
pub struct ProcessMemory {
    pub process: String,
    /// RSS once 10% of the items ended.
    pub warm_mib: f64,
    pub max_mib: f64,
    pub growth_after_warmup_mib: f64,
}

#[derive(Debug, Serialize)]
pub struct NatsMemory {
    pub items: u64,
    pub seconds: f64,
    pub processes: Vec<ProcessMemory>,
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

/// One job on a fresh server with `workers` worker processes; returns its wall time and,
/// when `sample` is set, the memory samples of every process.
fn run_case(
    o: &NatsBenchOptions,
    name: &str,
    pipeline: Pipeline,
    workers: usize,
    sample: bool,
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
    let total = match &pipeline.source {
        SourceSpec::Synth(s) => s.count,
        _ => 0,
    };
    let yaml = String::new();
    let artifacts = dir.join("artifacts");
    let t0 = Instant::now();
    let (id, _) = rt.block_on(submit_job(&pool, pipeline, yaml, artifacts))?;
    let mut samples: Vec<(f64, Vec<f64>)> = Vec::new();
    let mut next = 0.0;
    loop {
        std::thread::sleep(Duration::from_millis(if sample { 250 } else { 20 }));
        let Some(s) = rt.block_on(job_status(&pool, &id))? else {
            return Err("job disappeared".into());
        };
        if sample {
            let n = if total > 0 { total } else { o.memory_items };
            let f = s.settled as f64 / n.max(1) as f64;
            if f >= next {
                let mut rss = vec![server.rss_mib()];
                rss.extend(procs.0.iter().map(|(_, c)| rss_mib_of(c.id())));
                samples.push((f, rss));
                next += 0.05;
            }
        }
        if !s.state.resumable() {
            if s.state != JobState::Done {
                return Err(format!("bench job ended {:?}: {:?}", s.state, s.dead_letters).into());
            }
            break;
        }
        if t0.elapsed() > Duration::from_secs(3600) {
            return Err("bench job did not finish within an hour".into());
        }
    }
    let secs = t0.elapsed().as_secs_f64();
    let memory = sample.then(|| {
        let mut names = vec!["nats-server".to_string()];
        names.extend(procs.0.iter().map(|(n, _)| n.clone()));
        let processes = names
            .into_iter()
            .enumerate()
            .map(|(k, process)| {
                let warm = samples
                    .iter()
                    .find(|(f, _)| *f >= 0.1)
                    .map(|s| s.1[k])
                    .unwrap_or(0.0);
                let max = samples.iter().map(|s| s.1[k]).fold(warm, f64::max);
                ProcessMemory {
                    process,
                    warm_mib: warm,
                    max_mib: max,
                    growth_after_warmup_mib: max - warm,
                }
            })
            .collect();
        NatsMemory {
            items: o.memory_items,
            seconds: secs,
            processes,
        }
    });
    drop(procs);
    drop(server);
    let _ = std::fs::remove_dir_all(&dir);
    Ok((secs, memory))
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
        let (secs, _) = run_case(o, &format!("trivial-{w}"), p, w, false)?;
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
            let (secs, _) = run_case(o, &format!("real-{w}"), p, w, false)?;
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
    let memory = if o.memory_items > 0 {
        let manifest = o.scratch.join("memory.txt");
        crate::bench::write_manifest(&manifest, o.memory_items)?;
        let p = crate::bench::trivial_pipeline(&manifest, &o.scratch.join("out-mem"));
        run_case(o, "memory", p, 2, true)?.1
    } else {
        None
    };
    Ok(NatsBenchReport {
        in_process_items_per_s: inproc.trivial.items_per_s,
        in_process_ms_per_item_per_stage: inproc.trivial.overhead_ms_per_item_per_stage,
        rows,
        memory,
    })
}
