//! The committer: the one thread that writes a job's ledger and artifact records to sled.
//!
//! Workers never write sled themselves (blobs aside, which are content-addressed). They send
//! [`Commit`] messages: an item's whole ledger whenever it changes, a stage's encoded
//! artifacts, and at the end the item's final ledger. The committer keeps the latest version
//! of each in memory (bounded by the items in flight) and writes it:
//! - when the item finishes: its ledger and every artifact of its input in one group
//!   commit, flushed before the item counts as done;
//! - when it has waited [`CHECKPOINT`], so a long stage's `running` entry and a finished
//!   stage's artifact reach the disk while the item is still in flight;
//! - when the job ends or stops (everything left).
//!
//! Why a write-back buffer rather than a sled write per change: sled 0.34's memory grows
//! with every version it keeps of a page, and with concurrent writers; an item that flows
//! through its stages in a millisecond now costs two sled writes (its ledger and its
//! bundle) instead of about thirteen, from one thread. A `kill -9` loses at most the last
//! [`CHECKPOINT`] of unfinished stage records, never an item recorded done.

use super::{InFlight, Summary};
use crate::runtime::progress::JobProgress;
use crate::store::{DeadLetter, Store};
use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// How long a change of an unfinished item may wait in memory before it is written.
pub const CHECKPOINT: Duration = Duration::from_millis(250);

/// Most messages taken into one group commit.
const MAX_BATCH: usize = 4096;

/// A message to the committer.
pub enum Commit {
    /// An item's ledger changed: its key and whole encoded ledger.
    Ledger { key: Vec<u8>, bytes: Vec<u8> },
    /// A stage's artifact record (cache key -> encoded record) for the input `root`.
    Artifacts {
        root: [u8; 32],
        key: [u8; 32],
        record: Vec<u8>,
    },
    /// The item finished: its final ledger, written at once with its input's artifacts.
    Finished {
        key: Vec<u8>,
        bytes: Vec<u8>,
        root: [u8; 32],
        item: String,
        outcome: Outcome,
    },
    /// The item was given up on shutdown; it only frees its slot.
    Abandoned,
    /// A source entry that is not a usable item: a dead letter and a failed count.
    Rejected(DeadLetter),
}

/// How an item ended, for the dead-letter list and the counts.
pub enum Outcome {
    /// Done; `was_dead` removes the item from the dead-letter list of an earlier run.
    Done {
        was_dead: bool,
    },
    Failed(DeadLetter),
}

/// What the committer needs: not the engine, whose sender must drop to end the loop.
pub struct CommitCtx {
    pub store: Store,
    pub job: String,
    pub in_flight: Arc<InFlight>,
    pub progress: Arc<JobProgress>,
}

/// The artifact records of one input: (cache key, encoded record).
type Records = Vec<([u8; 32], Vec<u8>)>;

/// Changes not yet written, with the moment each was first buffered.
#[derive(Default)]
struct Pending {
    ledgers: HashMap<Vec<u8>, (Vec<u8>, Instant)>,
    artifacts: HashMap<[u8; 32], (Records, Instant)>,
}

/// One group commit being assembled.
#[derive(Default)]
struct Batch {
    ledgers: Vec<(Vec<u8>, Vec<u8>)>,
    artifacts: Vec<([u8; 32], Records)>,
    dead_put: Vec<DeadLetter>,
    dead_remove: Vec<String>,
}

impl Batch {
    fn is_empty(&self) -> bool {
        self.ledgers.is_empty()
            && self.artifacts.is_empty()
            && self.dead_put.is_empty()
            && self.dead_remove.is_empty()
    }
}

impl Pending {
    fn take(&mut self, c: Commit, batch: &mut Batch, counted: &mut Vec<Counted>) {
        match c {
            Commit::Ledger { key, bytes } => {
                let since = self
                    .ledgers
                    .get(&key)
                    .map(|(_, t)| *t)
                    .unwrap_or_else(Instant::now);
                self.ledgers.insert(key, (bytes, since));
            }
            Commit::Artifacts { root, key, record } => {
                let (records, _) = self
                    .artifacts
                    .entry(root)
                    .or_insert_with(|| (Vec::new(), Instant::now()));
                records.retain(|(k, _)| k != &key);
                records.push((key, record));
            }
            Commit::Finished {
                key,
                bytes,
                root,
                item,
                outcome,
            } => {
                self.ledgers.remove(&key);
                batch.ledgers.push((key, bytes));
                if let Some((records, _)) = self.artifacts.remove(&root) {
                    batch.artifacts.push((root, records));
                }
                match outcome {
                    Outcome::Done { was_dead } => {
                        if was_dead {
                            batch.dead_remove.push(item);
                        }
                        counted.push(Counted::Done);
                    }
                    Outcome::Failed(d) => {
                        batch.dead_put.push(d);
                        counted.push(Counted::Failed);
                    }
                }
            }
            Commit::Abandoned => counted.push(Counted::Abandoned),
            Commit::Rejected(d) => {
                batch.dead_put.push(d);
                counted.push(Counted::Failed);
            }
        }
    }

