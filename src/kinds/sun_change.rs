//! `sun_change`: pano-staging's sunlight moved to a new sun, as a stage (thin adapter);
//! inputs as `floor_material`; fails an item whose input has no sun.

use super::floor_material::{check_name, decomposition, staged};
use crate::artifacts::Artifacts;
use crate::registry::{typed_params, Stage, StageError, StageInput, StageKind};
use pano_staging::edit::SunEdit;
use pano_staging::sun::{sun_change, SunSettings};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SunChangeParams {
    #[serde(default = "default_name")]
    pub name: String,
    pub elevation_deg: f32,
    pub azimuth_deg: f32,
}

fn default_name() -> String {
    "sun_change".into()
}

pub struct SunChangeKind;

impl StageKind for SunChangeKind {
    fn name(&self) -> &'static str {
        "sun_change"
    }
    fn version(&self) -> u32 {
        1
    }
    fn description(&self) -> &'static str {
        "virtual staging: direct sunlight moved to a new sun direction (staged/NAME/rgb.png, edit.json)"
    }
    fn check_params(&self, params: &serde_json::Value) -> Result<serde_json::Value, String> {
        let (p, canon): (SunChangeParams, _) = typed_params(params)?;
        check_name(&p.name)?;
        SunEdit {
            elevation_deg: p.elevation_deg,
            azimuth_deg: p.azimuth_deg,
        }
        .validate()
        .map_err(|e| e.to_string())?;
        Ok(canon)
    }
    fn instantiate(&self, params: &serde_json::Value) -> Result<Box<dyn Stage>, StageError> {
        let (p, _): (SunChangeParams, _) = typed_params(params).map_err(StageError::Failed)?;
        Ok(Box::new(SunChangeStage { p }))
    }
}

struct SunChangeStage {
    p: SunChangeParams,
}

impl Stage for SunChangeStage {
    fn process(&mut self, input: &StageInput<'_>) -> Result<Artifacts, StageError> {
        let sc = decomposition(input)?
            .scene()
            .map_err(|e| StageError::BadInput(e.to_string()))?;
        let edit = SunEdit {
            elevation_deg: self.p.elevation_deg,
            azimuth_deg: self.p.azimuth_deg,
        };
        let r = sun_change(&sc, glam::Vec3A::from(edit.dir()), &SunSettings::default())
            .map_err(|e| StageError::BadInput(e.to_string()))?;
        staged(&self.p.name, &r.rgb, &serde_json::json!({ "sun": edit }))
    }
}
