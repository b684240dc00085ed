//! One module per CLI command; each parses its own arguments and returns an exit code.

pub mod bench;
pub mod effects;
pub mod hires_bench;
pub mod lighting;
pub mod nats;
pub mod net_args;
pub mod nets;
pub mod pool;
pub mod progress_display;
pub mod provenance;
pub mod real_labels;
pub mod removal_data;
pub mod removal_eval;
pub mod report;
pub mod run;
pub mod staging;
pub mod staging_breakdown;
pub mod staging_predicted;
pub mod synth;
pub mod train;
pub mod train_removal;
