//! The distributed backend: the same pipelines on NATS JetStream, with workers on any
//! number of machines.
//!
//! Layout of one pool (`--pool NAME`, default `panodecomp`; every name below starts with
//! it, so two pools on one NATS never see each other's jobs):
//! - stream `NAME_work` (work-queue retention, file storage), subjects
//!   `NAME.work.STAGE.JOB`: one message per item and stage to compute. One durable pull
//!   consumer per stage id, `stage_STAGE`, filtering `NAME.work.STAGE.*`, with explicit
//!   acks, an ack wait that workers extend with in-progress heartbeats while a stage
//!   computes, and a max-deliver limit;
//! - stream `NAME_events` (work-queue retention), subjects `NAME.events.JOB`: one event per
//!   item when it ends (done, failed, skipped); the pool folds them into the job's settle
//!   map and its totals into the job record;
//! - KV bucket `NAME_jobs`: job records ([`wire::DistJob`]);
//! - KV bucket `NAME_settled`: each job's settle map ([`settled`]): per item, whether it
//!   ended in the current feed and its final record, in chunk keys of 4,096 items;
//! - KV bucket `NAME_ledger`: per-item records of the items **in flight** that need one
//!   ([`ledger::DistLedger`], compare-and-set): the join of a stage with several inputs
//!   (or of several last stages), and the attempts and errors of retries and
//!   redeliveries. An item's record is purged from the bucket's stream (no tombstone)
//!   when its end is folded into the settle map, so the bucket holds at most the items in
//!   flight. A linear chain of stages never writes it: each work message carries the
//!   stages done before it ([`wire::WorkMsg::done`]);
//! - KV bucket `NAME_dead`: the dead-letter list, one key per job and failed item.
//!
//! Artifacts go to a **shared folder** ([`shared::SharedArtifacts`]), not to the JetStream
//! object store: a job's inputs and its outputs already live on a folder every worker
//! reads and writes (the ingest stage reads `--input`, the sink writes `--out`), so the
//! artifacts add no new requirement there, while in the object store every artifact byte
//! (1.5 MB per panorama and stage for the main pipeline's raw images) would pass through
//! the NATS servers, which would then carry 1,000 workers' data traffic on top of their
//! control traffic (see `deploy/SCALING.md`). Small artifacts (a record of at most
//! [`wire::INLINE_MAX`] bytes: JSON results, the trivial stages' hashes) are the exception:
//! they travel inline in the work message of the next stage, which is published durably
//! (and acknowledged by the server) before the stage's own message is acked, exactly when
//! an artifact in the shared folder would have been fsynced. Such an artifact is as
//! durable as the work that needs it, because it is part of that work: a message that
//! survives carries its inputs, and one that is lost is redone from its upstream message,
//! which is not acked until then. The server's ack is the durability point of every other
//! JetStream record too (work, ledger, settle map): stored by a quorum of the stream's
//! replicas in a cluster; on a single server, written to its file store, which survives a
//! crash of the server process (tested: SIGKILL + restart mid-job), while a crash of the
//! machine may lose what it had not synced yet (`sync_interval`) — and with it the acks
//! and work of that time, so the upstream messages come back and the stages are redone.
//! Inlining saves the fsync of a file per item and stage (4 ms on this machine's disk).
//! Each worker also keeps its own sled cache
//! ([`crate::store::Store`]) as a local cache in front of the shared folder.
//!
//! Cache keys and outputs are those of `panodecomp run`: the worker calls the engine's
//! [`crate::runtime::stage_salt`], [`crate::runtime::root_hash`],
//! [`crate::runtime::stage_key`] and [`crate::runtime::write_item_outputs`].

pub mod bench;
pub mod coordinator;
pub mod http;
pub mod ledger;
pub mod server;
pub mod settled;
pub mod shared;
pub mod wire;
pub mod worker;

use async_nats::jetstream::{self, consumer, kv, stream};
use std::path::Path;
use std::time::Duration;

/// Why talking to NATS failed.
#[derive(Debug, thiserror::Error)]
pub enum NatsError {
    #[error("credentials file {path}: {reason}")]
    Credentials { path: String, reason: String },
    #[error("connecting to {url}: {reason}")]
    Connect { url: String, reason: String },
    #[error("{what}: {reason}")]
    Op { what: String, reason: String },
    #[error("{0}")]
    Invalid(String),
}

