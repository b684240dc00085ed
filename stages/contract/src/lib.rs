//! `pano-contract`: the contract between the engine (`src/`) and the stage kinds that live
//! with their algorithms in the `stages/` crates.
//!
//! - [`item`]: [`Item`] and [`Locator`], one unit of work (a panorama);
//! - [`artifacts`]: [`Artifacts`], the named byte blobs a stage produces, and the raw codecs of
//!   the internal values (`@image`, `@semantic`, ...);
//! - [`port`]: typed input and output [`Port`]s: what a kind reads and what it provides;
//! - [`kind`]: the [`Kind`] trait a stage kind implements (typed parameters, ports,
//!   instantiation), its object-safe face [`StageKind`], and what one worker's [`Stage`] sees;
//! - [`registry`]: the [`Registry`] mapping `kind:` names to kinds;
//! - [`size`]: the `HxW` panorama size syntax shared by ingest kinds and pipelines.
//!
//! A kind is written once, in the crate of its algorithm, as a plain struct implementing
//! [`Kind`]; `src/kinds.rs` registers it with one line.

pub mod artifacts;
pub mod item;
pub mod kind;
pub mod port;
pub mod registry;
pub mod size;

pub use artifacts::{Artifacts, CodecError};
pub use item::{Item, Locator};
pub use kind::{failed, Kind, Role, Stage, StageError, StageInput, StageKind};
pub use port::{ArtifactType, Port};
pub use registry::{RegisterError, Registry};
pub use size::{parse_size, PanoSize};
