//! `diffuse`: specular removal by the pano-learn diffuse network. Needs `@image` (sRGB)
//! and the predicted specular `@spec_pred` (the `effects` stage); outputs `@diffuse` and the
//! 8-bit, exactly additive `diffuse.png` and `spec.png` (`spec = I - diffuse`).

use crate::artifacts::{decode_image, encode_image, Artifacts};
use crate::registry::{typed_params, Stage, StageError, StageInput, StageKind};
use pano_learn::components::additive_8bit;
use pano_learn::diffuse::DiffuseNet;
use pano_learn::net::{sha256_file, Net};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

fn failed(e: impl std::fmt::Display) -> StageError {
    StageError::Failed(e.to_string())
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DiffuseParams {
    /// Weights (with their `.json` spec beside them), relative to the working directory.
    #[serde(default = "default_model")]
    pub model: PathBuf,
}

fn default_model() -> PathBuf {
    "models/diffuse.safetensors".into()
}

pub struct DiffuseKind;

impl StageKind for DiffuseKind {
    fn name(&self) -> &'static str {
        "diffuse"
    }
    fn version(&self) -> u32 {
        1
    }
    fn description(&self) -> &'static str {
        "specular removal (diffuse U-Net on the image and the predicted specular): diffuse.png, spec.png"
    }
    fn check_params(&self, params: &serde_json::Value) -> Result<serde_json::Value, String> {
        let (_, canon): (DiffuseParams, _) = typed_params(params)?;
        Ok(canon)
    }
    fn path_params(&self) -> &'static [&'static str] {
        &["model"]
    }
    fn model_hash(&self, params: &serde_json::Value) -> Result<Option<String>, StageError> {
        let (p, _): (DiffuseParams, _) = typed_params(params).map_err(StageError::Failed)?;
        sha256_file(&p.model).map(Some).map_err(failed)
    }
    fn instantiate(&self, params: &serde_json::Value) -> Result<Box<dyn Stage>, StageError> {
        let (p, _): (DiffuseParams, _) = typed_params(params).map_err(StageError::Failed)?;
        let net = Net::load(&p.model).map_err(failed)?;
        Ok(Box::new(DiffuseStage {
            net: DiffuseNet::new(net).map_err(failed)?,
        }))
    }
}

struct DiffuseStage {
    net: DiffuseNet,
}

impl Stage for DiffuseStage {
    fn process(&mut self, input: &StageInput<'_>) -> Result<Artifacts, StageError> {
        let img = decode_image(input.get("@image")?, "@image").map_err(failed)?;
        let spec = decode_image(input.get("@spec_pred")?, "@spec_pred").map_err(failed)?;
        if img.channels != 3
            || (spec.height, spec.width, spec.channels) != (img.height, img.width, 3)
        {
            return Err(StageError::BadInput(format!(
                "image {}x{}x{} and specular {}x{}x{}: the diffuse network needs two RGB images of one size",
                img.height, img.width, img.channels, spec.height, spec.width, spec.channels
            )));
        }
        self.net
            .net
            .check_size(img.height, img.width)
            .map_err(|e| StageError::BadInput(format!("diffuse network: {e}")))?;
        let d = self.net.remove(&img, &spec).map_err(failed)?;
        let c = additive_8bit(&img, &d, &d);
        let png = |i| pano_core::io::encode_png8(i).map_err(failed);
        Ok(Artifacts::new()
            .with("diffuse.png", png(&c.diffuse)?)
            .with("spec.png", png(&c.spec)?)
            .with("@diffuse", encode_image(&c.diffuse)))
    }
}