impl NatsError {
    /// Wraps any NATS error with what was being done.
    pub fn op(what: impl Into<String>) -> impl FnOnce(String) -> NatsError {
        let what = what.into();
        move |reason| NatsError::Op { what, reason }
    }
}

/// Shorthand: maps a displayable error into [`NatsError::Op`].
pub(crate) fn op<E: std::fmt::Display>(what: &str) -> impl FnOnce(E) -> NatsError + '_ {
    move |e| NatsError::Op {
        what: what.to_string(),
        reason: e.to_string(),
    }
}

/// How a client proves who it is, read from a credentials file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Credentials {
    /// `user:password` on the file's first line.
    UserPassword { user: String, password: String },
    /// An nkey user seed (`SU...`) on the file's first line.
    NKey { seed: String },
}

impl Credentials {
    /// Reads a credentials file: its first line is `user:password`, or an nkey user seed.
    pub fn from_file(path: &Path) -> Result<Credentials, NatsError> {
        let bad = |reason: &str| NatsError::Credentials {
            path: path.display().to_string(),
            reason: reason.into(),
        };
        let text = std::fs::read_to_string(path).map_err(|e| bad(&e.to_string()))?;
        let line = text.lines().next().unwrap_or("").trim();
        if line.starts_with("SU") && !line.contains(':') {
            return Ok(Credentials::NKey { seed: line.into() });
        }
        match line.split_once(':') {
            Some((u, p)) if !u.is_empty() && !p.is_empty() => Ok(Credentials::UserPassword {
                user: u.into(),
                password: p.into(),
            }),
            _ => Err(bad(
                "the first line must be `user:password` or an nkey user seed (SU...)",
            )),
        }
    }
}

/// Connects to NATS (reconnecting for ever after a first successful connection).
pub async fn connect(
    url: &str,
    creds: Option<&Credentials>,
    name: &str,
) -> Result<async_nats::Client, NatsError> {
    let mut opts = async_nats::ConnectOptions::new()
        .name(name)
        .connection_timeout(Duration::from_secs(5))
        .max_reconnects(None);
    match creds {
        Some(Credentials::UserPassword { user, password }) => {
            opts = opts.user_and_password(user.clone(), password.clone())
        }
        Some(Credentials::NKey { seed }) => opts = opts.nkey(seed.clone()),
        None => {}
    }
    opts.connect(url).await.map_err(|e| NatsError::Connect {
        url: url.into(),
        reason: e.to_string(),
    })
}

/// The names of one pool's streams, consumers and buckets.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Layout {
    pub pool: String,
}

impl Layout {
    /// A pool's layout; its name must be letters, digits, `_` or `-`.
    pub fn new(pool: &str) -> Result<Layout, NatsError> {
        if pool.is_empty()
            || !pool
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
        {
            return Err(NatsError::Invalid(format!(
                "pool name `{pool}` must be letters, digits, `_` or `-`"
            )));
        }
        Ok(Layout { pool: pool.into() })
    }
    pub fn work_stream(&self) -> String {
        format!("{}_work", self.pool)
    }
    pub fn events_stream(&self) -> String {
        format!("{}_events", self.pool)
    }
    pub fn jobs_bucket(&self) -> String {
        format!("{}_jobs", self.pool)
    }
    pub fn ledger_bucket(&self) -> String {
        format!("{}_ledger", self.pool)
    }
    pub fn settled_bucket(&self) -> String {
        format!("{}_settled", self.pool)
    }
    pub fn dead_bucket(&self) -> String {
        format!("{}_dead", self.pool)
    }
    /// The subject of work for `stage` of `job`.
    pub fn work_subject(&self, stage: &str, job: &str) -> String {
        format!("{}.work.{stage}.{job}", self.pool)
    }
    /// The durable consumer of a stage.
    pub fn consumer(&self, stage: &str) -> String {
        format!("stage_{stage}")
    }
    pub fn events_subject(&self, job: &str) -> String {
        format!("{}.events.{job}", self.pool)
    }
    /// The durable consumer through which the pool counts events.
    pub fn events_consumer(&self) -> String {
        "pool".into()
    }
    /// The server's advisory when a work message reached max-deliver.
    pub fn max_deliveries_advisory(&self) -> String {
        format!(
            "$JS.EVENT.ADVISORY.CONSUMER.MAX_DELIVERIES.{}.*",
            self.work_stream()
        )
    }
}

