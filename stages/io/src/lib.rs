//! `pano-io`: the stage kinds that face files, on pano-core's image I/O.
//!
//! - [`decode::Decode`] (`decode`): the ingest kind of file sources;
//! - [`preview::Preview`] (`preview`): a small JPEG for people browsing outputs.

pub mod decode;
pub mod preview;

pub use decode::Decode;
pub use preview::Preview;
