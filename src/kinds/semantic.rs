//! `semantic`: panoramic semantic segmentation by the pano-learn student network, with the
//! paper's post-processing (no floor in the top half, no ceiling in the bottom half, one
//! floor region across the seam, lamps kept only where an upstream `@hdr` exceeds the
//! threshold). Needs `@image`; outputs the predicted `@semantic`, `semantic.png` (class ids)
//! and `semantic_color.png`. Later stages list `inputs: [semantic, input]` to prefer it.

use crate::artifacts::{decode_image, encode_grid_u8, Artifacts};
use crate::registry::{typed_params, Stage, StageError, StageInput, StageKind};
use pano_learn::net::{sha256_file, Net};
use pano_learn::postprocess::{postprocess, PostParams};
use pano_learn::segment::Segmenter;
use pano_nn::precision::Precision;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

fn failed(e: impl std::fmt::Display) -> StageError {
    StageError::Failed(e.to_string())
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SemanticParams {
    /// Weights (with their `.json` spec beside them), relative to the working directory.
    #[serde(default = "default_model")]
    pub model: PathBuf,
    /// Precision of the network's convolutions: `fp32` (default) or `bf16` (bf16 inputs
    /// and weights, fp32 accumulation; runs in fp32 where the CPU has no bf16 path).
    /// Part of the cache key.
    #[serde(default)]
    pub precision: Precision,
    /// Apply the post-processing rules.
    #[serde(default = "default_true")]
    pub postprocess: bool,
    /// Lamps need an estimated HDR luminance above this (when `@hdr` is upstream).
    #[serde(default = "default_lamp_threshold")]
    pub lamp_hdr_threshold: f32,
}

fn default_model() -> PathBuf {
    "models/semantic_student.safetensors".into()
}
fn default_true() -> bool {
    true
}
fn default_lamp_threshold() -> f32 {
    2.0
}

pub struct SemanticKind;

impl StageKind for SemanticKind {
    fn name(&self) -> &'static str {
        "semantic"
    }
    fn version(&self) -> u32 {
        1
    }
    fn description(&self) -> &'static str {
        "7-class panoramic semantic segmentation (student network + post-processing): semantic.png, semantic_color.png"
    }
    fn check_params(&self, params: &serde_json::Value) -> Result<serde_json::Value, String> {
        let (p, canon): (SemanticParams, _) = typed_params(params)?;
        if !(p.lamp_hdr_threshold.is_finite() && p.lamp_hdr_threshold >= 0.0) {
            return Err("lamp_hdr_threshold must be a finite value >= 0".into());
        }
        Ok(canon)
    }
    fn path_params(&self) -> &'static [&'static str] {
        &["model"]
    }
    fn model_hash(&self, params: &serde_json::Value) -> Result<Option<String>, StageError> {
        let (p, _): (SemanticParams, _) = typed_params(params).map_err(StageError::Failed)?;
        sha256_file(&p.model).map(Some).map_err(failed)
    }
    fn instantiate(&self, params: &serde_json::Value) -> Result<Box<dyn Stage>, StageError> {
        let (p, _): (SemanticParams, _) = typed_params(params).map_err(StageError::Failed)?;
        let net = Net::load(&p.model)
            .map_err(failed)?
            .with_precision(p.precision);
        let seg = Segmenter::new(net).map_err(failed)?;
        Ok(Box::new(SemanticStage { seg, p }))
    }
}

struct SemanticStage {
    seg: Segmenter,
    p: SemanticParams,
}

impl Stage for SemanticStage {
    fn process(&mut self, input: &StageInput<'_>) -> Result<Artifacts, StageError> {
        let img = decode_image(input.get("@image")?, "@image").map_err(failed)?;
        self.seg
            .net
            .check_size(img.height, img.width)
            .map_err(|e| StageError::BadInput(format!("semantic network: {e}")))?;
        let (mut sem, _) = self.seg.segment_pano(&img).map_err(failed)?;
        if self.p.postprocess {
            let hdr = match input.get("@hdr") {
                Ok(b) => Some(decode_image(b, "@hdr").map_err(failed)?),
                Err(_) => None,
            };
            let pp = PostParams {
                lamp_hdr_threshold: self.p.lamp_hdr_threshold,
            };
            sem = postprocess(&sem, hdr.as_ref(), &pp);
        }
        let ids = pano_core::io::encode_gray8(&sem).map_err(failed)?;
        let color =
            pano_core::io::encode_png8(&pano_core::semantic::colorize(&sem)).map_err(failed)?;
        Ok(Artifacts::new()
            .with("@semantic", encode_grid_u8(&sem))
            .with("semantic.png", ids)
            .with("semantic_color.png", color))
    }
}
