//! `hdr`: HDR estimation by the residue network ([`crate::hdr`]). Reads port `image` (sRGB);
//! provides the estimated linear HDR panorama as port `hdr` (for the semantic stage's lamp
//! rule) and writes `hdr.exr`.

use crate::hdr::HdrEstimator;
use crate::net::{sha256_file, Net};
use pano_contract::artifacts::{decode_image, encode_image};
use pano_contract::{failed, ArtifactType, Artifacts, Kind, Port, Stage, StageError, StageInput};
use pano_nn::precision::Precision;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HdrParams {
    /// Weights (with their `.json` spec beside them), relative to the working directory.
    pub model: PathBuf,
    /// Precision of the network's convolutions: `fp32` (default) or `bf16` (bf16 inputs
    /// and weights, fp32 accumulation; runs in fp32 where the CPU has no bf16 path).
    /// Part of the cache key.
    pub precision: Precision,
}

impl Default for HdrParams {
    fn default() -> Self {
        HdrParams {
            model: "models/hdr.safetensors".into(),
            precision: Precision::default(),
        }
    }
}

/// The `hdr` kind.
pub struct HdrKind;

impl Kind for HdrKind {
    type Params = HdrParams;
    fn name(&self) -> &'static str {
        "hdr"
    }
    fn version(&self) -> u32 {
        1
    }
    fn description(&self) -> &'static str {
        "HDR estimation from the LDR panorama (log-space residue U-Net): hdr.exr"
    }
    fn inputs(&self) -> Vec<Port> {
        vec![Port::new("image", ArtifactType::Image)]
    }
    fn outputs(&self) -> Vec<Port> {
        vec![Port::new("hdr", ArtifactType::HdrImage)]
    }
    fn path_params(&self) -> &'static [&'static str] {
        &["model"]
    }
    fn model_hash(&self, p: &HdrParams) -> Result<Option<String>, StageError> {
        sha256_file(&p.model).map(Some).map_err(failed)
    }
    fn instantiate(&self, p: &HdrParams) -> Result<Box<dyn Stage>, StageError> {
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
        let img = decode_image(input.get("image")?, "@image").map_err(failed)?;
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
