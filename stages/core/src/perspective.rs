//! Perspective views of a panorama: sampling a pinhole view (FoV, yaw, pitch, size) with
//! bilinear interpolation and horizontal wrap, and the way back, splatting (for images,
//! weighted) or back-projecting (for labels, nearest) a perspective map into the panorama.
//!
//! The view looks along azimuth `yaw` and elevation `pitch` (radians, the conventions of
//! [`crate::geometry`]); image x runs to the right (increasing azimuth), image y downward.
//! `fov` is the horizontal field of view.

use crate::geometry::{self, cross, dot, normalize, Vec3};
use crate::image::{Grid, Image};

/// A pinhole camera at the panorama centre.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PerspectiveView {
    /// Horizontal field of view, radians.
    pub fov: f32,
    /// Azimuth of the optical axis, radians.
    pub yaw: f32,
    /// Elevation of the optical axis, radians.
    pub pitch: f32,
    pub width: usize,
    pub height: usize,
}

impl PerspectiveView {
    /// Camera basis: forward, right, up (orthonormal).
    pub fn basis(&self) -> (Vec3, Vec3, Vec3) {
        let f = geometry::angles_to_dir(self.yaw, self.pitch);
        let r = [self.yaw.cos(), -self.yaw.sin(), 0.0];
        let u = cross(r, f);
        (f, r, u)
    }

    /// Focal length in pixels.
    pub fn focal(&self) -> f32 {
        (self.width as f32 / 2.0) / (self.fov / 2.0).tan()
    }

    /// The view's camera with its basis and focal length computed once: loops over pixels
    /// take it instead of calling [`PerspectiveView::ray`] (four trigonometric calls each).
    pub fn camera(&self) -> Camera {
        let (f, r, u) = self.basis();
        Camera {
            f,
            r,
            u,
            focal: self.focal(),
            cx: self.width as f32 / 2.0,
            cy: self.height as f32 / 2.0,
        }
    }

    /// Unit ray through the centre of view pixel `(y, x)` (may be fractional).
    pub fn ray(&self, y: f32, x: f32) -> Vec3 {
        self.camera().ray(y, x)
    }

    /// Continuous view pixel `(y, x)` of a direction, or `None` if it is behind the camera.
    pub fn project(&self, d: Vec3) -> Option<(f32, f32)> {
        self.camera().project(d)
    }
}

/// A [`PerspectiveView`]'s basis (forward, right, up), focal length and centre.
#[derive(Clone, Copy, Debug)]
pub struct Camera {
    f: Vec3,
    r: Vec3,
    u: Vec3,
    focal: f32,
    cx: f32,
    cy: f32,
}

impl Camera {
    /// Unit ray through the centre of view pixel `(y, x)` (may be fractional).
    pub fn ray(&self, y: f32, x: f32) -> Vec3 {
        let (f, r, u) = (self.f, self.r, self.u);
        let px = (x + 0.5 - self.cx) / self.focal;
        let py = (y + 0.5 - self.cy) / self.focal;
        normalize([
            f[0] + px * r[0] - py * u[0],
            f[1] + px * r[1] - py * u[1],
            f[2] + px * r[2] - py * u[2],
        ])
    }

    /// Continuous view pixel `(y, x)` of a direction, or `None` if it is behind the camera.
    pub fn project(&self, d: Vec3) -> Option<(f32, f32)> {
        let z = dot(d, self.f);
        if z <= 1e-6 {
            return None;
        }
        let x = dot(d, self.r) / z * self.focal + self.cx - 0.5;
        let y = -dot(d, self.u) / z * self.focal + self.cy - 0.5;
        Some((y, x))
    }
}

