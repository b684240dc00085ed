//! The staging applications as stage kinds: `floor_material`, `sun_change`, `insert` and
//! `albedo`. Each reads the decomposition through typed ports (`image`, `semantic`, `hdr`,
//! `layout`, `sun`, `diffuse`, `ambient`; never ground truth) and writes
//! `staged/NAME/rgb.png` and `staged/NAME/edit.json` (CONVENTIONS).

use crate::albedo::albedo;
use crate::components::sun_of_report;
use crate::edit::{FloorMaterialEdit, ObjectEdit, SunEdit};
use crate::error::StagingError;
use crate::floor::{floor_material, load_texture, FloorSettings};
use crate::insert::{insert, InsertSettings};
use crate::mesh::Mesh;
use crate::sun::{sun_change, SunSettings};
use crate::Decomposition;
use pano_contract::artifacts::{decode_grid_u8, decode_image};
use pano_contract::{failed, ArtifactType, Artifacts, Kind, Port, Stage, StageError, StageInput};
use pano_core::layout::Layout;
use pano_core::Image;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

fn bad(e: impl std::fmt::Display) -> StageError {
    StageError::BadInput(e.to_string())
}

/// The decomposition ports every staging kind reads.
fn decomposition_ports() -> Vec<Port> {
    vec![
        Port::new("image", ArtifactType::Image),
        Port::new("semantic", ArtifactType::Labels),
        Port::new("hdr", ArtifactType::HdrImage),
        Port::new("layout", ArtifactType::Json),
        Port::new("sun", ArtifactType::Json),
        Port::new("diffuse", ArtifactType::Image),
        Port::new("ambient", ArtifactType::Image),
    ]
}

/// The upstream decomposition of one item.
fn decomposition(input: &StageInput<'_>) -> Result<Decomposition, StageError> {
    let layout: Layout = serde_json::from_slice(input.get("layout")?).map_err(bad)?;
    let sun: serde_json::Value = serde_json::from_slice(input.get("sun")?).map_err(bad)?;
    let sun = sun_of_report(&sun);
    let image = |port: &str| -> Result<Image, StageError> {
        decode_image(input.get(port)?, port).map_err(failed)
    };
    Ok(Decomposition {
        input: image("image")?,
        diffuse: image("diffuse")?,
        ambient: image("ambient")?,
        semantic: decode_grid_u8(input.get("semantic")?, "semantic").map_err(failed)?,
        layout,
        hdr: image("hdr")?,
        sun,
    })
}

/// `staged/NAME/rgb.png` and `staged/NAME/edit.json`.
fn staged(name: &str, rgb: &Image, edit: &impl Serialize) -> Result<Artifacts, StageError> {
    let png = pano_core::io::encode_png8(rgb).map_err(failed)?;
    let mut json = serde_json::to_vec_pretty(edit).map_err(failed)?;
    json.push(b'\n');
    Ok(Artifacts::new()
        .with(format!("staged/{name}/rgb.png"), png)
        .with(format!("staged/{name}/edit.json"), json))
}

