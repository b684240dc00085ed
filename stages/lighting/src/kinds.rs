//! The stage kinds of pano-lighting:
//! - `coarse_masks`: the coarse specular mask and the coarse sun search with its sunlight
//!   mask, from ports `image` and `semantic` (`coarse_spec.png`, `coarse_sun.png`; ports
//!   `coarse_spec`, `coarse_sun`, `sun_coarse`);
//! - `sun_direction`: the fine sun search (1°, floor and walls) against a `sunlight` image
//!   (the `effects` stage's prediction in the main pipeline, never ground truth), seeded by
//!   the optional coarse candidates, deciding whether direct sunlight is present (`sun.json`;
//!   port `sun`). Window labels on pixels the sunlight lights are relabelled first
//!   ([`crate::sunlit_windows`]).

use crate::sunlit_windows::unlabel_sunlit_windows;
use crate::{
    coarse_spec_mask, encode_mask_png, CoarseParams, FineParams, LightingError, SpecMaskParams,
    SunCandidate, SunMaskParams, SunReport, SunSearch,
};
use pano_contract::artifacts::{decode_grid_u8, decode_image, encode_grid_u8};
use pano_contract::{failed, ArtifactType, Artifacts, Kind, Port, Stage, StageError, StageInput};
use pano_core::Grid;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CoarseMasksParams {
    /// Dilation of window/lamp columns for rough floors, degrees of azimuth.
    pub spec_dilate_deg: f32,
    pub include_lamps: bool,
    /// Grid step of the coarse sun search, degrees.
    pub step_deg: f32,
    /// Elevations kept.
    pub top_k: usize,
    /// Dilation of the coarse sunlight mask, pixels.
    pub sun_dilate_px: usize,
}

impl Default for CoarseMasksParams {
    fn default() -> Self {
        CoarseMasksParams {
            spec_dilate_deg: SpecMaskParams::default().dilate_deg,
            include_lamps: true,
            step_deg: CoarseParams::default().step_deg,
            top_k: CoarseParams::default().top_k,
            sun_dilate_px: SunMaskParams::default().dilate_px,
        }
    }
}

/// The `coarse_masks` kind.
pub struct CoarseMasksKind;

impl Kind for CoarseMasksKind {
    type Params = CoarseMasksParams;
    fn name(&self) -> &'static str {
        "coarse_masks"
    }
    fn version(&self) -> u32 {
        2
    }
    fn description(&self) -> &'static str {
        "coarse specular mask and coarse sun direction + sunlight mask from semantics (coarse_spec.png, coarse_sun.png)"
    }
    fn inputs(&self) -> Vec<Port> {
        vec![
            Port::new("image", ArtifactType::Image),
            Port::new("semantic", ArtifactType::Labels),
        ]
    }
    fn outputs(&self) -> Vec<Port> {
        vec![
            Port::new("coarse_spec", ArtifactType::Mask),
            Port::new("coarse_sun", ArtifactType::Mask),
            Port::new("sun_coarse", ArtifactType::Json),
        ]
    }
    fn check(&self, p: &CoarseMasksParams) -> Result<(), String> {
        if !(0.5..=45.0).contains(&p.step_deg)
            || p.top_k == 0
            || !(0.0..=90.0).contains(&p.spec_dilate_deg)
        {
            return Err("step_deg must be 0.5..45, top_k at least 1, spec_dilate_deg 0..90".into());
        }
        Ok(())
    }
    fn instantiate(&self, p: &CoarseMasksParams) -> Result<Box<dyn Stage>, StageError> {
        Ok(Box::new(CoarseMasks { p: p.clone() }))
    }
}

struct CoarseMasks {
    p: CoarseMasksParams,
}

fn mask_bytes(m: &Grid<bool>) -> Vec<u8> {
    encode_grid_u8(&m.map(|&b| if b { 255u8 } else { 0 }))
}

impl Stage for CoarseMasks {
    fn process(&mut self, input: &StageInput<'_>) -> Result<Artifacts, StageError> {
        let img = decode_image(input.get("image")?, "@image").map_err(failed)?;
        let sem = decode_grid_u8(input.get("semantic")?, "@semantic").map_err(failed)?;
        let spec = coarse_spec_mask(
            &sem,
            &SpecMaskParams {
                dilate_deg: self.p.spec_dilate_deg,
                include_lamps: self.p.include_lamps,
            },
        );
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
                    &SunMaskParams {
                        dilate_px: self.p.sun_dilate_px,
                    },
                );
                (c, m)
            }
            // No floor: no geometry, hence no sunlight can be placed.
            Err(_) => (Vec::new(), Grid::new(sem.height, sem.width, false)),
        };
        Ok(Artifacts::new()
            .with("coarse_spec.png", encode_mask_png(&spec).map_err(failed)?)
            .with("coarse_sun.png", encode_mask_png(&sun).map_err(failed)?)
            .with("@coarse_spec", mask_bytes(&spec))
            .with("@coarse_sun", mask_bytes(&sun))
            .with(
                "@sun_coarse",
                serde_json::to_vec(&candidates).map_err(failed)?,
            ))
    }
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SunDirectionParams {
    /// Grid step of the fine search, degrees.
    pub step_deg: f32,
    /// A floor/wall pixel counts as sunlit above this sunlight luminance.
    pub sunlit_threshold: f32,
    /// Present only with at least this share of floor/wall pixels sunlit.
    pub min_sunlit_fraction: f32,
    /// Present only when the best direction's score reaches this.
    pub min_score: f32,
    /// Window pixels whose sunlight luminance (8-bit sRGB scale, 0..1) exceeds this are
    /// relabelled before the search ([`crate::sunlit_windows`]); 0 turns it off.
    pub window_sunlit_threshold: f32,
}

