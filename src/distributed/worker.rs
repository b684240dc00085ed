//! A NATS worker process: `slots` threads, each taking a batch of messages at a time from
//! the stage consumers it serves and running that stage on each message's item.
//!
//! For one message (an item at a stage), a slot:
//! 1. drops it when its job is gone or cancelled, or its feed is stale;
//! 2. at the ingest stage, computes the item's root hash (reading the input file) and
//!    acks items recorded done with the same content by an earlier feed (a `skipped`
//!    event; the job's settle map, [`super::settled`], says so);
//! 3. computes the cache key exactly as `panodecomp run` does and looks the artifact up in
//!    its local sled cache, then in the shared folder; on a miss it loads the upstream
//!    artifacts (carried inline in the message, or from the local cache or the shared
//!    folder), counts the attempt in the item's ledger record when the message is a
//!    redelivery (and dead-letters the item past the pipeline's `retry.max_attempts`:
//!    every earlier attempt failed or its worker died; a redelivery that finds the artifact
//!    done, as after a server restart, is no attempt), and runs the stage;
//! 4. keeps a small artifact inline for the next message, or writes a large one to the
//!    shared folder (fsynced) and its local cache; joins the item's ledger record only
//!    where lineages meet (a stage with several inputs, or several last stages); prepares
//!    work for each downstream stage whose inputs are now all done and, when every stage is
//!    done, writes the item's files and prepares its `done` event;
//! 5. then the batch's work and events are published together, and each message is acked
//!    once the server acked everything it led to. A failure that retrying can help is
//!    recorded and nak'ed with the pipeline's backoff; bad input is dead-lettered at once.
//!
//! Every step is idempotent (content-addressed artifacts, compare-and-set ledger updates,
//! de-duplicated publishes, an item settled once per feed), so a redelivery after a crash
//! anywhere in between repeats work but never changes a result or a count.
//!
//! A batch is as large as the stage's measured cost allows ([`BATCH_BUDGET`]: one message
//! for real stages, up to [`MAX_BATCH`] for trivial ones), and in-progress heartbeats
//! (`AckProgress`, every third of the ack wait) cover every message of it until it is acked.

use super::settled::{fingerprint, locate, Chunk};
use super::shared::SharedArtifacts;
use super::wire::{Carried, DistJob, Event, EventKind, WorkMsg};
use super::{NatsError, PoolHandles};
use crate::artifacts::Artifacts;
use crate::job::JobState;
use crate::pipeline::Pipeline;
use crate::registry::{Registry, Stage, StageError, StageInput, StageKind, Wired};
use crate::runtime::{
    panic_message, root_hash, stage_key, stage_salt, staging_dir, write_item_outputs,
};
use crate::store::{encode_artifacts, hex, now_ms, LedgerEntry, StageState, Store};
use async_nats::jetstream::{self, consumer, AckKind};
use futures::StreamExt;
use std::collections::{BTreeMap, HashMap};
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
    /// Settle map chunks read for skip decisions, by (job, feed, chunk), newest last.
    chunks: Mutex<Vec<(ChunkId, Option<Arc<Chunk>>)>>,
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
        chunks: Mutex::new(Vec::new()),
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

/// The wall time one batch should take at most: its messages wait for each other (and
/// their acks for the whole batch), so it stays far below any ack wait.
const BATCH_BUDGET: Duration = Duration::from_millis(50);
/// Messages of one batch at most.
const MAX_BATCH: usize = 64;

/// The batch size for a stage whose messages took `cost` seconds each (1 until measured).
fn batch_size(cost: Option<f64>) -> usize {
    match cost {
        Some(c) if c > 0.0 => ((BATCH_BUDGET.as_secs_f64() / c) as usize).clamp(1, MAX_BATCH),
        Some(_) => MAX_BATCH,
        None => 1,
    }
}

fn slot_loop(s: &Arc<Shared>) {
    let mut prepared: HashMap<(String, String), Prepared> = HashMap::new();
    // Seconds per message, per stage (moving average).
    let mut cost: HashMap<String, f64> = HashMap::new();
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
            let n = batch_size(cost.get(&c.stage).copied());
            match s.rt.block_on(fetch_batch(&c.consumer, n)) {
                Ok(msgs) if !msgs.is_empty() => {
                    got = Some((c.stage.clone(), msgs));
                    break;
                }
                Ok(_) => {}
                Err(e) => {
                    tracing::debug!(stage = %c.stage, error = %e, "fetch failed");
                }
            }
        }
        match got {
            Some((stage, msgs)) => {
                idle = Duration::from_millis(2);
                let (n, t0) = (msgs.len(), Instant::now());
                if !s.handle_batch(msgs, &mut prepared) {
                    // NATS unreachable or similar: what was not acked comes back.
                    std::thread::sleep(Duration::from_millis(200));
                }
                let per = t0.elapsed().as_secs_f64() / n as f64;
                let c = cost.entry(stage).or_insert(per);
                *c = 0.7 * *c + 0.3 * per;
            }
            None => {
                std::thread::sleep(idle);
                idle = (idle * 2).min(Duration::from_millis(100));
            }
        }
    }
}

