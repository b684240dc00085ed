//! The decomposition a staging edit starts from: the input and its additive sRGB
//! components (`CONVENTIONS.md`), semantics, layout, HDR and sun, converted once to linear
//! light (`A` ambient, `S` direct sun, `P` specular, with `A + S + P` = the linear input),
//! and the panorama lookups the applications share.

use crate::error::StagingError;
use crate::room::{dir_pixel, pixel_dir, Room, Surface};
use glam::Vec3A;
use pano_core::color::{linear_to_srgb, srgb_to_linear};
use pano_core::layout::Layout;
use pano_core::{semantic, Grid, Image};

/// The sun direction of a `sun.json` report (the `sun_direction` stage's output): `None`
/// when it says the sun is absent or lacks its angles.
pub fn sun_of_report(report: &serde_json::Value) -> Option<[f32; 3]> {
    match (
        report["present"].as_bool(),
        report["elevation_deg"].as_f64(),
        report["azimuth_deg"].as_f64(),
    ) {
        (Some(true), Some(el), Some(az)) => Some(pano_core::geometry::report_angles_to_dir(
            el as f32, az as f32,
        )),
        _ => None,
    }
}

/// Everything upstream stages give a staging edit (all at the same size).
#[derive(Clone, Debug)]
pub struct Decomposition {
    /// The input panorama, sRGB in [0, 1].
    pub input: Image,
    pub diffuse: Image,
    pub ambient: Image,
    pub semantic: Grid<u8>,
    pub layout: Layout,
    /// Linear HDR panorama (camera units, as `hdr.exr`).
    pub hdr: Image,
    /// Direction toward the sun (camera frame), when a sun is present.
    pub sun: Option<[f32; 3]>,
}

/// Linear-light components and the room.
pub struct Scene {
    pub h: usize,
    pub w: usize,
    /// Linear ambient, direct sun and specular per pixel (`A + S + P = input`).
    pub a: Vec<Vec3A>,
    pub s: Vec<Vec3A>,
    pub p: Vec<Vec3A>,
    pub class: Vec<u8>,
    pub hdr: Image,
    pub room: Room,
    pub sun: Option<Vec3A>,
}

/// Whether a linear value is (nearly) clipped in the 8-bit input.
#[inline]
pub fn clipped(v: Vec3A) -> bool {
    v.max_element() >= 0.98
}

fn lin(px: &[f32]) -> Vec3A {
    Vec3A::new(
        srgb_to_linear(px[0]),
        srgb_to_linear(px[1]),
        srgb_to_linear(px[2]),
    )
}

impl Decomposition {
    fn check(&self, what: &str, img: &Image) -> Result<(), StagingError> {
        let (h, w) = (self.input.height, self.input.width);
        if img.height != h || img.width != w || img.channels != 3 {
            return Err(StagingError::Size {
                what: format!("{what} ({} channels)", img.channels),
                got_h: img.height,
                got_w: img.width,
                want_h: h,
                want_w: w,
            });
        }
        Ok(())
    }

    /// Checks the sizes and converts to linear light.
    pub fn scene(&self) -> Result<Scene, StagingError> {
        let (h, w) = (self.input.height, self.input.width);
        self.check("input", &self.input)?;
        self.check("diffuse", &self.diffuse)?;
        self.check("ambient", &self.ambient)?;
        self.check("hdr", &self.hdr)?;
        if self.semantic.height != h || self.semantic.width != w {
            return Err(StagingError::Size {
                what: "semantic".into(),
                got_h: self.semantic.height,
                got_w: self.semantic.width,
                want_h: h,
                want_w: w,
            });
        }
        let room = Room::from_layout(&self.layout)?;
        let n = h * w;
        let (mut a, mut s, mut p) = (
            Vec::with_capacity(n),
            Vec::with_capacity(n),
            Vec::with_capacity(n),
        );
        for k in 0..n {
            let i = lin(&self.input.data[3 * k..3 * k + 3]);
            let d = lin(&self.diffuse.data[3 * k..3 * k + 3]);
            let am = lin(&self.ambient.data[3 * k..3 * k + 3]);
            a.push(am);
            s.push(d - am);
            p.push(i - d);
        }
        Ok(Scene {
            h,
            w,
            a,
            s,
            p,
            class: self.semantic.data.clone(),
            hdr: self.hdr.clone(),
            room,
            sun: self.sun.map(|d| Vec3A::from(d).normalize()),
        })
    }
}

