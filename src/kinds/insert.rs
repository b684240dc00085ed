//! `insert`: pano-staging's furniture insertion as a stage (thin adapter); inputs as
//! `floor_material`. The meshes are loaded and their BVH built once per worker.

use super::floor_material::{check_name, decomposition, failed, staged};
use crate::artifacts::Artifacts;
use crate::registry::{typed_params, Stage, StageError, StageInput, StageKind};
use pano_learn::net::sha256_file;
use pano_staging::edit::ObjectEdit;
use pano_staging::insert::{insert, InsertSettings};
use pano_staging::mesh::Mesh;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InsertParams {
    #[serde(default = "default_name")]
    pub name: String,
    pub objects: Vec<ObjectEdit>,
}

fn default_name() -> String {
    "insert".into()
}

pub struct InsertKind;

impl StageKind for InsertKind {
    fn name(&self) -> &'static str {
        "insert"
    }
    fn version(&self) -> u32 {
        1
    }
    fn description(&self) -> &'static str {
        "virtual staging: OBJ meshes on the floor with shadows, occlusion and blocked reflections (staged/NAME/rgb.png, edit.json)"
    }
    fn check_params(&self, params: &serde_json::Value) -> Result<serde_json::Value, String> {
        let (p, canon): (InsertParams, _) = typed_params(params)?;
        check_name(&p.name)?;
        if p.objects.is_empty() {
            return Err("objects: at least one object".into());
        }
        for o in &p.objects {
            o.validate().map_err(|e| e.to_string())?;
        }
        Ok(canon)
    }
    fn model_hash(&self, params: &serde_json::Value) -> Result<Option<String>, StageError> {
        let (p, _): (InsertParams, _) = typed_params(params).map_err(StageError::Failed)?;
        let mut all = String::new();
        for o in &p.objects {
            all.push_str(&sha256_file(&o.mesh).map_err(failed)?);
        }
        Ok(Some(all))
    }
    fn instantiate(&self, params: &serde_json::Value) -> Result<Box<dyn Stage>, StageError> {
        let (p, _): (InsertParams, _) = typed_params(params).map_err(StageError::Failed)?;
        let mesh = Mesh::from_objects(&p.objects).map_err(failed)?;
        Ok(Box::new(InsertStage { p, mesh }))
    }
}

struct InsertStage {
    p: InsertParams,
    mesh: Mesh,
}

impl Stage for InsertStage {
    fn process(&mut self, input: &StageInput<'_>) -> Result<Artifacts, StageError> {
        let sc = decomposition(input)?
            .scene()
            .map_err(|e| StageError::BadInput(e.to_string()))?;
        let r = insert(&sc, &self.mesh, &InsertSettings::default())
            .map_err(|e| StageError::BadInput(e.to_string()))?;
        staged(
            &self.p.name,
            &r.rgb,
            &serde_json::json!({ "objects": self.p.objects }),
        )
    }
}