/// Default of [`SunDirectionParams::window_sunlit_threshold`], chosen on the development
/// split of seed 7200 (`eval-lighting --end-to-end`); see models/README.md.
pub const WINDOW_SUNLIT_THRESHOLD: f32 = 0.16;

impl Default for SunDirectionParams {
    fn default() -> Self {
        let f = FineParams::default();
        SunDirectionParams {
            step_deg: f.step_deg,
            sunlit_threshold: f.sunlit_threshold,
            min_sunlit_fraction: f.min_sunlit_fraction,
            min_score: f.min_score,
            window_sunlit_threshold: WINDOW_SUNLIT_THRESHOLD,
        }
    }
}

impl SunDirectionParams {
    /// The fine search's parameters.
    pub fn fine(&self) -> FineParams {
        FineParams {
            step_deg: self.step_deg,
            sunlit_threshold: self.sunlit_threshold,
            min_sunlit_fraction: self.min_sunlit_fraction,
            min_score: self.min_score,
            ..Default::default()
        }
    }
}

/// The `sun_direction` kind.
pub struct SunDirectionKind;

impl Kind for SunDirectionKind {
    type Params = SunDirectionParams;
    fn name(&self) -> &'static str {
        "sun_direction"
    }
    fn version(&self) -> u32 {
        // 4: window labels on sunlight relabelled; 5: the coarse candidates no longer
        // searched again (they only give the direction reported when no sun is found).
        5
    }
    fn description(&self) -> &'static str {
        "fine (1 deg) sun direction search against a sunlight image, floor and walls (sun.json)"
    }
    fn inputs(&self) -> Vec<Port> {
        vec![
            Port::new("semantic", ArtifactType::Labels),
            Port::new("sunlight", ArtifactType::Image),
            Port::optional("sun_coarse", ArtifactType::Json),
        ]
    }
    fn outputs(&self) -> Vec<Port> {
        vec![Port::new("sun", ArtifactType::Json)]
    }
    fn check(&self, p: &SunDirectionParams) -> Result<(), String> {
        if !(0.25..=10.0).contains(&p.step_deg) {
            return Err(format!("step_deg must be 0.25..10 (got {})", p.step_deg));
        }
        for (name, v) in [
            ("sunlit_threshold", p.sunlit_threshold),
            ("min_sunlit_fraction", p.min_sunlit_fraction),
            ("min_score", p.min_score),
            ("window_sunlit_threshold", p.window_sunlit_threshold),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("{name} must be 0..1 (got {v})"));
            }
        }
        Ok(())
    }
    fn instantiate(&self, p: &SunDirectionParams) -> Result<Box<dyn Stage>, StageError> {
        Ok(Box::new(SunDirection { p: p.clone() }))
    }
}

struct SunDirection {
    p: SunDirectionParams,
}

/// The `sun_direction` kind's search as a library call, on predictions only: window
/// labels on `sunlight` (luminance) are relabelled ([`unlabel_sunlit_windows`]), then
/// [`find_sun_on`] searches the relabelled map.
pub fn find_sun(
    sem: &Grid<u8>,
    sunlight: &Grid<f32>,
    coarse: Vec<SunCandidate>,
    p: &SunDirectionParams,
) -> Result<SunReport, LightingError> {
    let searched = unlabel_sunlit_windows(sem, sunlight, p.window_sunlit_threshold);
    find_sun_on(&searched, sunlight, coarse, p)
}

/// [`find_sun`] on a map whose sunlit windows are already relabelled: the fine search. It
/// scans every direction; the `coarse` candidates (the `coarse_masks` stage's, on the map
/// as predicted) only give the direction reported when it finds nothing and are copied
/// into the report. A map without floor gives an absent sun.
pub fn find_sun_on(
    searched: &Grid<u8>,
    sunlight: &Grid<f32>,
    coarse: Vec<SunCandidate>,
    p: &SunDirectionParams,
) -> Result<SunReport, LightingError> {
    match SunSearch::new(searched) {
        Ok(search) => search.fine(sunlight, &coarse, &p.fine()),
        Err(LightingError::Room(_)) => Ok(SunReport {
            present: false,
            elevation_deg: 90.0,
            azimuth_deg: 0.0,
            score: 0.0,
            coarse,
        }),
        Err(e) => Err(e),
    }
}

impl Stage for SunDirection {
    fn process(&mut self, input: &StageInput<'_>) -> Result<Artifacts, StageError> {
        let sem = decode_grid_u8(input.get("semantic")?, "@semantic").map_err(failed)?;
        let sunlight = decode_image(input.get("sunlight")?, "@sunlight")
            .map_err(failed)?
            .luminance();
        let coarse: Vec<SunCandidate> = match input.get("sun_coarse") {
            Ok(b) => serde_json::from_slice(b).map_err(failed)?,
            Err(_) => Vec::new(),
        };
        let report = find_sun(&sem, &sunlight, coarse, &self.p).map_err(failed)?;
        let json = report.to_json().map_err(failed)?;
        Ok(Artifacts::new()
            .with("@sun", json.clone())
            .with("sun.json", json))
    }
}
