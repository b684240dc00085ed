//! Records in JetStream KV: item ledgers and job records updated with compare-and-set,
//! the dead-letter list, and publishing work and events with de-duplication ids.

use super::wire::{DistJob, Event, EventKind, WorkMsg};
use super::{item_key, op, NatsError, PoolHandles};
use crate::store::{now_ms, DeadLetter, ItemLedger, ItemRecord, LedgerEntry, StageState};
use async_nats::jetstream::kv;
use bytes::Bytes;
use serde::{de::DeserializeOwned, Deserialize, Serialize};

/// An item's ledger in KV: the engine's [`ItemLedger`] and the feed its stage entries
/// belong to.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct DistLedger {
    pub epoch: u64,
    /// The feed in which the item last ended (done, failed or skipped): an end repeated in
    /// the same feed (a redelivery after the event was published) does not settle it again.
    #[serde(default)]
    pub settled_epoch: u64,
    #[serde(flatten)]
    pub ledger: ItemLedger,
}

/// Compare-and-set attempts before an update gives up (each conflict means another
/// writer got there first; a handful settles any real contention).
const CAS_TRIES: usize = 64;

/// Reads a JSON value and its revision (`None` when absent or deleted).
pub async fn get_json<T: DeserializeOwned>(
    store: &kv::Store,
    key: &str,
) -> Result<Option<(T, u64)>, NatsError> {
    let entry = store.entry(key).await.map_err(op("KV read"))?;
    match entry {
        Some(e) if e.operation == kv::Operation::Put => {
            let v = serde_json::from_slice(&e.value).map_err(|e| NatsError::Op {
                what: format!("KV record {key}"),
                reason: e.to_string(),
            })?;
            Ok(Some((v, e.revision)))
        }
        _ => Ok(None),
    }
}

/// Updates a JSON value with compare-and-set: `f` gets the current value (or `None`) and
/// returns the new one, or `None` to leave it; retried on conflicts. Returns the value
/// stored (or left).
pub async fn update_json<T, F>(
    store: &kv::Store,
    key: &str,
    mut f: F,
) -> Result<Option<T>, NatsError>
where
    T: Serialize + DeserializeOwned + Clone,
    F: FnMut(Option<T>) -> Option<T>,
{
    let mut last = String::new();
    for _ in 0..CAS_TRIES {
        let cur = get_json::<T>(store, key).await?;
        let (old, rev) = match cur {
            Some((v, r)) => (Some(v), r),
            None => (None, 0),
        };
        let Some(new) = f(old.clone()) else {
            return Ok(old);
        };
        let bytes = Bytes::from(serde_json::to_vec(&new).map_err(|e| NatsError::Op {
            what: format!("encoding KV record {key}"),
            reason: e.to_string(),
        })?);
        let res = if rev == 0 {
            store.create(key, bytes).await.map_err(|e| e.to_string())
        } else {
            store
                .update(key, bytes, rev)
                .await
                .map_err(|e| e.to_string())
        };
        match res {
            Ok(_) => return Ok(Some(new)),
            Err(e) => last = e,
        }
    }
    Err(NatsError::Op {
        what: format!("updating KV record {key}"),
        reason: format!("gave up after {CAS_TRIES} conflicting writes: {last}"),
    })
}

impl PoolHandles {
    pub async fn job(&self, id: &str) -> Result<Option<DistJob>, NatsError> {
        Ok(get_json::<DistJob>(&self.jobs, id).await?.map(|(j, _)| j))
    }

    /// Every job record of this pool.
    pub async fn jobs(&self) -> Result<Vec<DistJob>, NatsError> {
        use futures::TryStreamExt;
        let keys: Vec<String> = match self.jobs.keys().await {
            Ok(k) => k.try_collect().await.map_err(op("listing jobs"))?,
            Err(e) => return Err(op("listing jobs")(e)),
        };
        let mut out = Vec::new();
        for k in keys {
            if let Some(j) = self.job(&k).await? {
                out.push(j);
            }
        }
        Ok(out)
    }

    /// Updates a job record with compare-and-set.
    pub async fn update_job<F>(&self, id: &str, f: F) -> Result<Option<DistJob>, NatsError>
    where
        F: FnMut(Option<DistJob>) -> Option<DistJob>,
    {
        update_json(&self.jobs, id, f).await
    }

