//! `hdr`: HDR estimation by the pano-learn residue network. Needs `@image` (sRGB);
//! outputs the estimated linear HDR panorama as `@hdr` (raw float image, for the semantic
//! stage's lamp rule) and `hdr.exr`.

use crate::artifacts::{decode_image, encode_image, Artifacts};
use crate::registry::{typed_params, Stage, StageError, StageInput, StageKind};
use pano_learn::hdr::HdrEstimator;
use pano_learn::net::{sha256_file, Net};
use pano_nn::precision::Precision;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

fn failed(e: impl std::fmt::Display) -> StageError {
    StageError::Failed(e.to_string())
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HdrParams {
    /// Weights (with their `.json` spec beside them), relative to the working directory.
    #[serde(default = "default_model")]
    pub model: PathBuf,
    /// Precision of the network's convolutions: `fp32` (default) or `bf16` (bf16 inputs
    /// and weights, fp32 accumulation; runs in fp32 where the CPU has no bf16 path).
    /// Part of the cache key.
    #[serde(default)]
    pub precision: Precision,
}

fn default_model() -> PathBuf {
    "models/hdr.safetensors".into()
}

pub struct HdrKind;

impl StageKind for HdrKind {
    fn name(&self) -> &'static str {
        "hdr"
    }
    fn version(&self) -> u32 {
        1
    }
    fn description(&self) -> &'static str {
        "HDR estimation from the LDR panorama (log-space residue U-Net): hdr.exr"
    }
    fn check_params(&self, params: &serde_json::Value) -> Result<serde_json::Value, String> {
        let (_, canon): (HdrParams, _) = typed_params(params)?;
        Ok(canon)
    }
    fn path_params(&self) -> &'static [&'static str] {
        &["model"]
    }
    fn model_hash(&self, params: &serde_json::Value) -> Result<Option<String>, StageError> {
        let (p, _): (HdrParams, _) = typed_params(params).map_err(StageError::Failed)?;
        sha256_file(&p.model).map(Some).map_err(failed)
    }
    fn instantiate(&self, params: &serde_json::Value) -> Result<Box<dyn Stage>, StageError> {
        let (p, _): (HdrParams, _) = typed_params(params).map_err(StageError::Failed)?;
        let net = Net::load(&p.model)
            .map_err(failed)?
            .with_precision(p.precision);
        Ok(Box::new(HdrStage {
            est: HdrEstimator::new(net).map_err(failed)?,
        }))
    }
}

struct HdrStage {
    est: HdrEstimator,
}

impl Stage for HdrStage {
    fn process(&mut self, input: &StageInput<'_>) -> Result<Artifacts, StageError> {
        let img = decode_image(input.get("@image")?, "@image").map_err(failed)?;
        if img.channels != 3 {
            return Err(StageError::BadInput(format!(
                "image with {} channels: the HDR network needs RGB",
                img.channels
            )));
        }
        self.est
            .net
            .check_size(img.height, img.width)
            .map_err(|e| StageError::BadInput(format!("HDR network: {e}")))?;
        let hdr = self.est.estimate(&img).map_err(failed)?;
        let exr = pano_core::io::encode_exr(&hdr).map_err(failed)?;
        Ok(Artifacts::new()
            .with("@hdr", encode_image(&hdr))
            .with("hdr.exr", exr))
    }
}
