//! `ambient`: sunlight removal by the pano-learn semantic-aware inpainting network. Needs
//! `@diffuse` (the `diffuse` stage), the predicted sunlight `@sunlight_pred` (the `effects`
//! stage) and `@semantic` (and, when `coarse_region`, the `coarse_masks` stage's
//! `coarse_sun.png` widens the re-painted region); outputs `@ambient` and the 8-bit, exactly additive
//! `ambient.png` and `sunlight.png` (`sunlight = diffuse - ambient`).

use crate::artifacts::{decode_grid_u8, decode_image, encode_image, Artifacts};
use crate::registry::{typed_params, Stage, StageError, StageInput, StageKind};
use pano_learn::ambient::AmbientNet;
use pano_learn::components::additive_8bit;
use pano_learn::net::{sha256_file, Net};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

fn failed(e: impl std::fmt::Display) -> StageError {
    StageError::Failed(e.to_string())
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AmbientParams {
    /// Weights (with their `.json` spec beside them), relative to the working directory.
    #[serde(default = "default_model")]
    pub model: PathBuf,
    /// Also re-paint the coarse sunlight mask `coarse_sun.png` of the `coarse_masks` stage
    /// (predicted semantics and coarse sun direction) when an input provides it.
    #[serde(default = "default_true")]
    pub coarse_region: bool,
}

fn default_true() -> bool {
    true
}

fn default_model() -> PathBuf {
    "models/ambient.safetensors".into()
}

pub struct AmbientKind;

impl StageKind for AmbientKind {
    fn name(&self) -> &'static str {
        "ambient"
    }
    fn version(&self) -> u32 {
        1
    }
    fn description(&self) -> &'static str {
        "sunlight removal by semantic-aware inpainting of the sunlit region: ambient.png, sunlight.png"
    }
    fn check_params(&self, params: &serde_json::Value) -> Result<serde_json::Value, String> {
        let (_, canon): (AmbientParams, _) = typed_params(params)?;
        Ok(canon)
    }
    fn path_params(&self) -> &'static [&'static str] {
        &["model"]
    }
    fn model_hash(&self, params: &serde_json::Value) -> Result<Option<String>, StageError> {
        let (p, _): (AmbientParams, _) = typed_params(params).map_err(StageError::Failed)?;
        sha256_file(&p.model).map(Some).map_err(failed)
    }
    fn instantiate(&self, params: &serde_json::Value) -> Result<Box<dyn Stage>, StageError> {
        let (p, _): (AmbientParams, _) = typed_params(params).map_err(StageError::Failed)?;
        let net = Net::load(&p.model).map_err(failed)?;
        Ok(Box::new(AmbientStage {
            net: AmbientNet::new(net).map_err(failed)?,
            coarse_region: p.coarse_region,
        }))
    }
}

struct AmbientStage {
    net: AmbientNet,
    coarse_region: bool,
}

impl Stage for AmbientStage {
    fn process(&mut self, input: &StageInput<'_>) -> Result<Artifacts, StageError> {
        let diffuse = decode_image(input.get("@diffuse")?, "@diffuse").map_err(failed)?;
        let sun = decode_image(input.get("@sunlight_pred")?, "@sunlight_pred").map_err(failed)?;
        let sem = decode_grid_u8(input.get("@semantic")?, "@semantic").map_err(failed)?;
        let dims = (diffuse.height, diffuse.width);
        if diffuse.channels != 3
            || (sun.height, sun.width, sun.channels) != (dims.0, dims.1, 3)
            || (sem.height, sem.width) != dims
        {
            return Err(StageError::BadInput(format!(
                "diffuse {}x{}x{}, sunlight {}x{}x{}, semantics {}x{}: the ambient network needs one size",
                dims.0, dims.1, diffuse.channels, sun.height, sun.width, sun.channels, sem.height, sem.width
            )));
        }
        self.net
            .net
            .check_size(dims.0, dims.1)
            .map_err(|e| StageError::BadInput(format!("ambient network: {e}")))?;
        let hint = match input.get("coarse_sun.png") {
            Ok(png) if self.coarse_region => {
                let d = pano_core::io::decode_image(png, "coarse_sun.png", &Default::default())
                    .map_err(failed)?;
                let g = d.image.luminance().map(|&v| (v * 255.0).round() as u8);
                Some(pano_lighting::mask_from_gray8(&g))
            }
            _ => None,
        };
        let (a, _) = self
            .net
            .remove(&diffuse, &sun, &sem, hint.as_ref())
            .map_err(failed)?;
        let c = additive_8bit(&diffuse, &diffuse, &a);
        let png = |i| pano_core::io::encode_png8(i).map_err(failed);
        Ok(Artifacts::new()
            .with("ambient.png", png(&c.ambient)?)
            .with("sunlight.png", png(&c.sunlight)?)
            .with("@ambient", encode_image(&c.ambient)))
    }
}