/// Delivery settings of the stage consumers, fixed when a consumer is first created.
#[derive(Clone, Debug)]
pub struct Delivery {
    /// How long a delivered message may go without an ack or heartbeat before it is
    /// redelivered.
    pub ack_wait: Duration,
    /// Deliveries of one message at most (the server's limit; workers dead-letter an item
    /// at its pipeline's `retry.max_attempts` when that is lower).
    pub max_deliver: i64,
}

impl Default for Delivery {
    fn default() -> Self {
        Delivery {
            ack_wait: Duration::from_secs(30),
            max_deliver: 5,
        }
    }
}

/// Handles to one pool's streams and buckets (created when missing).
#[derive(Clone)]
pub struct PoolHandles {
    pub layout: Layout,
    pub js: jetstream::Context,
    pub work: stream::Stream,
    pub events: stream::Stream,
    pub jobs: kv::Store,
    pub ledger: kv::Store,
    pub settled: kv::Store,
    pub dead: kv::Store,
    /// The streams of the ledger and dead-letter buckets (a purge removes a key with no
    /// tombstone left).
    pub ledger_stream: stream::Stream,
    pub dead_stream: stream::Stream,
    pub delivery: Delivery,
}

/// The de-duplication window of both streams. It catches work published twice in quick
/// succession (a feed resumed by a restarted pool, a batch re-sent after a lost ack), not
/// the republishing of a message redelivered an ack wait later: the server keeps every
/// message id of the window in memory (one per item and stage), so its memory follows the
/// throughput times the window. At 4,500 items/s of trivial stages, 10 s took nats-server
/// to 176 MiB (57 MiB above its warm-up sample), 3 s to 89 MiB (11 MiB above;
/// `deploy/SCALING.md`). A duplicate past the window costs repeated work, never a wrong
/// count (an item settles once per feed, in the settle map).
const DUPLICATE_WINDOW: Duration = Duration::from_secs(3);

impl PoolHandles {
    /// Opens (creating when missing) the streams and buckets of a pool.
    pub async fn open(
        client: async_nats::Client,
        layout: Layout,
        delivery: Delivery,
    ) -> Result<PoolHandles, NatsError> {
        let js = jetstream::new(client);
        let work = open_stream(
            &js,
            stream::Config {
                name: layout.work_stream(),
                subjects: vec![format!("{}.work.>", layout.pool)],
                retention: stream::RetentionPolicy::WorkQueue,
                storage: stream::StorageType::File,
                duplicate_window: DUPLICATE_WINDOW,
                ..Default::default()
            },
            "creating the work stream",
        )
        .await?;
        let events = open_stream(
            &js,
            stream::Config {
                name: layout.events_stream(),
                subjects: vec![format!("{}.events.>", layout.pool)],
                retention: stream::RetentionPolicy::WorkQueue,
                storage: stream::StorageType::File,
                duplicate_window: DUPLICATE_WINDOW,
                ..Default::default()
            },
            "creating the events stream",
        )
        .await?;
        let bucket = |name: String, history: i64| kv::Config {
            bucket: name,
            history,
            storage: stream::StorageType::File,
            ..Default::default()
        };
        let jobs = open_kv(&js, bucket(layout.jobs_bucket(), 1)).await?;
        let ledger = open_kv(&js, bucket(layout.ledger_bucket(), 1)).await?;
        let settled = open_kv(&js, bucket(layout.settled_bucket(), 1)).await?;
        let dead = open_kv(&js, bucket(layout.dead_bucket(), 1)).await?;
        let kv_stream = |b: String| {
            let js = js.clone();
            async move {
                js.get_stream(format!("KV_{b}"))
                    .await
                    .map_err(op("opening a KV bucket's stream"))
            }
        };
        let ledger_stream = kv_stream(layout.ledger_bucket()).await?;
        let dead_stream = kv_stream(layout.dead_bucket()).await?;
        Ok(PoolHandles {
            layout,
            js,
            work,
            events,
            jobs,
            ledger,
            settled,
            dead,
            ledger_stream,
            dead_stream,
            delivery,
        })
    }

