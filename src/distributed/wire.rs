//! What travels through NATS: work messages, item events and job records (JSON).

use crate::job::{JobRecord, JobState};
use crate::registry::Item;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// One item to compute at one stage.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct WorkMsg {
    pub job: String,
    /// The feed of the job this message belongs to (a resubmitted job is fed again).
    pub epoch: u64,
    pub stage: String,
    pub item: Item,
    /// The item's position in its job's source (its slot in the job's settle map,
    /// [`super::settled`]).
    #[serde(default)]
    pub index: u64,
    /// BLAKE3 of the item's input content (hex); absent for the ingest stage, which
    /// computes it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub root: Option<String>,
    /// The item's stages done upstream of this one (along the path this message came by):
    /// their cache keys, and small artifacts carried inline.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub done: BTreeMap<String, Carried>,
    /// The item has (or may have) a record in the ledger bucket: a join wrote it, or a
    /// retry or redelivery did; its end purges it.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub keyed: bool,
}

/// A finished stage of an item, as it travels with the item's work.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Carried {
    /// The stage's cache key (hex).
    pub key: String,
    /// The stage's artifacts as one verified record ([`crate::store::encode_artifacts`],
    /// base64) when small ([`INLINE_MAX`]): then they live only here, in the durable
    /// JetStream message, and never in the shared folder.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inline: Option<String>,
}

/// Artifacts whose record is at most this many bytes travel inline in the work messages
/// (below the NATS payload limit even for a dozen such stages in one message).
pub const INLINE_MAX: usize = 16 * 1024;

impl Carried {
    /// A stage's entry: `record` inline when small, else only the key (the artifacts are
    /// in the shared folder).
    pub fn new(key: &[u8; 32], record: &[u8]) -> Carried {
        use base64::Engine;
        Carried {
            key: crate::store::hex(key),
            inline: (record.len() <= INLINE_MAX)
                .then(|| base64::engine::general_purpose::STANDARD.encode(record)),
        }
    }

    /// The inline artifacts, verified (`None`: not inline, or corrupt).
    pub fn artifacts(&self) -> Option<crate::artifacts::Artifacts> {
        use base64::Engine;
        let b = base64::engine::general_purpose::STANDARD
            .decode(self.inline.as_deref()?)
            .ok()?;
        crate::store::decode_artifacts(&b)
    }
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

/// An item ended. The pool folds each into the job's settle map ([`super::settled`]),
/// which counts an item once per feed however often its end is published (redeliveries,
/// server restarts).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Event {
    pub job: String,
    pub epoch: u64,
    pub item: String,
    /// The item's position in the job's source.
    pub index: u64,
    pub kind: EventKind,
    /// Fingerprint of the item id and its content ([`super::settled::fingerprint`]): a
    /// later feed skips the item when it is done with the same one.
    #[serde(default)]
    pub fp: u64,
    /// The item has a record in the ledger bucket, to purge now that it ended.
    #[serde(default)]
    pub keyed: bool,
}

impl Event {
    /// The end event of `m`'s item.
    pub fn new(m: &WorkMsg, kind: EventKind, fp: u64, keyed: bool) -> Event {
        Event {
            job: m.job.clone(),
            epoch: m.epoch,
            item: m.item.id.clone(),
            index: m.index,
            kind,
            fp,
            keyed: keyed || m.keyed,
        }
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
    /// Unused since session 5 (the settle map counts each item once); kept so that
    /// records written before still read.
    #[serde(default)]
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::artifacts::Artifacts;
    use crate::store::encode_artifacts;

    #[test]
    fn small_artifacts_travel_inline_verified_and_large_ones_by_key() {
        let small = Artifacts::new().with("@h", vec![7; 32]);
        let c = Carried::new(&[1; 32], &encode_artifacts(&small));
        assert!(c.inline.is_some());
        assert_eq!(c.artifacts(), Some(small));
        // Through JSON, as in a work message.
        let back: Carried =
            serde_json::from_str(&serde_json::to_string(&c).expect("json")).expect("parse");
        assert_eq!(back, c);
        // A damaged record is not served.
        let mut bad = c.clone();
        if let Some(s) = bad.inline.as_mut() {
            s.replace_range(s.len() - 8..s.len() - 4, "AAAA");
        }
        assert_eq!(bad.artifacts(), None);
        let large = Artifacts::new().with("@image", vec![3; INLINE_MAX + 1]);
        let c = Carried::new(&[2; 32], &encode_artifacts(&large));
        assert_eq!(c.inline, None);
        assert_eq!(c.key, crate::store::hex(&[2; 32]));
        assert_eq!(c.artifacts(), None);
    }
}
