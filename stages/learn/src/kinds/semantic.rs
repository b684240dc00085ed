//! `semantic`: panoramic semantic segmentation by the student network ([`crate::segment`]),
//! with the paper's post-processing ([`crate::postprocess`]: no floor in the top half, no
//! ceiling in the bottom half, one floor region across the seam, lamps kept only where the
//! optional `hdr` port exceeds the threshold). Reads port `image`; provides port `semantic`
//! and writes `semantic.png` (class ids) and `semantic_color.png`.

use crate::net::{sha256_file, Net};
use crate::postprocess::{postprocess, PostParams};
use crate::segment::Segmenter;
use pano_contract::artifacts::{decode_image, encode_grid_u8};
use pano_contract::{failed, ArtifactType, Artifacts, Kind, Port, Stage, StageError, StageInput};
use pano_nn::precision::Precision;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SemanticParams {
    /// Weights (with their `.json` spec beside them), relative to the working directory.
    pub model: PathBuf,
    /// Precision of the network's convolutions: `fp32` (default) or `bf16` (bf16 inputs
    /// and weights, fp32 accumulation; runs in fp32 where the CPU has no bf16 path).
    /// Part of the cache key.
    pub precision: Precision,
    /// Apply the post-processing rules.
    pub postprocess: bool,
    /// Lamps need an estimated HDR luminance above this (when port `hdr` is wired).
    pub lamp_hdr_threshold: f32,
}

impl Default for SemanticParams {
    fn default() -> Self {
        SemanticParams {
            model: "models/semantic_student.safetensors".into(),
            precision: Precision::default(),
            postprocess: true,
            lamp_hdr_threshold: crate::postprocess::LAMP_HDR_THRESHOLD,
        }
    }
}

/// The `semantic` kind.
pub struct SemanticKind;

impl Kind for SemanticKind {
    type Params = SemanticParams;
    fn name(&self) -> &'static str {
        "semantic"
    }
    fn version(&self) -> u32 {
        1
    }
    fn description(&self) -> &'static str {
        "7-class panoramic semantic segmentation (student network + post-processing): semantic.png, semantic_color.png"
    }
    fn inputs(&self) -> Vec<Port> {
        vec![
            Port::new("image", ArtifactType::Image),
            Port::optional("hdr", ArtifactType::HdrImage),
        ]
    }
    fn outputs(&self) -> Vec<Port> {
        vec![Port::new("semantic", ArtifactType::Labels)]
    }
    fn check(&self, p: &SemanticParams) -> Result<(), String> {
        if !(p.lamp_hdr_threshold.is_finite() && p.lamp_hdr_threshold >= 0.0) {
            return Err("lamp_hdr_threshold must be a finite value >= 0".into());
        }
        Ok(())
    }
    fn path_params(&self) -> &'static [&'static str] {
        &["model"]
    }
    fn model_hash(&self, p: &SemanticParams) -> Result<Option<String>, StageError> {
        sha256_file(&p.model).map(Some).map_err(failed)
    }
    fn instantiate(&self, p: &SemanticParams) -> Result<Box<dyn Stage>, StageError> {
        let net = Net::load(&p.model)
            .map_err(failed)?
            .with_precision(p.precision);
        let seg = Segmenter::new(net).map_err(failed)?;
        Ok(Box::new(SemanticStage { seg, p: p.clone() }))
    }
}

struct SemanticStage {
    seg: Segmenter,
    p: SemanticParams,
}

impl Stage for SemanticStage {
    fn process(&mut self, input: &StageInput<'_>) -> Result<Artifacts, StageError> {
        let img = decode_image(input.get("image")?, "@image").map_err(failed)?;
        self.seg
            .net
            .check_size(img.height, img.width)
            .map_err(|e| StageError::BadInput(format!("semantic network: {e}")))?;
        let (mut sem, _) = self.seg.segment_pano(&img).map_err(failed)?;
        if self.p.postprocess {
            let hdr = match input.get("hdr") {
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
