//! Typed ports: the values a stage kind reads ([`Kind::inputs`](crate::Kind::inputs)) and
//! provides ([`Kind::outputs`](crate::Kind::outputs)).
//!
//! A port has a name and an [`ArtifactType`]; its value travels as the artifact `@NAME`.
//! The pipeline wires every input port of a stage to one output port of an upstream stage
//! with the same type (`inputs: { semantic: semantic, sunlight: effects }`), or, where exactly
//! one stage of the pipeline provides a port of that name, automatically. Ports whose name
//! starts with [`GT_PREFIX`] carry a synthetic scene's ground truth: only evaluation kinds may
//! read them, so ground truth can never feed an inference stage.

use std::fmt;

/// The namespace of ground-truth ports (`gt.semantic`, `gt.sunlight`, ...).
pub const GT_PREFIX: &str = "gt.";

/// What a port carries, and so how its bytes are encoded ([`crate::artifacts`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ArtifactType {
    /// An sRGB-encoded float image, values in [0, 1] (`encode_image`).
    Image,
    /// A linear-light float image, HDR values (`encode_image`).
    HdrImage,
    /// Class ids of CONVENTIONS, one byte a pixel (`encode_grid_u8`).
    Labels,
    /// A 0..255 mask, one byte a pixel (`encode_grid_u8`).
    Mask,
    /// One float a pixel (`encode_grid_f32`).
    FloatMap,
    /// A JSON document.
    Json,
}

impl fmt::Display for ArtifactType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = match self {
            ArtifactType::Image => "image",
            ArtifactType::HdrImage => "hdr_image",
            ArtifactType::Labels => "labels",
            ArtifactType::Mask => "mask",
            ArtifactType::FloatMap => "float_map",
            ArtifactType::Json => "json",
        };
        f.write_str(s)
    }
}

/// One input or output port of a kind.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Port {
    pub name: &'static str,
    pub ty: ArtifactType,
    /// Inputs only: the stage cannot run without it. An optional input is wired when a
    /// provider exists and is simply absent otherwise.
    pub required: bool,
}

impl Port {
    /// A required input, or an output.
    pub const fn new(name: &'static str, ty: ArtifactType) -> Port {
        Port {
            name,
            ty,
            required: true,
        }
    }

    /// An optional input.
    pub const fn optional(name: &'static str, ty: ArtifactType) -> Port {
        Port {
            name,
            ty,
            required: false,
        }
    }

    /// Whether the port carries ground truth.
    pub fn is_ground_truth(&self) -> bool {
        self.name.starts_with(GT_PREFIX)
    }

    /// The artifact name its value travels under.
    pub fn artifact(&self) -> String {
        artifact_name(self.name)
    }
}

/// `@NAME`, the artifact of port `NAME`.
pub fn artifact_name(port: &str) -> String {
    format!("@{port}")
}