/// Bilinear sample of a panorama at continuous pixel coordinates (centres at integers);
/// columns wrap, rows clamp. Writes `channels` values into `out`.
pub fn sample_bilinear(pano: &Image, row: f32, col: f32, out: &mut [f32]) {
    let h = pano.height as isize;
    let w = pano.width as isize;
    let r0 = row.floor();
    let c0 = col.floor();
    let fr = row - r0;
    let fc = col - c0;
    let r0 = r0 as isize;
    let c0 = c0 as isize;
    let ra = r0.clamp(0, h - 1) as usize;
    let rb = (r0 + 1).clamp(0, h - 1) as usize;
    let ca = c0.rem_euclid(w) as usize;
    let cb = (c0 + 1).rem_euclid(w) as usize;
    let ch = pano.channels;
    for (k, o) in out.iter_mut().enumerate().take(ch) {
        let v00 = pano.data[pano.index(ra, ca) + k];
        let v01 = pano.data[pano.index(ra, cb) + k];
        let v10 = pano.data[pano.index(rb, ca) + k];
        let v11 = pano.data[pano.index(rb, cb) + k];
        *o = (1.0 - fr) * ((1.0 - fc) * v00 + fc * v01) + fr * ((1.0 - fc) * v10 + fc * v11);
    }
}

/// Bilinear sample of a panorama along a direction.
pub fn sample_dir(pano: &Image, d: Vec3, out: &mut [f32]) {
    let (r, c) = geometry::dir_to_pixel(d, pano.height, pano.width);
    sample_bilinear(pano, r, c, out);
}

/// Samples a perspective view from a panorama (bilinear, wrap-aware).
pub fn sample_view(pano: &Image, view: &PerspectiveView) -> Image {
    let cam = view.camera();
    let mut out = Image::new(view.height, view.width, pano.channels);
    let ch = pano.channels;
    for y in 0..view.height {
        for x in 0..view.width {
            let d = cam.ray(y as f32, x as f32);
            let i = out.index(y, x);
            sample_dir(pano, d, &mut out.data[i..i + ch]);
        }
    }
    out
}

/// Samples a label map (e.g. semantics) into a view by nearest neighbour.
pub fn sample_view_nearest<T: Clone>(pano: &Grid<T>, view: &PerspectiveView, fill: T) -> Grid<T> {
    let cam = view.camera();
    let mut out = Grid::new(view.height, view.width, fill);
    for y in 0..view.height {
        for x in 0..view.width {
            let d = cam.ray(y as f32, x as f32);
            let (r, c) = geometry::dir_to_pixel_index(d, pano.height, pano.width);
            out.set(y, x, pano.get(r, c).clone());
        }
    }
    out
}

/// Back-projects a perspective image into panorama space: every panorama pixel whose
/// direction falls inside the view gets the bilinear sample of the view there. Returns the
/// panorama-sized image and a coverage mask (pixels the view saw).
pub fn back_project(
    view_img: &Image,
    view: &PerspectiveView,
    height: usize,
    width: usize,
) -> (Image, Grid<bool>) {
    let cam = view.camera();
    let ch = view_img.channels;
    let mut out = Image::new(height, width, ch);
    let mut cover = Grid::new(height, width, false);
    let mut tmp = vec![0.0f32; ch];
    for i in 0..height {
        for j in 0..width {
            let d = geometry::pixel_to_dir(i, j, height, width);
            if let Some((y, x)) = cam.project(d) {
                if y >= -0.5
                    && x >= -0.5
                    && y <= view.height as f32 - 0.5
                    && x <= view.width as f32 - 0.5
                {
                    sample_planar_bilinear(view_img, y, x, &mut tmp);
                    let k = out.index(i, j);
                    out.data[k..k + ch].copy_from_slice(&tmp);
                    cover.set(i, j, true);
                }
            }
        }
    }
    (out, cover)
}