fn check_name(name: &str) -> Result<(), String> {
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

/// Hex sha256 of a file the stage reads (part of the cache key).
fn file_hash(p: &Path) -> Result<String, StageError> {
    let bytes = std::fs::read(p).map_err(|e| failed(format!("{}: {e}", p.display())))?;
    Ok(format!("{:x}", Sha256::digest(&bytes)))
}

// ------------------------------------------------------------------ floor_material

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FloorMaterialParams {
    #[serde(default = "floor_name")]
    pub name: String,
    pub albedo_texture: PathBuf,
    pub tile_size: f32,
    pub roughness: f32,
    pub specular: f32,
}

fn floor_name() -> String {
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

/// The `floor_material` kind.
pub struct FloorMaterialKind;

impl Kind for FloorMaterialKind {
    type Params = FloorMaterialParams;
    fn name(&self) -> &'static str {
        "floor_material"
    }
    fn version(&self) -> u32 {
        // 2: windows lit by their sky and ground halves; the floor's sun from the HDR map
        // where the diffuse is clipped (session 11).
        2
    }
    fn description(&self) -> &'static str {
        "virtual staging: a new floor texture and BRDF (staged/NAME/rgb.png, edit.json)"
    }
    fn inputs(&self) -> Vec<Port> {
        decomposition_ports()
    }
    fn outputs(&self) -> Vec<Port> {
        Vec::new()
    }
    fn check(&self, p: &FloorMaterialParams) -> Result<(), String> {
        check_name(&p.name)?;
        p.edit().validate().map_err(|e| e.to_string())
    }
    fn path_params(&self) -> &'static [&'static str] {
        &["albedo_texture"]
    }
    fn model_hash(&self, p: &FloorMaterialParams) -> Result<Option<String>, StageError> {
        file_hash(&p.albedo_texture).map(Some)
    }
    fn instantiate(&self, p: &FloorMaterialParams) -> Result<Box<dyn Stage>, StageError> {
        let tex = load_texture(&p.edit()).map_err(failed)?;
        Ok(Box::new(FloorMaterialStage { p: p.clone(), tex }))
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
            &serde_json::json!({
                "floor_material": edit,
                "sun_scale": r.sun_scale,
                "input_floor_albedo": r.albedo_in,
                "source_scale": r.source_scale,
            }),
        )
    }
}

// ------------------------------------------------------------------ sun_change

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SunChangeParams {
    #[serde(default = "sun_name")]
    pub name: String,
    pub elevation_deg: f32,
    pub azimuth_deg: f32,
}

fn sun_name() -> String {
    "sun_change".into()
}

/// The `sun_change` kind: fails an item whose input has no sun.
pub struct SunChangeKind;

impl Kind for SunChangeKind {
    type Params = SunChangeParams;
    fn name(&self) -> &'static str {
        "sun_change"
    }
    fn version(&self) -> u32 {
        1
    }
    fn description(&self) -> &'static str {
        "virtual staging: direct sunlight moved to a new sun direction (staged/NAME/rgb.png, edit.json)"
    }
    fn inputs(&self) -> Vec<Port> {
        decomposition_ports()
    }
    fn outputs(&self) -> Vec<Port> {
        Vec::new()
    }
    fn check(&self, p: &SunChangeParams) -> Result<(), String> {
        check_name(&p.name)?;
        SunEdit {
            elevation_deg: p.elevation_deg,
            azimuth_deg: p.azimuth_deg,
        }
        .validate()
        .map_err(|e| e.to_string())
    }
    fn instantiate(&self, p: &SunChangeParams) -> Result<Box<dyn Stage>, StageError> {
        Ok(Box::new(SunChangeStage { p: p.clone() }))
    }
}

struct SunChangeStage {
    p: SunChangeParams,
}

impl Stage for SunChangeStage {
    fn process(&mut self, input: &StageInput<'_>) -> Result<Artifacts, StageError> {
        let dec = decomposition(input)?;
        let sc = dec.scene().map_err(bad)?;
        let edit = SunEdit {
            elevation_deg: self.p.elevation_deg,
            azimuth_deg: self.p.azimuth_deg,
        };
        match sun_change(&sc, glam::Vec3A::from(edit.dir()), &SunSettings::default()) {
            Ok(r) => staged(
                &self.p.name,
                &r.rgb,
                &serde_json::json!({ "sun": edit, "applied": true }),
            ),
            // A room without sunlight has none to move: the staged image is the input, and
            // edit.json says that the edit was not applied and why.
            Err(StagingError::NoSun(reason)) => staged(
                &self.p.name,
                &dec.input,
                &serde_json::json!({ "sun": edit, "applied": false, "reason": reason }),
            ),
            Err(e) => Err(bad(e)),
        }
    }
}

// ------------------------------------------------------------------ insert

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InsertParams {
    #[serde(default = "insert_name")]
    pub name: String,
    pub objects: Vec<ObjectEdit>,
}

