//! `pano-staging`: the virtual-staging applications of the decomposition (Zhi et al. 2022,
//! section 8), working from the decomposition's components, the HDR map, the semantics, the
//! layout and the sun:
//! - [`floor::floor_material`]: a new floor texture and BRDF;
//! - [`sun::sun_change`]: the direct sunlight moved to a new sun;
//! - [`insert::insert`]: OBJ furniture with its shadows, occlusion and blocked reflections;
//! - [`albedo::albedo`]: an intrinsic decomposition of the ambient image vs the input.
//!
//! Edits follow `edit.json` of `CONVENTIONS.md` ([`edit`]); everything is in the camera
//! frame with camera height 1. None of this reads ground truth: it takes whatever
//! components the upstream stages (or an evaluation) hand it.

pub mod albedo;
pub mod bounce;
pub mod components;
pub mod edit;
pub mod error;
pub mod floor;
pub mod ggx;
pub mod insert;
pub mod irradiance;
pub mod kinds;
pub mod mesh;
pub mod metrics;
pub mod room;
pub mod sh;
pub mod sun;

pub use components::{Decomposition, Scene};
pub use error::StagingError;
