//! The settle map of a job: for each item (by its position in the job's source), whether
//! it ended in the current feed and its final record (done with a content fingerprint, or
//! failed). It is what keeps the NATS side's state bounded by the items in flight: an
//! item's own ledger key (only items that needed one: joins, retries, redeliveries) is
//! purged once its end is folded in here, and the map itself is a few hundred keys for a
//! million items (KV bucket `POOL_settled`, key `JOB.N` for items `N*CHUNK ..
//! (N+1)*CHUNK`, [`CHUNK`] slots of 9 bytes each).
//!
//! Only the pool writes it (compare-and-set, so a second pool process cannot lose an
//! update), folding the items' end events in batches. A slot settles once per feed: an end
//! published again (a redelivery, a server restart) finds its slot settled and is not
//! counted again. The job's totals are sums over its chunks, so they can always be
//! recomputed from the map.

/// Items per chunk key.
pub const CHUNK: u64 = 4096;

const SETTLED: u8 = 1;
const SKIPPED: u8 = 2;
const FINAL_MASK: u8 = 0b1100;
const FINAL_DONE: u8 = 0b0100;
const FINAL_FAILED: u8 = 0b1000;
const MAGIC: &[u8; 4] = b"PDS1";

/// The fingerprint of an item id and its content (root hash, hex) that a done record keeps.
pub fn fingerprint(item: &str, root: &str) -> u64 {
    let mut h = blake3::Hasher::new();
    h.update(item.as_bytes());
    h.update(&[0]);
    h.update(root.as_bytes());
    let b = h.finalize();
    let mut v = [0u8; 8];
    v.copy_from_slice(&b.as_bytes()[..8]);
    // 0 means "no fingerprint".
    u64::from_le_bytes(v).max(1)
}

/// The chunk number and slot of an item index.
pub fn locate(index: u64) -> (u64, usize) {
    (index / CHUNK, (index % CHUNK) as usize)
}

/// The KV key of chunk `n` of a job.
pub fn chunk_key(job: &str, n: u64) -> String {
    format!("{job}.{n}")
}

/// Totals of a chunk (or a job).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    /// Settled in the chunk's feed.
    pub settled: u64,
    /// Skipped in the chunk's feed.
    pub skipped: u64,
    /// Final record done (over all feeds).
    pub done: u64,
    /// Final record failed (over all feeds).
    pub failed: u64,
}

/// How an item's end was folded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fold {
    /// The first end of the item in this feed: counted.
    Settled {
        /// The final record was failed before (a dead letter to remove when now done).
        was_failed: bool,
    },
    /// The item already settled in this feed: not counted again.
    Repeat,
    /// An end of an older feed: ignored.
    Stale,
}

/// How an item ended, as the settle map records it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum End {
    Done { fp: u64 },
    Failed,
    Skipped,
}

/// One chunk of a job's settle map.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Chunk {
    /// The feed its settled bits belong to.
    pub epoch: u64,
    state: Vec<u8>,
    fp: Vec<u64>,
}

impl Default for Chunk {
    fn default() -> Self {
        Chunk {
            epoch: 0,
            state: vec![0; CHUNK as usize],
            fp: vec![0; CHUNK as usize],
        }
    }
}

impl Chunk {
    /// Folds the end of the item in `slot`, ended in feed `epoch`.
    pub fn fold(&mut self, slot: usize, epoch: u64, end: End) -> Fold {
        if slot >= self.state.len() || epoch < self.epoch {
            return Fold::Stale;
        }
        if epoch > self.epoch {
            for s in &mut self.state {
                *s &= FINAL_MASK;
            }
            self.epoch = epoch;
        }
        let s = &mut self.state[slot];
        if *s & SETTLED != 0 {
            return Fold::Repeat;
        }
        let was_failed = *s & FINAL_MASK == FINAL_FAILED;
        *s |= SETTLED;
        match end {
            End::Done { fp } => {
                *s = (*s & !FINAL_MASK) | FINAL_DONE;
                self.fp[slot] = fp;
            }
            End::Failed => {
                *s = (*s & !FINAL_MASK) | FINAL_FAILED;
                self.fp[slot] = 0;
            }
            End::Skipped => *s |= SKIPPED,
        }
        Fold::Settled { was_failed }
    }