    /// Moves into the batch every change older than `age` (all of them for zero).
    fn expire(&mut self, age: Duration, batch: &mut Batch) {
        let now = Instant::now();
        let old = |t: &Instant| now.duration_since(*t) >= age;
        let keys: Vec<Vec<u8>> = self
            .ledgers
            .iter()
            .filter(|(_, (_, t))| old(t))
            .map(|(k, _)| k.clone())
            .collect();
        for k in keys {
            if let Some((bytes, _)) = self.ledgers.remove(&k) {
                batch.ledgers.push((k, bytes));
            }
        }
        let roots: Vec<[u8; 32]> = self
            .artifacts
            .iter()
            .filter(|(_, (_, t))| old(t))
            .map(|(r, _)| *r)
            .collect();
        for r in roots {
            if let Some((records, _)) = self.artifacts.remove(&r) {
                batch.artifacts.push((r, records));
            }
        }
    }
}

enum Counted {
    Done,
    Failed,
    Abandoned,
}

/// Writes a batch: artifacts first, so that a ledger entry on disk implies its artifact
/// (sled recovers a prefix of its log), then ledgers and dead letters, then one flush.
fn write(ctx: &CommitCtx, batch: Batch) {
    let report = |what: &str, e: &dyn std::fmt::Display| {
        tracing::error!(error = %e, "{what} write failed");
    };
    for (root, records) in &batch.artifacts {
        if let Err(e) = ctx.store.put_artifact_records(root, records) {
            report("artifact record", &e);
        }
    }
    if let Err(e) = ctx.store.put_ledgers(
        batch
            .ledgers
            .iter()
            .map(|(k, v)| (k.as_slice(), v.as_slice())),
    ) {
        report("ledger", &e);
    }
    for d in &batch.dead_put {
        if let Err(e) = ctx.store.put_dead(&ctx.job, d) {
            report("dead letter", &e);
        }
    }
    for item in &batch.dead_remove {
        if let Err(e) = ctx.store.remove_dead(&ctx.job, item) {
            report("dead letter", &e);
        }
    }
    if let Err(e) = ctx.store.flush() {
        report("ledger flush", &e);
    }
}

/// Runs until every sender is gone, then writes what is left.
pub fn committer_loop(
    ctx: &CommitCtx,
    rx: crossbeam::channel::Receiver<Commit>,
    summary: &Mutex<Summary>,
) {
    let mut pending = Pending::default();
    let mut last_checkpoint = Instant::now();
    loop {
        let first = match rx.recv_timeout(CHECKPOINT) {
            Ok(c) => Some(c),
            Err(crossbeam::channel::RecvTimeoutError::Timeout) => None,
            Err(crossbeam::channel::RecvTimeoutError::Disconnected) => break,
        };
        let mut batch = Batch::default();
        let mut counted = Vec::new();
        if let Some(c) = first {
            pending.take(c, &mut batch, &mut counted);
            let mut n = 1;
            while let Ok(c) = rx.try_recv() {
                pending.take(c, &mut batch, &mut counted);
                n += 1;
                if n >= MAX_BATCH {
                    break;
                }
            }
        }
        if last_checkpoint.elapsed() >= CHECKPOINT {
            pending.expire(CHECKPOINT, &mut batch);
            last_checkpoint = Instant::now();
        }
        if !batch.is_empty() {
            write(ctx, batch);
        }
        count(ctx, summary, &counted);
    }
    let mut batch = Batch::default();
    pending.expire(Duration::ZERO, &mut batch);
    if !batch.is_empty() {
        write(ctx, batch);
    }
}

/// Counts finished items (after their flush) and frees their in-flight slots.
fn count(ctx: &CommitCtx, summary: &Mutex<Summary>, counted: &[Counted]) {
    if counted.is_empty() {
        return;
    }
    let mut s = summary.lock().unwrap_or_else(|p| p.into_inner());
    for c in counted {
        match c {
            Counted::Done => {
                s.done += 1;
                ctx.progress.item_done();
            }
            Counted::Failed => {
                s.failed += 1;
                ctx.progress.item_failed();
            }
            Counted::Abandoned => s.interrupted += 1,
        }
        ctx.in_flight.release();
    }
}
