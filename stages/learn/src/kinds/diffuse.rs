//! `diffuse`: specular removal by the diffuse network ([`crate::diffuse`]). Reads ports
//! `image` (sRGB) and `spec` (the `effects` stage's predicted specular); provides port
//! `diffuse` and writes the 8-bit, exactly additive `diffuse.png` and `spec.png`
//! (`spec = I - diffuse`).

use crate::components::additive_8bit;
use crate::diffuse::DiffuseNet;
use crate::net::{sha256_file, Net};
use pano_contract::artifacts::{decode_image, encode_image};
use pano_contract::{failed, ArtifactType, Artifacts, Kind, Port, Stage, StageError, StageInput};
use pano_nn::precision::Precision;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DiffuseParams {
    /// Weights (with their `.json` spec beside them), relative to the working directory.
    pub model: PathBuf,
    /// Precision of the network's convolutions (part of the cache key).
    pub precision: Precision,
}

impl Default for DiffuseParams {
    fn default() -> Self {
        DiffuseParams {
            model: "models/diffuse.safetensors".into(),
            precision: Precision::default(),
        }
    }
}

/// The `diffuse` kind.
pub struct DiffuseKind;

impl Kind for DiffuseKind {
    type Params = DiffuseParams;
    fn name(&self) -> &'static str {
        "diffuse"
    }
    fn version(&self) -> u32 {
        1
    }
    fn description(&self) -> &'static str {
        "specular removal (diffuse U-Net on the image and the predicted specular): diffuse.png, spec.png"
    }
    fn inputs(&self) -> Vec<Port> {
        vec![
            Port::new("image", ArtifactType::Image),
            Port::new("spec", ArtifactType::Image),
        ]
    }
    fn outputs(&self) -> Vec<Port> {
        vec![Port::new("diffuse", ArtifactType::Image)]
    }
    fn path_params(&self) -> &'static [&'static str] {
        &["model"]
    }
    fn model_hash(&self, p: &DiffuseParams) -> Result<Option<String>, StageError> {
        sha256_file(&p.model).map(Some).map_err(failed)
    }
    fn instantiate(&self, p: &DiffuseParams) -> Result<Box<dyn Stage>, StageError> {
        let net = Net::load(&p.model)
            .map_err(failed)?
            .with_precision(p.precision);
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
        let img = decode_image(input.get("image")?, "@image").map_err(failed)?;
        let spec = decode_image(input.get("spec")?, "@spec").map_err(failed)?;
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
        let c = additive_8bit(&img, d.clone(), d);
        let png = |i| pano_core::io::encode_png8(i).map_err(failed);
        Ok(Artifacts::new()
            .with("diffuse.png", png(&c.diffuse)?)
            .with("spec.png", png(&c.spec)?)
            .with("@diffuse", encode_image(&c.diffuse)))
    }
}
