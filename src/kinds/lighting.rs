//! `coarse_masks` and `sun_direction`: pano-lighting's coarse specular / sunlight masks and
//! sun-direction search as stages. Both need `@semantic` (the `semantic` stage's
//! prediction); `coarse_masks` needs `@image`, `sun_direction` the PREDICTED sunlight image
//! `@sunlight_pred` of the `effects` stage (never the ground truth) and, when given, the
//! coarse candidates `@sun_coarse` of `coarse_masks`. Its fine search (1 deg, floor and
//! walls) decides whether direct sunlight is present (`sun.json` `present`).

use crate::artifacts::{decode_grid_u8, decode_image, Artifacts};
use crate::registry::{typed_params, Stage, StageError, StageInput, StageKind};
use pano_lighting::{
    coarse_spec_mask, encode_mask_png, CoarseParams, FineParams, SpecMaskParams, SunCandidate,
    SunSearch,
};
use serde::{Deserialize, Serialize};

fn failed(e: impl std::fmt::Display) -> StageError {
    StageError::Failed(e.to_string())
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CoarseMasksParams {
    /// Dilation of window/lamp columns for rough floors, degrees of azimuth.
    #[serde(default = "default_dilate_deg")]
    pub spec_dilate_deg: f32,
    #[serde(default = "default_true")]
    pub include_lamps: bool,
    /// Grid step of the coarse sun search, degrees.
    #[serde(default = "default_step")]
    pub step_deg: f32,
    /// Elevations kept.
    #[serde(default = "default_top_k")]
    pub top_k: usize,
    /// Dilation of the coarse sunlight mask, pixels.
    #[serde(default = "default_sun_dilate")]
    pub sun_dilate_px: usize,
}

fn default_dilate_deg() -> f32 {
    SpecMaskParams::default().dilate_deg
}
fn default_true() -> bool {
    true
}
fn default_step() -> f32 {
    CoarseParams::default().step_deg
}
fn default_top_k() -> usize {
    CoarseParams::default().top_k
}
fn default_sun_dilate() -> usize {
    pano_lighting::SunMaskParams::default().dilate_px
}

pub struct CoarseMasksKind;

impl StageKind for CoarseMasksKind {
    fn name(&self) -> &'static str {
        "coarse_masks"
    }
    fn version(&self) -> u32 {
        1
    }
    fn description(&self) -> &'static str {
        "coarse specular mask and coarse sun direction + sunlight mask from semantics (coarse_spec.png, coarse_sun.png)"
    }
    fn check_params(&self, params: &serde_json::Value) -> Result<serde_json::Value, String> {
        let (p, canon): (CoarseMasksParams, _) = typed_params(params)?;
        if !(0.5..=45.0).contains(&p.step_deg)
            || p.top_k == 0
            || !(0.0..=90.0).contains(&p.spec_dilate_deg)
        {
            return Err("step_deg must be 0.5..45, top_k at least 1, spec_dilate_deg 0..90".into());
        }
        Ok(canon)
    }
    fn instantiate(&self, params: &serde_json::Value) -> Result<Box<dyn Stage>, StageError> {
        let (p, _): (CoarseMasksParams, _) = typed_params(params).map_err(StageError::Failed)?;
        Ok(Box::new(CoarseMasks { p }))
    }
}

struct CoarseMasks {
    p: CoarseMasksParams,
}

impl Stage for CoarseMasks {
    fn process(&mut self, input: &StageInput<'_>) -> Result<Artifacts, StageError> {
        let img = decode_image(input.get("@image")?, "@image").map_err(failed)?;
        let sem = decode_grid_u8(input.get("@semantic")?, "@semantic").map_err(failed)?;
        let spec = coarse_spec_mask(
            &sem,
            &SpecMaskParams {
                dilate_deg: self.p.spec_dilate_deg,
                include_lamps: self.p.include_lamps,
            },
        );
        let mut a =
            Artifacts::new().with("coarse_spec.png", encode_mask_png(&spec).map_err(failed)?);
        let (candidates, sun) = match SunSearch::new(&sem) {
            Ok(search) => {
                let c = search
                    .coarse(
                        &img,
                        &CoarseParams {
                            step_deg: self.p.step_deg,
                            top_k: self.p.top_k,
                            ..Default::default()
                        },
                    )
                    .map_err(failed)?;
                let m = search.sunlight_mask(
                    &c,
                    &pano_lighting::SunMaskParams {
                        dilate_px: self.p.sun_dilate_px,
                    },
                );
                (c, m)
            }
            // No floor: no geometry, hence no sunlight can be placed.
            Err(_) => (
                Vec::new(),
                pano_core::Grid::new(sem.height, sem.width, false),
            ),
        };
        a.insert("coarse_sun.png", encode_mask_png(&sun).map_err(failed)?);
        a.insert(
            "@sun_coarse",
            serde_json::to_vec(&candidates).map_err(failed)?,
        );
        Ok(a)
    }
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SunDirectionParams {
    /// Grid step of the fine search, degrees.
    #[serde(default = "default_fine_step")]
    pub step_deg: f32,
}

fn default_fine_step() -> f32 {
    FineParams::default().step_deg
}

pub struct SunDirectionKind;

impl StageKind for SunDirectionKind {
    fn name(&self) -> &'static str {
        "sun_direction"
    }
    fn version(&self) -> u32 {
        2
    }
    fn description(&self) -> &'static str {
        "fine (1 deg) sun direction search against a sunlight image, floor and walls (sun.json)"
    }
    fn check_params(&self, params: &serde_json::Value) -> Result<serde_json::Value, String> {
        let (p, canon): (SunDirectionParams, _) = typed_params(params)?;
        if !(0.25..=10.0).contains(&p.step_deg) {
            return Err(format!("step_deg must be 0.25..10 (got {})", p.step_deg));
        }
        Ok(canon)
    }
    fn instantiate(&self, params: &serde_json::Value) -> Result<Box<dyn Stage>, StageError> {
        let (p, _): (SunDirectionParams, _) = typed_params(params).map_err(StageError::Failed)?;
        Ok(Box::new(SunDirection { p }))
    }
}

struct SunDirection {
    p: SunDirectionParams,
}

impl Stage for SunDirection {
    fn process(&mut self, input: &StageInput<'_>) -> Result<Artifacts, StageError> {
        let sem = decode_grid_u8(input.get("@semantic")?, "@semantic").map_err(failed)?;
        let sunlight =
            decode_image(input.get("@sunlight_pred")?, "@sunlight_pred").map_err(failed)?;
        let coarse: Vec<SunCandidate> = match input.get("@sun_coarse") {
            Ok(b) => serde_json::from_slice(b).map_err(failed)?,
            Err(_) => Vec::new(),
        };
        let report = match SunSearch::new(&sem) {
            Ok(search) => search
                .fine(
                    &sunlight.luminance(),
                    &coarse,
                    &FineParams {
                        step_deg: self.p.step_deg,
                        ..Default::default()
                    },
                )
                .map_err(failed)?,
            Err(_) => pano_lighting::SunReport {
                present: false,
                elevation_deg: 90.0,
                azimuth_deg: 0.0,
                score: 0.0,
                coarse,
            },
        };
        Ok(Artifacts::new().with("sun.json", report.to_json().map_err(failed)?))
    }
}
