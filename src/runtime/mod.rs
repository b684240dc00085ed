//! The runtime: every stage is an actor with N workers pulling from a bounded queue.
//!
//! An item enters at the ingest stage `input` and moves through the DAG: when a stage has
//! finished an item, each downstream stage whose inputs are all finished gets it queued
//! (fan-out and fan-in). Before computing, a worker looks the artifact up in the cache by
//! its key, the hash of (input content, stage kind, version, canonical parameters, model
//! hash, and for each wired input port its name, the provider's key and output port), so a rerun recomputes nothing and a changed parameter reruns exactly
//! that stage and what depends on it. Failures fail the item alone (panics included), retry
//! with backoff when retrying can help, and end in the dead-letter list. When all stages are
//! done the sink writes the item's files and the committer thread (`commit`), the job's one sled
//! writer, records the item done, flushing the ledger (group commit) before it counts.
//!
//! A worker holds one of the pool's slots ([`fair::FairShare`]) only while its stage looks up
//! the cache and computes; it gives the slot back before it hands the item downstream, where a
//! full queue may make it wait. So waiting never holds a slot, and a pool with a single slot
//! runs any DAG to its end (a waiting worker only ever waits on a stage further down, and the
//! last stage never waits).

mod commit;
pub mod fair;
pub mod progress;
pub mod queue;