/// Bilinear lookup of a 3-channel panorama at continuous pixel coordinates (wrapping in
/// columns, clamped in rows).
pub fn sample_rgb(img: &Image, row: f32, col: f32) -> Vec3A {
    let (h, w) = (img.height as isize, img.width as isize);
    let y = (row - 0.5).clamp(0.0, (h - 1) as f32);
    let x = col - 0.5;
    let (y0, x0) = (y.floor(), x.floor());
    let (fy, fx) = (y - y0, x - x0);
    let y0 = y0 as isize;
    let y1 = (y0 + 1).min(h - 1);
    let x0 = x0 as isize;
    let px = |r: isize, c: isize| {
        let c = c.rem_euclid(w) as usize;
        let i = (r as usize * w as usize + c) * img.channels;
        Vec3A::new(img.data[i], img.data[i + 1], img.data[i + 2])
    };
    let top = px(y0, x0) * (1.0 - fx) + px(y0, x0 + 1) * fx;
    let bot = px(y1, x0) * (1.0 - fx) + px(y1, x0 + 1) * fx;
    top * (1.0 - fy) + bot * fy
}

/// Bilinear lookup in a per-pixel vector field (same wrapping as [`sample_rgb`]).
pub fn sample_field(v: &[Vec3A], h: usize, w: usize, row: f32, col: f32) -> Vec3A {
    let y = (row - 0.5).clamp(0.0, (h - 1) as f32);
    let x = col - 0.5;
    let (y0, x0) = (y.floor(), x.floor());
    let (fy, fx) = (y - y0, x - x0);
    let y0 = y0 as usize;
    let y1 = (y0 + 1).min(h - 1);
    let x0 = x0 as isize;
    let at = |r: usize, c: isize| v[r * w + c.rem_euclid(w as isize) as usize];
    let top = at(y0, x0) * (1.0 - fx) + at(y0, x0 + 1) * fx;
    let bot = at(y1, x0) * (1.0 - fx) + at(y1, x0 + 1) * fx;
    top * (1.0 - fy) + bot * fy
}

/// A surface point of pixel `(row, col)`: floor pixels on the floor plane, others on the
/// room's first hit. `None` for directions that hit nothing (a broken layout).
pub fn pixel_point(
    room: &Room,
    class: u8,
    row: usize,
    col: usize,
    h: usize,
    w: usize,
) -> Option<(Vec3A, Vec3A, Surface)> {
    let d = pixel_dir(row, col, h, w);
    if class == semantic::FLOOR && d.z < -1e-4 {
        return Some((d * (-1.0 / d.z), Vec3A::Z, Surface::Floor));
    }
    room.hit(Vec3A::ZERO, d)
        .map(|hit| (hit.p, hit.n, hit.surface))
}

/// The HDR radiance the camera sees at a 3D point (its panorama pixel).
pub fn radiance_at(hdr: &Image, p: Vec3A) -> Vec3A {
    let (r, c) = dir_pixel(p, hdr.height, hdr.width);
    sample_rgb(hdr, r, c)
}

/// Encodes linear RGB to an sRGB image quantised to 8-bit codes.
pub fn encode(lin: &[Vec3A], h: usize, w: usize) -> Image {
    let mut data = Vec::with_capacity(h * w * 3);
    for v in lin {
        for c in [v.x, v.y, v.z] {
            data.push(pano_core::color::quantize8(linear_to_srgb(
                c.clamp(0.0, 1.0),
            )));
        }
    }
    Image::from_vec(h, w, 3, data)
}

/// Linear input: `A + S + P` per pixel.
pub fn linear_input(sc: &Scene) -> Vec<Vec3A> {
    (0..sc.h * sc.w)
        .map(|k| sc.a[k] + sc.s[k] + sc.p[k])
        .collect()
}
