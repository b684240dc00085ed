//! The staging edits of `CONVENTIONS.md` (`edit.json`): a floor material, a new sun and
//! inserted objects, in the camera frame with camera height 1 (floor `z = -1`, Z up).
//! Pipelines describe them in YAML; the same structs serialise back as `edit.json`.

use crate::error::StagingError;
use pano_core::geometry::{report_angles_to_dir, Vec3};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// A sun direction (toward the sun), as in `sun.json`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SunEdit {
    pub elevation_deg: f32,
    pub azimuth_deg: f32,
}

impl SunEdit {
    /// Checks the ranges of `CONVENTIONS.md`.
    pub fn validate(&self) -> Result<(), StagingError> {
        let ok = self.elevation_deg > 0.0
            && self.elevation_deg <= 90.0
            && self.azimuth_deg > -180.0
            && self.azimuth_deg <= 180.0;
        if !ok {
            return Err(StagingError::Edit(format!(
                "sun elevation {} must lie in (0, 90] and azimuth {} in (-180, 180]",
                self.elevation_deg, self.azimuth_deg
            )));
        }
        Ok(())
    }

    /// Unit direction toward the sun (camera frame).
    pub fn dir(&self) -> Vec3 {
        report_angles_to_dir(self.elevation_deg, self.azimuth_deg)
    }
}

/// A new floor material. `roughness` is the GGX width `alpha` of the specular lobe and
/// `specular` its normal-incidence Fresnel reflectance; `specular = 0` is a matte floor
/// (carpet): no reflection at all.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FloorMaterialEdit {
    pub albedo_texture: PathBuf,
    /// One texture repeat, in floor units (camera height 1).
    pub tile_size: f32,
    pub roughness: f32,
    pub specular: f32,
}

impl FloorMaterialEdit {
    pub fn validate(&self) -> Result<(), StagingError> {
        if !(self.tile_size > 1e-3 && self.tile_size < 100.0) {
            return Err(StagingError::Edit(format!(
                "tile_size {} must lie in (0.001, 100)",
                self.tile_size
            )));
        }
        if !(0.005..=1.0).contains(&self.roughness) || !(0.0..=1.0).contains(&self.specular) {
            return Err(StagingError::Edit(format!(
                "roughness {} must lie in [0.005, 1] and specular {} in [0, 1]",
                self.roughness, self.specular
            )));
        }
        Ok(())
    }

    /// Whether the floor has a specular lobe (wood, tile) or none (carpet).
    pub fn glossy(&self) -> bool {
        self.specular > 0.0
    }
}

/// Which axis of the OBJ file points up (OBJ files are usually Y-up).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum UpAxis {
    #[default]
    Y,
    Z,
}

/// An inserted object: the mesh's lowest point rests on the floor, its bounding-box centre
/// at `position`, turned by `rotation_deg` about Z and scaled by `scale` (mesh units to
/// floor units). `albedo` (linear RGB, default 0.6 grey) and `up_axis` are extra keys.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectEdit {
    pub mesh: PathBuf,
    pub position: [f32; 2],
    #[serde(default)]
    pub rotation_deg: f32,
    pub scale: f32,
    #[serde(default = "default_albedo")]
    pub albedo: [f32; 3],
    #[serde(default)]
    pub up_axis: UpAxis,
}

fn default_albedo() -> [f32; 3] {
    [0.6, 0.6, 0.6]
}

impl ObjectEdit {
    pub fn validate(&self) -> Result<(), StagingError> {
        let finite = self.position.iter().all(|v| v.is_finite()) && self.rotation_deg.is_finite();
        if !(finite && self.scale > 1e-4 && self.scale < 1e4) {
            return Err(StagingError::Edit(format!(
                "object {}: position {:?}, rotation {} and scale {} must be finite (scale in (1e-4, 1e4))",
                self.mesh.display(),
                self.position,
                self.rotation_deg,
                self.scale
            )));
        }
        if self.albedo.iter().any(|a| !(0.0..=1.0).contains(a)) {
            return Err(StagingError::Edit(format!(
                "object {}: albedo {:?} must lie in [0, 1]",
                self.mesh.display(),
                self.albedo
            )));
        }
        Ok(())
    }
}
