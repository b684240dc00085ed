//! `panodecomp`: the streaming dataflow engine that runs panorama pipelines.
//!
//! - [`pipeline`]: YAML pipelines, parsed with positions and validated: kinds, typed
//!   parameters, port wiring and types, cycles;
//! - [`registry`]: the stage contract ([`pano_contract`]) as the engine sees it, and the
//!   standard registry;
//! - [`kinds`]: one registration line per stage kind (the kinds live in `stages/`);
//! - [`artifacts`]: what stages exchange (re-exported from [`pano_contract`]);
//! - [`source`]: streaming item sources;
//! - [`store`]: the sled ledger and content-addressed cache;
//! - [`runtime`]: stage actors, bounded queues, retries, the sink and group commit;
//! - [`job`]: job identity and records, running a job in-process;
//! - [`confine`]: the data-root policy of pool jobs;
//! - [`pool`]: the long-running worker pool and its HTTP API;
//! - [`distributed`]: the same pipelines on NATS JetStream, workers on many machines;
//! - [`bench`]: the engine benchmark.

pub use pano_contract::artifacts;
pub mod bench;
pub mod confine;
pub mod distributed;
pub mod job;
pub mod kinds;
pub mod pipeline;
pub mod pool;
pub mod registry;
pub mod runtime;
pub mod source;
pub mod store;
