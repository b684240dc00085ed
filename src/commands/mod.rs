//! One module per CLI command; each parses its own arguments and returns an exit code.

pub mod bench;
pub mod lighting;
pub mod nets;
pub mod pool;
pub mod progress_display;
pub mod report;
pub mod run;
pub mod staging;
pub mod synth;
pub mod train;
