//! A NATS worker process: `slots` threads, each taking one message at a time from the
//! stage consumers it serves and running that stage on that item.
//!
//! For one message (an item at a stage), a slot:
//! 1. drops it when its job is gone or cancelled, or its feed is stale;
//! 2. at the ingest stage, computes the item's root hash (reading the input file) and
//!    acks items already recorded done with the same content (a `skipped` event);
//! 3. computes the cache key exactly as `panodecomp run` does and looks the artifact up in
//!    its local sled cache, then in the shared folder; on a miss it loads the upstream
//!    artifacts the same way, counts the attempt in the ledger when the message is a
//!    redelivery (and dead-letters the item past the pipeline's `retry.max_attempts`:
//!    every earlier attempt failed or its worker died; a redelivery that finds the artifact
//!    done, as after a server restart, is no attempt), and runs the stage, sending in-progress heartbeats
//!    (`AckProgress`) every third of the ack wait so a long stage is not redelivered;
//! 4. writes the artifact to the shared folder (fsynced) and its local cache, records the
//!    stage done in the item's KV ledger (compare-and-set), publishes work for each
//!    downstream stage whose inputs are now all done, and, when every stage is done,
//!    writes the item's files and records it done (a `done` event);
//! 5. only then acks the message. A failure that retrying can help is recorded and nak'ed
//!    with the pipeline's backoff; bad input is dead-lettered at once.
//!
//! Every step is idempotent (content-addressed artifacts, compare-and-set ledger updates,
//! de-duplicated publishes), so a redelivery after a crash anywhere in between repeats work
//! but never changes a result or a count.

use super::ledger::DistLedger;
use super::shared::SharedArtifacts;
use super::wire::{DistJob, Event, EventKind, WorkMsg};
use super::{NatsError, PoolHandles};
use crate::artifacts::Artifacts;
use crate::job::JobState;
use crate::pipeline::Pipeline;
use crate::registry::{Registry, Stage, StageError, StageInput, StageKind, Wired};
use crate::runtime::{
    panic_message, root_hash, stage_key, stage_salt, staging_dir, write_item_outputs,
};
use crate::store::{hex, now_ms, ItemRecord, LedgerEntry, StageState, Store};
use async_nats::jetstream::{self, consumer, AckKind};
use futures::StreamExt;
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Environment variable for fault tests: a worker that starts computing a stage on the
/// item with this id aborts the whole process (a poison item that kills its worker).
pub const FAULT_ABORT_ENV: &str = "PANODECOMP_FAULT_ABORT_ITEM";

/// How a worker runs.
pub struct WorkerOptions {
    /// Stage ids to serve (`None`: every stage that has a consumer, rediscovered as jobs
    /// arrive).
    pub stages: Option<Vec<String>>,
    /// Items computed at once.
    pub slots: usize,
    /// Most rayon threads of one stage (`None`: the pipeline's `threads:`).
    pub max_threads: Option<usize>,
    /// The local sled cache.
    pub state: PathBuf,
    pub registry: Registry,
    /// Set to stop after the messages in hand.
    pub stop: Arc<AtomicBool>,
}

/// What a worker did.
#[derive(Debug, Default, serde::Serialize)]
pub struct WorkerSummary {
    pub computed: u64,
    pub cached: u64,
    pub failed: u64,
    pub dropped: u64,
}

#[derive(Default)]
struct Counters {
    computed: AtomicU64,
    cached: AtomicU64,
    failed: AtomicU64,
    dropped: AtomicU64,
}

/// One stage of one job, prepared once per slot.
struct Prepared {
    kind: Arc<dyn StageKind>,
    /// Wired ports `(port, providing stage, its artifact)`, sorted as the engine sorts them.
    bindings: Vec<(String, String, String)>,
    params: serde_json::Value,
    salt: [u8; 32],
    threads: usize,
    instance: Option<Box<dyn Stage>>,
    pool: Option<rayon::ThreadPool>,
}

