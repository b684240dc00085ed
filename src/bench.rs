//! `panodecomp bench`: engine throughput. A pipeline of trivial stages measures the
//! engine's own cost (per item per stage, items/s, with the sled cache and ledger on), a
//! long manifest run checks that memory stays flat, and the real stages are timed with 1
//! and 2 workers. The trivial kinds live only in this benchmark's registry, never in the
//! pipeline registry.

use crate::artifacts::Artifacts;
use crate::pipeline::{
    Pipeline, QueueConfig, RetryPolicy, SinkConfig, SourceSpec, StageSpec, SynthSource,
};
use crate::registry::{Registry, Stage, StageError, StageInput, StageKind};
use crate::runtime::{self, fair::FairShare, progress::JobProgress, RunOptions};
use crate::store::Store;
use serde::Serialize;
use std::io::Write;
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A trivial stage: hashes its inputs (or the item id) into a 32-byte artifact.
struct Trivial {
    ingest: bool,
    name: &'static str,
}

impl StageKind for Trivial {
    fn name(&self) -> &'static str {
        self.name
    }
    fn version(&self) -> u32 {
        1
    }
    fn description(&self) -> &'static str {
        "benchmark: hash of the inputs"
    }
    fn is_ingest(&self) -> bool {
        self.ingest
    }
    fn check_params(&self, _params: &serde_json::Value) -> Result<serde_json::Value, String> {
        Ok(serde_json::json!({}))
    }
    fn instantiate(&self, _params: &serde_json::Value) -> Result<Box<dyn Stage>, StageError> {
        Ok(Box::new(TrivialStage))
    }
}

struct TrivialStage;

impl Stage for TrivialStage {
    fn process(&mut self, input: &StageInput<'_>) -> Result<Artifacts, StageError> {
        let mut h = blake3::Hasher::new();
        h.update(input.item.id.as_bytes());
        for (_, a) in input.upstream {
            for b in a.entries.values() {
                h.update(b);
            }
        }
        Ok(Artifacts::new().with("@h", h.finalize().as_bytes().to_vec()))
    }
}

fn trivial_registry() -> Registry {
    let mut r = Registry::empty();
    r.register(Arc::new(Trivial {
        ingest: true,
        name: "bench_ingest",
    }));
    r.register(Arc::new(Trivial {
        ingest: false,
        name: "bench_step",
    }));
    r
}

fn stage(id: &str, kind: &str, inputs: &[&str], workers: usize) -> StageSpec {
    StageSpec {
        id: id.into(),
        kind: kind.into(),
        params: serde_json::json!({}),
        workers,
        threads: 1,
        inputs: inputs.iter().map(|s| s.to_string()).collect(),
    }
}

fn trivial_pipeline(manifest: &Path, out: &Path) -> Pipeline {
    Pipeline {
        name: "bench".into(),
        source: SourceSpec::Manifest(manifest.to_path_buf()),
        size: (256, 512),
        queue: QueueConfig {
            capacity: 256,
            max_mib: 64,
        },
        retry: RetryPolicy::default(),
        stages: vec![
            stage("input", "bench_ingest", &[], 1),
            stage("a", "bench_step", &["input"], 1),
            stage("b", "bench_step", &["a"], 1),
            stage("c", "bench_step", &["b"], 1),
        ],
        sink: SinkConfig {
            dir: out.to_path_buf(),
            stages: Some(vec![]),
        },
        input_roots: Vec::new(),
    }
}

fn write_manifest(path: &Path, n: u64) -> std::io::Result<()> {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    for k in 0..n {
        writeln!(f, "item-{k:08}")?;
    }
    f.flush()
}

/// Resident set size of this process in MiB (Linux), 0 elsewhere.
pub fn rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/statm")
        .ok()
        .and_then(|s| {
            s.split_whitespace()
                .nth(1)
                .and_then(|v| v.parse::<f64>().ok())
        })
        .map(|pages| pages * 4096.0 / 1048576.0)
        .unwrap_or(0.0)
}

#[derive(Debug, Serialize)]
pub struct TrivialFigures {
    pub items: u64,
    pub stages: usize,
    pub seconds: f64,
    pub items_per_s: f64,
    pub overhead_ms_per_item_per_stage: f64,
}

#[derive(Debug, Serialize)]
pub struct MemoryFigures {
    pub items: u64,
    pub seconds: f64,
    pub rss_start_mib: f64,
    /// RSS once 10% of the items are done (queues, caches and pools warmed up).
    pub rss_warm_mib: f64,
    pub rss_max_mib: f64,
    pub rss_end_mib: f64,
    /// Growth from the warm point to the maximum: what grows with the number of items.
    pub rss_growth_after_warmup_mib: f64,
    /// (fraction of items done, RSS MiB) samples.
    pub samples: Vec<(f64, f64)>,
}

#[derive(Debug, Serialize)]
pub struct RealFigures {
    pub pipeline: String,
    pub items: u64,
    pub workers: usize,
    pub seconds: f64,
    pub items_per_s: f64,
}

#[derive(Debug, Serialize)]
pub struct BenchReport {
    pub threads: usize,
    pub trivial: TrivialFigures,
    pub memory: Option<MemoryFigures>,
    pub real: Vec<RealFigures>,
}

