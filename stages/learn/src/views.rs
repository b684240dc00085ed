//! Perspective views of panoramas for the perspective-to-panorama transfer: the random
//! crops of the teacher's training (FoV 80-120 deg, elevation -60..60 deg, any azimuth),
//! the 14 fixed views of the voting baseline, and per-view lookup tables (the elevation
//! of each view pixel's ray, the panorama pixel it falls on) that make the warp `Phi` a
//! differentiable gather.

use pano_core::perspective::{sample_view, sample_view_nearest, PerspectiveView};
use pano_core::{geometry, Grid, Image};
use rand::Rng;
use std::f32::consts::{FRAC_PI_2, PI};

/// A random training crop of `size x size` pixels.
pub fn random_view(rng: &mut impl Rng, size: usize) -> PerspectiveView {
    PerspectiveView {
        fov: rng.random_range(80.0f32..120.0).to_radians(),
        yaw: rng.random_range(-PI..PI),
        pitch: rng.random_range(-60.0f32..60.0).to_radians(),
        width: size,
        height: size,
    }
}

/// The 14 views of the voting baseline (FoV 100 deg, `size x size`): six around the
/// horizon, three looking 55 deg up, three 55 deg down (staggered), zenith and nadir.
pub fn voting_views(size: usize) -> Vec<PerspectiveView> {
    let fov = 100f32.to_radians();
    let mut v = Vec::with_capacity(14);
    let view = |yaw: f32, pitch: f32| PerspectiveView {
        fov,
        yaw,
        pitch,
        width: size,
        height: size,
    };
    for k in 0..6 {
        v.push(view(-PI + k as f32 * PI / 3.0, 0.0));
    }
    for k in 0..3 {
        let yaw = -PI + k as f32 * 2.0 * PI / 3.0;
        v.push(view(yaw, 55f32.to_radians()));
        v.push(view(yaw + PI / 3.0, -55f32.to_radians()));
    }
    // Exactly +-90 deg makes the camera basis degenerate; 89.9 deg is the same view.
    v.push(view(0.0, 89.9f32.to_radians()));
    v.push(view(0.0, -89.9f32.to_radians()));
    v
}

/// Elevation over pi/2 of each view pixel's ray (row-major).
pub fn view_elevation(view: &PerspectiveView) -> Vec<f32> {
    let cam = view.camera();
    let mut v = Vec::with_capacity(view.width * view.height);
    for y in 0..view.height {
        for x in 0..view.width {
            let d = cam.ray(y as f32, x as f32);
            let (_, phi) = geometry::dir_to_angles(d);
            v.push(phi / FRAC_PI_2);
        }
    }
    v
}

/// Index (row * w + col) of the panorama pixel nearest to each view pixel's ray.
pub fn view_pano_index(view: &PerspectiveView, h: usize, w: usize) -> Vec<u32> {
    let cam = view.camera();
    let mut v = Vec::with_capacity(view.width * view.height);
    for y in 0..view.height {
        for x in 0..view.width {
            let d = cam.ray(y as f32, x as f32);
            let (r, c) = geometry::dir_to_pixel_index(d, h, w);
            v.push((r * w + c) as u32);
        }
    }
    v
}

/// The view of an image (bilinear) and of its labels (nearest).
pub fn crop(
    rgb: &Image,
    sem: Option<&Grid<u8>>,
    view: &PerspectiveView,
) -> (Image, Option<Grid<u8>>) {
    (
        sample_view(rgb, view),
        sem.map(|s| sample_view_nearest(s, view, pano_core::semantic::OTHER)),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn voting_views_cover_the_whole_sphere() {
        let (h, w) = (32usize, 64usize);
        let mut seen = vec![false; h * w];
        for v in voting_views(16) {
            for i in 0..h {
                for j in 0..w {
                    if let Some((y, x)) = v.project(geometry::pixel_to_dir(i, j, h, w)) {
                        if (-0.5..v.height as f32 - 0.5).contains(&y)
                            && (-0.5..v.width as f32 - 0.5).contains(&x)
                        {
                            seen[i * w + j] = true;
                        }
                    }
                }
            }
        }
        assert_eq!(seen.iter().filter(|&&s| !s).count(), 0);
    }

    #[test]
    fn view_index_points_where_the_ray_looks() {
        let v = PerspectiveView {
            fov: 1.5,
            yaw: 0.3,
            pitch: -0.4,
            width: 8,
            height: 8,
        };
        let idx = view_pano_index(&v, 64, 128);
        let el = view_elevation(&v);
        let centre = 4 * 8 + 4;
        let row = idx[centre] as usize / 128;
        let phi = geometry::row_to_elevation(row as f32, 64);
        assert!((phi - el[centre] * FRAC_PI_2).abs() < 0.06);
    }
}
