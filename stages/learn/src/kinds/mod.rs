//! The stage kinds of pano-learn's networks and geometry: `hdr`, `semantic`, `layout`,
//! `effects`, and the removal stages `diffuse`, `ambient`, `hires`.

pub mod ambient;
pub mod diffuse;
pub mod effects;
pub mod hdr;
pub mod hires;
pub mod layout;
pub mod semantic;

pub use ambient::AmbientKind;
pub use diffuse::DiffuseKind;
pub use effects::EffectsKind;
pub use hdr::HdrKind;
pub use hires::HiresKind;
pub use layout::LayoutKind;
pub use semantic::SemanticKind;
