//! `pano-lighting`: coarse lighting-effect masks and the sun direction from semantics
//! (Zhi et al. 2022, sections 4 and 8). Functions of data only: no files, no queues.
//!
//! - [`coarse_spec_mask`]: floor pixels in the columns of windows and lamps (`coarse_spec.png`);
//! - [`SunSearch`]: precomputed room model and window samples of one semantic map, with
//!   [`SunSearch::coarse`] (5 deg search on the image, top-K), [`SunSearch::sunlight_mask`]
//!   (`coarse_sun.png`) and [`SunSearch::fine`] (1 deg search on a sunlight image, `sun.json`);
//! - [`SunReport`] / [`SunCandidate`]: `sun.json`; [`encode_mask_png`]: the mask files;
//! - [`room_model`] / [`wall_smoothing`]: the per-column wall polygon (straightened) and its
//!   ray casts; [`samples`]: the window, ring and sunlit points the searches cast;
//! - [`metrics`]: recall / precision / IoU and angular errors for evaluation;
//! - [`mod@bench`]: timings of both searches; [`box_scene`]: analytic box rooms with a known sun,
//!   for tests and benchmarks.
//!
//! - [`kinds`]: the stage kinds `coarse_masks` and `sun_direction`.
//!
//! Coordinates follow `CONVENTIONS.md` via `pano_core::geometry` (camera height 1).

pub mod bench;
pub mod box_scene;
pub mod encode;
pub mod error;
mod fastmath;
pub mod kinds;
pub mod metrics;
pub mod report;
pub mod room_model;
pub mod samples;
pub mod search;
pub mod spec_mask;
pub mod sun_mask;
pub mod sunlit_windows;
pub mod wall_smoothing;

pub use encode::{encode_mask_png, mask_from_gray8};
pub use error::LightingError;
pub use report::{SunCandidate, SunReport};
pub use samples::SampleParams;
pub use search::{direction_grid, CoarseParams, FineParams, SunSearch, Targets};
pub use spec_mask::{coarse_spec_mask, SpecMaskParams};
pub use sun_mask::SunMaskParams;
