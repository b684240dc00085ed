//! The job state in one sled database plus a content-addressed blob directory.
//!
//! Trees: `artifacts` (input content hash -> a bundle of every stage output computed from
//! that input, each under its cache key), `blobs` (blobs up to 64 KiB), `ledger`
//! (job/item -> the item's done/failed record and, per stage, state, attempts, error,
//! timings), `dead` (the dead-letter list), `jobs` (job records). One sled key per item in
//! `ledger` and per input in `artifacts`, because sled's memory grows with its key count;
//! during a run both are written by the job's one committer thread (`runtime::commit`),
//! which writes each key about once per item.
//!
//! Blobs are addressed by their BLAKE3 hash and verified on every read, so a truncated or
//! altered blob is detected and treated as a cache miss (recomputed, never served). Blobs up
//! to 64 KiB live inline in sled, which group-commits them with the ledger (thousands of
//! small artifacts a second without an fsync each); larger ones are files written to a
//! temporary name, fsynced and renamed, which keeps sled's log small and makes writes
//! idempotent under at-least-once execution: the same content always lands at the same name.

use crate::artifacts::Artifacts;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Blobs at most this large are stored inline in sled.
pub const INLINE_MAX: usize = 64 * 1024;

#[derive(Debug, thiserror::Error)]
pub enum StoreError {
    #[error("state database {path}: {source}")]
    Db {
        path: String,
        #[source]
        source: sled::Error,
    },
    #[error("state database {path} is in use by another panodecomp process (only one process may open a state folder at a time)")]
    Locked { path: String },
    #[error("state {what}: {source}")]
    Io {
        what: String,
        #[source]
        source: std::io::Error,
    },
    #[error("state record {key}: {reason}")]
    Record { key: String, reason: String },
}

fn db_err(path: &Path) -> impl Fn(sled::Error) -> StoreError + '_ {
    move |source| StoreError::Db {
        path: path.display().to_string(),
        source,
    }
}

/// Processing state of one (item, stage).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StageState {
    Pending,
    Running,
    Done,
    Failed,
}

/// The ledger entry of one (item, stage).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LedgerEntry {
    pub state: StageState,
    /// Times the stage was started on this item (computations, not cache hits).
    pub attempts: u32,
    pub error: Option<String>,
    pub started_ms: u64,
    pub finished_ms: u64,
    pub duration_ms: f64,
    /// The artifact's cache key (hex).
    pub cache_key: String,
    /// Whether the last completion was served from the cache.
    pub cached: bool,
}

/// Final state of an item within a job.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ItemRecord {
    pub done: bool,
    /// BLAKE3 of the item's input content (hex).
    pub root_hash: String,
    pub finished_ms: u64,
    pub error: Option<String>,
    /// The stage that failed, for failed items.
    pub failed_stage: Option<String>,
}

/// Everything the ledger holds about one item of a job, under one sled key.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct ItemLedger {
    /// Set once the item is done or failed.
    pub record: Option<ItemRecord>,
    /// Per stage id.
    pub stages: std::collections::BTreeMap<String, LedgerEntry>,
}

/// The sled key of an item's ledger.
pub fn ledger_key(job: &str, item: &str) -> Vec<u8> {
    key2(job, item)
}

/// The stored form of an item's ledger.
pub fn encode_ledger(l: &ItemLedger) -> Vec<u8> {
    // Serializing plain structs of strings and numbers cannot fail.
    serde_json::to_vec(l).unwrap_or_default()
}

/// Appends `[32-byte cache key][u32 length][record]` to a bundle.
fn push_bundle(out: &mut Vec<u8>, key: &[u8; 32], record: &[u8]) {
    out.extend_from_slice(key);
    out.extend_from_slice(&(record.len() as u32).to_le_bytes());
    out.extend_from_slice(record);
}

/// The (cache key, record) pairs of a bundle; a truncated tail is ignored.
fn parse_bundle(b: &[u8]) -> Vec<([u8; 32], &[u8])> {
    let mut out = Vec::new();
    let mut i = 0;
    while i + 36 <= b.len() {
        let Ok(key) = <[u8; 32]>::try_from(&b[i..i + 32]) else {
            break;
        };
        let n = u32::from_le_bytes([b[i + 32], b[i + 33], b[i + 34], b[i + 35]]) as usize;
        let Some(r) = b.get(i + 36..i + 36 + n) else {
            break;
        };
        out.push((key, r));
        i += 36 + n;
    }
    out
}