    /// Whether the item in `slot` is recorded done with fingerprint `fp`.
    pub fn done_with(&self, slot: usize, fp: u64) -> bool {
        self.state
            .get(slot)
            .is_some_and(|s| s & FINAL_MASK == FINAL_DONE)
            && self.fp.get(slot) == Some(&fp)
    }

    /// Whether the item in `slot` settled in feed `epoch`.
    pub fn settled_in(&self, slot: usize, epoch: u64) -> bool {
        self.epoch == epoch && self.state.get(slot).is_some_and(|s| s & SETTLED != 0)
    }

    pub fn counts(&self) -> Counts {
        let mut c = Counts::default();
        for s in &self.state {
            c.settled += u64::from(s & SETTLED != 0);
            c.skipped += u64::from(s & SKIPPED != 0);
            c.done += u64::from(s & FINAL_MASK == FINAL_DONE);
            c.failed += u64::from(s & FINAL_MASK == FINAL_FAILED);
        }
        c
    }

    /// The stored form: magic, epoch, one state byte per slot, then the fingerprints of
    /// the done slots only (in slot order), which keeps a chunk of a fresh feed small.
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(12 + self.state.len() + 8 * 64);
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&self.epoch.to_le_bytes());
        out.extend_from_slice(&self.state);
        for (s, fp) in self.state.iter().zip(&self.fp) {
            if s & FINAL_MASK == FINAL_DONE {
                out.extend_from_slice(&fp.to_le_bytes());
            }
        }
        out
    }

    /// Reads [`Chunk::encode`]'s form (`None`: not a chunk).
    pub fn decode(b: &[u8]) -> Option<Chunk> {
        let n = CHUNK as usize;
        if b.get(..4)? != MAGIC {
            return None;
        }
        let epoch = u64::from_le_bytes(b.get(4..12)?.try_into().ok()?);
        let state = b.get(12..12 + n)?.to_vec();
        let mut fp = vec![0u64; n];
        let mut at = 12 + n;
        for (k, s) in state.iter().enumerate() {
            if s & FINAL_MASK == FINAL_DONE {
                fp[k] = u64::from_le_bytes(b.get(at..at + 8)?.try_into().ok()?);
                at += 8;
            }
        }
        (at == b.len()).then_some(Chunk { epoch, state, fp })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_item_settles_once_per_feed_and_keeps_its_final_record() {
        let mut c = Chunk::default();
        let fp = fingerprint("a", "00ff");
        assert_eq!(
            c.fold(3, 1, End::Done { fp }),
            Fold::Settled { was_failed: false }
        );
        assert_eq!(c.fold(3, 1, End::Done { fp }), Fold::Repeat);
        assert_eq!(c.fold(3, 1, End::Failed), Fold::Repeat);
        assert_eq!(
            c.fold(4, 1, End::Failed),
            Fold::Settled { was_failed: false }
        );
        let k = c.counts();
        assert_eq!((k.settled, k.done, k.failed, k.skipped), (2, 1, 1, 0));
        assert!(c.done_with(3, fp));
        assert!(!c.done_with(3, fingerprint("a", "00fe")));
        // A new feed: nothing settled, final records kept; an old feed's end is ignored.
        assert_eq!(
            c.fold(3, 2, End::Skipped),
            Fold::Settled { was_failed: false }
        );
        assert_eq!(c.fold(5, 1, End::Done { fp }), Fold::Stale);
        assert_eq!(
            c.fold(4, 2, End::Done { fp: 9 }),
            Fold::Settled { was_failed: true }
        );
        let k = c.counts();
        assert_eq!((k.settled, k.done, k.failed, k.skipped), (2, 2, 0, 1));
        assert!(c.settled_in(3, 2) && !c.settled_in(3, 1) && !c.settled_in(5, 2));
        // The stored form round-trips; a truncated one is refused.
        let b = c.encode();
        assert_eq!(b.len(), 12 + CHUNK as usize + 2 * 8);
        assert_eq!(Chunk::decode(&b), Some(c.clone()));
        assert_eq!(Chunk::decode(&b[..b.len() - 1]), None);
        assert_eq!(Chunk::decode(b"nope"), None);
    }

    #[test]
    fn positions_map_to_chunks_and_slots() {
        assert_eq!(locate(0), (0, 0));
        assert_eq!(locate(CHUNK + 5), (1, 5));
        assert_eq!(chunk_key("j", 7), "j.7");
        assert_ne!(fingerprint("a", "b"), fingerprint("b", "a"));
    }
}
