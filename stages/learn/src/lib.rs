//! `pano-learn`: the learned stages of panodecomp, trained with candle on the CPU through
//! the pano-nn network layer.
//!
//! - [`segment`]: panoramic semantic segmentation (7 classes of CONVENTIONS) by the
//!   paper's perspective-to-panorama transfer ([`train_semantic`]: teacher on
//!   perspective crops, student on panoramas), the 14-view voting baseline, and the
//!   [`postprocess`] rules.
//! - [`hdr`]: HDR estimation, a U-Net predicting the log-space HDR-LDR residue.
//! - [`layout`]: room geometry from a semantic map (floor/ceiling-wall boundaries, wall
//!   points at camera height 1, an optional Manhattan fit) as a `layout.json` `Layout`.
//! - [`trainer`]: the seeded, resumable training loop with CSV/PNG loss curves;
//!   [`net`]: networks with their weights (safetensors + JSON spec); [`eval`]: the
//!   held-out evaluation; [`manifest`]: `models/manifest.json`.

pub mod augment;
pub mod data;
pub mod error;
pub mod eval;
pub mod hdr;
pub mod layout;
pub mod loss;
pub mod manifest;
pub mod metrics;
pub mod net;
pub mod plot;
pub mod postprocess;
pub mod real_labels;
pub mod segment;
pub mod train_semantic;
pub mod trainer;
pub mod views;

pub use error::{LearnError, Result};
