//! `synth`: the ingest kind of the synthetic source. Renders scene `index` of `seed` (the
//! renderer and its textures are set up once per worker) and provides the input image
//! (port `image`, file `rgb.png`) and the ground truth in its own namespace: ports
//! `gt.semantic` and `gt.sunlight`, which only evaluation kinds may read, and every
//! ground-truth file under `gt/`.

use crate::{Synth, SynthConfig};
use pano_contract::artifacts::{encode_grid_u8, encode_image};
use pano_contract::{
    failed, ArtifactType, Artifacts, Kind, Locator, PanoSize, Port, Role, Stage, StageError,
    StageInput,
};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SynthParams {
    pub size: PanoSize,
    /// Folder of floor textures (procedural materials only when absent).
    pub textures: Option<PathBuf>,
    /// Folder of outdoor HDR panoramas seen through the windows (procedural sky when absent).
    pub outdoor: Option<PathBuf>,
}

/// The `synth` kind.
pub struct SynthKind;

impl Kind for SynthKind {
    type Params = SynthParams;
    fn name(&self) -> &'static str {
        "synth"
    }
    fn version(&self) -> u32 {
        3
    }
    fn description(&self) -> &'static str {
        "render a synthetic empty room with its ground truth (the synthetic source's ingest stage)"
    }
    fn role(&self) -> Role {
        Role::Ingest
    }
    fn inputs(&self) -> Vec<Port> {
        Vec::new()
    }
    fn outputs(&self) -> Vec<Port> {
        vec![
            Port::new("image", ArtifactType::Image),
            // Like `decode`'s, present only when the original is larger than the working
            // size; a scene is rendered at the working size, so never here.
            Port::new("image_full", ArtifactType::Image),
            Port::new("gt.semantic", ArtifactType::Labels),
            Port::new("gt.sunlight", ArtifactType::Image),
        ]
    }
    fn path_params(&self) -> &'static [&'static str] {
        &["textures", "outdoor"]
    }
    fn instantiate(&self, p: &SynthParams) -> Result<Box<dyn Stage>, StageError> {
        let mut cfg = SynthConfig::new(p.size.height, p.size.width);
        cfg.textures_dir = p.textures.clone();
        cfg.outdoor_dir = p.outdoor.clone();
        let synth = Synth::new(cfg).map_err(failed)?;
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
        let scene = self.synth.render(seed, index).map_err(failed)?;
        let mut a = Artifacts::new()
            .with("@image", encode_image(&scene.rgb))
            .with("@gt.semantic", encode_grid_u8(&scene.semantic))
            .with("@gt.sunlight", encode_image(&scene.sunlight));
        for (name, bytes) in scene.encode_files().map_err(failed)? {
            if name == "rgb.png" {
                a.insert("rgb.png", bytes.clone());
            }
            a.insert(format!("gt/{name}"), bytes);
        }
        Ok(a)
    }
}