use crate::artifacts::Artifacts;
use crate::pipeline::{Pipeline, INPUT_STAGE};
use crate::registry::{Item, Locator, Registry, Stage, StageError, StageInput, StageKind, Wired};
use crate::store::{
    encode_ledger, hex, ledger_key, now_ms, DeadLetter, ItemLedger, ItemRecord, LedgerEntry,
    StageState, Store, StoreError,
};
use commit::{Commit, CommitCtx, Outcome};
use fair::{FairShare, Slot};
use progress::{JobProgress, StageCounters};
use queue::BoundedQueue;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error(transparent)]
    Source(#[from] crate::source::SourceError),
    #[error("stage `{stage}`: unknown kind `{kind}`")]
    UnknownKind { stage: String, kind: String },
    #[error("stage `{stage}`: {reason}")]
    Params { stage: String, reason: String },
    #[error("stages `{a}` and `{b}` both write `{file}`: give one of them another output name or leave it out of sink.stages")]
    Collision { file: String, a: String, b: String },
    #[error("sink {path}: {source}")]
    Sink {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

/// How a job is run.
pub struct RunOptions {
    pub job_id: String,
    /// Set to stop: the source stops, queued work is dropped (checkpointed in the cache),
    /// in-flight stage computations finish.
    pub stop: Arc<AtomicBool>,
    /// Worker slots shared with other jobs of a pool.
    pub share: Arc<FairShare>,
    /// Counters for progress displays and the pool's API.
    pub progress: Arc<JobProgress>,
}

/// The outcome of a run.
#[derive(Clone, Debug, Default, serde::Serialize, serde::Deserialize, PartialEq)]
pub struct Summary {
    /// Items completed in this run.
    pub done: u64,
    /// Items that failed (in this run).
    pub failed: u64,
    /// Items already recorded done by an earlier run, not touched.
    pub skipped: u64,
    /// Stage results served from the cache.
    pub cached: u64,
    /// Stage results computed.
    pub computed: u64,
    /// Items left unfinished because the run was stopped.
    pub interrupted: u64,
    pub elapsed_s: f64,
}

/// The stage name of dead letters for refused source entries.
pub const SOURCE_STAGE: &str = "source";

struct StageRt {
    id: String,
    kind: Arc<dyn StageKind>,
    params: serde_json::Value,
    salt: [u8; 32],
    workers: usize,
    threads: usize,
    inputs: Vec<usize>,
    /// Wired input ports: (port, providing stage, its artifact `@output`), sorted by port.
    bindings: Vec<(String, usize, String)>,
    downstream: Vec<usize>,
    write_outputs: bool,
    queue: Arc<BoundedQueue<Msg>>,
    counters: Arc<StageCounters>,
}

struct ItemState {
    root: Option<[u8; 32]>,
    keys: Vec<Option<[u8; 32]>>,
    results: Vec<Option<Arc<Artifacts>>>,
    remaining: Vec<usize>,
    finished: usize,
    closed: bool,
    /// The item's ledger; every change is sent whole to the committer.
    ledger: ItemLedger,
    /// Whether an earlier run left the item in the dead-letter list.
    was_dead: bool,
}

struct ItemCtx {
    item: Item,
    state: Mutex<ItemState>,
}

struct Msg {
    ctx: Arc<ItemCtx>,
    attempt: u32,
}

/// Counts items between the source and their commit, bounding memory.
struct InFlight {
    max: usize,
    n: Mutex<usize>,
    cv: Condvar,
}

impl InFlight {
    fn acquire(&self, stop: &AtomicBool) -> bool {
        let mut g = self.n.lock().unwrap_or_else(|p| p.into_inner());
        while *g >= self.max {
            if stop.load(Ordering::Relaxed) {
                return false;
            }
            g = self
                .cv
                .wait_timeout(g, Duration::from_millis(100))
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
        *g += 1;
        true
    }
    fn release(&self) {
        let mut g = self.n.lock().unwrap_or_else(|p| p.into_inner());
        *g = g.saturating_sub(1);
        drop(g);
        self.cv.notify_all();
    }
    fn wait_zero(&self) {
        let mut g = self.n.lock().unwrap_or_else(|p| p.into_inner());
        while *g > 0 {
            g = self.cv.wait(g).unwrap_or_else(|p| p.into_inner());
        }
    }
}

struct Engine {
    job: String,
    stages: Vec<StageRt>,
    store: Store,
    out_dir: PathBuf,
    /// [`staging_dir`] of this job.
    tmp_dir: PathBuf,
    retry: crate::pipeline::RetryPolicy,
    stop: Arc<AtomicBool>,
    share: Arc<FairShare>,
    in_flight: Arc<InFlight>,
    commits: crossbeam::channel::Sender<Commit>,
    progress: Arc<JobProgress>,
}

/// The hash identifying one stage configuration (kind, version, canonical params, model).
/// Public so that other backends (`crate::distributed`) compute the same cache keys.
pub fn stage_salt(
    kind: &dyn StageKind,
    params: &serde_json::Value,
) -> Result<[u8; 32], StageError> {
    let mut h = blake3::Hasher::new();
    h.update(b"panodecomp-stage-v2\0");
    h.update(kind.name().as_bytes());
    h.update(&kind.version().to_le_bytes());
    h.update(params.to_string().as_bytes());
    h.update(b"\0");
    if let Some(m) = kind.model_hash(params)? {
        h.update(m.as_bytes());
    }
    Ok(*h.finalize().as_bytes())
}

/// BLAKE3 of an item's input content (the file's bytes, or its synthetic/manifest id),
/// and the file's bytes, which the ingest stage then decodes without reading them again.
/// Public so that other backends (`crate::distributed`) compute the same cache keys.
pub fn root_hash(item: &Item) -> ([u8; 32], Option<Vec<u8>>) {
    let mut h = blake3::Hasher::new();
    let mut content = None;
    match &item.locator {
        Locator::File(p) => {
            h.update(b"file\0");
            match std::fs::read(p) {
                Ok(bytes) => {
                    h.update(&bytes);
                    content = Some(bytes);
                }
                Err(_) => {
                    h.update(b"missing\0");
                    h.update(p.display().to_string().as_bytes());
                }
            }
        }
        Locator::Synth { seed, index } => {
            h.update(b"synth\0");
            h.update(&seed.to_le_bytes());
            h.update(&index.to_le_bytes());
        }
        Locator::Id(id) => {
            h.update(b"id\0");
            h.update(id.as_bytes());
        }
    }
    (*h.finalize().as_bytes(), content)
}

/// The cache key of a stage's artifact: its salt ([`stage_salt`]), the item's root hash
/// for a stage without inputs (ingest) or without wired ports, and for each wired port
/// (sorted by port) its name, the provider's key and the provider's output artifact.
/// Public so that other backends (`crate::distributed`) compute the same cache keys.
pub fn stage_key(
    salt: &[u8; 32],
    root: &[u8; 32],
    has_inputs: bool,
    bound: &[(&str, [u8; 32], &str)],
) -> [u8; 32] {
    let mut h = blake3::Hasher::new();
    h.update(salt);
    if !has_inputs {
        h.update(root);
    }
    for (port, k, artifact) in bound {
        h.update(port.as_bytes());
        h.update(b"\0");
        h.update(k);
        h.update(artifact.as_bytes());
        h.update(b"\0");
    }
    if bound.is_empty() && has_inputs {
        // A stage reading no port still depends on the item.
        h.update(root);
    }
    *h.finalize().as_bytes()
}

/// Public so that other backends (`crate::distributed`) report panics alike.
pub fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        s.to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "unknown panic".into()
    }
}

/// Runs a job to its end (or until `opts.stop`). Items already recorded done are skipped.
pub fn run_job(
    store: &Store,
    registry: &Registry,
    pipeline: &Pipeline,
    opts: &RunOptions,
) -> Result<Summary, RunError> {
    let started = Instant::now();
    let ids: Vec<String> = pipeline.stages.iter().map(|s| s.id.clone()).collect();
    let index_of = |id: &str| ids.iter().position(|x| x == id);
    let mut stages = Vec::new();
    let max_bytes = pipeline.queue.max_mib * 1024 * 1024;
    for s in &pipeline.stages {
        let kind = registry.get(&s.kind).ok_or_else(|| RunError::UnknownKind {
            stage: s.id.clone(),
            kind: s.kind.clone(),
        })?;
        // Validation stored the canonical parameters; a pipeline built by hand gets them here.
        let params = kind
            .canonical_params(&s.params)
            .map_err(|reason| RunError::Params {
                stage: s.id.clone(),
                reason,
            })?;
        let mut bindings: Vec<(String, usize, String)> = s
            .bindings
            .iter()
            .filter_map(|b| {
                index_of(&b.stage).map(|i| {
                    (
                        b.port.clone(),
                        i,
                        pano_contract::port::artifact_name(&b.output),
                    )
                })
            })
            .collect();
        bindings.sort();
        let salt = stage_salt(kind.as_ref(), &params).map_err(|e| RunError::Params {
            stage: s.id.clone(),
            reason: e.to_string(),
        })?;
        let counters = opts.progress.stage(&s.id);
        stages.push(StageRt {
            id: s.id.clone(),
            kind,
            params,
            salt,
            workers: s.workers.max(1),
            threads: s.threads.max(1),
            inputs: s.inputs.iter().filter_map(|i| index_of(i)).collect(),
            bindings,
            downstream: pipeline
                .downstream(&s.id)
                .iter()
                .filter_map(|d| index_of(d))
                .collect(),
            write_outputs: pipeline
                .sink
                .stages
                .as_ref()
                .is_none_or(|l| l.contains(&s.id)),
            queue: Arc::new(BoundedQueue::new(pipeline.queue.capacity, max_bytes)),
            counters,
        });
    }
    let total_workers: usize = stages.iter().map(|s| s.workers).sum();
    // Temporary files an interrupted run of this job left behind.
    let tmp_dir = staging_dir(&pipeline.sink.dir, &opts.job_id);
    let _ = std::fs::remove_dir_all(&tmp_dir);
    let (tx, rx) = crossbeam::channel::unbounded::<Commit>();
    let in_flight = Arc::new(InFlight {
        max: pipeline.queue.capacity * stages.len() + total_workers,
        n: Mutex::new(0),
        cv: Condvar::new(),
    });
    let engine = Arc::new(Engine {
        job: opts.job_id.clone(),
        in_flight: in_flight.clone(),
        stages,
        store: store.clone(),
        out_dir: pipeline.sink.dir.clone(),
        tmp_dir: tmp_dir.clone(),
        retry: pipeline.retry.clone(),
        stop: opts.stop.clone(),
        share: opts.share.clone(),
        commits: tx,
        progress: opts.progress.clone(),
    });
    let summary = Arc::new(Mutex::new(Summary::default()));

    // Committer: group-commits item records, then counts them done and frees their slot.
    let committer = {
        let cc = CommitCtx {
            store: store.clone(),
            job: opts.job_id.clone(),
            in_flight: in_flight.clone(),
            progress: opts.progress.clone(),
        };
        let summary = summary.clone();
        std::thread::Builder::new()
            .name("committer".into())
            .spawn(move || commit::committer_loop(&cc, rx, &summary))
            .map_err(|source| RunError::Sink {
                path: "committer thread".into(),
                source,
            })?
    };
    let mut workers = Vec::new();
    for (si, st) in engine.stages.iter().enumerate() {
        for w in 0..st.workers {
            let engine = engine.clone();
            let summary = summary.clone();
            let name = format!("{}-{w}", st.id);
            let h = std::thread::Builder::new()
                .name(name)
                .spawn(move || worker_loop(&engine, si, &summary))
                .map_err(|source| RunError::Sink {
                    path: "worker thread".into(),
                    source,
                })?;
            workers.push(h);
        }
    }

    // The source streams items into the ingest queue. Its refused entries are judged anew
    // (before the committer writes anything).
    store.remove_dead_of_stage(&opts.job_id, SOURCE_STAGE)?;
    let mut source_error = None;
    match crate::source::open(&pipeline.source, &pipeline.input_roots) {
        Err(e) => source_error = Some(e),
        Ok(iter) => {
            for it in iter {
                if engine.stop.load(Ordering::Relaxed) {
                    break;
                }
                let item = match it {
                    Ok(i) => i,
                    Err(e) => {
                        // Recorded as a failed entry (dead letter), like a bad input.
                        tracing::error!(error = %e, "source entry refused");
                        engine.progress.add_discovered(1);
                        if !engine.in_flight.acquire(&engine.stop) {
                            break;
                        }
                        let _ = engine.commits.send(Commit::Rejected(DeadLetter {
                            item: e.entry().to_string(),
                            stage: SOURCE_STAGE.into(),
                            error: e.to_string(),
                            attempts: 1,
                            at_ms: now_ms(),
                        }));
                        continue;
                    }
                };
                engine.progress.add_discovered(1);
                if !engine.in_flight.acquire(&engine.stop) {
                    break;
                }
                let n = engine.stages.len();
                let remaining = engine.stages.iter().map(|s| s.inputs.len()).collect();
                let ctx = Arc::new(ItemCtx {
                    item,
                    state: Mutex::new(ItemState {
                        root: None,
                        keys: vec![None; n],
                        results: vec![None; n],
                        remaining,
                        finished: 0,
                        closed: false,
                        ledger: ItemLedger::default(),
                        was_dead: false,
                    }),
                });
                let input = 0usize;
                debug_assert_eq!(engine.stages[input].id, INPUT_STAGE);
                engine.stages[input]
                    .counters
                    .queued
                    .fetch_add(1, Ordering::Relaxed);
                if let Err(m) = engine.stages[input].queue.push(Msg { ctx, attempt: 1 }, 0) {
                    engine.abandon(&m.ctx);
                }
            }
        }
    }
    engine.progress.source_finished();
    engine.in_flight.wait_zero();
    for st in &engine.stages {
        st.queue.close();
    }
    for h in workers {
        let _ = h.join();
    }
    // All commits were sent; closing the channel ends the committer.
    drop(engine);
    let _ = committer.join();
    let _ = std::fs::remove_dir_all(&tmp_dir);
    if let Some(e) = source_error {
        return Err(e.into());
    }
    let mut s = summary.lock().unwrap_or_else(|p| p.into_inner()).clone();
    s.elapsed_s = started.elapsed().as_secs_f64();
    Ok(s)
}

/// A held slot and the stage's `active` count, both given back on drop.
struct ActiveSlot<'a> {
    _slot: Slot,
    active: &'a std::sync::atomic::AtomicU64,
}

