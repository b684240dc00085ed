//! Errors of the staging applications.

use thiserror::Error;

#[derive(Debug, Error)]
pub enum StagingError {
    #[error("{what} is {got_h}x{got_w}, expected {want_h}x{want_w}")]
    Size {
        what: String,
        got_h: usize,
        got_w: usize,
        want_h: usize,
        want_w: usize,
    },
    #[error("bad layout: {0}")]
    Layout(String),
    #[error("bad edit: {0}")]
    Edit(String),
    #[error("cannot read mesh {path}: {detail}")]
    Mesh { path: String, detail: String },
    #[error("cannot read texture {path}: {detail}")]
    Texture { path: String, detail: String },
    #[error("{0}")]
    NoSun(String),
}