/// A dead-letter entry: an item that exhausted the retry policy or had bad input.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DeadLetter {
    pub item: String,
    pub stage: String,
    pub error: String,
    pub attempts: u32,
    pub at_ms: u64,
}

/// Entries at most this large are stored inside the artifact record itself (one sled value
/// per stage and item instead of two).
pub const RECORD_INLINE_MAX: usize = 4 * 1024;

/// One entry of an artifact record: its blob's hash and length, and the bytes themselves
/// when small.
struct RecordEntry {
    name: String,
    hash: [u8; 32],
    len: u64,
    inline: Option<Vec<u8>>,
}

/// Binary artifact record: per entry `u16 name length, name, 32-byte hash, u64 length,
/// u8 inline flag, [bytes]`. Hand-written: it is on the per-item hot path and JSON would
/// spell the inline bytes as numbers.
fn encode_record(entries: &[RecordEntry]) -> Vec<u8> {
    let mut v = b"PDA1".to_vec();
    for e in entries {
        v.extend_from_slice(&(e.name.len() as u16).to_le_bytes());
        v.extend_from_slice(e.name.as_bytes());
        v.extend_from_slice(&e.hash);
        v.extend_from_slice(&e.len.to_le_bytes());
        match &e.inline {
            Some(b) => {
                v.push(1);
                v.extend_from_slice(b);
            }
            None => v.push(0),
        }
    }
    v
}

fn decode_record(b: &[u8]) -> Option<Vec<RecordEntry>> {
    let mut out = Vec::new();
    if !b.starts_with(b"PDA1") {
        return None;
    }
    let mut i = 4;
    while i < b.len() {
        let nl = u16::from_le_bytes([*b.get(i)?, *b.get(i + 1)?]) as usize;
        i += 2;
        let name = String::from_utf8(b.get(i..i + nl)?.to_vec()).ok()?;
        i += nl;
        let hash: [u8; 32] = b.get(i..i + 32)?.try_into().ok()?;
        i += 32;
        let len = u64::from_le_bytes(b.get(i..i + 8)?.try_into().ok()?);
        i += 8;
        let flag = *b.get(i)?;
        i += 1;
        let inline = if flag == 1 {
            let bytes = b.get(i..i + len as usize)?.to_vec();
            i += len as usize;
            Some(bytes)
        } else {
            None
        };
        out.push(RecordEntry {
            name,
            hash,
            len,
            inline,
        });
    }
    Some(out)
}

/// One stage's artifacts as a self-contained record (every entry inline, with its BLAKE3
/// hash), for backends that keep artifacts outside sled (`crate::distributed`'s shared
/// folder). [`decode_artifacts`] verifies every entry.
pub fn encode_artifacts(a: &Artifacts) -> Vec<u8> {
    let entries: Vec<RecordEntry> = a
        .entries
        .iter()
        .map(|(name, bytes)| RecordEntry {
            name: name.clone(),
            hash: *blake3::hash(bytes).as_bytes(),
            len: bytes.len() as u64,
            inline: Some(bytes.clone()),
        })
        .collect();
    encode_record(&entries)
}

/// Decodes a record of [`encode_artifacts`]; `None` when it is truncated, corrupt, or any
/// entry's length or hash does not match.
pub fn decode_artifacts(b: &[u8]) -> Option<Artifacts> {
    let mut a = Artifacts::new();
    for e in decode_record(b)? {
        let bytes = e.inline?;
        if bytes.len() as u64 != e.len || blake3::hash(&bytes).as_bytes() != &e.hash {
            return None;
        }
        a.insert(e.name, bytes);
    }
    Some(a)
}

/// Statistics of `cache stats`.
#[derive(Debug, Default, Serialize)]
pub struct CacheStats {
    pub artifact_records: u64,
    pub inline_blobs: u64,
    pub inline_bytes: u64,
    pub file_blobs: u64,
    pub file_bytes: u64,
    pub ledger_entries: u64,
    pub items: u64,
    pub dead_letters: u64,
    pub jobs: u64,
    pub db_bytes_on_disk: u64,
}

/// What `cache gc` removed.
#[derive(Debug, Default, Serialize)]
pub struct GcReport {
    pub artifact_records_removed: u64,
    pub blobs_removed: u64,
    pub bytes_freed: u64,
    pub temp_files_removed: u64,
}

