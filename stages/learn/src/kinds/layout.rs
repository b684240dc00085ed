//! `layout`: room geometry from port `semantic` ([`crate::layout`]): floor-wall and
//! ceiling-wall boundaries per column, wall points at camera height 1, optionally a
//! Manhattan fit of the floor polygon. Writes `layout.json` (the form of the synthetic ground
//! truth) and provides it as port `layout`. A panorama without visible floor fails as bad
//! input (no floor plane to place walls on).

use crate::layout::{estimate_layout, LayoutParams as Options};
use pano_contract::artifacts::decode_grid_u8;
use pano_contract::{failed, ArtifactType, Artifacts, Kind, Port, Stage, StageError, StageInput};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LayoutParams {
    /// Fit a Manhattan polygon (straightened walls); else a simplified wall polyline.
    pub manhattan: bool,
    /// Simplification tolerance, fraction of the median wall distance.
    pub simplify_tolerance: f32,
}

impl Default for LayoutParams {
    fn default() -> Self {
        LayoutParams {
            manhattan: true,
            simplify_tolerance: Options::default().simplify_tolerance,
        }
    }
}

/// The `layout` kind.
pub struct LayoutKind;

impl Kind for LayoutKind {
    type Params = LayoutParams;
    fn name(&self) -> &'static str {
        "layout"
    }
    fn version(&self) -> u32 {
        2
    }
    fn description(&self) -> &'static str {
        "room layout (floor polygon, ceiling, openings, lamps; camera height 1) from semantics: layout.json"
    }
    fn inputs(&self) -> Vec<Port> {
        vec![Port::new("semantic", ArtifactType::Labels)]
    }
    fn outputs(&self) -> Vec<Port> {
        vec![Port::new("layout", ArtifactType::Json)]
    }
    fn check(&self, p: &LayoutParams) -> Result<(), String> {
        if !(0.0..=0.5).contains(&p.simplify_tolerance) {
            return Err("simplify_tolerance must lie in 0..0.5".into());
        }
        Ok(())
    }
    fn instantiate(&self, p: &LayoutParams) -> Result<Box<dyn Stage>, StageError> {
        Ok(Box::new(LayoutStage {
            o: Options {
                manhattan: p.manhattan,
                simplify_tolerance: p.simplify_tolerance,
                ..Options::default()
            },
        }))
    }
}

struct LayoutStage {
    o: Options,
}

impl Stage for LayoutStage {
    fn process(&mut self, input: &StageInput<'_>) -> Result<Artifacts, StageError> {
        let sem = decode_grid_u8(input.get("semantic")?, "@semantic").map_err(failed)?;
        let est =
            estimate_layout(&sem, &self.o).map_err(|e| StageError::BadInput(e.to_string()))?;
        let mut json = serde_json::to_vec_pretty(&est.layout).map_err(failed)?;
        json.push(b'\n');
        Ok(Artifacts::new()
            .with("@layout", json.clone())
            .with("layout.json", json))
    }
}