struct Shared {
    pool: PoolHandles,
    rt: tokio::runtime::Handle,
    store: Store,
    registry: Registry,
    stop: Arc<AtomicBool>,
    jobs: Mutex<HashMap<String, (Arc<DistJob>, Instant)>>,
    consumers: Mutex<(Vec<ConsumerRef>, Instant)>,
    fixed_stages: Option<Vec<String>>,
    max_threads: Option<usize>,
    counters: Counters,
    abort_item: Option<String>,
    /// This process's staging folder name (unique across machines).
    tmp_name: String,
}

#[derive(Clone)]
struct ConsumerRef {
    stage: String,
    consumer: consumer::Consumer<consumer::pull::Config>,
}

/// How long a job record is trusted before it is read again (cancel takes this long to
/// reach a worker).
const JOB_REFRESH: Duration = Duration::from_secs(1);
const CONSUMER_REFRESH: Duration = Duration::from_secs(2);

/// Runs a worker until `opts.stop` is set.
pub fn run_worker(
    rt: &tokio::runtime::Runtime,
    pool: PoolHandles,
    opts: WorkerOptions,
) -> Result<WorkerSummary, NatsError> {
    let store = Store::open(&opts.state).map_err(|e| NatsError::Op {
        what: format!("opening the local cache {}", opts.state.display()),
        reason: e.to_string(),
    })?;
    let shared = Arc::new(Shared {
        pool,
        rt: rt.handle().clone(),
        store,
        registry: opts.registry,
        stop: opts.stop,
        jobs: Mutex::new(HashMap::new()),
        consumers: Mutex::new((Vec::new(), Instant::now() - CONSUMER_REFRESH * 2)),
        fixed_stages: opts.stages,
        max_threads: opts.max_threads,
        counters: Counters::default(),
        abort_item: std::env::var(FAULT_ABORT_ENV)
            .ok()
            .filter(|s| !s.is_empty()),
        tmp_name: format!("worker-{:016x}", rand::random::<u64>()),
    });
    if let Some(stages) = &shared.fixed_stages {
        let mut list = Vec::new();
        for s in stages {
            let consumer = rt.block_on(shared.pool.stage_consumer(s))?;
            list.push(ConsumerRef {
                stage: s.clone(),
                consumer,
            });
        }
        order_consumers(&mut list);
        *lock(&shared.consumers) = (list, Instant::now());
    }
    let mut threads = Vec::new();
    for k in 0..opts.slots.max(1) {
        let s = shared.clone();
        let h = std::thread::Builder::new()
            .name(format!("slot-{k}"))
            .spawn(move || slot_loop(&s))
            .map_err(|e| NatsError::Op {
                what: "starting a worker slot".into(),
                reason: e.to_string(),
            })?;
        threads.push(h);
    }
    for h in threads {
        let _ = h.join();
    }
    let c = &shared.counters;
    Ok(WorkerSummary {
        computed: c.computed.load(Ordering::Relaxed),
        cached: c.cached.load(Ordering::Relaxed),
        failed: c.failed.load(Ordering::Relaxed),
        dropped: c.dropped.load(Ordering::Relaxed),
    })
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|p| p.into_inner())
}

/// Downstream stages first, the ingest stage last: a worker finishes items before it
/// starts new ones, which keeps the number of items in flight low.
fn order_consumers(list: &mut [ConsumerRef]) {
    list.sort_by_key(|c| (c.stage == crate::pipeline::INPUT_STAGE, c.stage.clone()));
}

fn slot_loop(s: &Arc<Shared>) {
    let mut prepared: HashMap<(String, String), Prepared> = HashMap::new();
    let mut idle = Duration::from_millis(2);
    while !s.stop.load(Ordering::Relaxed) {
        let consumers = match s.consumers() {
            Ok(c) => c,
            Err(e) => {
                tracing::warn!(error = %e, "listing stage consumers; retrying");
                std::thread::sleep(Duration::from_millis(500));
                continue;
            }
        };
        let mut got = None;
        for c in &consumers {
            match s.rt.block_on(fetch_one(&c.consumer)) {
                Ok(Some(m)) => {
                    got = Some(m);
                    break;
                }
                Ok(None) => {}
                Err(e) => {
                    tracing::debug!(stage = %c.stage, error = %e, "fetch failed");
                }
            }
        }
        match got {
            Some(msg) => {
                idle = Duration::from_millis(2);
                if let Err(e) = s.handle(msg, &mut prepared) {
                    // NATS unreachable or similar: the message is not acked and comes back.
                    tracing::warn!(error = %e, "message left for redelivery");
                    std::thread::sleep(Duration::from_millis(200));
                }
            }
            None => {
                std::thread::sleep(idle);
                idle = (idle * 2).min(Duration::from_millis(100));
            }
        }
    }
}

