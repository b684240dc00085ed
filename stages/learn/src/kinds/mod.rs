//! The stage kinds of pano-learn's networks and geometry: `hdr`, `semantic`, `layout`.

pub mod hdr;
pub mod layout;
pub mod semantic;

pub use hdr::HdrKind;
pub use layout::LayoutKind;
pub use semantic::SemanticKind;