/// The state folder of a job runner.
#[derive(Clone)]
pub struct Store {
    root: PathBuf,
    db: sled::Db,
    artifacts: sled::Tree,
    blobs: sled::Tree,
    ledger: sled::Tree,

    dead: sled::Tree,
    jobs: sled::Tree,
    blob_dir: PathBuf,
}

pub fn now_ms() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_millis() as u64)
        .unwrap_or(0)
}

pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

fn key2(a: &str, b: &str) -> Vec<u8> {
    let mut k = a.as_bytes().to_vec();
    k.push(0);
    k.extend_from_slice(b.as_bytes());
    k
}

impl Store {
    /// Opens (creating) the state folder.
    pub fn open(root: &Path) -> Result<Store, StoreError> {
        std::fs::create_dir_all(root).map_err(|source| StoreError::Io {
            what: format!("folder {}", root.display()),
            source,
        })?;
        let db_path = root.join("db");
        // sled's page cache; `PANODECOMP_SLED_CACHE_MIB` overrides the default of 8 MiB.
        let cache_mib: u64 = std::env::var("PANODECOMP_SLED_CACHE_MIB")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(8);
        let db = sled::Config::new().path(&db_path).cache_capacity(cache_mib * 1024 * 1024).open().map_err(|e| {
            let locked = matches!(&e, sled::Error::Io(io) if io.kind() == std::io::ErrorKind::WouldBlock)
                || e.to_string().contains("lock");
            if locked {
                StoreError::Locked {
                    path: db_path.display().to_string(),
                }
            } else {
                StoreError::Db {
                    path: db_path.display().to_string(),
                    source: e,
                }
            }
        })?;
        let e = db_err(&db_path);
        let blob_dir = root.join("blobs");
        std::fs::create_dir_all(&blob_dir).map_err(|source| StoreError::Io {
            what: format!("folder {}", blob_dir.display()),
            source,
        })?;
        Ok(Store {
            root: root.to_path_buf(),
            artifacts: db.open_tree("artifacts").map_err(&e)?,
            blobs: db.open_tree("blobs").map_err(&e)?,
            ledger: db.open_tree("ledger").map_err(&e)?,
            dead: db.open_tree("dead").map_err(&e)?,
            jobs: db.open_tree("jobs").map_err(&e)?,
            db,
            blob_dir,
        })
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    fn e(&self) -> impl Fn(sled::Error) -> StoreError + '_ {
        move |source| StoreError::Db {
            path: self.root.join("db").display().to_string(),
            source,
        }
    }

    /// Makes everything written so far durable.
    pub fn flush(&self) -> Result<(), StoreError> {
        self.db.flush().map_err(self.e())?;
        Ok(())
    }

    fn blob_path(&self, hash: &str) -> PathBuf {
        self.blob_dir.join(&hash[..2]).join(hash)
    }

    /// Stores a blob under its BLAKE3 hash, which it returns.
    fn put_blob(&self, bytes: &[u8]) -> Result<[u8; 32], StoreError> {
        let raw = blake3::hash(bytes);
        let hash = raw.to_hex().to_string();
        if bytes.len() <= INLINE_MAX {
            self.blobs
                .insert(hash.as_bytes(), bytes)
                .map_err(self.e())?;
            return Ok(*raw.as_bytes());
        }
        let path = self.blob_path(&hash);
        if let Ok(meta) = std::fs::metadata(&path) {
            if meta.len() == bytes.len() as u64 {
                return Ok(*raw.as_bytes());
            }
        }
        let io = |what: &Path| {
            let what = what.display().to_string();
            move |source| StoreError::Io { what, source }
        };
        let dir = path.parent().unwrap_or(&self.blob_dir).to_path_buf();
        std::fs::create_dir_all(&dir).map_err(io(&dir))?;
        let tmp = dir.join(format!(".{hash}.{}.tmp", std::process::id()));
        {
            let mut f = std::fs::File::create(&tmp).map_err(io(&tmp))?;
            f.write_all(bytes).map_err(io(&tmp))?;
            f.sync_all().map_err(io(&tmp))?;
        }
        std::fs::rename(&tmp, &path).map_err(io(&path))?;
        Ok(*raw.as_bytes())
    }