impl Drop for ActiveSlot<'_> {
    fn drop(&mut self) {
        self.active.fetch_sub(1, Ordering::Relaxed);
    }
}

fn worker_loop(engine: &Arc<Engine>, si: usize, summary: &Mutex<Summary>) {
    let st = &engine.stages[si];
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(st.threads)
        .thread_name({
            let id = st.id.clone();
            move |k| format!("{id}-rayon-{k}")
        })
        .build()
        .ok();
    let mut instance: Option<Box<dyn Stage>> = None;
    while let Some(msg) = st.queue.pop() {
        st.counters.queued.fetch_sub(1, Ordering::Relaxed);
        metrics::gauge!("panodecomp_queue_depth", "stage" => st.id.clone())
            .set(st.queue.len() as f64);
        if engine.stop.load(Ordering::Relaxed) {
            engine.abandon(&msg.ctx);
            continue;
        }
        let slot = engine.share.acquire(&engine.job);
        st.counters.active.fetch_add(1, Ordering::Relaxed);
        engine.handle(si, msg, &mut instance, pool.as_ref(), summary, slot);
    }
}

impl Engine {
    /// Gives up an item on shutdown (its finished stages stay cached); once per item.
    fn abandon(&self, ctx: &ItemCtx) {
        let mut g = ctx.state.lock().unwrap_or_else(|p| p.into_inner());
        if !g.closed {
            g.closed = true;
            drop(g);
            let _ = self.commits.send(Commit::Abandoned);
        }
    }