/// How long one fetch may take before it is given up and issued again. A fetch is a
/// request the server answers at once (a message or "none"), but async-nats' `fetch` has no
/// deadline of its own: a request lost with a server restart (sent to the old connection,
/// or held by a server that was then killed) is never answered, and without this bound the
/// slot waited for it for ever while the restarted server held the job's work.
const FETCH_TIMEOUT: Duration = Duration::from_secs(5);

/// One message if the consumer has one now.
async fn fetch_one(
    c: &consumer::Consumer<consumer::pull::Config>,
) -> Result<Option<jetstream::Message>, NatsError> {
    let fetch = async {
        let mut batch = c
            .fetch()
            .max_messages(1)
            .messages()
            .await
            .map_err(super::op("fetching work"))?;
        match batch.next().await {
            Some(Ok(m)) => Ok(Some(m)),
            Some(Err(e)) => Err(super::op("fetching work")(e)),
            None => Ok(None),
        }
    };
    tokio::time::timeout(FETCH_TIMEOUT, fetch)
        .await
        .map_err(|_| NatsError::Op {
            what: "fetching work".into(),
            reason: format!("no answer within {FETCH_TIMEOUT:?} (server restarted?)"),
        })?
}

fn parse_key(h: &str) -> Option<[u8; 32]> {
    if h.len() != 64 {
        return None;
    }
    let mut out = [0u8; 32];
    for (k, b) in out.iter_mut().enumerate() {
        *b = u8::from_str_radix(h.get(2 * k..2 * k + 2)?, 16).ok()?;
    }
    Some(out)
}

/// Sends `AckProgress` for a message every `every` until dropped.
struct Heartbeat(tokio::task::JoinHandle<()>);

impl Heartbeat {
    fn start(rt: &tokio::runtime::Handle, msg: Arc<jetstream::Message>, every: Duration) -> Self {
        Heartbeat(rt.spawn(async move {
            loop {
                tokio::time::sleep(every).await;
                if let Err(e) = msg.ack_with(AckKind::Progress).await {
                    tracing::debug!(error = %e, "heartbeat failed");
                }
            }
        }))
    }
}

impl Drop for Heartbeat {
    fn drop(&mut self) {
        self.0.abort();
    }
}

impl Shared {
    fn consumers(&self) -> Result<Vec<ConsumerRef>, NatsError> {
        {
            let g = lock(&self.consumers);
            if self.fixed_stages.is_some() || g.1.elapsed() < CONSUMER_REFRESH {
                return Ok(g.0.clone());
            }
        }
        let ids = self.rt.block_on(self.pool.stage_ids())?;
        let mut list = Vec::new();
        for id in ids {
            let consumer = self.rt.block_on(self.pool.stage_consumer(&id))?;
            list.push(ConsumerRef {
                stage: id,
                consumer,
            });
        }
        order_consumers(&mut list);
        *lock(&self.consumers) = (list.clone(), Instant::now());
        Ok(list)
    }

    fn job(&self, id: &str) -> Result<Option<Arc<DistJob>>, NatsError> {
        if let Some((j, at)) = lock(&self.jobs).get(id) {
            if at.elapsed() < JOB_REFRESH {
                return Ok(Some(j.clone()));
            }
        }
        let j = self.rt.block_on(self.pool.job(id))?.map(Arc::new);
        if let Some(j) = &j {
            lock(&self.jobs).insert(id.to_string(), (j.clone(), Instant::now()));
        }
        Ok(j)
    }

    fn ack(&self, msg: &jetstream::Message) -> Result<(), NatsError> {
        self.rt
            .block_on(msg.ack())
            .map_err(super::op("acking work"))
    }

