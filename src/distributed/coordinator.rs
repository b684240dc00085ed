//! The pool of a NATS deployment (`panodecomp serve --nats`): it feeds each job's source
//! into the work stream, counts the items' end events into the job records, and
//! dead-letters messages the server gave up on (max-deliver advisories). Workers do the
//! computing; the pool holds no item state of its own, so it can restart at any time: a
//! feed resumes from its checkpoint, and events are counted once (by the settle map,
//! [`super::settled`], whose chunks it folds them into before it acks them).
//!
//! Submitting, status and cancel ([`submit_job`], [`job_status`], [`cancel_job`]) talk to
//! NATS directly, so they work from any machine that can reach it.

use super::settled::{locate, Chunk, Counts, End, Fold, CHUNK};
use super::wire::{DistJob, Event, EventKind, WorkMsg};
use super::{op, NatsError, PoolHandles};
use crate::job::{JobRecord, JobState};
use crate::pipeline::{Pipeline, INPUT_STAGE};
use crate::pool::Limits;
use crate::registry::Item;
use crate::runtime::SOURCE_STAGE;
use crate::store::{now_ms, DeadLetter};
use async_nats::jetstream::consumer;
use futures::StreamExt;
use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// How the pool runs.
#[derive(Clone)]
pub struct CoordinatorOptions {
    /// Items of one job between the feed and their end, at most (bounds the work stream).
    pub max_in_flight: u64,
    /// The pool's caps (`serve --max-*`): a queued job whose pipeline asks for more is
    /// refused (state `error`, with the reason), and at most `max_jobs` jobs run at once
    /// (the others wait queued, oldest first). Jobs submitted through NATS directly
    /// (`submit --nats`) never pass the HTTP API, so the pool applies them here.
    pub limits: Limits,
    pub stop: Arc<AtomicBool>,
}

/// Feed checkpoints: every this many items, or this often.
const CHECKPOINT_ITEMS: u64 = 512;
const CHECKPOINT_EVERY: Duration = Duration::from_millis(250);

/// Runs the pool until `opts.stop` is set.
pub async fn run_coordinator(pool: PoolHandles, opts: CoordinatorOptions) -> Result<(), NatsError> {
    let events = tokio::spawn(count_events(pool.clone(), opts.stop.clone()));
    let advisories = tokio::spawn(watch_max_deliveries(pool.clone(), opts.stop.clone()));
    let feeding: Arc<Mutex<HashSet<String>>> = Arc::default();
    // Finished jobs whose leftover ledger records were purged (by this process).
    let mut swept: HashSet<(String, u64)> = HashSet::new();
    while !opts.stop.load(Ordering::Relaxed) {
        match pool.jobs().await {
            Ok(mut jobs) => {
                jobs.sort_by_key(|j| j.record.created_ms);
                let mut running = jobs
                    .iter()
                    .filter(|j| j.record.state == JobState::Running)
                    .count();
                for j in jobs {
                    let id = j.record.id.clone();
                    if j.record.state == JobState::Queued {
                        if let Err(why) = opts.limits.check(&j.record.pipeline) {
                            if let Err(e) = refuse(&pool, &id, why).await {
                                tracing::warn!(job = %id, error = %e, "refusing a job");
                            }
                            continue;
                        }
                        if running >= opts.limits.max_jobs {
                            continue;
                        }
                        running += 1;
                    }
                    if j.finished() && !swept.contains(&(id.clone(), j.epoch)) {
                        // No item of a finished job is in flight: ledger records left by
                        // late duplicates (a redelivery after its item ended) go too.
                        let subject = format!("$KV.{}.{id}.>", pool.layout.ledger_bucket());
                        match pool.ledger_stream.purge().filter(subject).await {
                            Ok(_) => {
                                swept.insert((id.clone(), j.epoch));
                            }
                            Err(e) => {
                                tracing::debug!(job = %id, error = %e, "purging a job's ledger records")
                            }
                        }
                    }
                    if j.finished() {
                        // The workers' staging folders (empty unless a worker died mid-write).
                        let staging = crate::runtime::staging_dir(&j.record.pipeline.sink.dir, &id);
                        if staging.exists() {
                            let _ = std::fs::remove_dir_all(&staging);
                        }
                    }
                    let wants_feed = matches!(j.record.state, JobState::Queued | JobState::Running)
                        && !j.source_done;
                    let mut g = feeding.lock().unwrap_or_else(|p| p.into_inner());
                    if wants_feed && g.insert(id.clone()) {
                        let (pool, opts, feeding) = (pool.clone(), opts.clone(), feeding.clone());
                        tokio::spawn(async move {
                            if let Err(e) = feed(&pool, &id, &opts).await {
                                tracing::warn!(job = %id, error = %e, "feed interrupted; resuming");
                            }
                            feeding
                                .lock()
                                .unwrap_or_else(|p| p.into_inner())
                                .remove(&id);
                        });
                    }
                }
            }
            Err(e) => tracing::warn!(error = %e, "listing jobs"),
        }
        tokio::time::sleep(Duration::from_millis(250)).await;
    }
    events.abort();
    advisories.abort();
    Ok(())
}

