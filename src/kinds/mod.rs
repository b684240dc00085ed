//! The stage kinds of the project: adapters from the vision crates in `stages/` to the
//! engine's [`crate::registry::Stage`] contract. Each module registers one kind.

pub mod albedo;
pub mod decode;
pub mod floor_material;
pub mod hdr;
pub mod insert;
pub mod layout;
pub mod lighting;
pub mod preview;
pub mod semantic;
pub mod sun_change;
pub mod synth;

use crate::registry::Registry;
use std::sync::Arc;

/// Registers every kind (called by [`Registry::standard`]).
pub fn register_all(r: &mut Registry) {
    r.register(Arc::new(decode::DecodeKind));
    r.register(Arc::new(preview::PreviewKind));
    r.register(Arc::new(synth::SynthKind));
    r.register(Arc::new(lighting::CoarseMasksKind));
    r.register(Arc::new(lighting::SunDirectionKind));
    r.register(Arc::new(semantic::SemanticKind));
    r.register(Arc::new(hdr::HdrKind));
    r.register(Arc::new(layout::LayoutKind));
    r.register(Arc::new(floor_material::FloorMaterialKind));
    r.register(Arc::new(sun_change::SunChangeKind));
    r.register(Arc::new(insert::InsertKind));
    r.register(Arc::new(albedo::AlbedoKind));
}
