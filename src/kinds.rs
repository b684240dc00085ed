//! The stage kinds a pipeline can name. Each kind lives with its algorithm in a `stages/`
//! crate and implements [`pano_contract::Kind`] there; this file only registers it, one line
//! per kind.

use pano_contract::{RegisterError, Registry};

/// Registers every kind of the project (called by [`crate::registry::standard`]).
pub fn register_all(r: &mut Registry) -> Result<(), RegisterError> {
    r.register(pano_io::Decode)?;
    r.register(pano_io::Preview)?;
    r.register(pano_synth::kind::SynthKind)?;
    r.register(pano_learn::kinds::HdrKind)?;
    r.register(pano_learn::kinds::SemanticKind)?;
    r.register(pano_learn::kinds::LayoutKind)?;
    r.register(pano_learn::kinds::EffectsKind)?;
    r.register(pano_learn::kinds::DiffuseKind)?;
    r.register(pano_learn::kinds::AmbientKind)?;
    r.register(pano_learn::kinds::HiresKind)?;
    r.register(pano_lighting::kinds::CoarseMasksKind)?;
    r.register(pano_lighting::kinds::SunDirectionKind)?;
    r.register(pano_staging::kinds::FloorMaterialKind)?;
    r.register(pano_staging::kinds::SunChangeKind)?;
    r.register(pano_staging::kinds::InsertKind)?;
    r.register(pano_staging::kinds::AlbedoKind)?;
    Ok(())
}