/// Ends a queued job in error: its pipeline asks for more than the pool allows.
async fn refuse(pool: &PoolHandles, id: &str, why: String) -> Result<(), NatsError> {
    tracing::warn!(job = %id, %why, "job refused");
    pool.update_job(id, |j| {
        let mut j = j?;
        if j.record.state != JobState::Queued {
            return None;
        }
        j.record.state = JobState::Error;
        j.record.error = Some(format!("refused by the pool: {why}"));
        j.record.updated_ms = now_ms();
        Some(j)
    })
    .await?;
    Ok(())
}

/// Feeds a job's source from its checkpoint, bounded by `max_in_flight`.
async fn feed(pool: &PoolHandles, id: &str, opts: &CoordinatorOptions) -> Result<(), NatsError> {
    let Some(job) = pool
        .update_job(id, |j| {
            let mut j = j?;
            if j.record.state == JobState::Queued {
                j.record.state = JobState::Running;
                j.record.updated_ms = now_ms();
                Some(j)
            } else {
                None
            }
        })
        .await?
    else {
        return Ok(());
    };
    if job.record.state != JobState::Running || job.source_done {
        return Ok(());
    }
    let (epoch, start) = (job.epoch, job.fed);
    let pipeline = job.record.pipeline.clone();
    // The source is a blocking iterator: read it on a thread, a bounded channel apart.
    let (tx, mut rx) = tokio::sync::mpsc::channel::<Result<Item, (String, String)>>(256);
    let reader = {
        let pipeline = pipeline.clone();
        tokio::task::spawn_blocking(move || {
            let iter = match crate::source::open(&pipeline.source, &pipeline.input_roots) {
                Ok(i) => i,
                Err(e) => {
                    let _ = tx.blocking_send(Err((String::new(), e.to_string())));
                    return;
                }
            };
            for it in iter.skip(start as usize) {
                let v = it.map_err(|e| (e.entry().to_string(), e.to_string()));
                if tx.blocking_send(v).is_err() {
                    return;
                }
            }
        })
    };
    let mut fed = start;
    let mut settled = job.settled;
    let mut last_ckpt = (fed, std::time::Instant::now());
    // Publishes in flight: their acks are awaited together (before each checkpoint, which
    // must count only work the server has stored).
    let mut acks = Vec::new();
    while let Some(next) = rx.recv().await {
        if opts.stop.load(Ordering::Relaxed) {
            break;
        }
        // Back-pressure: wait while too many items of this job are in flight.
        while fed.saturating_sub(settled) >= opts.max_in_flight {
            await_acks(&mut acks).await?;
            tokio::time::sleep(Duration::from_millis(20)).await;
            let Some(j) = pool.job(id).await? else {
                return Ok(());
            };
            if j.record.state != JobState::Running || j.epoch != epoch {
                return Ok(());
            }
            settled = j.settled;
        }
        match next {
            Ok(item) => {
                acks.push(
                    pool.send_work(&WorkMsg {
                        job: id.to_string(),
                        epoch,
                        stage: INPUT_STAGE.into(),
                        item,
                        index: fed,
                        root: None,
                        done: BTreeMap::new(),
                        keyed: false,
                    })
                    .await?,
                );
                if acks.len() >= FEED_WINDOW {
                    await_acks(&mut acks).await?;
                }
            }
            Err((entry, error)) if entry.is_empty() => {
                // The source itself cannot be read: the job ends in error.
                pool.update_job(id, |j| {
                    let mut j = j?;
                    j.record.state = JobState::Error;
                    j.record.error = Some(error.clone());
                    j.record.updated_ms = now_ms();
                    Some(j)
                })
                .await?;
                return Ok(());
            }
            Err((entry, error)) => {
                // A refused entry: a failed item of stage `source`, never sent to a worker.
                tracing::warn!(job = %id, %error, "source entry refused");
                let key = super::item_key(id, &entry);
                let d = DeadLetter {
                    item: entry.clone(),
                    stage: SOURCE_STAGE.into(),
                    error,
                    attempts: 1,
                    at_ms: now_ms(),
                };
                let bytes = serde_json::to_vec(&d).map_err(op("encoding a dead letter"))?;
                pool.dead
                    .put(&key, bytes.into())
                    .await
                    .map_err(op("writing a dead letter"))?;
                acks.push(
                    pool.send_event(&Event {
                        job: id.to_string(),
                        epoch,
                        item: entry,
                        index: fed,
                        kind: EventKind::Failed,
                        fp: 0,
                        keyed: false,
                    })
                    .await?,
                );
            }
        }
        fed += 1;
        if fed - last_ckpt.0 >= CHECKPOINT_ITEMS || last_ckpt.1.elapsed() >= CHECKPOINT_EVERY {
            await_acks(&mut acks).await?;
            let j = checkpoint(pool, id, epoch, fed, false).await?;
            match j {
                Some(j) if j.record.state == JobState::Running => settled = j.settled,
                _ => return Ok(()),
            }
            last_ckpt = (fed, std::time::Instant::now());
        }
    }
    let _ = reader.await;
    await_acks(&mut acks).await?;
    if !opts.stop.load(Ordering::Relaxed) {
        checkpoint(pool, id, epoch, fed, true).await?;
    }
    Ok(())
}