    fn drop_msg(&self, msg: &jetstream::Message, why: &str) -> Result<(), NatsError> {
        tracing::info!(why, "dropping work message");
        self.counters.dropped.fetch_add(1, Ordering::Relaxed);
        self.ack(msg)
    }

    /// An artifact from the local cache or the shared folder.
    fn artifact(
        &self,
        shared: &SharedArtifacts,
        root: &[u8; 32],
        key: &[u8; 32],
    ) -> Option<Artifacts> {
        if let Ok(Some(a)) = self.store.get_artifacts(root, key) {
            return Some(a);
        }
        let a = shared.get(key)?;
        self.cache_locally(root, key, &a);
        Some(a)
    }

    fn cache_locally(&self, root: &[u8; 32], key: &[u8; 32], a: &Artifacts) {
        match self.store.prepare_artifacts(a) {
            Ok(record) => {
                if let Err(e) = self.store.put_artifact_records(root, &[(*key, record)]) {
                    tracing::warn!(error = %e, "local cache write failed");
                }
            }
            Err(e) => tracing::warn!(error = %e, "local cache write failed"),
        }
    }

    /// Writes the files of the item's finished stages (by the ledger's cache keys).
    fn sink(
        &self,
        job: &DistJob,
        shared: &SharedArtifacts,
        root: &[u8; 32],
        item: &str,
        ledger: &DistLedger,
    ) -> Result<(), String> {
        let p = &job.record.pipeline;
        let mut arts: Vec<(String, Option<Artifacts>)> = Vec::new();
        for st in &p.stages {
            if !p.sink.stages.as_ref().is_none_or(|l| l.contains(&st.id)) {
                continue;
            }
            let a = ledger
                .ledger
                .stages
                .get(&st.id)
                .filter(|e| e.state == StageState::Done)
                .and_then(|e| parse_key(&e.cache_key))
                .map(|k| {
                    self.artifact(shared, root, &k).ok_or_else(|| {
                        format!(
                            "the artifact of stage `{}` is missing from the shared folder",
                            st.id
                        )
                    })
                })
                .transpose()?;
            arts.push((st.id.clone(), a));
        }
        let view: Vec<(&str, Option<&Artifacts>)> = arts
            .iter()
            .map(|(id, a)| (id.as_str(), a.as_ref()))
            .collect();
        // Each worker process stages its writes in its own folder inside the job's staging
        // folder (many machines write at once); the pool removes it when the job ends.
        let tmp = staging_dir(&p.sink.dir, &job.record.id).join(&self.tmp_name);
        write_item_outputs(&p.sink.dir, item, &view, &tmp).map_err(|e| e.to_string())
    }

    /// Dead-letters the item of `m` (writing its finished stages' files first) and acks.
    fn dead_letter(
        &self,
        msg: &jetstream::Message,
        job: &DistJob,
        m: &WorkMsg,
        attempts: u32,
        error: String,
    ) -> Result<(), NatsError> {
        tracing::warn!(item = %m.item.id, stage = %m.stage, %error, "item failed");
        let shared = SharedArtifacts::new(&job.artifacts);
        if let Some(root) = m.root.as_deref().and_then(parse_key) {
            let ledger = self
                .rt
                .block_on(self.pool.item_ledger(&m.job, &m.item.id))?;
            if let Err(e) = self.sink(job, &shared, &root, &m.item.id, &ledger) {
                tracing::warn!(error = %e, "writing the finished stages of a failed item");
            }
        }
        self.rt
            .block_on(self.pool.dead_letter(m, attempts, error))?;
        self.counters.failed.fetch_add(1, Ordering::Relaxed);
        self.ack(msg)
    }

