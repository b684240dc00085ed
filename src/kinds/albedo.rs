//! `albedo`: pano-staging's intrinsic decomposition of the ambient image next to that of
//! the input, as a stage (thin adapter); inputs as `floor_material`. Outputs
//! `staged/NAME/rgb.png` (albedo of the ambient image), `staged/NAME/input_albedo.png` and
//! `staged/NAME/edit.json` with the sun leakage of both.

use super::floor_material::{check_name, decomposition, failed, staged};
use crate::artifacts::Artifacts;
use crate::registry::{typed_params, Stage, StageError, StageInput, StageKind};
use pano_staging::albedo::albedo;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AlbedoParams {
    #[serde(default = "default_name")]
    pub name: String,
    /// Shading scale of the Retinex split, fraction of the panorama height.
    #[serde(default = "default_sigma")]
    pub sigma_frac: f32,
}

fn default_name() -> String {
    "albedo".into()
}
fn default_sigma() -> f32 {
    1.0 / 16.0
}

pub struct AlbedoKind;

impl StageKind for AlbedoKind {
    fn name(&self) -> &'static str {
        "albedo"
    }
    fn version(&self) -> u32 {
        1
    }
    fn description(&self) -> &'static str {
        "virtual staging: intrinsic (Retinex) albedo of the ambient image vs the input (staged/NAME/)"
    }
    fn check_params(&self, params: &serde_json::Value) -> Result<serde_json::Value, String> {
        let (p, canon): (AlbedoParams, _) = typed_params(params)?;
        check_name(&p.name)?;
        if !(0.001..=0.5).contains(&p.sigma_frac) {
            return Err("sigma_frac must lie in 0.001..0.5".into());
        }
        Ok(canon)
    }
    fn instantiate(&self, params: &serde_json::Value) -> Result<Box<dyn Stage>, StageError> {
        let (p, _): (AlbedoParams, _) = typed_params(params).map_err(StageError::Failed)?;
        Ok(Box::new(AlbedoStage { p }))
    }
}

struct AlbedoStage {
    p: AlbedoParams,
}

impl Stage for AlbedoStage {
    fn process(&mut self, input: &StageInput<'_>) -> Result<Artifacts, StageError> {
        let sc = decomposition(input)?
            .scene()
            .map_err(|e| StageError::BadInput(e.to_string()))?;
        let r = albedo(&sc, self.p.sigma_frac);
        let mut a = staged(
            &self.p.name,
            &r.ambient_albedo,
            &serde_json::json!({ "albedo": { "sigma_frac": self.p.sigma_frac },
                "sun_leakage_input": r.leakage_input, "sun_leakage_ambient": r.leakage_ambient }),
        )?;
        a.insert(
            format!("staged/{}/input_albedo.png", self.p.name),
            pano_core::io::encode_png8(&r.input_albedo).map_err(failed)?,
        );
        Ok(a)
    }
}