    fn handle(
        &self,
        si: usize,
        msg: Msg,
        instance: &mut Option<Box<dyn Stage>>,
        pool: Option<&rayon::ThreadPool>,
        summary: &Mutex<Summary>,
        slot: Slot,
    ) {
        let st = &self.stages[si];
        // Released (and the stage counted inactive) when the computation ends, before the
        // item moves on: handing it downstream may wait on a full queue.
        let slot = ActiveSlot {
            _slot: slot,
            active: &st.counters.active,
        };
        let ctx = msg.ctx.clone();
        let span = tracing::info_span!("stage", stage = %st.id, item = %ctx.item.id);
        let _e = span.enter();
        // Key and inputs (and, for the ingest stage, the input file's bytes).
        let mut content: Option<Vec<u8>> = None;
        let (key, upstream, root, prev) = {
            let mut g = ctx.state.lock().unwrap_or_else(|p| p.into_inner());
            if g.closed {
                return;
            }
            let root = match g.root {
                Some(r) => r,
                None => {
                    drop(g);
                    let (r, bytes) = root_hash(&ctx.item);
                    content = bytes;
                    g = ctx.state.lock().unwrap_or_else(|p| p.into_inner());
                    g.root = Some(r);
                    r
                }
            };
            if si == 0 && msg.attempt == 1 {
                // An item recorded done with the same content is not touched again.
                let ledger = match self.store.load_ledger(&self.job, &ctx.item.id) {
                    Ok(l) => l,
                    Err(e) => {
                        tracing::warn!(error = %e, "unreadable ledger; starting the item afresh");
                        ItemLedger::default()
                    }
                };
                if let Some(rec) = &ledger.record {
                    if rec.done && rec.root_hash == hex(&root) {
                        g.closed = true;
                        drop(g);
                        summary.lock().unwrap_or_else(|p| p.into_inner()).skipped += 1;
                        self.progress.item_skipped();
                        self.in_flight.release();
                        return;
                    }
                    g.was_dead = !rec.done;
                }
                g.ledger = ledger;
            }
            let prev = g.ledger.stages.get(&st.id).cloned();
            let mut bound = Vec::new();
            let mut upstream = Vec::new();
            for (port, i, artifact) in &st.bindings {
                if let (Some(k), Some(a)) = (g.keys[*i], g.results[*i].clone()) {
                    bound.push((port.as_str(), k, artifact.as_str()));
                    upstream.push(Wired {
                        port: port.clone(),
                        from_stage: self.stages[*i].id.clone(),
                        artifacts: a,
                        artifact: artifact.clone(),
                    });
                }
            }
            let key = stage_key(&st.salt, &root, !st.inputs.is_empty(), &bound);
            (key, upstream, root, prev)
        };
        let key_hex = hex(&key);
        let attempts_before = prev.as_ref().map(|p| p.attempts).unwrap_or(0);
        let t0 = Instant::now();
        let cached = match self.store.get_artifacts(&root, &key) {
            Ok(c) => c,
            Err(e) => {
                tracing::warn!(error = %e, "cache read failed; recomputing");
                None
            }
        };
        let result: Result<(Artifacts, bool), StageError> = match cached {
            Some(a) => Ok((a, true)),
            None => {
                let started_ms = now_ms();
                self.record_stage(
                    &ctx,
                    &st.id,
                    LedgerEntry {
                        state: StageState::Running,
                        attempts: attempts_before + 1,
                        error: None,
                        started_ms,
                        finished_ms: 0,
                        duration_ms: 0.0,
                        cache_key: key_hex.clone(),
                        cached: false,
                    },
                );
                if instance.is_none() {
                    match st.kind.instantiate(&st.params) {
                        Ok(i) => *instance = Some(i),
                        Err(e) => {
                            self.fail(si, &ctx, &root, e, msg.attempt, attempts_before + 1);
                            return;
                        }
                    }
                }
                let input = StageInput {
                    item: &ctx.item,
                    content: content.as_deref(),
                    ports: &upstream,
                };
                let inst = instance.as_mut().expect("instantiated above");
                // The CPU time of the thread that runs the stage (a pool thread under
                // `install`), measured on that thread.
                let timed = |inst: &mut Box<dyn Stage>| {
                    let c0 = cpu_time::ThreadTime::now();
                    let r = inst.process(&input);
                    (r, c0.elapsed())
                };
                let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| match pool {
                    Some(p) => p.install(|| timed(inst)),
                    None => timed(inst),
                }));
                match run {
                    Ok((r, cpu)) => {
                        if r.is_ok() {
                            st.counters
                                .cpu_us
                                .fetch_add(cpu.as_micros() as u64, Ordering::Relaxed);
                        }
                        r.map(|a| (a, false))
                    }
                    Err(p) => {
                        // The instance may hold broken state after a panic: make a new one.
                        *instance = None;
                        Err(StageError::Failed(format!(
                            "stage panicked: {}",
                            panic_message(p.as_ref())
                        )))
                    }
                }
            }
        };
        let elapsed = t0.elapsed();
        drop(slot);
        if matches!(result, Ok((_, false))) {
            st.counters
                .busy_us
                .fetch_add(elapsed.as_micros() as u64, Ordering::Relaxed);
        }
        metrics::histogram!("panodecomp_stage_seconds", "stage" => st.id.clone())
            .record(elapsed.as_secs_f64());
        match result {
            Err(e) => {
                let attempts = attempts_before + 1;
                if e.retryable()
                    && msg.attempt < self.retry.max_attempts
                    && !self.stop.load(Ordering::Relaxed)
                {
                    tracing::warn!(error = %e, attempt = msg.attempt, "stage failed; retrying");
                    self.record_stage(
                        &ctx,
                        &st.id,
                        LedgerEntry {
                            state: StageState::Pending,
                            attempts,
                            error: Some(e.to_string()),
                            started_ms: 0,
                            finished_ms: now_ms(),
                            duration_ms: elapsed.as_secs_f64() * 1e3,
                            cache_key: key_hex,
                            cached: false,
                        },
                    );
                    metrics::counter!("panodecomp_retries_total", "stage" => st.id.clone())
                        .increment(1);
                    self.schedule_retry(si, ctx, msg.attempt + 1);
                } else {
                    self.fail(si, &ctx, &root, e, msg.attempt, attempts);
                }
            }
            Ok((artifacts, was_cached)) => {
                if !was_cached {
                    match self.store.prepare_artifacts(&artifacts) {
                        Ok(record) => {
                            let _ = self.commits.send(Commit::Artifacts { root, key, record });
                        }
                        Err(e) => tracing::error!(error = %e, "cache write failed"),
                    }
                }
                self.record_stage(
                    &ctx,
                    &st.id,
                    LedgerEntry {
                        state: StageState::Done,
                        attempts: if was_cached {
                            attempts_before
                        } else {
                            attempts_before + 1
                        },
                        error: None,
                        started_ms: prev.as_ref().map(|p| p.started_ms).unwrap_or(0),
                        finished_ms: now_ms(),
                        duration_ms: elapsed.as_secs_f64() * 1e3,
                        cache_key: key_hex,
                        cached: was_cached,
                    },
                );
                {
                    let mut s = summary.lock().unwrap_or_else(|p| p.into_inner());
                    if was_cached {
                        s.cached += 1;
                    } else {
                        s.computed += 1;
                    }
                }
                if was_cached {
                    st.counters.cached.fetch_add(1, Ordering::Relaxed);
                }
                st.counters.done.fetch_add(1, Ordering::Relaxed);
                metrics::counter!("panodecomp_items_total", "stage" => st.id.clone(), "state" => if was_cached { "cached" } else { "done" }).increment(1);
                self.advance(si, ctx, key, Arc::new(artifacts), root);
            }
        }
    }

    fn advance(
        &self,
        si: usize,
        ctx: Arc<ItemCtx>,
        key: [u8; 32],
        artifacts: Arc<Artifacts>,
        root: [u8; 32],
    ) {
        let st = &self.stages[si];
        let (ready, complete) = {
            let mut g = ctx.state.lock().unwrap_or_else(|p| p.into_inner());
            if g.closed {
                return;
            }
            g.keys[si] = Some(key);
            g.results[si] = Some(artifacts);
            g.finished += 1;
            // Downstream stages whose inputs are all finished, with those inputs' size.
            let mut ready = Vec::new();
            for &d in &st.downstream {
                g.remaining[d] -= 1;
                if g.remaining[d] == 0 {
                    let bytes: usize = self.stages[d]
                        .inputs
                        .iter()
                        .filter_map(|&i| g.results[i].as_ref().map(|a| a.bytes()))
                        .sum();
                    ready.push((d, bytes));
                }
            }
            let complete = g.finished == self.stages.len();
            if complete {
                g.closed = true;
            }
            (ready, complete)
        };
        for (d, bytes) in ready {
            self.stages[d]
                .counters
                .queued
                .fetch_add(1, Ordering::Relaxed);
            match self.stages[d].queue.push(
                Msg {
                    ctx: ctx.clone(),
                    attempt: 1,
                },
                bytes,
            ) {
                Ok(waited) => {
                    if waited > Duration::from_micros(50) {
                        metrics::counter!("panodecomp_backpressure_seconds_total", "stage" => st.id.clone()).increment(waited.as_micros() as u64);
                        st.counters
                            .backpressure_us
                            .fetch_add(waited.as_micros() as u64, Ordering::Relaxed);
                    }
                }
                Err(m) => {
                    self.stages[d]
                        .counters
                        .queued
                        .fetch_sub(1, Ordering::Relaxed);
                    self.abandon(&m.ctx);
                }
            }
        }
        if complete {
            match self.sink(&ctx) {
                Ok(()) => self.finish(&ctx, &root, None),
                Err(e) => self.finish(&ctx, &root, Some(("sink".into(), e.to_string(), 1))),
            }
        }
    }

    fn fail(
        &self,
        si: usize,
        ctx: &ItemCtx,
        root: &[u8; 32],
        e: StageError,
        attempt: u32,
        attempts: u32,
    ) {
        let st = &self.stages[si];
        tracing::warn!(error = %e, "item failed");
        st.counters.failed.fetch_add(1, Ordering::Relaxed);
        metrics::counter!("panodecomp_items_total", "stage" => st.id.clone(), "state" => "failed")
            .increment(1);
        let msg = format!(
            "{}: stage `{}` failed after {attempt} attempt(s): {e}",
            ctx.item.id, st.id
        );
        self.record_stage(
            ctx,
            &st.id,
            LedgerEntry {
                state: StageState::Failed,
                attempts,
                error: Some(msg.clone()),
                started_ms: 0,
                finished_ms: now_ms(),
                duration_ms: 0.0,
                cache_key: String::new(),
                cached: false,
            },
        );
        let mut g = ctx.state.lock().unwrap_or_else(|p| p.into_inner());
        if g.closed {
            return;
        }
        g.closed = true;
        drop(g);
        // The stages that did finish still deliver their files (the item stays failed):
        // a real photo without a sunlight image still gets its semantics, HDR and layout.
        if let Err(e) = self.sink(ctx) {
            tracing::warn!(error = %e, "writing the finished stages of a failed item");
        }
        self.finish(ctx, root, Some((st.id.clone(), msg, attempt)));
    }

    /// Records a stage's ledger entry: in the item's ledger, and sent whole to the
    /// committer while the item's lock is held, so its versions reach it in order.
    fn record_stage(&self, ctx: &ItemCtx, stage: &str, e: LedgerEntry) {
        let mut g = ctx.state.lock().unwrap_or_else(|p| p.into_inner());
        g.ledger.stages.insert(stage.to_string(), e);
        let _ = self.commits.send(Commit::Ledger {
            key: ledger_key(&self.job, &ctx.item.id),
            bytes: encode_ledger(&g.ledger),
        });
    }

    /// Ends an item: done, or failed at `(stage, error, attempts)`. The committer writes its
    /// final ledger with its artifacts and counts it after the flush.
    fn finish(&self, ctx: &ItemCtx, root: &[u8; 32], failed: Option<(String, String, u32)>) {
        let mut g = ctx.state.lock().unwrap_or_else(|p| p.into_inner());
        let finished_ms = now_ms();
        g.ledger.record = Some(ItemRecord {
            done: failed.is_none(),
            root_hash: hex(root),
            finished_ms,
            error: failed.as_ref().map(|f| f.1.clone()),
            failed_stage: failed.as_ref().map(|f| f.0.clone()),
        });
        let outcome = match failed {
            None => Outcome::Done {
                was_dead: g.was_dead,
            },
            Some((stage, error, attempts)) => Outcome::Failed(DeadLetter {
                item: ctx.item.id.clone(),
                stage,
                error,
                attempts,
                at_ms: finished_ms,
            }),
        };
        let _ = self.commits.send(Commit::Finished {
            key: ledger_key(&self.job, &ctx.item.id),
            bytes: encode_ledger(&g.ledger),
            root: *root,
            item: ctx.item.id.clone(),
            outcome,
        });
    }

    fn schedule_retry(&self, si: usize, ctx: Arc<ItemCtx>, attempt: u32) {
        let delay = Duration::from_millis(
            self.retry
                .backoff_ms
                .saturating_mul(1 << (attempt - 2).min(16)),
        );
        // Retries are rare; a short-lived thread per retry keeps the workers free while it
        // waits. The item keeps its in-flight slot meanwhile, so the run cannot end first.
        let queue = self.stages[si].queue.clone();
        self.stages[si]
            .counters
            .queued
            .fetch_add(1, Ordering::Relaxed);
        std::thread::spawn(move || {
            std::thread::sleep(delay);
            let _ = queue.push(Msg { ctx, attempt }, 0);
        });
    }

    /// Writes the item's output files atomically into `out/<item id>/`.
    fn sink(&self, ctx: &ItemCtx) -> Result<(), RunError> {
        let g = ctx.state.lock().unwrap_or_else(|p| p.into_inner());
        let stages: Vec<(&str, Option<&Artifacts>)> = self
            .stages
            .iter()
            .enumerate()
            .filter(|(_, st)| st.write_outputs)
            .map(|(si, st)| (st.id.as_str(), g.results[si].as_deref()))
            .collect();
        write_item_outputs(&self.out_dir, &ctx.item.id, &stages, &self.tmp_dir)
    }
}