/// How long one fetch may take before it is given up and issued again. A fetch is a
/// request the server answers at once (the messages it has, then "no more"), but
/// async-nats' `fetch` has no deadline of its own: a request lost with a server restart
/// (sent to the old connection, or held by a server that was then killed) is never
/// answered, and without this bound the slot waited for it for ever while the restarted
/// server held the job's work.
const FETCH_TIMEOUT: Duration = Duration::from_secs(5);

/// Up to `n` messages the consumer has now.
async fn fetch_batch(
    c: &consumer::Consumer<consumer::pull::Config>,
    n: usize,
) -> Result<Vec<jetstream::Message>, NatsError> {
    let mut out = Vec::new();
    let fetch = async {
        let mut batch = c
            .fetch()
            .max_messages(n)
            .messages()
            .await
            .map_err(super::op("fetching work"))?;
        while let Some(m) = batch.next().await {
            match m {
                Ok(m) => out.push(m),
                Err(e) if out.is_empty() => return Err(super::op("fetching work")(e)),
                Err(_) => break,
            }
        }
        Ok(())
    };
    let res = tokio::time::timeout(FETCH_TIMEOUT, fetch).await;
    match res {
        Ok(Ok(())) => Ok(out),
        // Messages already in hand are handled; the rest of the batch comes back.
        Ok(Err(_)) | Err(_) if !out.is_empty() => Ok(out),
        Ok(Err(e)) => Err(e),
        Err(_) => Err(NatsError::Op {
            what: "fetching work".into(),
            reason: format!("no answer within {FETCH_TIMEOUT:?} (server restarted?)"),
        }),
    }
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

/// Sends `AckProgress` for messages every `every` until dropped.
struct Heartbeat(tokio::task::JoinHandle<()>);

impl Heartbeat {
    fn start(rt: &tokio::runtime::Handle, msgs: Vec<jetstream::Message>, every: Duration) -> Self {
        Heartbeat(rt.spawn(async move {
            loop {
                tokio::time::sleep(every).await;
                for msg in &msgs {
                    if let Err(e) = msg.ack_with(AckKind::Progress).await {
                        tracing::debug!(error = %e, "heartbeat failed");
                    }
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

/// What handling one message leads to: work and events to publish, then its ack (`None`:
/// left unacked, for redelivery).
#[derive(Default)]
struct Outcome {
    work: Vec<WorkMsg>,
    events: Vec<Event>,
    ack: Option<AckKind>,
}

/// Settle map chunks a worker keeps for skip decisions.
const CACHED_CHUNKS: usize = 4;

/// A settle map chunk of a feed of a job: (job, feed, chunk number).
type ChunkId = (String, u64, u64);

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

    fn drop_msg(&self, out: &mut Outcome, why: &str) -> Result<(), NatsError> {
        tracing::info!(why, "dropping work message");
        self.counters.dropped.fetch_add(1, Ordering::Relaxed);
        out.ack = Some(AckKind::Ack);
        Ok(())
    }

    /// Handles a batch of messages of one stage, then publishes what they led to and acks
    /// each message whose publishes the server acked. `false` when NATS failed.
    fn handle_batch(
        &self,
        msgs: Vec<jetstream::Message>,
        prepared: &mut HashMap<(String, String), Prepared>,
    ) -> bool {
        let _hb = Heartbeat::start(&self.rt, msgs.clone(), self.pool.delivery.ack_wait / 3);
        let mut pending = Vec::with_capacity(msgs.len());
        let mut ok = true;
        for msg in msgs {
            // A redelivered message (its earlier worker may have died on it) is handled
            // alone: what the batch did before it is acked first, and it is acked at once,
            // so a poison item in the batch costs no other item an attempt more than once.
            let alone = msg.info().is_ok_and(|i| i.delivered > 1);
            if alone {
                ok &= self.flush(std::mem::take(&mut pending));
            }
            let mut out = Outcome::default();
            if let Err(e) = self.handle(&msg, prepared, &mut out) {
                // NATS is unreachable or similar: this message and the rest of the batch
                // are left for redelivery.
                tracing::warn!(error = %e, "messages left for redelivery");
                ok = false;
                break;
            }
            pending.push((msg, out));
            if alone {
                ok &= self.flush(std::mem::take(&mut pending));
            }
        }
        ok &= self.flush(pending);
        ok
    }

    /// Publishes what handled messages led to, waits for the server's acks together, then
    /// acks each message whose publishes were all acknowledged. `false` when NATS failed.
    fn flush(&self, outs: Vec<(jetstream::Message, Outcome)>) -> bool {
        if outs.is_empty() {
            return true;
        }
        let pool = &self.pool;
        let mut ok = true;
        self.rt.block_on(async {
            // Send everything, then wait for the server's acks together (each ack has its
            // own deadline, so an outage costs one deadline, not one per publish).
            let mut acks = Vec::new();
            let mut failed = vec![false; outs.len()];
            for (k, (_, out)) in outs.iter().enumerate() {
                for w in &out.work {
                    match pool.send_work(w).await {
                        Ok(a) => acks.push((k, a)),
                        Err(e) => {
                            tracing::warn!(error = %e, "publishing work");
                            failed[k] = true;
                        }
                    }
                }
                for e in &out.events {
                    match pool.send_event(e).await {
                        Ok(a) => acks.push((k, a)),
                        Err(e) => {
                            tracing::warn!(error = %e, "publishing an event");
                            failed[k] = true;
                        }
                    }
                }
            }
            let results = futures::future::join_all(
                acks.into_iter().map(|(k, a)| async move { (k, a.await) }),
            )
            .await;
            for (k, r) in results {
                if let Err(e) = r {
                    tracing::warn!(error = %e, "publish not acknowledged");
                    failed[k] = true;
                }
            }
            for ((msg, out), failed) in outs.into_iter().zip(failed) {
                match out.ack {
                    Some(kind) if !failed => {
                        if let Err(e) = msg.ack_with(kind).await {
                            tracing::warn!(error = %e, "acking work");
                            ok = false;
                        }
                    }
                    Some(_) => ok = false,
                    None => {}
                }
            }
        });
        ok
    }

    /// The artifacts of `m`'s stage as the item's ledger record has them (an earlier
    /// delivery got as far as a join before the message came back).
    fn recorded(
        &self,
        m: &WorkMsg,
        shared: &SharedArtifacts,
        root: &[u8; 32],
        key: &[u8; 32],
    ) -> Option<Artifacts> {
        let l = match self.rt.block_on(self.pool.item_ledger(&m.job, &m.item.id)) {
            Ok(l) => l?,
            Err(e) => {
                tracing::debug!(error = %e, "reading an item's ledger record");
                return None;
            }
        };
        let c = l
            .done
            .get(&m.stage)
            .filter(|c| l.epoch == m.epoch && c.key == hex(key))?;
        self.carried_artifact(shared, root, c)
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

    /// A finished stage's artifacts: inline in what the message carried, else from the
    /// local cache or the shared folder.
    fn carried_artifact(
        &self,
        shared: &SharedArtifacts,
        root: &[u8; 32],
        c: &Carried,
    ) -> Option<Artifacts> {
        if c.inline.is_some() {
            return c.artifacts();
        }
        self.artifact(shared, root, &parse_key(&c.key)?)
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

    /// Whether an earlier feed recorded the item in slot `index` done with fingerprint `fp`.
    fn done_before(&self, job: &str, epoch: u64, index: u64, fp: u64) -> Result<bool, NatsError> {
        let (n, slot) = locate(index);
        let key = (job.to_string(), epoch, n);
        let cached = lock(&self.chunks)
            .iter()
            .find(|(k, _)| *k == key)
            .map(|(_, c)| c.clone());
        let chunk = match cached {
            Some(c) => c,
            None => {
                let c = self
                    .rt
                    .block_on(self.pool.chunk(job, n))?
                    .map(|(c, _)| Arc::new(c));
                let mut g = lock(&self.chunks);
                g.retain(|(k, _)| *k != key);
                g.push((key, c.clone()));
                if g.len() > CACHED_CHUNKS {
                    g.remove(0);
                }
                c
            }
        };
        Ok(chunk.is_some_and(|c| c.done_with(slot, fp)))
    }

    /// Writes the files of the item's finished stages.
    fn sink(
        &self,
        job: &DistJob,
        shared: &SharedArtifacts,
        root: &[u8; 32],
        item: &str,
        done: &BTreeMap<String, Carried>,
    ) -> Result<(), String> {
        let p = &job.record.pipeline;
        let mut arts: Vec<(String, Option<Artifacts>)> = Vec::new();
        for st in &p.stages {
            if !p.sink.stages.as_ref().is_none_or(|l| l.contains(&st.id)) {
                continue;
            }
            let a = done
                .get(&st.id)
                .map(|c| {
                    self.carried_artifact(shared, root, c).ok_or_else(|| {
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
        out: &mut Outcome,
        job: &DistJob,
        m: &WorkMsg,
        attempts: u32,
        error: String,
    ) -> Result<(), NatsError> {
        tracing::warn!(item = %m.item.id, stage = %m.stage, %error, "item failed");
        let shared = SharedArtifacts::new(&job.artifacts);
        if let Some(root) = m.root.as_deref().and_then(parse_key) {
            let mut done = m.done.clone();
            if let Some(l) = self
                .rt
                .block_on(self.pool.item_ledger(&m.job, &m.item.id))?
                .filter(|l| l.epoch == m.epoch)
            {
                done.extend(l.done);
            }
            if let Err(e) = self.sink(job, &shared, &root, &m.item.id, &done) {
                tracing::warn!(error = %e, "writing the finished stages of a failed item");
            }
        }
        self.rt
            .block_on(self.pool.dead_letter(m, attempts, error))?;
        self.counters.failed.fetch_add(1, Ordering::Relaxed);
        out.ack = Some(AckKind::Ack);
        Ok(())
    }

    fn handle(
        &self,
        msg: &jetstream::Message,
        prepared: &mut HashMap<(String, String), Prepared>,
        out: &mut Outcome,
    ) -> Result<(), NatsError> {
        let delivered = msg.info().map(|i| i.delivered.max(1) as u32).unwrap_or(1);
        let m: WorkMsg = match serde_json::from_slice(&msg.payload) {
            Ok(m) => m,
            Err(e) => return self.drop_msg(out, &format!("unreadable work message: {e}")),
        };
        let Some(job) = self.job(&m.job)? else {
            return self.drop_msg(out, "job not found");
        };
        if job.record.state == JobState::Cancelled {
            return self.drop_msg(out, "job cancelled");
        }
        if m.epoch < job.epoch {
            return self.drop_msg(out, "work of an earlier feed of the job");
        }
        let pipeline: &Pipeline = &job.record.pipeline;
        let Some(si) = pipeline.stages.iter().position(|s| s.id == m.stage) else {
            return self.drop_msg(out, "stage not in the job's pipeline");
        };
        let spec = &pipeline.stages[si];
        let max_attempts = pipeline
            .retry
            .max_attempts
            .min((self.pool.delivery.max_deliver - 1).max(1) as u32)
            .max(1);
        let shared = SharedArtifacts::new(&job.artifacts);
        // A redelivered message may have left the item a ledger record (its attempts):
        // the item's end purges it.
        let mut keyed = m.keyed || delivered > 1;

        // Root hash (the ingest stage reads the input).
        let mut m = m;
        let mut content = None;
        let root = match m.root.as_deref() {
            Some(h) => match parse_key(h) {
                Some(r) => r,
                None => return self.drop_msg(out, "bad root hash"),
            },
            None => {
                let (r, bytes) = root_hash(&m.item);
                content = bytes;
                m.root = Some(hex(&r));
                r
            }
        };
        let fp = fingerprint(&m.item.id, &hex(&root));
        // An item done with the same content in an earlier feed is skipped (the first
        // feed has nothing to skip).
        if spec.inputs.is_empty()
            && m.epoch > 1
            && self.done_before(&m.job, m.epoch, m.index, fp)?
        {
            out.events
                .push(Event::new(&m, EventKind::Skipped, fp, keyed));
            out.ack = Some(AckKind::Ack);
            return Ok(());
        }

        // The stage, prepared once per slot and job.
        let pkey = (m.job.clone(), m.stage.clone());
        if !prepared.contains_key(&pkey) {
            let prep = match self.prepare(spec) {
                Ok(p) => p,
                Err(e) => return self.dead_letter(out, &job, &m, delivered, e),
            };
            prepared.insert(pkey.clone(), prep);
        }
        let Some(prep) = prepared.get_mut(&pkey) else {
            return Ok(());
        };
        // The keys of the input stages, then of the wired ports.
        let mut input_keys: HashMap<&str, [u8; 32]> = HashMap::new();
        for id in &spec.inputs {
            match m.done.get(id).and_then(|c| parse_key(&c.key)) {
                Some(k) => input_keys.insert(id.as_str(), k),
                None => return self.drop_msg(out, "an input stage's key is missing"),
            };
        }
        let mut bound = Vec::new();
        for (port, stage, artifact) in &prep.bindings {
            match input_keys.get(stage.as_str()) {
                Some(k) => bound.push((port.as_str(), *k, artifact.as_str())),
                None => return self.drop_msg(out, "a wired input's key is missing"),
            }
        }
        let key = stage_key(&prep.salt, &root, !spec.inputs.is_empty(), &bound);
        let mut was_cached = true;
        // This delivery's attempt: the ledger's count when it computes, else the delivery.
        let mut attempt = delivered;
        let found = self.artifact(&shared, &root, &key).or_else(|| {
            // A redelivery whose stage an earlier delivery finished is no attempt.
            (delivered > 1)
                .then(|| self.recorded(&m, &shared, &root, &key))
                .flatten()
        });
        let artifacts = match found {
            Some(a) => a,
            None => {
                was_cached = false;
                let mut fetched: HashMap<&str, Arc<Artifacts>> = HashMap::new();
                let mut upstream = Vec::new();
                for (port, stage, artifact) in &prep.bindings {
                    let a = match fetched.get(stage.as_str()) {
                        Some(a) => Some(a.clone()),
                        None => m
                            .done
                            .get(stage.as_str())
                            .and_then(|c| self.carried_artifact(&shared, &root, c))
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
                                out,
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
                        return self.dead_letter(out, &job, &m, n - 1, error);
                    }
                    attempt = n;
                }
                if self.abort_item.as_deref() == Some(m.item.id.as_str()) {
                    eprintln!("fault injection: aborting on item {}", m.item.id);
                    std::process::abort();
                }
                let result = compute(prep, &m, content.as_deref(), &upstream);
                match result {
                    Ok(a) => a,
                    Err(e) => {
                        return self.retry_or_fail(out, &job, &m, attempt, max_attempts, e, &key)
                    }
                }
            }
        };
        // Small artifacts travel inline with the item's next work; large ones go to the
        // shared folder (fsynced) before anything refers to them.
        // (A large artifact found in the local cache may have come from another job's
        // shared folder: `put` is a no-op when this job's folder has it.)
        let record = encode_artifacts(&artifacts);
        let me = Carried::new(&key, &record);
        if me.inline.is_none() {
            if let Err(e) = shared.put(&key, &artifacts) {
                let e = StageError::Transient(format!(
                    "writing the shared folder {}: {e}",
                    shared.dir().display()
                ));
                return self.retry_or_fail(out, &job, &m, attempt, max_attempts, e, &key);
            }
        }
        if !was_cached {
            // The local cache sits in front of the shared folder: an inline artifact never
            // goes there (it would only grow the cache with every item it passes).
            if me.inline.is_none() {
                self.cache_locally(&root, &key, &artifacts);
            }
            self.counters.computed.fetch_add(1, Ordering::Relaxed);
        } else {
            self.counters.cached.fetch_add(1, Ordering::Relaxed);
        }
        let mut done = m.done.clone();
        done.insert(m.stage.clone(), me);
        // Lineages meet in the item's ledger record: at a downstream stage with several
        // inputs, or at the end when the item has several last stages.
        let downstream: Vec<&crate::pipeline::StageSpec> = pipeline
            .stages
            .iter()
            .filter(|d| d.inputs.contains(&m.stage))
            .collect();
        let all_done =
            |d: &BTreeMap<String, Carried>| pipeline.stages.iter().all(|s| d.contains_key(&s.id));
        let join = downstream.iter().any(|d| d.inputs.len() > 1)
            || (downstream.is_empty() && !all_done(&done));
        if join {
            match self.rt.block_on(self.pool.join(&m, &done))? {
                Some(all) => done = all,
                None => return self.drop_msg(out, "work of an earlier feed of the item"),
            }
            keyed = true;
        }
        for d in downstream {
            if d.inputs.iter().all(|i| done.contains_key(i)) {
                out.work.push(WorkMsg {
                    job: m.job.clone(),
                    epoch: m.epoch,
                    stage: d.id.clone(),
                    item: m.item.clone(),
                    index: m.index,
                    root: m.root.clone(),
                    done: done.clone(),
                    keyed,
                });
            }
        }
        // The item's end.
        if all_done(&done) {
            if let Err(e) = self.sink(&job, &shared, &root, &m.item.id, &done) {
                let e = StageError::Transient(format!("sink: {e}"));
                return self.retry_or_fail(out, &job, &m, attempt, max_attempts, e, &key);
            }
            out.events.push(Event::new(&m, EventKind::Done, fp, keyed));
        }
        out.ack = Some(AckKind::Ack);
        Ok(())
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
        out: &mut Outcome,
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
            out.ack = Some(AckKind::Nak(Some(delay)));
            return Ok(());
        }
        self.dead_letter(out, job, m, attempt, e.to_string())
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
