//! `panodecomp bench`: engine throughput. A pipeline of trivial stages measures the
//! engine's own cost (per item per stage, items/s, with the sled cache and ledger on), a
//! long manifest run checks that memory stays flat, and the main pipeline
//! (`pipelines/decompose.yaml`, its stages wired as the file wires them) is timed on
//! synthetic scenes with 1 and 2 workers per stage, with each stage's share of the time. The trivial kinds live only in this benchmark's registry, never in the
//! pipeline registry.

use crate::artifacts::Artifacts;
use crate::pipeline::{
    Binding, Pipeline, QueueConfig, RetryPolicy, SinkConfig, SourceSpec, StageSpec, SynthSource,
};
use crate::registry::{
    ArtifactType, Kind, Port, RegisterError, Registry, Role, Stage, StageError, StageInput,
};
use crate::runtime::{self, fair::FairShare, progress::JobProgress, RunOptions};
use crate::store::Store;
use serde::Serialize;
use std::io::Write;
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// A trivial kind: hashes its input port `h` (or the item id) into a 32-byte port `h`.
struct Trivial {
    ingest: bool,
    name: &'static str,
}

/// The trivial kinds take no parameters.
#[derive(Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct NoParams {}

impl Kind for Trivial {
    type Params = NoParams;
    fn name(&self) -> &'static str {
        self.name
    }
    fn version(&self) -> u32 {
        1
    }
    fn description(&self) -> &'static str {
        "benchmark: hash of the inputs"
    }
    fn role(&self) -> Role {
        if self.ingest {
            Role::Ingest
        } else {
            Role::Transform
        }
    }
    fn inputs(&self) -> Vec<Port> {
        if self.ingest {
            Vec::new()
        } else {
            vec![Port::new("h", ArtifactType::Json)]
        }
    }
    fn outputs(&self) -> Vec<Port> {
        vec![Port::new("h", ArtifactType::Json)]
    }
    fn instantiate(&self, _params: &NoParams) -> Result<Box<dyn Stage>, StageError> {
        Ok(Box::new(TrivialStage))
    }
}

struct TrivialStage;

impl Stage for TrivialStage {
    fn process(&mut self, input: &StageInput<'_>) -> Result<Artifacts, StageError> {
        let mut h = blake3::Hasher::new();
        h.update(input.item.id.as_bytes());
        if let Ok(b) = input.get("h") {
            h.update(b);
        }
        Ok(Artifacts::new().with("@h", h.finalize().as_bytes().to_vec()))
    }
}

/// The registry of the benchmark's trivial kinds (`bench_ingest`, `bench_step`); also
/// served by `panodecomp worker --bench-kinds` for `bench --nats`.
pub fn trivial_registry() -> Result<Registry, RegisterError> {
    let mut r = Registry::empty();
    register_trivial(&mut r)?;
    Ok(r)
}

/// Adds the benchmark's trivial kinds to a registry.
pub fn register_trivial(r: &mut Registry) -> Result<(), RegisterError> {
    r.register(Trivial {
        ingest: true,
        name: "bench_ingest",
    })?;
    r.register(Trivial {
        ingest: false,
        name: "bench_step",
    })
}

fn stage(id: &str, kind: &str, input: Option<&str>, workers: usize) -> StageSpec {
    StageSpec {
        id: id.into(),
        kind: kind.into(),
        params: serde_json::json!({}),
        workers,
        threads: 1,
        bindings: input
            .map(|i| Binding {
                port: "h".into(),
                stage: i.into(),
                output: "h".into(),
            })
            .into_iter()
            .collect(),
        inputs: input.map(String::from).into_iter().collect(),
    }
}

/// The benchmark's pipeline: ingest and three trivial stages over a manifest of ids.
pub fn trivial_pipeline(manifest: &Path, out: &Path) -> Pipeline {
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
            stage("input", "bench_ingest", None, 1),
            stage("a", "bench_step", Some("input"), 1),
            stage("b", "bench_step", Some("a"), 1),
            stage("c", "bench_step", Some("b"), 1),
        ],
        sink: SinkConfig {
            dir: out.to_path_buf(),
            stages: Some(vec![]),
        },
        input_roots: Vec::new(),
    }
}