    /// Reads and verifies a blob; `None` if missing, truncated or corrupt (a corrupt blob is
    /// deleted so that it is recomputed).
    pub fn get_blob(&self, hash: &str, len: u64) -> Result<Option<Vec<u8>>, StoreError> {
        let bytes = if len as usize <= INLINE_MAX {
            match self.blobs.get(hash.as_bytes()).map_err(self.e())? {
                Some(v) => v.to_vec(),
                None => return Ok(None),
            }
        } else {
            match std::fs::read(self.blob_path(hash)) {
                Ok(b) => b,
                Err(_) => return Ok(None),
            }
        };
        if bytes.len() as u64 != len || blake3::hash(&bytes).to_hex().as_str() != hash {
            tracing::warn!(
                blob = hash,
                "corrupt cached blob (length or checksum mismatch); recomputing"
            );
            if len as usize <= INLINE_MAX {
                self.blobs.remove(hash.as_bytes()).map_err(self.e())?;
            } else {
                let _ = std::fs::remove_file(self.blob_path(hash));
            }
            return Ok(None);
        }
        Ok(Some(bytes))
    }

    /// Encodes one stage's artifacts as a record for [`Store::put_artifact_records`]; blobs
    /// larger than [`RECORD_INLINE_MAX`] are stored first (files or inline blobs, both
    /// content-addressed, so this is safe from any thread).
    pub fn prepare_artifacts(&self, a: &Artifacts) -> Result<Vec<u8>, StoreError> {
        let mut entries = Vec::with_capacity(a.entries.len());
        for (name, bytes) in &a.entries {
            let inline = bytes.len() <= RECORD_INLINE_MAX;
            let hash = if inline {
                *blake3::hash(bytes).as_bytes()
            } else {
                self.put_blob(bytes)?
            };
            entries.push(RecordEntry {
                name: name.clone(),
                hash,
                len: bytes.len() as u64,
                inline: inline.then(|| bytes.clone()),
            });
        }
        Ok(encode_record(&entries))
    }

    /// Stores records from [`Store::prepare_artifacts`] under their cache keys, in the bundle
    /// of their input (`root`, the BLAKE3 of the input content): one sled write per input
    /// however many stages it carries. One sled key per input rather than per stage: sled's
    /// memory grows with its key count.
    pub fn put_artifact_records(
        &self,
        root: &[u8; 32],
        records: &[([u8; 32], Vec<u8>)],
    ) -> Result<(), StoreError> {
        self.artifacts
            .fetch_and_update(root, |old| {
                let mut out = Vec::new();
                for (k, r) in parse_bundle(old.unwrap_or(&[])) {
                    if !records.iter().any(|(key, _)| key == &k) {
                        push_bundle(&mut out, &k, r);
                    }
                }
                for (key, record) in records {
                    push_bundle(&mut out, key, record);
                }
                Some(out)
            })
            .map_err(self.e())?;
        Ok(())
    }

    /// Loads cached artifacts; `None` when absent or when any entry fails verification
    /// (the entry is then dropped so the stage recomputes).
    pub fn get_artifacts(
        &self,
        root: &[u8; 32],
        key: &[u8; 32],
    ) -> Result<Option<Artifacts>, StoreError> {
        let Some(v) = self.artifacts.get(root).map_err(self.e())? else {
            return Ok(None);
        };
        let Some(record) = parse_bundle(&v)
            .into_iter()
            .find(|(k, _)| k == key)
            .map(|(_, r)| r.to_vec())
        else {
            return Ok(None);
        };
        let mut a = Artifacts::new();
        let mut ok = true;
        match decode_record(&record) {
            None => ok = false,
            Some(entries) => {
                for e in entries {
                    let bytes = match e.inline {
                        Some(b)
                            if b.len() as u64 == e.len
                                && blake3::hash(&b).as_bytes() == &e.hash =>
                        {
                            Some(b)
                        }
                        Some(_) => None,
                        None => self.get_blob(&hex(&e.hash), e.len)?,
                    };
                    match bytes {
                        Some(b) => a.insert(e.name, b),
                        None => {
                            ok = false;
                            break;
                        }
                    }
                }
            }
        }
        if !ok {
            tracing::warn!(key = %hex(key), "corrupt cached artifact; recomputing");
            self.artifacts
                .fetch_and_update(root, |old| {
                    let mut out = Vec::new();
                    for (k, r) in parse_bundle(old.unwrap_or(&[])) {
                        if &k != key {
                            push_bundle(&mut out, &k, r);
                        }
                    }
                    (!out.is_empty()).then_some(out)
                })
                .map_err(self.e())?;
            return Ok(None);
        }
        Ok(Some(a))
    }