    pub async fn item_ledger(&self, job: &str, item: &str) -> Result<DistLedger, NatsError> {
        Ok(get_json::<DistLedger>(&self.ledger, &item_key(job, item))
            .await?
            .map(|(l, _)| l)
            .unwrap_or_default())
    }

    /// Updates an item's ledger with compare-and-set and returns it as stored.
    pub async fn update_ledger<F>(
        &self,
        job: &str,
        item: &str,
        mut f: F,
    ) -> Result<DistLedger, NatsError>
    where
        F: FnMut(&mut DistLedger) -> bool,
    {
        let stored = update_json::<DistLedger, _>(&self.ledger, &item_key(job, item), |old| {
            let mut l = old.unwrap_or_default();
            f(&mut l).then_some(l)
        })
        .await?;
        Ok(stored.unwrap_or_default())
    }

    /// Starts an item's feed `epoch` at its ingest: stage entries of older feeds are
    /// dropped (their keys may belong to other content), its final record is kept.
    pub async fn start_feed(
        &self,
        job: &str,
        item: &str,
        epoch: u64,
    ) -> Result<DistLedger, NatsError> {
        self.update_ledger(job, item, |l| {
            if l.epoch >= epoch {
                return false;
            }
            l.epoch = epoch;
            l.ledger.stages.clear();
            true
        })
        .await
    }

    /// Sets one stage's ledger entry for feed `epoch` (left alone when the item's ledger
    /// belongs to another feed: the caller sees that in the returned ledger's epoch).
    pub async fn record_stage(
        &self,
        m: &WorkMsg,
        entry: LedgerEntry,
    ) -> Result<DistLedger, NatsError> {
        self.update_ledger(&m.job, &m.item.id, |l| {
            if l.epoch != m.epoch {
                return false;
            }
            l.ledger.stages.insert(m.stage.clone(), entry.clone());
            true
        })
        .await
    }

    /// Counts a new attempt at `m`'s stage (a redelivered message about to compute it);
    /// returns the attempt's number and the last recorded error. The first delivery's
    /// attempt is not recorded, so a redelivery after it counts as the second.
    pub async fn begin_attempt(&self, m: &WorkMsg) -> Result<(u32, Option<String>), NatsError> {
        let mut out = (2, None);
        self.update_ledger(&m.job, &m.item.id, |l| {
            if l.epoch != m.epoch {
                return false;
            }
            let e = l
                .ledger
                .stages
                .entry(m.stage.clone())
                .or_insert_with(|| LedgerEntry {
                    state: StageState::Pending,
                    attempts: 0,
                    error: None,
                    started_ms: 0,
                    finished_ms: 0,
                    duration_ms: 0.0,
                    cache_key: String::new(),
                    cached: false,
                });
            e.attempts = e.attempts.max(1) + 1;
            e.state = StageState::Pending;
            e.started_ms = now_ms();
            out = (e.attempts, e.error.clone());
            true
        })
        .await?;
        Ok(out)
    }

    /// Records an item's end in feed `epoch`: its new final record (`None`: skipped, the
    /// record stays); a done item's stage entries are dropped. Compare-and-set, so a redelivery that ends the item again learns that
    /// it is a repeat ([`End`]).
    pub async fn record_end(
        &self,
        job: &str,
        item: &str,
        epoch: u64,
        record: Option<ItemRecord>,
    ) -> Result<End, NatsError> {
        let mut end = End::default();
        self.update_ledger(job, item, |l| {
            let same = record.as_ref().is_none_or(|record| {
                l.ledger
                    .record
                    .as_ref()
                    .is_some_and(|r| r.done == record.done && r.root_hash == record.root_hash)
            });
            end = End {
                changed: !same,
                prev: l.ledger.record.as_ref().map(|r| r.done),
                settles: l.settled_epoch != epoch,
            };
            if same && !end.settles {
                return false;
            }
            if let (false, Some(r)) = (same, &record) {
                l.ledger.record = Some(r.clone());
            }
            if record.as_ref().is_some_and(|r| r.done) {
                // A done item keeps only its final record (what a resubmission skips by):
                // its stage entries were for the workers and the sink, both finished, and
                // the ledger holds one key per item for ever, so it is kept small.
                l.ledger.stages.clear();
            }
            l.settled_epoch = epoch;
            true
        })
        .await?;
        Ok(end)
    }

