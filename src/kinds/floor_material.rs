//! `floor_material`: pano-staging's new floor material as a stage (thin adapter). Needs
//! `@image`, `@semantic`, `@hdr`, `layout.json`, `sun.json` and the decomposition's
//! `@diffuse` and `@ambient` (raw images, or `diffuse.png` / `ambient.png`); outputs
//! `staged/NAME/rgb.png` and `staged/NAME/edit.json`. Also holds the shared reading of the
//! upstream decomposition for the other staging kinds.

use crate::artifacts::{decode_grid_u8, decode_image, Artifacts};
use crate::registry::{typed_params, Stage, StageError, StageInput, StageKind};
use pano_core::geometry::report_angles_to_dir;
use pano_core::io::{decode_image as decode_file, ReadOptions};
use pano_core::layout::Layout;
use pano_core::Image;
use pano_learn::net::sha256_file;
use pano_staging::edit::FloorMaterialEdit;
use pano_staging::floor::{floor_material, load_texture, FloorSettings};
use pano_staging::Decomposition;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

pub(crate) fn failed(e: impl std::fmt::Display) -> StageError {
    StageError::Failed(e.to_string())
}

fn bad(e: impl std::fmt::Display) -> StageError {
    StageError::BadInput(e.to_string())
}

/// A raw `@name` image, or else the `name.png` file artifact.
fn component(input: &StageInput<'_>, name: &str) -> Result<Image, StageError> {
    let raw = format!("@{name}");
    if input.has(&raw) {
        return decode_image(input.get(&raw)?, &raw).map_err(failed);
    }
    let file = format!("{name}.png");
    decode_file(input.get(&file)?, &file, &ReadOptions::any_aspect())
        .map(|d| d.image)
        .map_err(bad)
}

/// The upstream decomposition of one item.
pub(crate) fn decomposition(input: &StageInput<'_>) -> Result<Decomposition, StageError> {
    let layout: Layout = serde_json::from_slice(input.get("layout.json")?).map_err(bad)?;
    let sun: serde_json::Value = serde_json::from_slice(input.get("sun.json")?).map_err(bad)?;
    let sun = match (
        sun["present"].as_bool(),
        sun["elevation_deg"].as_f64(),
        sun["azimuth_deg"].as_f64(),
    ) {
        (Some(true), Some(el), Some(az)) => Some(report_angles_to_dir(el as f32, az as f32)),
        _ => None,
    };
    Ok(Decomposition {
        input: decode_image(input.get("@image")?, "@image").map_err(failed)?,
        diffuse: component(input, "diffuse")?,
        ambient: component(input, "ambient")?,
        semantic: decode_grid_u8(input.get("@semantic")?, "@semantic").map_err(failed)?,
        layout,
        hdr: decode_image(input.get("@hdr")?, "@hdr").map_err(failed)?,
        sun,
    })
}

/// `staged/NAME/rgb.png` and `staged/NAME/edit.json`.
pub(crate) fn staged(
    name: &str,
    rgb: &Image,
    edit: &impl Serialize,
) -> Result<Artifacts, StageError> {
    let png = pano_core::io::encode_png8(rgb).map_err(failed)?;
    let mut json = serde_json::to_vec_pretty(edit).map_err(failed)?;
    json.push(b'\n');
    Ok(Artifacts::new()
        .with(format!("staged/{name}/rgb.png"), png)
        .with(format!("staged/{name}/edit.json"), json))
}

pub(crate) fn check_name(name: &str) -> Result<(), String> {
    if name.is_empty()
        || !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
    {
        return Err(format!(
            "name `{name}` must be a plain name (letters, digits, _ and -)"
        ));
    }
    Ok(())
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FloorMaterialParams {
    #[serde(default = "default_name")]
    pub name: String,
    pub albedo_texture: PathBuf,
    pub tile_size: f32,
    pub roughness: f32,
    pub specular: f32,
}

fn default_name() -> String {
    "floor_material".into()
}

impl FloorMaterialParams {
    fn edit(&self) -> FloorMaterialEdit {
        FloorMaterialEdit {
            albedo_texture: self.albedo_texture.clone(),
            tile_size: self.tile_size,
            roughness: self.roughness,
            specular: self.specular,
        }
    }
}

pub struct FloorMaterialKind;

impl StageKind for FloorMaterialKind {
    fn name(&self) -> &'static str {
        "floor_material"
    }
    fn version(&self) -> u32 {
        1
    }
    fn description(&self) -> &'static str {
        "virtual staging: a new floor texture and BRDF (staged/NAME/rgb.png, edit.json)"
    }
    fn check_params(&self, params: &serde_json::Value) -> Result<serde_json::Value, String> {
        let (p, canon): (FloorMaterialParams, _) = typed_params(params)?;
        check_name(&p.name)?;
        p.edit().validate().map_err(|e| e.to_string())?;
        Ok(canon)
    }
    fn path_params(&self) -> &'static [&'static str] {
        &["albedo_texture"]
    }
    fn model_hash(&self, params: &serde_json::Value) -> Result<Option<String>, StageError> {
        let (p, _): (FloorMaterialParams, _) = typed_params(params).map_err(StageError::Failed)?;
        sha256_file(&p.albedo_texture).map(Some).map_err(failed)
    }
    fn instantiate(&self, params: &serde_json::Value) -> Result<Box<dyn Stage>, StageError> {
        let (p, _): (FloorMaterialParams, _) = typed_params(params).map_err(StageError::Failed)?;
        let tex = load_texture(&p.edit()).map_err(failed)?;
        Ok(Box::new(FloorMaterialStage { p, tex }))
    }
}

struct FloorMaterialStage {
    p: FloorMaterialParams,
    tex: pano_synth::texture::Texture,
}

impl Stage for FloorMaterialStage {
    fn process(&mut self, input: &StageInput<'_>) -> Result<Artifacts, StageError> {
        let sc = decomposition(input)?.scene().map_err(bad)?;
        let edit = self.p.edit();
        let r = floor_material(&sc, &edit, &self.tex, &FloorSettings::default()).map_err(bad)?;
        staged(
            &self.p.name,
            &r.rgb,
            &serde_json::json!({ "floor_material": edit, "sun_scale": r.sun_scale }),
        )
    }
}