    fn handle(
        &self,
        msg: jetstream::Message,
        prepared: &mut HashMap<(String, String), Prepared>,
    ) -> Result<(), NatsError> {
        let delivered = msg.info().map(|i| i.delivered.max(1) as u32).unwrap_or(1);
        let m: WorkMsg = match serde_json::from_slice(&msg.payload) {
            Ok(m) => m,
            Err(e) => return self.drop_msg(&msg, &format!("unreadable work message: {e}")),
        };
        let Some(job) = self.job(&m.job)? else {
            return self.drop_msg(&msg, "job not found");
        };
        if job.record.state == JobState::Cancelled {
            return self.drop_msg(&msg, "job cancelled");
        }
        if m.epoch < job.epoch {
            return self.drop_msg(&msg, "work of an earlier feed of the job");
        }
        let pipeline: &Pipeline = &job.record.pipeline;
        let Some(si) = pipeline.stages.iter().position(|s| s.id == m.stage) else {
            return self.drop_msg(&msg, "stage not in the job's pipeline");
        };
        let spec = &pipeline.stages[si];
        let max_attempts = pipeline
            .retry
            .max_attempts
            .min((self.pool.delivery.max_deliver - 1).max(1) as u32)
            .max(1);
        let shared = SharedArtifacts::new(&job.artifacts);

        // Root hash (the ingest stage reads the input).
        let mut m = m;
        let mut content = None;
        let root = match m.root.as_deref() {
            Some(h) => match parse_key(h) {
                Some(r) => r,
                None => return self.drop_msg(&msg, "bad root hash"),
            },
            None => {
                let (r, bytes) = root_hash(&m.item);
                content = bytes;
                m.root = Some(hex(&r));
                r
            }
        };
        if spec.inputs.is_empty() {
            let ledger = self
                .rt
                .block_on(self.pool.start_feed(&m.job, &m.item.id, m.epoch))?;
            if ledger.epoch != m.epoch {
                return self.drop_msg(&msg, "work of an earlier feed of the item");
            }
            if ledger
                .ledger
                .record
                .as_ref()
                .is_some_and(|r| r.done && r.root_hash == hex(&root))
            {
                let end = self
                    .rt
                    .block_on(self.pool.record_end(&m.job, &m.item.id, m.epoch, None))?;
                self.rt.block_on(self.pool.publish_event(&Event::new(
                    &m,
                    EventKind::Skipped,
                    end,
                )))?;
                return self.ack(&msg);
            }
        }

        // The stage, prepared once per slot and job.
        let pkey = (m.job.clone(), m.stage.clone());
        if !prepared.contains_key(&pkey) {
            let prep = match self.prepare(spec) {
                Ok(p) => p,
                Err(e) => return self.dead_letter(&msg, &job, &m, delivered, e),
            };
            prepared.insert(pkey.clone(), prep);
        }
        let Some(prep) = prepared.get_mut(&pkey) else {
            return Ok(());
        };
        // The keys of the input stages (in the order of `inputs`), then of the wired ports.
        let mut input_keys: HashMap<&str, [u8; 32]> = HashMap::new();
        for (id, h) in spec.inputs.iter().zip(&m.inputs) {
            match parse_key(h) {
                Some(k) => input_keys.insert(id.as_str(), k),
                None => return self.drop_msg(&msg, "bad input key"),
            };
        }
        let mut bound = Vec::new();
        for (port, stage, artifact) in &prep.bindings {
            match input_keys.get(stage.as_str()) {
                Some(k) => bound.push((port.as_str(), *k, artifact.as_str())),
                None => return self.drop_msg(&msg, "a wired input's key is missing"),
            }
        }
        let key = stage_key(&prep.salt, &root, !spec.inputs.is_empty(), &bound);
        let t0 = Instant::now();
        let mut was_cached = true;
        // This delivery's attempt: the ledger's count when it computes, else the delivery.
        let mut attempt = delivered;
        let artifacts = match self.artifact(&shared, &root, &key) {
            Some(a) => a,
            None => {
                was_cached = false;
                let mut fetched: HashMap<&str, Arc<Artifacts>> = HashMap::new();
                let mut upstream = Vec::new();
                for (port, stage, artifact) in &prep.bindings {
                    let a = match fetched.get(stage.as_str()) {
                        Some(a) => Some(a.clone()),
                        None => input_keys
                            .get(stage.as_str())
                            .and_then(|k| self.artifact(&shared, &root, k))
                            .map(Arc::new),
                    };
                    match a {
                        Some(a) => {
                            fetched.insert(stage.as_str(), a.clone());
                            upstream.push(Wired {
                                port: port.clone(),
                                from_stage: stage.clone(),
                                artifacts: a,
                                artifact: artifact.clone(),
                            });
                        }
                        None => {
                            let id = stage;
                            let e = StageError::Transient(format!(
                                "the artifact of upstream stage `{id}` is missing from the shared folder {}",
                                shared.dir().display()
                            ));
                            return self.retry_or_fail(
                                &msg,
                                &job,
                                &m,
                                delivered,
                                max_attempts,
                                e,
                                &key,
                            );
                        }
                    }
                }
                // A redelivered message starts computing again: count the attempt in the
                // ledger (deliveries alone also count server restarts and lost acks).
                if delivered > 1 {
                    let (n, error) = self.rt.block_on(self.pool.begin_attempt(&m))?;
                    if n > max_attempts {
                        let error = error.unwrap_or_else(|| {
                            format!(
                                "its worker was lost (killed or crashed) during each of {} attempts, without reporting an error",
                                n - 1
                            )
                        });
                        return self.dead_letter(&msg, &job, &m, n - 1, error);
                    }
                    attempt = n;
                }
                if self.abort_item.as_deref() == Some(m.item.id.as_str()) {
                    eprintln!("fault injection: aborting on item {}", m.item.id);
                    std::process::abort();
                }
                let msg_arc = Arc::new(msg.clone());
                let _hb = Heartbeat::start(&self.rt, msg_arc, self.pool.delivery.ack_wait / 3);
                let result = compute(prep, &m, content.as_deref(), &upstream);
                match result {
                    Ok(a) => a,
                    Err(e) => {
                        return self.retry_or_fail(&msg, &job, &m, attempt, max_attempts, e, &key)
                    }
                }
            }
        };
        if !was_cached {
            if let Err(e) = shared.put(&key, &artifacts) {
                let e = StageError::Transient(format!(
                    "writing the shared folder {}: {e}",
                    shared.dir().display()
                ));
                return self.retry_or_fail(&msg, &job, &m, attempt, max_attempts, e, &key);
            }
            self.cache_locally(&root, &key, &artifacts);
            self.counters.computed.fetch_add(1, Ordering::Relaxed);
        } else {
            self.counters.cached.fetch_add(1, Ordering::Relaxed);
        }
        let entry = LedgerEntry {
            state: StageState::Done,
            attempts: if was_cached { 0 } else { attempt },
            error: None,
            started_ms: 0,
            finished_ms: now_ms(),
            duration_ms: t0.elapsed().as_secs_f64() * 1e3,
            cache_key: hex(&key),
            cached: was_cached,
        };
        let ledger = self.rt.block_on(self.pool.record_stage(&m, entry))?;
        if ledger.epoch != m.epoch {
            return self.drop_msg(&msg, "work of an earlier feed of the item");
        }
        // Downstream stages whose inputs are all done.
        let done_key = |id: &str| {
            ledger
                .ledger
                .stages
                .get(id)
                .filter(|e| e.state == StageState::Done)
                .map(|e| e.cache_key.clone())
        };
        for d in pipeline.downstream(&m.stage) {
            let Some(dspec) = pipeline.stages.iter().find(|s| s.id == d) else {
                continue;
            };
            let keys: Option<Vec<String>> = dspec.inputs.iter().map(|i| done_key(i)).collect();
            if let Some(inputs) = keys {
                self.rt.block_on(self.pool.publish_work(&WorkMsg {
                    job: m.job.clone(),
                    epoch: m.epoch,
                    stage: d.clone(),
                    item: m.item.clone(),
                    root: m.root.clone(),
                    inputs,
                }))?;
            }
        }
        // The item's end.
        if pipeline.stages.iter().all(|s| done_key(&s.id).is_some()) {
            if let Err(e) = self.sink(&job, &shared, &root, &m.item.id, &ledger) {
                let e = StageError::Transient(format!("sink: {e}"));
                return self.retry_or_fail(&msg, &job, &m, attempt, max_attempts, e, &key);
            }
            let end = self.rt.block_on(self.pool.record_end(
                &m.job,
                &m.item.id,
                m.epoch,
                Some(ItemRecord {
                    done: true,
                    root_hash: hex(&root),
                    finished_ms: now_ms(),
                    error: None,
                    failed_stage: None,
                }),
            ))?;
            if end.prev == Some(false) {
                self.rt
                    .block_on(self.pool.remove_dead(&m.job, &m.item.id))?;
            }
            self.rt.block_on(
                self.pool
                    .publish_event(&Event::new(&m, EventKind::Done, end)),
            )?;
        }
        self.ack(&msg)
    }