    pub async fn put_dead(&self, job: &str, d: &DeadLetter) -> Result<(), NatsError> {
        let bytes = serde_json::to_vec(d).map_err(op("encoding a dead letter"))?;
        self.dead
            .put(item_key(job, &d.item), bytes.into())
            .await
            .map_err(op("writing a dead letter"))?;
        Ok(())
    }

    pub async fn remove_dead(&self, job: &str, item: &str) -> Result<(), NatsError> {
        self.dead
            .delete(item_key(job, item))
            .await
            .map_err(op("removing a dead letter"))
    }

    /// The dead-letter list of a job.
    pub async fn dead_letters(&self, job: &str) -> Result<Vec<DeadLetter>, NatsError> {
        use futures::TryStreamExt;
        let prefix = format!("{job}.");
        let keys: Vec<String> = match self.dead.keys().await {
            Ok(k) => k.try_collect().await.map_err(op("listing dead letters"))?,
            Err(e) => return Err(op("listing dead letters")(e)),
        };
        let mut out = Vec::new();
        for k in keys.into_iter().filter(|k| k.starts_with(&prefix)) {
            if let Some((d, _)) = get_json::<DeadLetter>(&self.dead, &k).await? {
                out.push(d);
            }
        }
        out.sort_by(|a, b| a.item.cmp(&b.item));
        Ok(out)
    }

    /// Publishes work (de-duplicated by its message id) and waits for the server's ack.
    pub async fn publish_work(&self, m: &WorkMsg) -> Result<(), NatsError> {
        let subject = self.layout.work_subject(&m.stage, &m.job);
        let payload = serde_json::to_vec(m).map_err(op("encoding work"))?;
        let mut headers = async_nats::HeaderMap::new();
        headers.insert("Nats-Msg-Id", m.msg_id().as_str());
        self.js
            .publish_with_headers(subject, headers, payload.into())
            .await
            .map_err(op("publishing work"))?
            .await
            .map_err(op("publishing work (ack)"))?;
        Ok(())
    }

    /// Publishes an item's end event (de-duplicated by its message id).
    pub async fn publish_event(&self, e: &Event) -> Result<(), NatsError> {
        let payload = serde_json::to_vec(e).map_err(op("encoding an event"))?;
        let mut headers = async_nats::HeaderMap::new();
        headers.insert("Nats-Msg-Id", e.msg_id().as_str());
        self.js
            .publish_with_headers(self.layout.events_subject(&e.job), headers, payload.into())
            .await
            .map_err(op("publishing an event"))?
            .await
            .map_err(op("publishing an event (ack)"))?;
        Ok(())
    }

    /// Dead-letters an item: its stage's ledger entry and final record say failed, the
    /// dead-letter list gets it with `error`, and the failed event is published. The
    /// caller writes the finished stages' files first.
    pub async fn dead_letter(
        &self,
        m: &WorkMsg,
        attempts: u32,
        error: String,
    ) -> Result<(), NatsError> {
        let now = now_ms();
        let msg = format!(
            "{}: stage `{}` failed after {attempts} attempt(s): {error}",
            m.item.id, m.stage
        );
        let entry = LedgerEntry {
            state: StageState::Failed,
            attempts,
            error: Some(msg.clone()),
            started_ms: 0,
            finished_ms: now,
            duration_ms: 0.0,
            cache_key: String::new(),
            cached: false,
        };
        self.record_stage(m, entry).await?;
        self.put_dead(
            &m.job,
            &DeadLetter {
                item: m.item.id.clone(),
                stage: m.stage.clone(),
                error: msg.clone(),
                attempts,
                at_ms: now,
            },
        )
        .await?;
        let end = self
            .record_end(
                &m.job,
                &m.item.id,
                m.epoch,
                Some(ItemRecord {
                    done: false,
                    root_hash: m.root.clone().unwrap_or_default(),
                    finished_ms: now,
                    error: Some(msg),
                    failed_stage: Some(m.stage.clone()),
                }),
            )
            .await?;
        self.publish_event(&Event::new(m, EventKind::Failed, end))
            .await
    }
}

/// What recording an item's end changed.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct End {
    /// The item's final record changed (first end, or done ↔ failed).
    pub changed: bool,
    /// The final record's `done` before.
    pub prev: Option<bool>,
    /// The first end of the item in this feed (it settles the item).
    pub settles: bool,
}
