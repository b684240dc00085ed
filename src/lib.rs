//! `panodecomp`: the streaming dataflow engine that runs panorama pipelines.
//!
//! - [`pipeline`]: YAML pipelines, parsed with positions and validated;
//! - [`registry`]: the [`registry::Stage`] contract and the kinds a pipeline can name;
//! - [`kinds`]: the project's stage kinds, adapters around the `stages/` crates;
//! - [`artifacts`]: what stages exchange;
//! - [`source`]: streaming item sources;
//! - [`store`]: the sled ledger and content-addressed cache;
//! - [`runtime`]: stage actors, bounded queues, retries, the sink and group commit;
//! - [`job`]: job identity and records, running a job in-process;
//! - [`confine`]: the data-root policy of pool jobs;
//! - [`pool`]: the long-running worker pool and its HTTP API;
//! - [`distributed`]: the same pipelines on NATS JetStream, workers on many machines;
//! - [`bench`]: the engine benchmark.

pub mod artifacts;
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