    fn prepare(&self, spec: &crate::pipeline::StageSpec) -> Result<Prepared, String> {
        let kind = self
            .registry
            .get(&spec.kind)
            .ok_or_else(|| format!("this worker has no stage kind `{}`", spec.kind))?;
        let params = kind.canonical_params(&spec.params)?;
        let salt = stage_salt(kind.as_ref(), &params).map_err(|e| e.to_string())?;
        let mut bindings: Vec<(String, String, String)> = spec
            .bindings
            .iter()
            .map(|b| {
                (
                    b.port.clone(),
                    b.stage.clone(),
                    pano_contract::port::artifact_name(&b.output),
                )
            })
            .collect();
        bindings.sort();
        Ok(Prepared {
            kind,
            bindings,
            params,
            salt,
            threads: spec
                .threads
                .min(self.max_threads.unwrap_or(usize::MAX))
                .max(1),
            instance: None,
            pool: None,
        })
    }

    /// A failed computation: nak'ed for a retry after the pipeline's backoff while
    /// attempts remain and retrying can help, else dead-lettered.
    #[allow(clippy::too_many_arguments)]
    fn retry_or_fail(
        &self,
        msg: &jetstream::Message,
        job: &DistJob,
        m: &WorkMsg,
        attempt: u32,
        max_attempts: u32,
        e: StageError,
        key: &[u8; 32],
    ) -> Result<(), NatsError> {
        if e.retryable() && attempt < max_attempts {
            tracing::warn!(item = %m.item.id, stage = %m.stage, error = %e, attempt, "stage failed; retrying");
            let entry = LedgerEntry {
                state: StageState::Pending,
                attempts: attempt,
                error: Some(e.to_string()),
                started_ms: 0,
                finished_ms: now_ms(),
                duration_ms: 0.0,
                cache_key: hex(key),
                cached: false,
            };
            self.rt.block_on(self.pool.record_stage(m, entry))?;
            let delay = Duration::from_millis(
                job.record
                    .pipeline
                    .retry
                    .backoff_ms
                    .saturating_mul(1 << (attempt.max(1) - 1).min(16)),
            );
            return self
                .rt
                .block_on(msg.ack_with(AckKind::Nak(Some(delay))))
                .map_err(super::op("nak"));
        }
        self.dead_letter(msg, job, m, attempt, e.to_string())
    }
}

/// Runs the stage (in its rayon pool, panics caught) on one item.
fn compute(
    prep: &mut Prepared,
    m: &WorkMsg,
    content: Option<&[u8]>,
    upstream: &[Wired],
) -> Result<Artifacts, StageError> {
    if prep.instance.is_none() {
        prep.instance = Some(prep.kind.instantiate(&prep.params)?);
    }
    if prep.pool.is_none() {
        prep.pool = rayon::ThreadPoolBuilder::new()
            .num_threads(prep.threads)
            .build()
            .ok();
    }
    let input = StageInput {
        item: &m.item,
        content,
        ports: upstream,
    };
    let pool = prep.pool.as_ref();
    let Some(inst) = prep.instance.as_mut() else {
        return Err(StageError::Failed("stage not instantiated".into()));
    };
    let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| match pool {
        Some(p) => p.install(|| inst.process(&input)),
        None => inst.process(&input),
    }));
    match run {
        Ok(r) => r,
        Err(p) => {
            prep.instance = None;
            Err(StageError::Failed(format!(
                "stage panicked: {}",
                panic_message(p.as_ref())
            )))
        }
    }
}