/// The trivial pipeline with two last stages (ingest, then `a` and `b` on it): on NATS,
/// each item's end joins two lineages through its ledger record.
pub fn trivial_fanout_pipeline(manifest: &Path, out: &Path) -> Pipeline {
    let mut p = trivial_pipeline(manifest, out);
    p.stages = vec![
        stage("input", "bench_ingest", None, 1),
        stage("a", "bench_step", Some("input"), 1),
        stage("b", "bench_step", Some("input"), 1),
    ];
    p
}

/// Writes a manifest of `n` ids.
pub fn write_manifest(path: &Path, n: u64) -> std::io::Result<()> {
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
    /// Compute time of each stage (ms per item, and share of all stages' compute time).
    pub stage_share: Vec<StageShare>,
}

#[derive(Debug, Serialize)]
pub struct StageShare {
    pub stage: String,
    /// Wall time computing, per item (inflated when other processes load the cores).
    pub ms_per_item: f64,
    pub share: f64,
    /// CPU time of the computing thread per item (exact with 1 thread per worker, as
    /// here, and robust to load).
    pub cpu_ms_per_item: f64,
    pub cpu_share: f64,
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
    main_pipeline: &Path,
) -> Result<BenchReport, Box<dyn std::error::Error>> {
    std::fs::create_dir_all(scratch)?;
    let registry = trivial_registry()?;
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
    // The main pipeline's stages, wired as its file wires them, on synthetic scenes.
    let standard = crate::registry::standard();
    let mut real = Vec::new();
    if real_items > 0 {
        let (main, _) = Pipeline::load(main_pipeline, &standard)?;
        for workers in [1usize, 2] {
            let store = Store::open(&scratch.join(format!("state-real-{workers}")))?;
            let mut p = main.clone();
            p.name = "bench-real".into();
            p.source = SourceSpec::Synth(SynthSource {
                count: real_items,
                seed: 7,
                first: 0,
            });
            if let Some(st) = p
                .stages
                .iter_mut()
                .find(|s| s.id == crate::pipeline::INPUT_STAGE)
            {
                st.kind = p.source.ingest_kind().into();
                st.params = serde_json::json!({"size": format!("{}x{}", p.size.0, p.size.1)});
            }
            for st in &mut p.stages {
                st.workers = workers;
                st.threads = 1;
            }
            p.sink = SinkConfig {
                dir: scratch.join("out-real"),
                stages: Some(vec![]),
            };
            let progress = JobProgress::new();
            let s = rayon::ThreadPoolBuilder::new()
                .num_threads(1)
                .build()?
                .install(|| {
                    run_with(
                        &store,
                        &standard,
                        &p,
                        &format!("bench-real-{workers}"),
                        progress.clone(),
                    )
                })?;
            let snap = progress.snapshot();
            let busy: f64 = snap.stages.iter().map(|st| st.busy_ms).sum();
            let cpu: f64 = snap.stages.iter().map(|st| st.cpu_ms).sum();
            real.push(RealFigures {
                pipeline: format!(
                    "{} ({}), synthetic source, 1 thread per worker",
                    main_pipeline.display(),
                    p.stages
                        .iter()
                        .map(|s| s.id.as_str())
                        .collect::<Vec<_>>()
                        .join(" -> ")
                ),
                items: real_items,
                workers,
                seconds: s.elapsed_s,
                items_per_s: real_items as f64 / s.elapsed_s,
                stage_share: snap
                    .stages
                    .iter()
                    .map(|st| StageShare {
                        stage: st.stage.clone(),
                        ms_per_item: st.busy_ms / real_items as f64,
                        share: if busy > 0.0 { st.busy_ms / busy } else { 0.0 },
                        cpu_ms_per_item: st.cpu_ms / real_items as f64,
                        cpu_share: if cpu > 0.0 { st.cpu_ms / cpu } else { 0.0 },
                    })
                    .collect(),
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