/// Marks a job finished when its feed has ended and every fed item settled; a job that
/// finishes now first loses its workers' staging folders (they hold files only where a
/// worker died mid-write), so that a finished job's output folder is exactly its outputs.
fn settle(j: &mut DistJob) {
    let running = j.record.state == JobState::Running;
    j.settle_state();
    if running && j.finished() {
        let staging = crate::runtime::staging_dir(&j.record.pipeline.sink.dir, &j.record.id);
        if staging.exists() {
            if let Err(e) = std::fs::remove_dir_all(&staging) {
                tracing::warn!(path = %staging.display(), error = %e, "removing a finished job's staging folder");
            }
        }
    }
}

/// Publishes of the feed in flight at most.
const FEED_WINDOW: usize = 256;

/// Waits for the server's acks of publishes in flight.
async fn await_acks(
    acks: &mut Vec<async_nats::jetstream::context::PublishAckFuture>,
) -> Result<(), NatsError> {
    for r in
        futures::future::join_all(acks.drain(..).map(std::future::IntoFuture::into_future)).await
    {
        r.map_err(op("publishing work (ack)"))?;
    }
    Ok(())
}

async fn checkpoint(
    pool: &PoolHandles,
    id: &str,
    epoch: u64,
    fed: u64,
    source_done: bool,
) -> Result<Option<DistJob>, NatsError> {
    pool.update_job(id, |j| {
        let mut j = j?;
        if j.epoch != epoch || j.record.state != JobState::Running {
            return None;
        }
        j.fed = j.fed.max(fed);
        j.source_done |= source_done;
        settle(&mut j);
        Some(j)
    })
    .await
}

/// Counts end events into job records: folds them into each job's settle map (an item
/// once per feed), then writes the job's totals, purges the ledger records of the items
/// that ended, and only then acks the events.
async fn count_events(pool: PoolHandles, stop: Arc<AtomicBool>) {
    let mut folds: HashMap<String, JobFold> = HashMap::new();
    while !stop.load(Ordering::Relaxed) {
        if let Err(e) = count_events_once(&pool, &stop, &mut folds).await {
            tracing::warn!(error = %e, "counting events; retrying");
            // What was cached may be behind the store now.
            folds.clear();
            tokio::time::sleep(Duration::from_millis(500)).await;
        }
    }
}

