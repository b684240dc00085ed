//! Records in JetStream KV: the ledger records of items in flight and job records,
//! updated with compare-and-set; the settle map's chunks; the dead-letter list; and
//! publishing work (with de-duplication ids) and events.

use super::settled::{chunk_key, Chunk};
use super::wire::{Carried, DistJob, Event, EventKind, WorkMsg};
use super::{item_key, op, NatsError, PoolHandles};
use crate::store::{now_ms, DeadLetter, ItemLedger, LedgerEntry, StageState};
use async_nats::jetstream::context::PublishAckFuture;
use async_nats::jetstream::kv;
use bytes::Bytes;
use serde::{de::DeserializeOwned, Deserialize, Serialize};
use std::collections::BTreeMap;

/// The ledger record of an item in flight (only items that need one: a join, a retry, a
/// redelivery): the feed it belongs to, the stages done that were joined here, and the
/// engine's per-stage entries (attempts, errors).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct DistLedger {
    pub epoch: u64,
    /// Stages done, as the work messages carried them to the join.
    #[serde(default)]
    pub done: BTreeMap<String, Carried>,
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

/// The keys of a bucket that match `filter` (a key pattern: `>`, or `job.>`), each once,
/// sorted, from the stream-info request that lists the subjects the bucket's stream holds:
/// one request per 100,000 subjects (nats-server pages the list, and a key added or purged
/// between two pages can shift the second one; with fewer keys there is one page). A
/// deleted key is listed until purged; reading it gives `None`.
///
/// Not `kv::Store::keys`: that reads an ordered consumer until it has caught up, and while
/// a key keeps changing (a running job's record is rewritten many times a second) it yields
/// that key again for each new revision. The pool's job listing once got thousands of
/// repeats in a few seconds and read the record for each: its memory rose by up to 61 MiB
/// for those seconds (`tests/nats_memory.rs`, perf's page faults in `jobs`).
async fn bucket_keys(store: &kv::Store, filter: &str) -> Result<Vec<String>, NatsError> {
    use futures::TryStreamExt;
    let subjects = format!("{}{filter}", store.prefix);
    let what = format!("listing the keys of bucket {}", store.name);
    let listed: Vec<(String, usize)> = store
        .stream
        .info_with_subjects(&subjects)
        .await
        .map_err(op(&what))?
        .try_collect()
        .await
        .map_err(op(&what))?;
    let mut keys: Vec<String> = listed
        .into_iter()
        .filter_map(|(s, _)| s.strip_prefix(store.prefix.as_str()).map(str::to_string))
        .collect();
    keys.sort_unstable();
    keys.dedup();
    Ok(keys)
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
        let mut out = Vec::new();
        for k in bucket_keys(&self.jobs, ">").await? {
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

    /// An item's ledger record, if it has one.
    pub async fn item_ledger(
        &self,
        job: &str,
        item: &str,
    ) -> Result<Option<DistLedger>, NatsError> {
        Ok(get_json::<DistLedger>(&self.ledger, &item_key(job, item))
            .await?
            .map(|(l, _)| l))
    }

    /// Updates the ledger record of `m`'s item for `m`'s feed with compare-and-set and
    /// returns it as stored: a record of an older feed is started afresh, one of a newer
    /// feed is left alone (the caller sees that in the returned epoch).
    pub async fn update_ledger<F>(&self, m: &WorkMsg, mut f: F) -> Result<DistLedger, NatsError>
    where
        F: FnMut(&mut DistLedger),
    {
        let stored =
            update_json::<DistLedger, _>(&self.ledger, &item_key(&m.job, &m.item.id), |old| {
                let mut l = old.unwrap_or_default();
                if l.epoch > m.epoch {
                    return None;
                }
                if l.epoch < m.epoch {
                    l = DistLedger {
                        epoch: m.epoch,
                        ..Default::default()
                    };
                }
                f(&mut l);
                Some(l)
            })
            .await?;
        Ok(stored.unwrap_or_default())
    }

    /// Joins the stages `done` (those `m` carried, and its own) into the item's record:
    /// returns every stage done so far in this feed (`None`: the record belongs to a newer
    /// feed).
    pub async fn join(
        &self,
        m: &WorkMsg,
        done: &BTreeMap<String, Carried>,
    ) -> Result<Option<BTreeMap<String, Carried>>, NatsError> {
        let l = self
            .update_ledger(m, |l| {
                for (k, v) in done {
                    l.done.insert(k.clone(), v.clone());
                }
            })
            .await?;
        Ok((l.epoch == m.epoch).then_some(l.done))
    }

    /// Sets one stage's ledger entry (an error to keep, a failed stage).
    pub async fn record_stage(&self, m: &WorkMsg, entry: LedgerEntry) -> Result<(), NatsError> {
        self.update_ledger(m, |l| {
            l.ledger.stages.insert(m.stage.clone(), entry.clone());
        })
        .await?;
        Ok(())
    }

    /// Counts a new attempt at `m`'s stage (a redelivered message about to compute it);
    /// returns the attempt's number and the last recorded error. The first delivery's
    /// attempt is not recorded, so a redelivery after it counts as the second.
    pub async fn begin_attempt(&self, m: &WorkMsg) -> Result<(u32, Option<String>), NatsError> {
        let mut out = (2, None);
        self.update_ledger(m, |l| {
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
        })
        .await?;
        Ok(out)
    }

    /// Removes an item's ledger record completely (its stream's messages for the key: no
    /// tombstone remains, so the server keeps no state for it).
    pub async fn purge_item(&self, job: &str, item: &str) -> Result<(), NatsError> {
        let subject = format!(
            "$KV.{}.{}",
            self.layout.ledger_bucket(),
            item_key(job, item)
        );
        self.ledger_stream
            .purge()
            .filter(subject)
            .await
            .map_err(op("purging an item's ledger record"))?;
        Ok(())
    }

    /// Chunk `n` of a job's settle map and its revision (`None`: not written yet).
    pub async fn chunk(&self, job: &str, n: u64) -> Result<Option<(Chunk, u64)>, NatsError> {
        let key = chunk_key(job, n);
        let entry = self.settled.entry(&key).await.map_err(op("KV read"))?;
        match entry {
            Some(e) if e.operation == kv::Operation::Put => match Chunk::decode(&e.value) {
                Some(c) => Ok(Some((c, e.revision))),
                None => Err(NatsError::Op {
                    what: format!("settle map chunk {key}"),
                    reason: "not a chunk record".into(),
                }),
            },
            _ => Ok(None),
        }
    }

    /// Writes chunk `n` of a job's settle map if it is still at `revision` (0: absent);
    /// `false` when another writer got there first.
    pub async fn put_chunk(
        &self,
        job: &str,
        n: u64,
        c: &Chunk,
        revision: u64,
    ) -> Result<Option<u64>, NatsError> {
        let key = chunk_key(job, n);
        let bytes = Bytes::from(c.encode());
        let res = if revision == 0 {
            self.settled
                .create(&key, bytes)
                .await
                .map_err(|e| e.to_string())
        } else {
            self.settled
                .update(&key, bytes, revision)
                .await
                .map_err(|e| e.to_string())
        };
        match res {
            Ok(rev) => Ok(Some(rev)),
            Err(e) => {
                tracing::debug!(error = %e, key, "settle map chunk changed meanwhile");
                Ok(None)
            }
        }
    }

    pub async fn put_dead(&self, job: &str, d: &DeadLetter) -> Result<(), NatsError> {
        let bytes = serde_json::to_vec(d).map_err(op("encoding a dead letter"))?;
        self.dead
            .put(item_key(job, &d.item), bytes.into())
            .await
            .map_err(op("writing a dead letter"))?;
        Ok(())
    }

    /// Removes an item's dead letter (purged: no tombstone remains).
    pub async fn remove_dead(&self, job: &str, item: &str) -> Result<(), NatsError> {
        let subject = format!("$KV.{}.{}", self.layout.dead_bucket(), item_key(job, item));
        self.dead_stream
            .purge()
            .filter(subject)
            .await
            .map_err(op("removing a dead letter"))?;
        Ok(())
    }

    /// The dead-letter list of a job.
    pub async fn dead_letters(&self, job: &str) -> Result<Vec<DeadLetter>, NatsError> {
        let mut out = Vec::new();
        for k in bucket_keys(&self.dead, &format!("{job}.>")).await? {
            if let Some((d, _)) = get_json::<DeadLetter>(&self.dead, &k).await? {
                out.push(d);
            }
        }
        out.sort_by(|a, b| a.item.cmp(&b.item));
        Ok(out)
    }

    /// Sends work (de-duplicated by its message id); the returned future is the server's
    /// ack, which the caller awaits before acking what led to this work.
    pub async fn send_work(&self, m: &WorkMsg) -> Result<PublishAckFuture, NatsError> {
        let subject = self.layout.work_subject(&m.stage, &m.job);
        let payload = serde_json::to_vec(m).map_err(op("encoding work"))?;
        let mut headers = async_nats::HeaderMap::new();
        headers.insert("Nats-Msg-Id", m.msg_id().as_str());
        self.js
            .publish_with_headers(subject, headers, payload.into())
            .await
            .map_err(op("publishing work"))
    }

    /// Publishes work and waits for the server's ack.
    pub async fn publish_work(&self, m: &WorkMsg) -> Result<(), NatsError> {
        self.send_work(m)
            .await?
            .await
            .map_err(op("publishing work (ack)"))?;
        Ok(())
    }

    /// Sends an item's end event; the returned future is the server's ack.
    pub async fn send_event(&self, e: &Event) -> Result<PublishAckFuture, NatsError> {
        let payload = serde_json::to_vec(e).map_err(op("encoding an event"))?;
        self.js
            .publish(self.layout.events_subject(&e.job), payload.into())
            .await
            .map_err(op("publishing an event"))
    }

    /// Publishes an item's end event and waits for the server's ack.
    pub async fn publish_event(&self, e: &Event) -> Result<(), NatsError> {
        self.send_event(e)
            .await?
            .await
            .map_err(op("publishing an event (ack)"))?;
        Ok(())
    }

    /// Dead-letters an item: its stage's ledger entry says failed, the dead-letter list
    /// gets it with `error`, and the failed event is published. The caller writes the
    /// finished stages' files first.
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
                error: msg,
                attempts,
                at_ms: now,
            },
        )
        .await?;
        self.publish_event(&Event::new(m, EventKind::Failed, 0, true))
            .await
    }
}