    /// The durable consumer of a stage (created when missing).
    pub async fn stage_consumer(
        &self,
        stage: &str,
    ) -> Result<consumer::Consumer<consumer::pull::Config>, NatsError> {
        let name = self.layout.consumer(stage);
        self.work
            .get_or_create_consumer(
                &name,
                consumer::pull::Config {
                    durable_name: Some(name.clone()),
                    filter_subject: format!("{}.work.{stage}.*", self.layout.pool),
                    ack_policy: consumer::AckPolicy::Explicit,
                    ack_wait: self.delivery.ack_wait,
                    max_deliver: self.delivery.max_deliver,
                    max_ack_pending: 10_000,
                    ..Default::default()
                },
            )
            .await
            .map_err(op("creating a stage consumer"))
    }

    /// The stage ids that have a consumer on this pool.
    pub async fn stage_ids(&self) -> Result<Vec<String>, NatsError> {
        use futures::TryStreamExt;
        let names: Vec<String> = self
            .work
            .consumer_names()
            .try_collect()
            .await
            .map_err(op("listing stage consumers"))?;
        let mut ids: Vec<String> = names
            .into_iter()
            .filter_map(|n| n.strip_prefix("stage_").map(str::to_string))
            .collect();
        ids.sort();
        Ok(ids)
    }
}

/// Opens a stream, creating it when missing. A pool and its workers open the same streams
/// as they start, often at the same moment: when another process's create wins the race,
/// the server may refuse this one (seen as "subjects overlap with an existing stream",
/// code 10065, with the pool and a worker started together), and the stream the other
/// process made is then the one to use.
async fn open_stream(
    js: &jetstream::Context,
    cfg: stream::Config,
    what: &'static str,
) -> Result<stream::Stream, NatsError> {
    let name = cfg.name.clone();
    match js.get_or_create_stream(cfg).await {
        Ok(s) => Ok(s),
        Err(e) => match js.get_stream(&name).await {
            Ok(s) => {
                tracing::debug!(error = %e, stream = %name, "created meanwhile by another process");
                Ok(s)
            }
            Err(_) => Err(op(what)(e)),
        },
    }
}

/// Opens a KV bucket, creating its stream when missing. The stream is created here with
/// the settings of async-nats' own `create_key_value` (`KV_` stream, `$KV.` subjects,
/// history as messages per subject, rollups, direct gets, discard new) because that
/// function first asks for the account's info, whose reply from a 2.9 server (Debian's
/// nats-server) this client cannot parse.
async fn open_kv(js: &jetstream::Context, cfg: kv::Config) -> Result<kv::Store, NatsError> {
    if let Ok(s) = js.get_key_value(cfg.bucket.clone()).await {
        return Ok(s);
    }
    let stream = stream::Config {
        name: format!("KV_{}", cfg.bucket),
        description: Some(cfg.description.clone()),
        subjects: vec![format!("$KV.{}.>", cfg.bucket)],
        max_messages_per_subject: cfg.history.max(1),
        max_bytes: cfg.max_bytes,
        max_age: cfg.max_age,
        max_message_size: cfg.max_value_size,
        storage: cfg.storage,
        allow_rollup: true,
        deny_delete: true,
        deny_purge: false,
        allow_direct: true,
        num_replicas: cfg.num_replicas.max(1),
        discard: stream::DiscardPolicy::New,
        ..Default::default()
    };
    open_stream(js, stream, "creating a KV bucket's stream").await?;
    js.get_key_value(cfg.bucket.clone())
        .await
        .map_err(|e| NatsError::Op {
            what: format!("opening KV bucket {}", cfg.bucket),
            reason: e.to_string(),
        })
}

/// The KV key of an item of a job: `JOB.ID` when the id is letters, digits, `_` and `-`,
/// else `JOB.=HEX` (KV keys allow few characters; `=` cannot start a plain id).
pub fn item_key(job: &str, item: &str) -> String {
    if !item.is_empty()
        && item
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        format!("{job}.{item}")
    } else {
        format!("{job}.={}", crate::store::hex(item.as_bytes()))
    }
}