/// Back-projects a perspective label map into panorama space by nearest neighbour.
pub fn back_project_nearest<T: Clone>(
    view_map: &Grid<T>,
    view: &PerspectiveView,
    height: usize,
    width: usize,
) -> Grid<Option<T>> {
    let cam = view.camera();
    let mut out = Grid::new(height, width, None);
    for i in 0..height {
        for j in 0..width {
            let d = geometry::pixel_to_dir(i, j, height, width);
            if let Some((y, x)) = cam.project(d) {
                let yi = (y + 0.5).floor();
                let xi = (x + 0.5).floor();
                if yi >= 0.0
                    && xi >= 0.0
                    && (yi as usize) < view.height
                    && (xi as usize) < view.width
                {
                    out.set(i, j, Some(view_map.get(yi as usize, xi as usize).clone()));
                }
            }
        }
    }
    out
}

/// Splats a perspective image into a panorama accumulator: each view pixel adds its value,
/// times `weight`, to the panorama pixel its ray hits, and `weight` to `weights`.
/// Dividing `acc` by `weights` afterwards gives the merge of several views.
pub fn splat(
    view_img: &Image,
    view: &PerspectiveView,
    weight: f32,
    acc: &mut Image,
    weights: &mut Grid<f32>,
) {
    let cam = view.camera();
    let ch = view_img.channels.min(acc.channels);
    for y in 0..view.height {
        for x in 0..view.width {
            let d = cam.ray(y as f32, x as f32);
            let (r, c) = geometry::dir_to_pixel_index(d, acc.height, acc.width);
            let src = view_img.index(y, x);
            let dst = acc.index(r, c);
            for k in 0..ch {
                acc.data[dst + k] += weight * view_img.data[src + k];
            }
            let wi = r * weights.width + c;
            weights.data[wi] += weight;
        }
    }
}

/// Bilinear sample of an ordinary (non-wrapping) image; coordinates clamp at the border.
pub fn sample_planar_bilinear(img: &Image, y: f32, x: f32, out: &mut [f32]) {
    let h = img.height as isize;
    let w = img.width as isize;
    let y0 = y.floor();
    let x0 = x.floor();
    let fy = y - y0;
    let fx = x - x0;
    let (y0, x0) = (y0 as isize, x0 as isize);
    let ya = y0.clamp(0, h - 1) as usize;
    let yb = (y0 + 1).clamp(0, h - 1) as usize;
    let xa = x0.clamp(0, w - 1) as usize;
    let xb = (x0 + 1).clamp(0, w - 1) as usize;
    for (k, o) in out.iter_mut().enumerate().take(img.channels) {
        let v00 = img.data[img.index(ya, xa) + k];
        let v01 = img.data[img.index(ya, xb) + k];
        let v10 = img.data[img.index(yb, xa) + k];
        let v11 = img.data[img.index(yb, xb) + k];
        *o = (1.0 - fy) * ((1.0 - fx) * v00 + fx * v01) + fy * ((1.0 - fx) * v10 + fx * v11);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ray_and_project_are_inverse() {
        let v = PerspectiveView {
            fov: 1.5,
            yaw: 2.9,
            pitch: -0.4,
            width: 64,
            height: 48,
        };
        for &(y, x) in &[(0.0f32, 0.0f32), (10.3, 40.7), (47.0, 63.0)] {
            let (y2, x2) = v.project(v.ray(y, x)).expect("in front");
            assert!((y - y2).abs() < 1e-3 && (x - x2).abs() < 1e-3);
        }
    }

    #[test]
    fn view_centre_looks_along_yaw_pitch() {
        let v = PerspectiveView {
            fov: 1.0,
            yaw: 0.7,
            pitch: 0.2,
            width: 9,
            height: 9,
        };
        let d = v.ray(4.0, 4.0);
        let (t, p) = geometry::dir_to_angles(d);
        assert!((t - 0.7).abs() < 1e-5 && (p - 0.2).abs() < 1e-5);
        // Right in the image is increasing azimuth, up is increasing elevation.
        let (tr, _) = geometry::dir_to_angles(v.ray(4.0, 8.0));
        let (_, pu) = geometry::dir_to_angles(v.ray(0.0, 4.0));
        assert!(tr > 0.7 && pu > 0.2);
    }
}
