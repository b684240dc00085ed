//! `effects`: lighting-effects detection by the effects network ([`crate::effects`]), or
//! by a weighted ensemble of such networks ([`crate::effects_model`]). Reads port `image`
//! (sRGB) and, for a network that reads the floor's mirror image
//! ([`crate::effects::InputMode::Reflected`]), port `layout` (the `layout` stage's room);
//! provides the specular and direct-sunlight components as ports `spec`
//! and `sunlight` (float images, for `sun_direction` and the removal stages) and writes them
//! as `spec.png` and `sunlight.png` (8-bit sRGB-encoded, additive, CONVENTIONS). It reads no
//! ground truth.

use crate::effects::InputMode;
use crate::effects_model::EffectsModel;
use pano_contract::artifacts::{decode_image, encode_image};
use pano_contract::{failed, ArtifactType, Artifacts, Kind, Port, Stage, StageError, StageInput};
use pano_core::layout::Layout;
use pano_nn::precision::Precision;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EffectsParams {
    /// Weights (with their `.json` spec beside them), or an ensemble description
    /// (`.ensemble.json`, [`crate::effects_model`]), relative to the working directory.
    pub model: PathBuf,
    /// Working height of the network (the image is area-resized to it and the components
    /// back); absent: the image's own height.
    pub height: Option<usize>,
    /// Precision of the network's convolutions (part of the cache key).
    pub precision: Precision,
}

impl Default for EffectsParams {
    fn default() -> Self {
        EffectsParams {
            model: "models/effects.ensemble.json".into(),
            height: None,
            precision: Precision::default(),
        }
    }
}

/// The `effects` kind.
pub struct EffectsKind;

impl Kind for EffectsKind {
    type Params = EffectsParams;
    fn name(&self) -> &'static str {
        "effects"
    }
    fn version(&self) -> u32 {
        2
    }
    fn description(&self) -> &'static str {
        "lighting effects: specular and direct-sunlight components (spec.png, sunlight.png)"
    }
    fn inputs(&self) -> Vec<Port> {
        vec![
            Port::new("image", ArtifactType::Image),
            Port::optional("layout", ArtifactType::Json),
        ]
    }
    fn outputs(&self) -> Vec<Port> {
        vec![
            Port::new("spec", ArtifactType::Image),
            Port::new("sunlight", ArtifactType::Image),
        ]
    }
    fn check(&self, p: &EffectsParams) -> Result<(), String> {
        match p.height {
            Some(h) if h == 0 || h > 4096 => Err(format!("height must be 1..4096 (got {h})")),
            _ => Ok(()),
        }
    }
    fn path_params(&self) -> &'static [&'static str] {
        &["model"]
    }
    fn model_hash(&self, p: &EffectsParams) -> Result<Option<String>, StageError> {
        EffectsModel::sha256(&p.model).map(Some).map_err(failed)
    }
    fn instantiate(&self, p: &EffectsParams) -> Result<Box<dyn Stage>, StageError> {
        Ok(Box::new(EffectsStage {
            net: EffectsModel::load(&p.model, p.precision).map_err(failed)?,
            height: p.height,
        }))
    }
}

struct EffectsStage {
    net: EffectsModel,
    height: Option<usize>,
}

impl Stage for EffectsStage {
    fn process(&mut self, input: &StageInput<'_>) -> Result<Artifacts, StageError> {
        let img = decode_image(input.get("image")?, "@image").map_err(failed)?;
        if img.channels != 3 {
            return Err(StageError::BadInput(format!(
                "image with {} channels: the effects network needs RGB",
                img.channels
            )));
        }
        let h = self.height.unwrap_or(img.height);
        self.net
            .check_size(h, 2 * h)
            .map_err(|e| StageError::BadInput(format!("effects network: {e}")))?;
        let layout: Option<Layout> = match (self.net.mode(), input.get("layout")) {
            (InputMode::Reflected, Ok(b)) => Some(
                serde_json::from_slice(b)
                    .map_err(|e| StageError::BadInput(format!("layout.json: {e}")))?,
            ),
            (InputMode::Reflected, Err(_)) => {
                return Err(StageError::BadInput(
                    "this effects network reads the floor's mirror image of the room: the \
                     pipeline needs a `layout` stage"
                        .into(),
                ))
            }
            _ => None,
        };
        let e = self
            .net
            .predict_at(&img, layout.as_ref(), self.height)
            .map_err(failed)?;
        Ok(Artifacts::new()
            .with("@spec", encode_image(&e.spec))
            .with("@sunlight", encode_image(&e.sunlight))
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
