//! The window points the sun search projects: the window region ("inner") and the wall ring
//! just outside it, as 3D points on the walls with their outward wall normals, subsampled on
//! a regular pixel grid to a bounded count. Stored as structure-of-arrays for the hot loop.

use crate::room_model::RoomModel;
use pano_core::filters::{self, Structure};
use pano_core::{semantic, Grid};

/// How the window region and its ring are sampled.
#[derive(Clone, Debug, PartialEq)]
pub struct SampleParams {
    /// At most this many window-region points (grid-subsampled above it).
    pub max_inner: usize,
    /// At most this many ring points.
    pub max_ring: usize,
    /// Ring width in pixels around the window; 0 = `max(2, height / 64)`.
    pub ring_px: usize,
    /// Erode the window region by this many pixels before sampling it (robustness to
    /// predicted window boundaries); 0 = none.
    pub inner_erode_px: usize,
    /// Straighten the wall polygon over this fraction of the width on each side of every
    /// column (`wall_smoothing`); 0 = use the wall distances as they are.
    pub wall_fit_fraction: f32,
}

impl Default for SampleParams {
    fn default() -> Self {
        SampleParams {
            max_inner: 400,
            max_ring: 400,
            ring_px: 0,
            inner_erode_px: 0,
            wall_fit_fraction: 1.0 / 32.0,
        }
    }
}

/// 3D wall points, outward normals and columns, structure-of-arrays.
#[derive(Clone, Debug, Default)]
pub struct Samples {
    pub x: Vec<f32>,
    pub y: Vec<f32>,
    pub z: Vec<f32>,
    pub nx: Vec<f32>,
    pub ny: Vec<f32>,
    /// Column of the point (the pixel's column: wall points sit at column centres).
    pub col: Vec<f32>,
}

impl Samples {
    pub fn len(&self) -> usize {
        self.x.len()
    }

    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    fn from_mask(mask: &Grid<bool>, model: &RoomModel, max: usize) -> Samples {
        let stride = grid_stride(mask.count(), max);
        let mut s = Samples::default();
        for i in (0..mask.height).step_by(stride) {
            for j in (0..mask.width).step_by(stride) {
                if !*mask.get(i, j) {
                    continue;
                }
                let p = model.wall_point(i, j);
                if p[2] <= -1.0 || !p.iter().all(|v| v.is_finite()) {
                    continue;
                }
                let nrm = model.wall_normal(j);
                s.x.push(p[0]);
                s.y.push(p[1]);
                s.z.push(p[2]);
                s.nx.push(nrm[0]);
                s.ny.push(nrm[1]);
                s.col.push(j as f32);
            }
        }
        s
    }
}

/// Step of the regular pixel grid that keeps about `max` of `n` pixels (1 = all of them;
/// `max == 0` means no limit).
fn grid_stride(n: usize, max: usize) -> usize {
    if n > max && max > 0 {
        ((n as f64 / max as f64).sqrt().ceil() as usize).max(1)
    } else {
        1
    }
}

/// The window-region and ring samples of a semantic map.
pub fn window_samples(sem: &Grid<u8>, model: &RoomModel, p: &SampleParams) -> (Samples, Samples) {
    let window = semantic::class_mask(sem, semantic::WINDOW);
    let inner_mask = if p.inner_erode_px > 0 {
        filters::erode(&window, p.inner_erode_px, Structure::Square)
    } else {
        window.clone()
    };
    let ring_px = if p.ring_px == 0 {
        (sem.height / 64).max(2)
    } else {
        p.ring_px
    };
    let grown = filters::dilate(&window, ring_px, Structure::Square);
    let mut ring = Grid::new(sem.height, sem.width, false);
    for (k, r) in ring.data.iter_mut().enumerate() {
        let c = sem.data[k];
        *r = grown.data[k] && !window.data[k] && (c == semantic::WALL || c == semantic::DOOR);
    }
    (
        Samples::from_mask(&inner_mask, model, p.max_inner),
        Samples::from_mask(&ring, model, p.max_ring),
    )
}

/// Sunlit floor and wall points of a sunlight image with their sunlight values as weights,
/// grid-subsampled to a bounded count (the fine search's recall term).
#[derive(Clone, Debug, Default)]
pub struct SunlitSamples {
    pub x: Vec<f32>,
    pub y: Vec<f32>,
    pub z: Vec<f32>,
    /// Outward wall normal of wall points; `None` for floor points.
    pub normal: Vec<Option<[f32; 2]>>,
    pub col: Vec<f32>,
    pub weight: Vec<f32>,
}

impl SunlitSamples {
    pub fn len(&self) -> usize {
        self.x.len()
    }

    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Sum of the weights.
    pub fn total_weight(&self) -> f32 {
        self.weight.iter().sum()
    }
}

/// The pixels of floor (class 1) and wall/door classes whose value exceeds `threshold`,
/// subsampled to at most `max` points. `values` holds NaN off the target classes.
pub fn sunlit_samples(
    sem: &Grid<u8>,
    values: &[f32],
    model: &RoomModel,
    threshold: f32,
    max: usize,
) -> SunlitSamples {
    let (h, w) = (sem.height, sem.width);
    let lit = |k: usize| values[k] > threshold;
    let stride = grid_stride((0..h * w).filter(|&k| lit(k)).count(), max);
    let mut s = SunlitSamples::default();
    for i in (0..h).step_by(stride) {
        for j in (0..w).step_by(stride) {
            let k = i * w + j;
            if !lit(k) {
                continue;
            }
            let Some((p, normal)) = model.surface_point(i, j, sem.data[k] == semantic::FLOOR)
            else {
                continue;
            };
            if !p.iter().all(|v| v.is_finite()) {
                continue;
            }
            s.x.push(p[0]);
            s.y.push(p[1]);
            s.z.push(p[2]);
            s.normal.push(normal);
            s.col.push(j as f32);
            s.weight.push(values[k]);
        }
    }
    s
}