async fn count_events_once(
    pool: &PoolHandles,
    stop: &AtomicBool,
    folds: &mut HashMap<String, JobFold>,
) -> Result<(), NatsError> {
    let name = pool.layout.events_consumer();
    let c = pool
        .events
        .get_or_create_consumer(
            &name,
            consumer::pull::Config {
                durable_name: Some(name.clone()),
                ack_policy: consumer::AckPolicy::Explicit,
                ack_wait: Duration::from_secs(30),
                max_ack_pending: 20_000,
                ..Default::default()
            },
        )
        .await
        .map_err(op("creating the events consumer"))?;
    while !stop.load(Ordering::Relaxed) {
        let mut batch = c
            .fetch()
            .max_messages(4096)
            .expires(Duration::from_millis(250))
            .messages()
            .await
            .map_err(op("fetching events"))?;
        // The server ends the request after 250 ms; a request lost with a server restart
        // is given up after 2 s here (async-nats itself waits 5 s more than `expires`).
        let deadline = tokio::time::Instant::now() + Duration::from_secs(2);
        let mut msgs = Vec::new();
        while let Ok(Some(m)) = tokio::time::timeout_at(deadline, batch.next()).await {
            match m {
                Ok(m) => msgs.push(m),
                Err(e) => {
                    tracing::debug!(error = %e, "events fetch");
                    break;
                }
            }
        }
        if msgs.is_empty() {
            tokio::time::sleep(Duration::from_millis(20)).await;
            continue;
        }
        let mut by_job: BTreeMap<String, Vec<Event>> = BTreeMap::new();
        for m in &msgs {
            match serde_json::from_slice::<Event>(&m.payload) {
                Ok(e) => by_job.entry(e.job.clone()).or_default().push(e),
                Err(e) => tracing::warn!(error = %e, "unreadable event"),
            }
        }
        for (job, evs) in by_job {
            let f = folds.entry(job.clone()).or_default();
            f.fold(pool, &job, &evs).await?;
        }
        for m in &msgs {
            m.ack().await.map_err(op("acking events"))?;
        }
    }
    Ok(())
}

/// What the pool knows of one job's settle map: each chunk's feed and totals, and the
/// chunks it wrote last (with their revisions).
#[derive(Default)]
struct JobFold {
    loaded: bool,
    counts: BTreeMap<u64, (u64, Counts)>,
    recent: Vec<(u64, Chunk, u64)>,
}

/// Chunks of a job kept in the pool's memory (items settle roughly in feed order).
const RECENT_CHUNKS: usize = 4;

impl JobFold {
    /// Reads every chunk of the job once (the totals are sums over them).
    async fn load(&mut self, pool: &PoolHandles, job: &str, fed: u64) -> Result<(), NatsError> {
        let mut n = 0;
        loop {
            match pool.chunk(job, n).await? {
                Some((c, _)) => {
                    self.counts.insert(n, (c.epoch, c.counts()));
                }
                None if n > fed / CHUNK => break,
                None => {}
            }
            n += 1;
        }
        self.loaded = true;
        Ok(())
    }

