//! What travels through NATS: work messages, item events and job records (JSON).

use crate::job::{JobRecord, JobState};
use crate::registry::Item;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// One item to compute at one stage.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct WorkMsg {
    pub job: String,
    /// The feed of the job this message belongs to (a resubmitted job is fed again).
    pub epoch: u64,
    pub stage: String,
    pub item: Item,
    /// BLAKE3 of the item's input content (hex); absent for the ingest stage, which
    /// computes it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub root: Option<String>,
    /// Cache keys (hex) of the stage's inputs, in the order of its `inputs:`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub inputs: Vec<String>,
}

impl WorkMsg {
    /// The message id that de-duplicates republished work.
    pub fn msg_id(&self) -> String {
        format!(
            "{}.{}.{}",
            super::item_key(&self.job, &self.item.id),
            self.epoch,
            self.stage
        )
    }
}

/// How an item ended.
#[derive(Clone, Copy, Debug, Serialize, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum EventKind {
    /// Every stage finished; outputs written.
    Done,
    /// Dead-lettered.
    Failed,
    /// Recorded done by an earlier feed with the same content: not touched.
    Skipped,
}

/// An item ended (published once per item and feed, de-duplicated by message id).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Event {
    pub job: String,
    pub epoch: u64,
    pub item: String,
    pub kind: EventKind,
    /// Whether this end changed the item's final record (done ↔ failed, or first end):
    /// the job's totals count only these, so a redelivered item is never counted twice.
    pub changed: bool,
    /// The item's final record before (`Some(true)` done, `Some(false)` failed).
    #[serde(default)]
    pub prev: Option<bool>,
    /// The item's first end in this feed: the job counts it settled (and skipped) only
    /// then. The stream's de-duplication window alone cannot ensure that: a server
    /// restart forgets the ids of events already consumed.
    pub settles: bool,
}

impl Event {
    /// The end event of `m`'s item.
    pub fn new(m: &WorkMsg, kind: EventKind, end: super::ledger::End) -> Event {
        Event {
            job: m.job.clone(),
            epoch: m.epoch,
            item: m.item.id.clone(),
            kind,
            changed: end.changed,
            prev: end.prev,
            settles: end.settles,
        }
    }

    pub fn msg_id(&self) -> String {
        format!(
            "{}.{}.end",
            super::item_key(&self.job, &self.item),
            self.epoch
        )
    }
}

/// A job on a NATS pool: the in-process job record plus where its artifacts go and how far
/// its feed got.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct DistJob {
    pub record: JobRecord,
    /// The shared artifact folder of this job's workers.
    pub artifacts: PathBuf,
    /// Incremented each time the job is (re)submitted and fed from the start.
    pub epoch: u64,
    /// Source entries published in this feed (checkpointed while feeding).
    pub fed: u64,
    /// The source has been read to its end in this feed.
    pub source_done: bool,
    /// Items of this feed that ended (done, failed or skipped).
    pub settled: u64,
    /// Items recorded done, over all feeds.
    pub done: u64,
    /// Items in the dead-letter list, over all feeds.
    pub failed: u64,
    /// Items of this feed skipped as already done.
    pub skipped: u64,
    /// Highest event stream sequence counted (events at or below it are not counted again).
    pub applied_seq: u64,
}

impl DistJob {
    pub fn finished(&self) -> bool {
        !self.record.state.resumable()
    }

    /// Marks the job finished when its feed has ended and every fed item settled.
    pub fn settle_state(&mut self) {
        if self.record.state == JobState::Running && self.source_done && self.settled >= self.fed {
            self.record.state = if self.failed > 0 {
                JobState::DoneWithFailures
            } else {
                JobState::Done
            };
            self.record.updated_ms = crate::store::now_ms();
        }
    }
}