    /// Everything the ledger holds about one item (empty when the item is new).
    pub fn load_ledger(&self, job: &str, item: &str) -> Result<ItemLedger, StoreError> {
        Ok(self
            .get_json::<ItemLedger>(&self.ledger, &ledger_key(job, item))?
            .unwrap_or_default())
    }

    /// Writes item ledgers from [`encode_ledger`], keyed by [`ledger_key`], in one batch.
    pub fn put_ledgers<'a>(
        &self,
        entries: impl IntoIterator<Item = (&'a [u8], &'a [u8])>,
    ) -> Result<(), StoreError> {
        let mut batch = sled::Batch::default();
        for (k, v) in entries {
            batch.insert(k, v);
        }
        self.ledger.apply_batch(batch).map_err(self.e())?;
        Ok(())
    }

    /// All item records of a job.
    /// The ledgers of a job's finished items (done or failed), by item id.
    pub fn job_items(&self, job: &str) -> Result<Vec<(String, ItemLedger)>, StoreError> {
        let mut prefix = job.as_bytes().to_vec();
        prefix.push(0);
        let mut out = Vec::new();
        for kv in self.ledger.scan_prefix(&prefix) {
            let (k, v) = kv.map_err(self.e())?;
            if let Ok(l) = serde_json::from_slice::<ItemLedger>(&v) {
                if l.record.is_some() {
                    out.push((String::from_utf8_lossy(&k[prefix.len()..]).to_string(), l));
                }
            }
        }
        Ok(out)
    }

    pub fn put_dead(&self, job: &str, d: &DeadLetter) -> Result<(), StoreError> {
        self.put_json(&self.dead, &key2(job, &d.item), d)
    }

    pub fn remove_dead(&self, job: &str, item: &str) -> Result<(), StoreError> {
        self.dead.remove(key2(job, item)).map_err(self.e())?;
        Ok(())
    }

    /// Removes a job's dead letters of one stage (refused source entries are judged anew
    /// by every run).
    pub fn remove_dead_of_stage(&self, job: &str, stage: &str) -> Result<(), StoreError> {
        let mut prefix = job.as_bytes().to_vec();
        prefix.push(0);
        for kv in self.dead.scan_prefix(&prefix) {
            let (k, v) = kv.map_err(self.e())?;
            if serde_json::from_slice::<DeadLetter>(&v).is_ok_and(|d| d.stage == stage) {
                self.dead.remove(k).map_err(self.e())?;
            }
        }
        Ok(())
    }

    /// The dead-letter list of a job.
    pub fn dead_letters(&self, job: &str) -> Result<Vec<DeadLetter>, StoreError> {
        let mut prefix = job.as_bytes().to_vec();
        prefix.push(0);
        let mut out = Vec::new();
        for kv in self.dead.scan_prefix(&prefix) {
            let (_, v) = kv.map_err(self.e())?;
            if let Ok(d) = serde_json::from_slice(&v) {
                out.push(d);
            }
        }
        Ok(out)
    }

    pub fn put_job<T: Serialize>(&self, id: &str, job: &T) -> Result<(), StoreError> {
        self.put_json(&self.jobs, id.as_bytes(), job)
    }

    pub fn get_job<T: serde::de::DeserializeOwned>(
        &self,
        id: &str,
    ) -> Result<Option<T>, StoreError> {
        self.get_json(&self.jobs, id.as_bytes())
    }

    /// All job records.
    pub fn jobs<T: serde::de::DeserializeOwned>(&self) -> Result<Vec<T>, StoreError> {
        let mut out = Vec::new();
        for kv in self.jobs.iter() {
            let (_, v) = kv.map_err(self.e())?;
            if let Ok(j) = serde_json::from_slice(&v) {
                out.push(j);
            }
        }
        Ok(out)
    }

    fn get_json<T: serde::de::DeserializeOwned>(
        &self,
        tree: &sled::Tree,
        k: &[u8],
    ) -> Result<Option<T>, StoreError> {
        match tree.get(k).map_err(self.e())? {
            None => Ok(None),
            Some(v) => serde_json::from_slice(&v)
                .map(Some)
                .map_err(|e| StoreError::Record {
                    key: String::from_utf8_lossy(k).replace('\0', "/"),
                    reason: e.to_string(),
                }),
        }
    }

    fn put_json<T: Serialize>(&self, tree: &sled::Tree, k: &[u8], v: &T) -> Result<(), StoreError> {
        let bytes = serde_json::to_vec(v).map_err(|e| StoreError::Record {
            key: String::from_utf8_lossy(k).replace('\0', "/"),
            reason: e.to_string(),
        })?;
        tree.insert(k, bytes).map_err(self.e())?;
        Ok(())
    }

    /// Counts of `cache stats`.
    pub fn stats(&self) -> Result<CacheStats, StoreError> {
        let mut s = CacheStats {
            artifact_records: 0,
            inline_blobs: self.blobs.len() as u64,
            ledger_entries: 0,
            items: self.ledger.len() as u64,
            dead_letters: self.dead.len() as u64,
            jobs: self.jobs.len() as u64,
            db_bytes_on_disk: self.db.size_on_disk().map_err(self.e())?,
            ..Default::default()
        };
        for kv in self.blobs.iter() {
            let (_, v) = kv.map_err(self.e())?;
            s.inline_bytes += v.len() as u64;
        }
        for kv in self.artifacts.iter() {
            let (_, v) = kv.map_err(self.e())?;
            s.artifact_records += parse_bundle(&v).len() as u64;
        }
        for kv in self.ledger.iter() {
            let (_, v) = kv.map_err(self.e())?;
            if let Ok(l) = serde_json::from_slice::<ItemLedger>(&v) {
                s.ledger_entries += l.stages.len() as u64;
            }
        }
        for f in walk_files(&self.blob_dir) {
            if !is_temp(&f) {
                s.file_blobs += 1;
                s.file_bytes += std::fs::metadata(&f).map(|m| m.len()).unwrap_or(0);
            }
        }
        Ok(s)
    }

    /// Removes artifact records no ledger entry refers to, blobs no record refers to, and
    /// temporary files left by crashes.
    pub fn gc(&self) -> Result<GcReport, StoreError> {
        let mut rep = GcReport::default();
        let mut live_keys = std::collections::HashSet::new();
        for kv in self.ledger.iter() {
            let (_, v) = kv.map_err(self.e())?;
            if let Ok(l) = serde_json::from_slice::<ItemLedger>(&v) {
                for e in l.stages.into_values() {
                    live_keys.insert(e.cache_key);
                }
            }
        }
        let mut live_blobs = std::collections::HashSet::new();
        for kv in self.artifacts.iter() {
            let (root, v) = kv.map_err(self.e())?;
            let mut kept = Vec::new();
            for (k, r) in parse_bundle(&v) {
                if !live_keys.contains(&hex(&k)) {
                    rep.artifact_records_removed += 1;
                    continue;
                }
                for e in decode_record(r).unwrap_or_default() {
                    if e.inline.is_none() {
                        live_blobs.insert(hex(&e.hash));
                    }
                }
                push_bundle(&mut kept, &k, r);
            }
            if kept.is_empty() {
                self.artifacts.remove(&root).map_err(self.e())?;
            } else if kept.len() != v.len() {
                self.artifacts.insert(&root, kept).map_err(self.e())?;
            }
        }
        for kv in self.blobs.iter() {
            let (k, v) = kv.map_err(self.e())?;
            if !live_blobs.contains(String::from_utf8_lossy(&k).as_ref()) {
                self.blobs.remove(&k).map_err(self.e())?;
                rep.blobs_removed += 1;
                rep.bytes_freed += v.len() as u64;
            }
        }
        for f in walk_files(&self.blob_dir) {
            let name = f
                .file_name()
                .map(|n| n.to_string_lossy().to_string())
                .unwrap_or_default();
            if is_temp(&f) {
                let _ = std::fs::remove_file(&f);
                rep.temp_files_removed += 1;
            } else if !live_blobs.contains(&name) {
                rep.bytes_freed += std::fs::metadata(&f).map(|m| m.len()).unwrap_or(0);
                let _ = std::fs::remove_file(&f);
                rep.blobs_removed += 1;
            }
        }
        self.flush()?;
        Ok(rep)
    }
}

fn is_temp(p: &Path) -> bool {
    p.extension().is_some_and(|e| e == "tmp")
}

fn walk_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let Ok(rd) = std::fs::read_dir(dir) else {
        return out;
    };
    for e in rd.flatten() {
        let p = e.path();
        if p.is_dir() {
            out.extend(walk_files(&p));
        } else {
            out.push(p);
        }
    }
    out
}
