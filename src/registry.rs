//! The engine's view of the stage contract ([`pano_contract`]): re-exports, and the
//! [`standard`] registry of every kind the project provides ([`crate::kinds`]).

pub use pano_contract::kind::Wired;
pub use pano_contract::{
    failed, ArtifactType, Item, Kind, Locator, Port, RegisterError, Registry, Role, Stage,
    StageError, StageInput, StageKind,
};

/// Every kind the project provides.
pub fn standard() -> Registry {
    let mut r = Registry::empty();
    // The project's own kinds are checked by the tests; a broken declaration is a bug.
    crate::kinds::register_all(&mut r).expect("the project's stage kinds are well declared");
    r
}