fn insert_name() -> String {
    "insert".into()
}

/// The `insert` kind: the meshes are loaded and their BVH built once per worker.
pub struct InsertKind;

impl Kind for InsertKind {
    type Params = InsertParams;
    fn name(&self) -> &'static str {
        "insert"
    }
    fn version(&self) -> u32 {
        1
    }
    fn description(&self) -> &'static str {
        "virtual staging: OBJ meshes on the floor with shadows, occlusion and blocked reflections (staged/NAME/rgb.png, edit.json)"
    }
    fn inputs(&self) -> Vec<Port> {
        decomposition_ports()
    }
    fn outputs(&self) -> Vec<Port> {
        Vec::new()
    }
    fn check(&self, p: &InsertParams) -> Result<(), String> {
        check_name(&p.name)?;
        if p.objects.is_empty() {
            return Err("objects: at least one object".into());
        }
        for o in &p.objects {
            o.validate().map_err(|e| e.to_string())?;
        }
        Ok(())
    }
    fn model_hash(&self, p: &InsertParams) -> Result<Option<String>, StageError> {
        let mut all = String::new();
        for o in &p.objects {
            all.push_str(&file_hash(&o.mesh)?);
        }
        Ok(Some(all))
    }
    fn instantiate(&self, p: &InsertParams) -> Result<Box<dyn Stage>, StageError> {
        let mesh = Mesh::from_objects(&p.objects).map_err(failed)?;
        Ok(Box::new(InsertStage { p: p.clone(), mesh }))
    }
}

struct InsertStage {
    p: InsertParams,
    mesh: Mesh,
}

impl Stage for InsertStage {
    fn process(&mut self, input: &StageInput<'_>) -> Result<Artifacts, StageError> {
        let sc = decomposition(input)?.scene().map_err(bad)?;
        let r = insert(&sc, &self.mesh, &InsertSettings::default()).map_err(bad)?;
        staged(
            &self.p.name,
            &r.rgb,
            &serde_json::json!({ "objects": self.p.objects }),
        )
    }
}

// ------------------------------------------------------------------ albedo

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AlbedoParams {
    pub name: String,
    /// Shading scale of the Retinex split, fraction of the panorama height.
    pub sigma_frac: f32,
}

impl Default for AlbedoParams {
    fn default() -> Self {
        AlbedoParams {
            name: "albedo".into(),
            sigma_frac: 1.0 / 16.0,
        }
    }
}

/// The `albedo` kind: the intrinsic decomposition of the ambient image next to that of the
/// input (`staged/NAME/rgb.png`, `staged/NAME/input_albedo.png`, `edit.json` with the sun
/// leakage of both).
pub struct AlbedoKind;

impl Kind for AlbedoKind {
    type Params = AlbedoParams;
    fn name(&self) -> &'static str {
        "albedo"
    }
    fn version(&self) -> u32 {
        1
    }
    fn description(&self) -> &'static str {
        "virtual staging: intrinsic (Retinex) albedo of the ambient image vs the input (staged/NAME/)"
    }
    fn inputs(&self) -> Vec<Port> {
        decomposition_ports()
    }
    fn outputs(&self) -> Vec<Port> {
        Vec::new()
    }
    fn check(&self, p: &AlbedoParams) -> Result<(), String> {
        check_name(&p.name)?;
        if !(0.001..=0.5).contains(&p.sigma_frac) {
            return Err("sigma_frac must lie in 0.001..0.5".into());
        }
        Ok(())
    }
    fn instantiate(&self, p: &AlbedoParams) -> Result<Box<dyn Stage>, StageError> {
        Ok(Box::new(AlbedoStage { p: p.clone() }))
    }
}

struct AlbedoStage {
    p: AlbedoParams,
}

impl Stage for AlbedoStage {
    fn process(&mut self, input: &StageInput<'_>) -> Result<Artifacts, StageError> {
        let sc = decomposition(input)?.scene().map_err(bad)?;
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
