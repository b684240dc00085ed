//! `synth`: the ingest stage of the synthetic source. Renders scene `index` of `seed` with
//! pano-synth (the renderer and its textures are set up once per worker) and outputs the
//! input image (`@image`, `rgb.png`), the ground truth the later stages use while their
//! learned counterparts do not exist (`@semantic`, `@sunlight`), and every ground-truth file
//! under `gt/`.

use crate::artifacts::{encode_grid_u8, encode_image, Artifacts};
use crate::registry::{typed_params, Locator, Stage, StageError, StageInput, StageKind};
use pano_synth::{Synth, SynthConfig};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SynthParams {
    #[serde(default = "default_size")]
    pub size: String,
    /// Folder of floor textures (procedural materials only when absent).
    #[serde(default)]
    pub textures: Option<PathBuf>,
    /// Folder of outdoor HDR panoramas seen through the windows (procedural sky when absent).
    #[serde(default)]
    pub outdoor: Option<PathBuf>,
}

fn default_size() -> String {
    "256x512".into()
}

pub struct SynthKind;

impl StageKind for SynthKind {
    fn name(&self) -> &'static str {
        "synth"
    }
    fn version(&self) -> u32 {
        1
    }
    fn description(&self) -> &'static str {
        "render a synthetic empty room with its ground truth (the synthetic source's ingest stage)"
    }
    fn is_ingest(&self) -> bool {
        true
    }
    fn check_params(&self, params: &serde_json::Value) -> Result<serde_json::Value, String> {
        let (p, canon): (SynthParams, _) = typed_params(params)?;
        crate::pipeline::parse_size(&p.size)?;
        Ok(canon)
    }
    fn path_params(&self) -> &'static [&'static str] {
        &["textures", "outdoor"]
    }
    fn instantiate(&self, params: &serde_json::Value) -> Result<Box<dyn Stage>, StageError> {
        let (p, _): (SynthParams, _) = typed_params(params).map_err(StageError::Failed)?;
        let (h, w) = crate::pipeline::parse_size(&p.size).map_err(StageError::Failed)?;
        let mut cfg = SynthConfig::new(h, w);
        cfg.textures_dir = p.textures;
        cfg.outdoor_dir = p.outdoor;
        let synth = Synth::new(cfg).map_err(|e| StageError::Failed(e.to_string()))?;
        Ok(Box::new(SynthStage { synth }))
    }
}

struct SynthStage {
    synth: Synth,
}

impl Stage for SynthStage {
    fn process(&mut self, input: &StageInput<'_>) -> Result<Artifacts, StageError> {
        let Locator::Synth { seed, index } = input.item.locator else {
            return Err(StageError::BadInput(format!(
                "`{}` is not a synthetic scene",
                input.item.id
            )));
        };
        let scene = self
            .synth
            .render(seed, index)
            .map_err(|e| StageError::Failed(e.to_string()))?;
        let mut a = Artifacts::new()
            .with("@image", encode_image(&scene.rgb))
            .with("@semantic", encode_grid_u8(&scene.semantic))
            .with("@sunlight", encode_image(&scene.sunlight));
        for (name, bytes) in scene
            .encode_files()
            .map_err(|e| StageError::Failed(e.to_string()))?
        {
            if name == "rgb.png" {
                a.insert("rgb.png", bytes.clone());
            }
            a.insert(format!("gt/{name}"), bytes);
        }
        Ok(a)
    }
}