    async fn fold(
        &mut self,
        pool: &PoolHandles,
        job: &str,
        evs: &[Event],
    ) -> Result<(), NatsError> {
        let Some(j) = pool.job(job).await? else {
            return Ok(());
        };
        if !self.loaded {
            self.load(pool, job, j.fed).await?;
        }
        let mut by_chunk: BTreeMap<u64, Vec<&Event>> = BTreeMap::new();
        for e in evs.iter().filter(|e| e.epoch >= j.epoch) {
            by_chunk.entry(locate(e.index).0).or_default().push(e);
        }
        let mut undead = Vec::new();
        for (n, list) in by_chunk {
            let mut tries = 0;
            loop {
                tries += 1;
                let (mut c, rev) = match self.recent.iter().position(|r| r.0 == n) {
                    Some(k) => {
                        let (_, c, rev) = self.recent.remove(k);
                        (c, rev)
                    }
                    None => pool.chunk(job, n).await?.unwrap_or_default(),
                };
                let mut settled = Vec::new();
                for e in &list {
                    let end = match e.kind {
                        EventKind::Done => End::Done { fp: e.fp },
                        EventKind::Failed => End::Failed,
                        EventKind::Skipped => End::Skipped,
                    };
                    if let Fold::Settled { was_failed } = c.fold(locate(e.index).1, e.epoch, end) {
                        settled.push((*e, was_failed));
                    }
                }
                if settled.is_empty() {
                    // Every end was a repeat: nothing to write.
                    self.remember(n, c, rev);
                    break;
                }
                match pool.put_chunk(job, n, &c, rev).await? {
                    Some(rev) => {
                        self.counts.insert(n, (c.epoch, c.counts()));
                        self.remember(n, c, rev);
                        undead.extend(
                            settled
                                .into_iter()
                                .filter(|(e, was_failed)| *was_failed && e.kind == EventKind::Done)
                                .map(|(e, _)| e.item.clone()),
                        );
                        break;
                    }
                    None if tries < 16 => continue,
                    None => {
                        return Err(NatsError::Op {
                            what: format!("folding events into job {job}'s settle map"),
                            reason: "chunk kept changing (another pool process?)".into(),
                        })
                    }
                }
            }
        }
        let counts = &self.counts;
        pool.update_job(job, |j| {
            let mut j = j?;
            let mut t = Counts::default();
            for (epoch, c) in counts.values() {
                if *epoch == j.epoch {
                    t.settled += c.settled;
                    t.skipped += c.skipped;
                }
                t.done += c.done;
                t.failed += c.failed;
            }
            if (t.settled, t.skipped, t.done, t.failed) == (j.settled, j.skipped, j.done, j.failed)
            {
                return None;
            }
            (j.settled, j.skipped, j.done, j.failed) = (t.settled, t.skipped, t.done, t.failed);
            settle(&mut j);
            Some(j)
        })
        .await?;
        for item in undead {
            pool.remove_dead(job, &item).await?;
        }
        for e in evs.iter().filter(|e| e.keyed) {
            pool.purge_item(job, &e.item).await?;
        }
        Ok(())
    }

    fn remember(&mut self, n: u64, c: Chunk, rev: u64) {
        self.recent.retain(|r| r.0 != n);
        self.recent.push((n, c, rev));
        if self.recent.len() > RECENT_CHUNKS {
            self.recent.remove(0);
        }
    }
}

/// Dead-letters the work messages the server stopped delivering (max-deliver reached
/// while no worker could dead-letter them: each delivery's worker died).
async fn watch_max_deliveries(pool: PoolHandles, stop: Arc<AtomicBool>) {
    while !stop.load(Ordering::Relaxed) {
        let client = pool.js.client();
        let mut sub = match client
            .subscribe(pool.layout.max_deliveries_advisory())
            .await
        {
            Ok(s) => s,
            Err(e) => {
                tracing::warn!(error = %e, "subscribing to max-deliver advisories");
                tokio::time::sleep(Duration::from_secs(1)).await;
                continue;
            }
        };
        while let Some(msg) = sub.next().await {
            let v: serde_json::Value = serde_json::from_slice(&msg.payload).unwrap_or_default();
            let Some(seq) = v["stream_seq"].as_u64() else {
                continue;
            };
            let deliveries = v["deliveries"].as_u64().unwrap_or(0) as u32;
            if let Err(e) = dead_letter_seq(&pool, seq, deliveries).await {
                tracing::warn!(error = %e, seq, "dead-lettering a message past max-deliver");
            }
        }
    }
}

