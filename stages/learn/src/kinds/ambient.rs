//! `ambient`: sunlight removal by the semantic-aware inpainting network ([`crate::ambient`]).
//! Reads ports `diffuse` (the `diffuse` stage), `sunlight` (the `effects` stage's predicted
//! sunlight), `semantic` and, optionally, `coarse_sun` (the `coarse_masks` stage's coarse
//! sunlight mask, which widens the re-painted region when `coarse_region`); provides port
//! `ambient` and writes the 8-bit, exactly additive `ambient.png` and `sunlight.png`
//! (`sunlight = diffuse - ambient`).

use crate::ambient::{AmbientNet, SHADING_RATIO_BY_DEFAULT};
use crate::components::additive_8bit;
use crate::net::{sha256_file, Net};
use crate::shading_ratio::RatioParams;
use pano_contract::artifacts::{decode_grid_u8, decode_image, encode_image};
use pano_contract::{failed, ArtifactType, Artifacts, Kind, Port, Stage, StageError, StageInput};
use pano_nn::precision::Precision;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AmbientParams {
    /// Weights (with their `.json` spec beside them), relative to the working directory.
    pub model: PathBuf,
    /// Also re-paint the coarse sunlight mask of the `coarse_masks` stage (predicted
    /// semantics and coarse sun direction) when it is wired.
    pub coarse_region: bool,
    /// Replace the network's output by the shading-ratio estimate on the unsaturated
    /// sunlit pixels (`pano_learn::shading_ratio`). Default
    /// [`SHADING_RATIO_BY_DEFAULT`] (off: with the shipped effects and diffuse networks it
    /// loses inside the sunlit region on a development split, [`AmbientNet`]).
    pub shading_ratio: bool,
    /// The network may only darken the naive estimate `I_diff - I_sunl`
    /// ([`AmbientNet::darken_only`]).
    pub darken_only: bool,
    /// Precision of the network's convolutions (part of the cache key).
    pub precision: Precision,
}

impl Default for AmbientParams {
    fn default() -> Self {
        AmbientParams {
            model: "models/ambient.safetensors".into(),
            coarse_region: true,
            shading_ratio: SHADING_RATIO_BY_DEFAULT,
            darken_only: true,
            precision: Precision::default(),
        }
    }
}

/// The `ambient` kind.
pub struct AmbientKind;

impl Kind for AmbientKind {
    type Params = AmbientParams;
    fn name(&self) -> &'static str {
        "ambient"
    }
    fn version(&self) -> u32 {
        // 6: the shading ratio on by default; 7: off again (session 12's effects network).
        7
    }
    fn description(&self) -> &'static str {
        "sunlight removal: semantic-aware inpainting (darkening only) of the sunlit region, optionally the shading ratio on its unsaturated pixels: ambient.png, sunlight.png"
    }
    fn inputs(&self) -> Vec<Port> {
        vec![
            Port::new("diffuse", ArtifactType::Image),
            Port::new("sunlight", ArtifactType::Image),
            Port::new("semantic", ArtifactType::Labels),
            Port::optional("coarse_sun", ArtifactType::Mask),
        ]
    }
    fn outputs(&self) -> Vec<Port> {
        vec![Port::new("ambient", ArtifactType::Image)]
    }
    fn path_params(&self) -> &'static [&'static str] {
        &["model"]
    }
    fn model_hash(&self, p: &AmbientParams) -> Result<Option<String>, StageError> {
        sha256_file(&p.model).map(Some).map_err(failed)
    }
    fn instantiate(&self, p: &AmbientParams) -> Result<Box<dyn Stage>, StageError> {
        let net = Net::load(&p.model)
            .map_err(failed)?
            .with_precision(p.precision);
        let mut ambient = AmbientNet::new(net).map_err(failed)?;
        ambient.ratio = p.shading_ratio.then(RatioParams::default);
        ambient.darken_only = p.darken_only;
        Ok(Box::new(AmbientStage {
            net: ambient,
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
        let diffuse = decode_image(input.get("diffuse")?, "@diffuse").map_err(failed)?;
        let sun = decode_image(input.get("sunlight")?, "@sunlight").map_err(failed)?;
        let sem = decode_grid_u8(input.get("semantic")?, "@semantic").map_err(failed)?;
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
        let hint = match input.get("coarse_sun") {
            Ok(bytes) if self.coarse_region => {
                let g = decode_grid_u8(bytes, "@coarse_sun").map_err(failed)?;
                Some(pano_lighting::mask_from_gray8(&g))
            }
            _ => None,
        };
        let (a, _) = self
            .net
            .remove(&diffuse, &sun, &sem, hint.as_ref())
            .map_err(failed)?;
        let c = additive_8bit(&diffuse, diffuse.clone(), a);
        let png = |i| pano_core::io::encode_png8(i).map_err(failed);
        Ok(Artifacts::new()
            .with("ambient.png", png(&c.ambient)?)
            .with("sunlight.png", png(&c.sunlight)?)
            .with("@ambient", encode_image(&c.ambient)))
    }
}
