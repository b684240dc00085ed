//! One unit of work: an [`Item`] (a panorama) and where its content comes from.

use std::path::PathBuf;

/// Where an item's content comes from.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Locator {
    /// An image file.
    File(PathBuf),
    /// Synthetic scene `index` of `seed`.
    Synth { seed: u64, index: u64 },
    /// A bare id from a manifest (no file behind it).
    Id(String),
}

/// One unit of work: a panorama.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Item {
    /// The item's name: the input's stem, the scene id or the manifest id. Names the output folder.
    pub id: String,
    pub locator: Locator,
}