async fn dead_letter_seq(pool: &PoolHandles, seq: u64, deliveries: u32) -> Result<(), NatsError> {
    let raw = pool
        .work
        .get_raw_message(seq)
        .await
        .map_err(op("reading a message past max-deliver"))?;
    if let Ok(m) = serde_json::from_slice::<WorkMsg>(&raw.payload) {
        let ledger = pool.item_ledger(&m.job, &m.item.id).await?;
        let error = ledger
            .and_then(|l| l.ledger.stages.get(&m.stage).and_then(|e| e.error.clone()))
            .unwrap_or_else(|| {
                format!("its worker was lost (killed or crashed) during each of {deliveries} deliveries, without reporting an error")
            });
        pool.dead_letter(&m, deliveries, error).await?;
    }
    pool.work
        .delete_message(seq)
        .await
        .map_err(op("removing a message past max-deliver"))?;
    Ok(())
}

/// Submits a job: a new job, or a finished one fed again (items recorded done are skipped).
/// Returns the job id and whether it was already running.
pub async fn submit_job(
    pool: &PoolHandles,
    pipeline: Pipeline,
    yaml: String,
    artifacts: PathBuf,
) -> Result<(String, bool), NatsError> {
    let record = JobRecord::new(pipeline, yaml);
    let id = record.id.clone();
    for s in &record.pipeline.stages {
        pool.stage_consumer(&s.id).await?;
    }
    let mut already = false;
    pool.update_job(&id, |old| match old {
        Some(j) if !j.finished() => {
            already = true;
            None
        }
        Some(mut j) => {
            already = false;
            j.epoch += 1;
            j.fed = 0;
            j.settled = 0;
            j.skipped = 0;
            j.source_done = false;
            j.record.state = JobState::Queued;
            j.record.error = None;
            j.record.updated_ms = now_ms();
            j.artifacts = artifacts.clone();
            Some(j)
        }
        None => {
            already = false;
            Some(DistJob {
                record: record.clone(),
                artifacts: artifacts.clone(),
                epoch: 1,
                fed: 0,
                source_done: false,
                settled: 0,
                done: 0,
                failed: 0,
                skipped: 0,
                applied_seq: 0,
            })
        }
    })
    .await?;
    Ok((id, already))
}

/// A job's status: its record, the work waiting per stage, and its dead letters.
#[derive(Debug, serde::Serialize)]
pub struct JobStatus {
    pub id: String,
    pub state: JobState,
    pub epoch: u64,
    pub fed: u64,
    pub source_done: bool,
    pub settled: u64,
    pub done: u64,
    pub failed: u64,
    pub skipped: u64,
    /// Messages waiting (or in progress) per stage.
    pub pending: BTreeMap<String, u64>,
    pub dead_letters: Vec<DeadLetter>,
    pub error: Option<String>,
}

pub async fn job_status(pool: &PoolHandles, id: &str) -> Result<Option<JobStatus>, NatsError> {
    let Some(j) = pool.job(id).await? else {
        return Ok(None);
    };
    let mut pending = BTreeMap::new();
    let info = pool
        .work
        .info_with_subjects(format!("{}.work.*.{id}", pool.layout.pool))
        .await;
    if let Ok(mut subjects) = info {
        while let Some(Ok((subject, n))) = subjects.next().await {
            let stage = subject.split('.').nth(2).unwrap_or("?").to_string();
            *pending.entry(stage).or_insert(0) += n as u64;
        }
    }
    Ok(Some(JobStatus {
        id: j.record.id.clone(),
        state: j.record.state,
        epoch: j.epoch,
        fed: j.fed,
        source_done: j.source_done,
        settled: j.settled,
        done: j.done,
        failed: j.failed,
        skipped: j.skipped,
        pending,
        dead_letters: pool.dead_letters(id).await?,
        error: j.record.error.clone(),
    }))
}

/// Cancels a job: its feed stops, its waiting work is purged, workers drop what they hold.
pub async fn cancel_job(pool: &PoolHandles, id: &str) -> Result<bool, NatsError> {
    let mut found = false;
    pool.update_job(id, |j| {
        let mut j = j?;
        found = true;
        if j.finished() {
            return None;
        }
        j.record.state = JobState::Cancelled;
        j.record.updated_ms = now_ms();
        Some(j)
    })
    .await?;
    if found {
        pool.work
            .purge()
            .filter(format!("{}.work.*.{id}", pool.layout.pool))
            .await
            .map_err(op("purging a cancelled job's work"))?;
    }
    Ok(found)
}
