//! `decode`: the ingest stage of file sources. Reads a JPEG/PNG/EXR/HDR panorama, validates
//! it (pano-core's typed errors become bad-input failures naming the file), tone-maps float
//! HDR input to an LDR photo (automatic exposure, sRGB), and area-resizes it, in linear light,
//! to the working size. Outputs `@image` (sRGB floats) and `rgb.png`; when the input is
//! larger than the working size, also the original (area-resized down to at most
//! 1024x2048) as the internal `@image_full` for the `hires` stage (never written by the
//! sink: internal artifacts are not files).

use crate::artifacts::{encode_image, Artifacts};
use crate::registry::{typed_params, Locator, Stage, StageError, StageInput, StageKind};
use pano_core::color;
use pano_core::io::{self, Encoding, ReadOptions};
use pano_core::resize;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DecodeParams {
    /// Working size `HxW`.
    #[serde(default = "default_size")]
    pub size: String,
}

fn default_size() -> String {
    "256x512".into()
}

pub struct DecodeKind;

impl StageKind for DecodeKind {
    fn name(&self) -> &'static str {
        "decode"
    }
    fn version(&self) -> u32 {
        2
    }
    fn description(&self) -> &'static str {
        "read, validate, tone-map (HDR) and area-resize a panorama file to the working size"
    }
    fn is_ingest(&self) -> bool {
        true
    }
    fn check_params(&self, params: &serde_json::Value) -> Result<serde_json::Value, String> {
        let (p, canon): (DecodeParams, _) = typed_params(params)?;
        crate::pipeline::parse_size(&p.size)?;
        Ok(canon)
    }
    fn instantiate(&self, params: &serde_json::Value) -> Result<Box<dyn Stage>, StageError> {
        let (p, _): (DecodeParams, _) = typed_params(params).map_err(StageError::Failed)?;
        let (h, w) = crate::pipeline::parse_size(&p.size).map_err(StageError::Failed)?;
        Ok(Box::new(Decode {
            height: h,
            width: w,
        }))
    }
}

struct Decode {
    height: usize,
    width: usize,
}

impl Stage for Decode {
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
        let small = resize::resize_area(&linear, self.height, self.width);
        let srgb = to_srgb(&small);
        let png = io::encode_png8(&srgb).map_err(|e| StageError::Failed(e.to_string()))?;
        let mut a = Artifacts::new()
            .with("@image", encode_image(&srgb))
            .with("rgb.png", png);
        if linear.height > self.height {
            let h = pano_learn::hires::hires_height(linear.height);
            let full = resize::resize_area(&linear, h, 2 * h);
            a.insert("@image_full", encode_image(&to_srgb(&full)));
        }
        Ok(a)
    }
}
