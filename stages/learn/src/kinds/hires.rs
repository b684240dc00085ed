//! `hires`: the components at the original resolution (at most 1024x2048), guided by the
//! original photo ([`crate::hires`]). Reads ports `image`, `diffuse`, `ambient` and, when the
//! ingest stage resized the input, `image_full` (the original; without it the working size is
//! the original size). Writes `hires/{rgb,spec,sunlight,diffuse,ambient}.png`.

use crate::hires::{upsample_components, HiresParams};
use pano_contract::artifacts::decode_image;
use pano_contract::{failed, ArtifactType, Artifacts, Kind, Port, Stage, StageError, StageInput};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HiresStageParams {
    /// Box radius of the local linear models, working-size pixels.
    pub radius: usize,
    /// Regularisation of the models' slope.
    pub eps: f32,
}

impl Default for HiresStageParams {
    fn default() -> Self {
        HiresStageParams {
            radius: HiresParams::default().radius,
            eps: HiresParams::default().eps,
        }
    }
}

/// The `hires` kind.
pub struct HiresKind;

impl Kind for HiresKind {
    type Params = HiresStageParams;
    fn name(&self) -> &'static str {
        "hires"
    }
    fn version(&self) -> u32 {
        // 2: the specular from its own guided detail model, the diffuse the photo minus it.
        2
    }
    fn description(&self) -> &'static str {
        "components at the original resolution by guided upsampling: hires/{rgb,spec,sunlight,diffuse,ambient}.png"
    }
    fn inputs(&self) -> Vec<Port> {
        vec![
            Port::new("image", ArtifactType::Image),
            Port::optional("image_full", ArtifactType::Image),
            Port::new("diffuse", ArtifactType::Image),
            Port::new("ambient", ArtifactType::Image),
        ]
    }
    fn outputs(&self) -> Vec<Port> {
        Vec::new()
    }
    fn check(&self, p: &HiresStageParams) -> Result<(), String> {
        if !((1..=16).contains(&p.radius) && p.eps > 0.0 && p.eps < 1.0) {
            return Err("radius must be 1..16 and eps in (0, 1)".into());
        }
        Ok(())
    }
    fn instantiate(&self, p: &HiresStageParams) -> Result<Box<dyn Stage>, StageError> {
        Ok(Box::new(HiresStage {
            p: HiresParams {
                radius: p.radius,
                eps: p.eps,
            },
        }))
    }
}

struct HiresStage {
    p: HiresParams,
}

impl Stage for HiresStage {
    fn process(&mut self, input: &StageInput<'_>) -> Result<Artifacts, StageError> {
        let img = decode_image(input.get("image")?, "@image").map_err(failed)?;
        let full = match input.get("image_full") {
            Ok(b) => decode_image(b, "@image_full").map_err(failed)?,
            Err(_) => img.clone(),
        };
        let diffuse = decode_image(input.get("diffuse")?, "@diffuse").map_err(failed)?;
        let ambient = decode_image(input.get("ambient")?, "@ambient").map_err(failed)?;
        let dims = |i: &pano_core::Image| (i.height, i.width, i.channels);
        if dims(&diffuse) != dims(&img) || dims(&ambient) != dims(&img) || img.channels != 3 {
            return Err(StageError::BadInput(
                "image, diffuse and ambient must be RGB images of one size".into(),
            ));
        }
        if full.channels != 3 || full.height < img.height || full.width != 2 * full.height {
            return Err(StageError::BadInput(format!(
                "original image {}x{}x{}: expected a 2:1 RGB image no smaller than the working size",
                full.height, full.width, full.channels
            )));
        }
        let hi = upsample_components(&full, &img, &diffuse, &ambient, &self.p);
        let png = |i| pano_core::io::encode_png8(i).map_err(failed);
        Ok(Artifacts::new()
            .with("hires/rgb.png", png(&full)?)
            .with("hires/spec.png", png(&hi.spec)?)
            .with("hires/sunlight.png", png(&hi.sunlight)?)
            .with("hires/diffuse.png", png(&hi.diffuse)?)
            .with("hires/ambient.png", png(&hi.ambient)?))
    }
}
