//! `hires`: the components at the original resolution (at most 1024x2048), guided by the
//! original photo (pano-learn `hires`). Needs `@image`, `@diffuse`, `@ambient` and, when the
//! ingest stage resized the input, the original `@image_full` (without it the working size
//! is the original size). Outputs `hires/{rgb,spec,sunlight,diffuse,ambient}.png`.

use crate::artifacts::{decode_image, Artifacts};
use crate::registry::{typed_params, Stage, StageError, StageInput, StageKind};
use pano_learn::hires::{upsample_components, HiresParams};
use serde::{Deserialize, Serialize};

fn failed(e: impl std::fmt::Display) -> StageError {
    StageError::Failed(e.to_string())
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HiresStageParams {
    /// Box radius of the local linear models, working-size pixels.
    #[serde(default = "default_radius")]
    pub radius: usize,
    /// Regularisation of the models' slope.
    #[serde(default = "default_eps")]
    pub eps: f32,
}

fn default_radius() -> usize {
    HiresParams::default().radius
}
fn default_eps() -> f32 {
    HiresParams::default().eps
}

pub struct HiresKind;

impl StageKind for HiresKind {
    fn name(&self) -> &'static str {
        "hires"
    }
    fn version(&self) -> u32 {
        1
    }
    fn description(&self) -> &'static str {
        "components at the original resolution by guided upsampling: hires/{rgb,spec,sunlight,diffuse,ambient}.png"
    }
    fn check_params(&self, params: &serde_json::Value) -> Result<serde_json::Value, String> {
        let (p, canon): (HiresStageParams, _) = typed_params(params)?;
        if !((1..=16).contains(&p.radius) && p.eps > 0.0 && p.eps < 1.0) {
            return Err("radius must be 1..16 and eps in (0, 1)".into());
        }
        Ok(canon)
    }
    fn instantiate(&self, params: &serde_json::Value) -> Result<Box<dyn Stage>, StageError> {
        let (p, _): (HiresStageParams, _) = typed_params(params).map_err(StageError::Failed)?;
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
        let img = decode_image(input.get("@image")?, "@image").map_err(failed)?;
        let full = if input.has("@image_full") {
            decode_image(input.get("@image_full")?, "@image_full").map_err(failed)?
        } else {
            img.clone()
        };
        let diffuse = decode_image(input.get("@diffuse")?, "@diffuse").map_err(failed)?;
        let ambient = decode_image(input.get("@ambient")?, "@ambient").map_err(failed)?;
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
            .with("hires/rgb.png", png(&hi.rgb)?)
            .with("hires/spec.png", png(&hi.c.spec)?)
            .with("hires/sunlight.png", png(&hi.c.sunlight)?)
            .with("hires/diffuse.png", png(&hi.c.diffuse)?)
            .with("hires/ambient.png", png(&hi.c.ambient)?))
    }
}
