//! `decode`: the ingest kind of file sources. Reads a JPEG/PNG/EXR/HDR panorama, validates
//! it (pano-core's typed errors become bad-input failures naming the file), tone-maps float
//! HDR input to an LDR photo (automatic exposure, sRGB), and area-resizes it, in linear light,
//! to the working size. Provides port `image` (sRGB floats) and writes `rgb.png`; when the
//! input is larger than the working size, also port `image_full`: the original, area-resized
//! down to at most 1024x2048, for the `hires` stage (internal, never written by the sink).

use pano_contract::{
    artifacts::encode_image, failed, ArtifactType, Artifacts, Kind, Locator, PanoSize, Port, Role,
    Stage, StageError, StageInput,
};
use pano_core::color;
use pano_core::io::{self, Encoding, ReadOptions};
use pano_core::resize;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DecodeParams {
    /// Working size `HxW`.
    pub size: PanoSize,
}

/// The `decode` kind.
pub struct Decode;

impl Kind for Decode {
    type Params = DecodeParams;
    fn name(&self) -> &'static str {
        "decode"
    }
    fn version(&self) -> u32 {
        3
    }
    fn description(&self) -> &'static str {
        "read, validate, tone-map (HDR) and area-resize a panorama file to the working size"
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
            Port::new("image_full", ArtifactType::Image),
        ]
    }
    fn instantiate(&self, p: &DecodeParams) -> Result<Box<dyn Stage>, StageError> {
        Ok(Box::new(DecodeStage {
            height: p.size.height,
            width: p.size.width,
        }))
    }
}

struct DecodeStage {
    height: usize,
    width: usize,
}

impl Stage for DecodeStage {
    fn process(&mut self, input: &StageInput<'_>) -> Result<Artifacts, StageError> {
        let path = match &input.item.locator {
            Locator::File(p) => p,
            Locator::Synth { .. } => {
                return Err(StageError::BadInput(
                    "decode reads files; synthetic scenes are ingested by `synth`".into(),
                ))
            }
            Locator::Id(id) => {
                return Err(StageError::BadInput(format!(
                    "manifest id `{id}` names no file"
                )))
            }
        };
        let item = path.display().to_string();
        let read = match input.content {
            Some(bytes) => io::decode_image(bytes, &item, &ReadOptions::default()),
            None => io::read_image(path, &ReadOptions::default()),
        };
        let decoded = read.map_err(|e| match &e {
            pano_core::ImageError::Io { source, .. }
                if source.kind() != std::io::ErrorKind::NotFound =>
            {
                StageError::Transient(e.to_string())
            }
            _ => StageError::BadInput(e.to_string()),
        })?;
        let linear = match decoded.encoding {
            Encoding::LinearFloat => {
                let exposure = color::auto_exposure(&decoded.image, 0.5, 0.18);
                decoded.image.map(|v| (v * exposure).clamp(0.0, 1.0))
            }
            Encoding::Srgb8 | Encoding::Srgb16 => decoded.image.map(color::srgb_to_linear),
        };
        let to_srgb =
            |img: &pano_core::Image| img.map(|v| color::quantize8(color::linear_to_srgb(v)));
        // An 8-bit input already at the working size comes back exactly: the sRGB curve's
        // round trip errs by far less than half a code, which quantize8 rounds away.
        let srgb = to_srgb(&resize::resize_area(&linear, self.height, self.width));
        let png = io::encode_png8(&srgb).map_err(failed)?;
        let mut a = Artifacts::new()
            .with("@image", encode_image(&srgb))
            .with("rgb.png", png);
        if linear.height > self.height {
            let h = pano_core::upsample::hires_height(linear.height);
            let full = resize::resize_area(&linear, h, 2 * h);
            a.insert("@image_full", encode_image(&to_srgb(&full)));
        }
        Ok(a)
    }
}