/// The sink: writes the output files of an item's finished stages (`(stage id, its
/// artifacts if finished)`, in pipeline order, only the stages `sink.stages` selects)
/// atomically into `out_dir/<item id>/` via `tmp_dir`, after checking that no two stages
/// write the same file. Public so that other backends (`crate::distributed`) write
/// outputs alike.
pub fn write_item_outputs(
    out_dir: &Path,
    item_id: &str,
    stages: &[(&str, Option<&Artifacts>)],
    tmp_dir: &Path,
) -> Result<(), RunError> {
    let dir = out_dir.join(item_id);
    let mut wrote_any = false;
    let mut written: HashMap<&str, &str> = HashMap::new();
    for (id, a) in stages {
        let Some(a) = a else { continue };
        for (name, _) in a.outputs() {
            if let Some(other) = written.insert(name.as_str(), id) {
                return Err(RunError::Collision {
                    file: name.clone(),
                    a: other.to_string(),
                    b: id.to_string(),
                });
            }
        }
    }
    for (_, a) in stages {
        let Some(a) = a else { continue };
        for (name, bytes) in a.outputs() {
            write_atomic(&dir.join(name), bytes, tmp_dir)?;
            wrote_any = true;
        }
    }
    if wrote_any {
        sync_dir(&dir);
    }
    Ok(())
}

