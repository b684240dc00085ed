//! `pano-learn`: the learned stages of panodecomp, trained with candle on the CPU through
//! the pano-nn network layer.
//!
//! - [`segment`]: panoramic semantic segmentation (7 classes of CONVENTIONS) by the
//!   paper's perspective-to-panorama transfer ([`train_semantic`]: teacher on
//!   perspective crops, student on panoramas), the 14-view voting baseline, and the
//!   [`postprocess`] rules.
//! - [`effects`]: lighting-effects detection (specular and direct sunlight), trained by
//!   [`train_effects`] with the paper's local [`discriminator`]s on the predicted coarse
//!   masks of [`effects_data`].
//!   [`effects_model`] is what inference loads: one effects network or a weighted
//!   ensemble of several, whose sunlight may pass a [`sunlight_filter`].
//! - [`hdr`]: HDR estimation, a U-Net predicting the log-space HDR-LDR residue.
//! - [`diffuse`], [`ambient`]: specular removal and sunlight removal (semantic-aware
//!   inpainting) from the predicted lighting effects ([`train_removal`] trains them,
//!   [`eval_removal`] scores them), [`hires`]: guided upsampling of the components to the
//!   original resolution; [`components`] holds the additive component algebra and
//!   [`image_metrics`] PSNR / SSIM.
//! - [`layout`]: room geometry from a semantic map (floor/ceiling-wall boundaries, wall
//!   points at camera height 1, an optional Manhattan fit) as a `layout.json` `Layout`;
//!   [`reflection`]: the floor's mirror image of the room through it (an effects input).
//! - [`trainer`]: the seeded, resumable training loop with CSV/PNG loss curves;
//!   [`net`]: networks with their weights (safetensors + JSON spec); [`eval`]: the
//!   held-out evaluation; [`manifest`]: `models/manifest.json`.
//! - [`kinds`]: the stage kinds (`hdr`, `semantic`, `layout`, `effects`, `diffuse`,
//!   `ambient`, `hires`) on the pano-contract traits.

pub mod ambient;
pub mod augment;
pub mod checkpoint;
pub mod components;
pub mod data;
pub mod diffuse;
pub mod discriminator;
pub mod effects;
pub mod effects_data;
pub mod effects_model;
pub mod error;
pub mod eval;
pub mod eval_effects;
pub mod eval_removal;
pub mod hdr;
pub mod hires;
pub mod image_metrics;
pub mod kinds;
pub mod layout;
pub mod loss;
pub mod manifest;
pub mod metrics;
pub mod net;
pub mod plot;
pub mod postprocess;
pub mod real_labels;
pub mod reflection;
pub mod retexture;
pub mod segment;
pub mod shading_ratio;
pub mod sunlight_filter;
pub mod train_effects;
pub mod train_removal;
pub mod train_semantic;
pub mod trainer;
pub mod views;

pub use error::{LearnError, Result};
