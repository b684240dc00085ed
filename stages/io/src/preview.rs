//! `preview`: a small JPEG of the working image for people browsing outputs (`preview.jpg`),
//! optionally with the semantic map blended over it when a stage provides one.

use pano_contract::artifacts::{decode_grid_u8, decode_image};
use pano_contract::{failed, ArtifactType, Artifacts, Kind, Port, Stage, StageError, StageInput};
use pano_core::{io, resize, semantic};
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PreviewParams {
    /// Width of the preview in pixels (height = width / 2).
    pub width: usize,
    /// JPEG quality 1-100.
    pub quality: u8,
    /// Blend the semantic colours over the image (0 = off, 1 = colours only).
    pub semantic_overlay: f32,
    /// Output file name.
    pub file: String,
}

impl Default for PreviewParams {
    fn default() -> Self {
        PreviewParams {
            width: 256,
            quality: 85,
            semantic_overlay: 0.0,
            file: "preview.jpg".into(),
        }
    }
}

/// The `preview` kind.
pub struct Preview;

impl Kind for Preview {
    type Params = PreviewParams;
    fn name(&self) -> &'static str {
        "preview"
    }
    fn version(&self) -> u32 {
        1
    }
    fn description(&self) -> &'static str {
        "small JPEG preview of the input, optionally with the semantic map blended over it"
    }
    fn inputs(&self) -> Vec<Port> {
        vec![
            Port::new("image", ArtifactType::Image),
            Port::optional("semantic", ArtifactType::Labels),
        ]
    }
    fn outputs(&self) -> Vec<Port> {
        Vec::new()
    }
    fn check(&self, p: &PreviewParams) -> Result<(), String> {
        if p.width < 2 || !p.width.is_multiple_of(2) || p.width > 8192 {
            return Err(format!("width must be even, 2..8192 (got {})", p.width));
        }
        if !(1..=100).contains(&p.quality) {
            return Err(format!("quality must be 1..100 (got {})", p.quality));
        }
        if !(0.0..=1.0).contains(&p.semantic_overlay) {
            return Err(format!(
                "semantic_overlay must be in [0, 1] (got {})",
                p.semantic_overlay
            ));
        }
        if !p.file.ends_with(".jpg")
            || p.file.contains('/')
            || p.file.contains("..")
            || p.file.starts_with('@')
        {
            return Err(format!(
                "file must be a plain name ending in .jpg (got `{}`)",
                p.file
            ));
        }
        Ok(())
    }
    fn instantiate(&self, p: &PreviewParams) -> Result<Box<dyn Stage>, StageError> {
        Ok(Box::new(PreviewStage { p: p.clone() }))
    }
}

struct PreviewStage {
    p: PreviewParams,
}

impl Stage for PreviewStage {
    fn process(&mut self, input: &StageInput<'_>) -> Result<Artifacts, StageError> {
        let img = decode_image(input.get("image")?, "@image").map_err(failed)?;
        let mut img = resize::resize_area(&img, self.p.width / 2, self.p.width);
        if self.p.semantic_overlay > 0.0 && input.has("semantic") {
            let sem = decode_grid_u8(input.get("semantic")?, "@semantic").map_err(failed)?;
            let col = resize::resize_area(&semantic::colorize(&sem), img.height, img.width);
            let a = self.p.semantic_overlay;
            for (v, c) in img.data.iter_mut().zip(&col.data) {
                *v = (1.0 - a) * *v + a * c;
            }
        }
        let jpg = io::encode_jpeg(&img, self.p.quality).map_err(failed)?;
        Ok(Artifacts::new().with(self.p.file.clone(), jpg))
    }
}