fn run(
    store: &Store,
    registry: &Registry,
    p: &Pipeline,
    job: &str,
) -> Result<runtime::Summary, runtime::RunError> {
    run_with(store, registry, p, job, JobProgress::new())
}

fn run_with(
    store: &Store,
    registry: &Registry,
    p: &Pipeline,
    job: &str,
    progress: Arc<JobProgress>,
) -> Result<runtime::Summary, runtime::RunError> {
    let workers: usize = p.stages.iter().map(|s| s.workers).sum();
    runtime::run_job(
        store,
        registry,
        p,
        &RunOptions {
            job_id: job.into(),
            stop: Arc::new(AtomicBool::new(false)),
            share: FairShare::new(workers),
            progress,
        },
    )
}

/// Runs the benchmark in a scratch folder.
pub fn run_bench(
    scratch: &Path,
    items: u64,
    memory_items: u64,
    real_items: u64,
) -> Result<BenchReport, Box<dyn std::error::Error>> {
    std::fs::create_dir_all(scratch)?;
    let registry = trivial_registry();
    // Engine overhead through three trivial stages (plus the ingest), cache and ledger on.
    let manifest = scratch.join("trivial.txt");
    write_manifest(&manifest, items)?;
    let store = Store::open(&scratch.join("state-trivial"))?;
    let p = trivial_pipeline(&manifest, &scratch.join("out"));
    let s = run(&store, &registry, &p, "bench-trivial")?;
    let stages = p.stages.len();
    let trivial = TrivialFigures {
        items,
        stages,
        seconds: s.elapsed_s,
        items_per_s: items as f64 / s.elapsed_s,
        overhead_ms_per_item_per_stage: s.elapsed_s * 1e3 / (items as f64 * stages as f64),
    };
    drop(store);
    // Memory over a long manifest.
    let memory = if memory_items > 0 {
        let manifest = scratch.join("memory.txt");
        write_manifest(&manifest, memory_items)?;
        let store = Store::open(&scratch.join("state-memory"))?;
        let p = trivial_pipeline(&manifest, &scratch.join("out"));
        let start = rss_mib();
        let done = Arc::new(AtomicBool::new(false));
        let progress = JobProgress::new();
        let sampler = {
            let (done, progress) = (done.clone(), progress.clone());
            std::thread::spawn(move || {
                let mut samples = Vec::new();
                let mut next = 0.0f64;
                while !done.load(std::sync::atomic::Ordering::Relaxed) {
                    let f = progress.snapshot().done as f64 / memory_items as f64;
                    if f >= next {
                        samples.push((f, rss_mib()));
                        next += 0.05;
                    }
                    std::thread::sleep(Duration::from_millis(50));
                }
                samples
            })
        };
        let t0 = Instant::now();
        run_with(&store, &registry, &p, "bench-memory", progress)?;
        done.store(true, std::sync::atomic::Ordering::Relaxed);
        let mut samples = sampler.join().unwrap_or_default();
        let end = rss_mib();
        samples.push((1.0, end));
        let warm = samples
            .iter()
            .find(|(f, _)| *f >= 0.1)
            .map(|s| s.1)
            .unwrap_or(start);
        let max = samples.iter().map(|s| s.1).fold(start, f64::max);
        Some(MemoryFigures {
            items: memory_items,
            seconds: t0.elapsed().as_secs_f64(),
            rss_start_mib: start,
            rss_warm_mib: warm,
            rss_max_mib: max,
            rss_end_mib: end,
            rss_growth_after_warmup_mib: max - warm,
            samples,
        })
    } else {
        None
    };
    // Real stages: synthetic rendering + coarse masks + sun direction.
    let standard = Registry::standard();
    let mut real = Vec::new();
    if real_items > 0 {
        for workers in [1usize, 2] {
            let store = Store::open(&scratch.join(format!("state-real-{workers}")))?;
            let p = Pipeline {
                name: "bench-real".into(),
                source: SourceSpec::Synth(SynthSource {
                    count: real_items,
                    seed: 7,
                    first: 0,
                }),
                size: (256, 512),
                queue: QueueConfig::default(),
                retry: RetryPolicy::default(),
                stages: vec![
                    StageSpec {
                        params: serde_json::json!({"size": "256x512"}),
                        ..stage("input", "synth", &[], workers)
                    },
                    stage("masks", "coarse_masks", &["input"], workers),
                    StageSpec {
                        params: serde_json::json!({"height": 128}),
                        ..stage("effects", "effects", &["input"], workers)
                    },
                    stage(
                        "sun",
                        "sun_direction",
                        &["input", "masks", "effects"],
                        workers,
                    ),
                ],
                sink: SinkConfig {
                    dir: scratch.join("out-real"),
                    stages: Some(vec![]),
                },
                input_roots: Vec::new(),
            };
            let s = rayon::ThreadPoolBuilder::new()
                .num_threads(1)
                .build()?
                .install(|| run(&store, &standard, &p, &format!("bench-real-{workers}")))?;
            real.push(RealFigures {
                pipeline: "synth -> coarse_masks, effects -> sun_direction (1 thread per worker)"
                    .into(),
                items: real_items,
                workers,
                seconds: s.elapsed_s,
                items_per_s: real_items as f64 / s.elapsed_s,
            });
        }
    }
    Ok(BenchReport {
        threads: std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1),
        trivial,
        memory,
        real,
    })
}