/// The folder, inside the sink's folder, where one job writes its files before renaming
/// them into place (same file system, so the rename is atomic). A killed run leaves its
/// temporary files only here, never beside the outputs; the next run of the job clears it
/// at start, and a run that ends removes it.
pub fn staging_dir(out_dir: &Path, job: &str) -> PathBuf {
    let safe: String = job
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    out_dir.join(format!(".panodecomp-tmp-{safe}"))
}

static TMP_SEQ: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// Writes a file via a temporary file in `tmp_dir`, fsync and rename: readers never see a
/// partial file, and an interrupted write leaves nothing in the output tree.
pub fn write_atomic(path: &Path, bytes: &[u8], tmp_dir: &Path) -> Result<(), RunError> {
    use std::io::Write;
    let err = |source| RunError::Sink {
        path: path.display().to_string(),
        source,
    };
    if let Some(parent) = path.parent() {
        std::fs::create_dir_all(parent).map_err(err)?;
    }
    std::fs::create_dir_all(tmp_dir).map_err(err)?;
    let tmp = tmp_dir.join(format!(
        "{}-{}",
        std::process::id(),
        TMP_SEQ.fetch_add(1, Ordering::Relaxed)
    ));
    {
        let mut f = std::fs::File::create(&tmp).map_err(err)?;
        f.write_all(bytes).map_err(err)?;
        f.sync_all().map_err(err)?;
    }
    std::fs::rename(&tmp, path).map_err(err)?;
    Ok(())
}

fn sync_dir(dir: &Path) {
    if let Ok(f) = std::fs::File::open(dir) {
        let _ = f.sync_all();
    }
}
