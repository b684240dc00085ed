//! `pano-core`: the panorama primitives every vision stage of panodecomp stands on.
//!
//! Nothing here knows about queues, caches or pipelines. It holds:
//! - [`image`]: in-memory float images and single-channel grids;
//! - [`geometry`]: the equirectangular pixel <-> direction convention of `CONVENTIONS.md`;
//! - [`perspective`]: perspective views sampled from, and splatted back into, a panorama;
//! - [`filters`]: wrap-aware morphology, blurs and connected components;
//! - [`room`]: floor and wall 3D points from a semantic map (camera height 1);
//! - [`semantic`]: the class ids and their colours;
//! - [`color`]: sRGB transfer functions and tone-mapping;
//! - [`io`]: validated reading of JPEG/PNG/EXR/HDR panoramas and writing of PNG/EXR;
//! - [`resize`]: area resampling to the working size;
//! - [`upsample`]: wrap-aware bilinear / bicubic upsampling and guided (joint) upsampling.

pub mod color;
pub mod error;
pub mod filters;
pub mod geometry;
pub mod image;
pub mod io;
pub mod layout;
pub mod perspective;
pub mod resize;
pub mod room;
pub mod semantic;
pub mod upsample;

pub use error::ImageError;
pub use image::{Grid, Image};
