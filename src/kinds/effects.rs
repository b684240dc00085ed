//! `effects`: lighting-effects detection by the pano-learn effects network. Needs
//! `@image` (sRGB); writes the specular and direct-sunlight components as `spec.png` and
//! `sunlight.png` (8-bit sRGB-encoded, additive, CONVENTIONS) and as raw float images
//! `@spec_pred` / `@sunlight_pred` for the stages downstream (`sun_direction`, removal).
//! It never reads ground truth.

use crate::artifacts::{decode_image, encode_image, Artifacts};
use crate::registry::{typed_params, Stage, StageError, StageInput, StageKind};
use pano_learn::effects::EffectsNet;
use pano_learn::net::{sha256_file, Net};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

fn failed(e: impl std::fmt::Display) -> StageError {
    StageError::Failed(e.to_string())
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EffectsParams {
    /// Weights (with their `.json` spec beside them), relative to the working directory.
    #[serde(default = "default_model")]
    pub model: PathBuf,
    /// Working height of the network (the image is area-resized to it and the components
    /// back); absent: the image's own height.
    #[serde(default)]
    pub height: Option<usize>,
}

fn default_model() -> PathBuf {
    "models/effects.safetensors".into()
}

pub struct EffectsKind;

impl StageKind for EffectsKind {
    fn name(&self) -> &'static str {
        "effects"
    }
    fn version(&self) -> u32 {
        1
    }
    fn description(&self) -> &'static str {
        "lighting effects: specular and direct-sunlight components (spec.png, sunlight.png)"
    }
    fn check_params(&self, params: &serde_json::Value) -> Result<serde_json::Value, String> {
        let (p, canon): (EffectsParams, _) = typed_params(params)?;
        if let Some(h) = p.height {
            if h == 0 || h > 4096 {
                return Err(format!("height must be 1..4096 (got {h})"));
            }
        }
        Ok(canon)
    }
    fn path_params(&self) -> &'static [&'static str] {
        &["model"]
    }
    fn model_hash(&self, params: &serde_json::Value) -> Result<Option<String>, StageError> {
        let (p, _): (EffectsParams, _) = typed_params(params).map_err(StageError::Failed)?;
        sha256_file(&p.model).map(Some).map_err(failed)
    }
    fn instantiate(&self, params: &serde_json::Value) -> Result<Box<dyn Stage>, StageError> {
        let (p, _): (EffectsParams, _) = typed_params(params).map_err(StageError::Failed)?;
        let net = Net::load(&p.model).map_err(failed)?;
        Ok(Box::new(EffectsStage {
            net: EffectsNet::new(net).map_err(failed)?,
            height: p.height,
        }))
    }
}

struct EffectsStage {
    net: EffectsNet,
    height: Option<usize>,
}

impl Stage for EffectsStage {
    fn process(&mut self, input: &StageInput<'_>) -> Result<Artifacts, StageError> {
        let img = decode_image(input.get("@image")?, "@image").map_err(failed)?;
        if img.channels != 3 {
            return Err(StageError::BadInput(format!(
                "image with {} channels: the effects network needs RGB",
                img.channels
            )));
        }
        let h = self.height.unwrap_or(img.height);
        self.net
            .net
            .check_size(h, 2 * h)
            .map_err(|e| StageError::BadInput(format!("effects network: {e}")))?;
        let e = self.net.predict_at(&img, self.height).map_err(failed)?;
        Ok(Artifacts::new()
            .with("@spec_pred", encode_image(&e.spec))
            .with("@sunlight_pred", encode_image(&e.sunlight))
            .with(
                "spec.png",
                pano_core::io::encode_png8(&e.spec).map_err(failed)?,
            )
            .with(
                "sunlight.png",
                pano_core::io::encode_png8(&e.sunlight).map_err(failed)?,
            ))
    }
}
