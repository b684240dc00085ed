//! `sun_change`: moves the direct sunlight to a new sun direction (paper, section 8). The
//! sunlit region is projected back to the windows along the estimated sun and from there
//! again with the new sun onto the floor and the walls (layout geometry, camera height 1).
//! It is done as a gather, so it leaves no holes: a floor or wall point `q'` looks toward
//! the new sun, meets a wall point `w` (a window, if any light came through it), and `w`
//! looks back along the old sun to the surface point `q` it lit in the input. The sun
//! irradiance through `w` is `E0 = (S/A)(q) E(q) / cos_old(q)` (`E` the ambient irradiance
//! rendered from the HDR map, [`crate::irradiance`]; the unknown albedo cancels in `S/A`),
//! and the new sunlight at `q'` is `A(q') / E(q') * E0 * cos_new(q')`. The ambient and
//! specular components are kept, the ambient scaled by the moved patches' changed bounce
//! ([`crate::bounce`]).

use crate::bounce::{bounce_factors, reflects, BounceOptions};
use crate::components::{encode, sample_field, Scene};
use crate::error::StagingError;
use crate::irradiance::{pixel_points, EnvPatches, IrradianceField};
use crate::room::{dir_pixel, Surface};
use glam::Vec3A;
use pano_core::Image;
use rayon::prelude::*;

/// Settings of the sun transfer.
#[derive(Clone, Copy, Debug)]
pub struct SunSettings {
    pub env_rows: usize,
    pub grid_step: f32,
    /// Smallest cosine of the old sun with a surface for its sunlight to be trusted.
    pub min_cos: f32,
    /// Rows of the grid of the bounce correction ([`crate::bounce`]).
    pub bounce_rows: usize,
    /// Input sunlight is trusted only where its luminance is at least this fraction of the
    /// ambient's (0: everywhere).
    pub min_ratio: f32,
    /// Whether the sun's colour is one colour (the input's sunlight-weighted `S / A`)
    /// rather than each pixel's own channel ratios.
    pub one_colour: bool,
}

impl Default for SunSettings {
    fn default() -> Self {
        SunSettings {
            env_rows: 64,
            grid_step: 0.1,
            min_cos: 0.08,
            bounce_rows: 32,
            min_ratio: 0.0,
            one_colour: false,
        }
    }
}

/// The staged image and the new sunlight.
pub struct SunResult {
    pub rgb: Image,
    /// New linear direct sunlight per pixel.
    pub sunlight: Vec<Vec3A>,
    pub sunlit_pixels: usize,
}

/// The irradiance `E0` through the window point that the ray from `p` toward the sun `s`
/// leaves the room by, recovered from the input's sunlight (looked up along `s_old`). Zero
/// where no sunlight came through.
pub fn window_sun(
    sc: &Scene,
    field: &IrradianceField,
    ratio: &[Vec3A],
    p: Vec3A,
    s: Vec3A,
    s_old: Vec3A,
    min_cos: f32,
) -> Vec3A {
    let Some(exit) = sc.room.hit(p, s) else {
        return Vec3A::ZERO;
    };
    if !matches!(exit.surface, Surface::Wall(_)) {
        return Vec3A::ZERO;
    }
    // Back into the room along the old sun, from just inside the wall.
    let Some(q) = sc.room.hit(exit.p + exit.n * 1e-3, -s_old) else {
        return Vec3A::ZERO;
    };
    let cos_old = q.n.dot(s_old);
    if cos_old < min_cos || matches!(q.surface, Surface::Ceiling) {
        return Vec3A::ZERO;
    }
    let (r, c) = dir_pixel(q.p, sc.h, sc.w);
    let rq = sample_field(ratio, sc.h, sc.w, r, c);
    rq * field.at(&sc.room, q.p, q.surface) / cos_old
}

/// Whether pixels of a class are surfaces the sun lights diffusely (floor, wall, door).
pub fn receives_sun(class: u8) -> bool {
    use pano_core::semantic::{DOOR, FLOOR, WALL};
    matches!(class, FLOOR | WALL | DOOR)
}

/// Per-pixel sun-to-ambient ratio `S / A` of the input on floor and walls (zero elsewhere).
pub fn sun_ratio(sc: &Scene, pts: &[Option<(Vec3A, Vec3A, Surface)>]) -> Vec<Vec3A> {
    sun_ratio_with(sc, pts, 0.0, false)
}

/// [`sun_ratio`], zero where the luminance ratio is below `min_ratio`, and with
/// `one_colour` each pixel's luminance ratio times the one colour of the input's sunlight.
pub fn sun_ratio_with(
    sc: &Scene,
    pts: &[Option<(Vec3A, Vec3A, Surface)>],
    min_ratio: f32,
    one_colour: bool,
) -> Vec<Vec3A> {
    let lum = |v: Vec3A| 0.2126 * v.x + 0.7152 * v.y + 0.0722 * v.z;
    let ok = |k: usize| receives_sun(sc.class[k]) && pts[k].is_some();
    // The sunlight's colour: sum of S over sum of A (per channel), at unit luminance.
    let (mut ss, mut sa) = (Vec3A::ZERO, Vec3A::ZERO);
    for k in (0..sc.h * sc.w).filter(|&k| ok(k)) {
        let (a, s) = (sc.a[k].max(Vec3A::ZERO), sc.s[k].max(Vec3A::ZERO));
        if lum(a) > 1e-4 && lum(s) >= min_ratio.max(0.05) * lum(a) {
            ss += s;
            sa += a;
        }
    }
    let colour = if sa.min_element() > 1e-6 {
        let c = ss / sa;
        c / lum(c).max(1e-6)
    } else {
        Vec3A::ONE
    };
    (0..sc.h * sc.w)
        .map(|k| {
            if !ok(k) {
                return Vec3A::ZERO;
            }
            let (a, s) = (sc.a[k], sc.s[k]);
            let la = lum(a.max(Vec3A::ZERO));
            let r = if la > 1e-4 {
                (lum(s) / la).max(0.0)
            } else {
                0.0
            };
            if r < min_ratio || r <= 0.0 {
                return Vec3A::ZERO;
            }
            if one_colour {
                return colour * r;
            }
            let f = |s: f32, a: f32| if a > 1e-4 { (s / a).max(0.0) } else { 0.0 };
            Vec3A::new(f(s.x, a.x), f(s.y, a.y), f(s.z, a.z))
        })
        .collect()
}

/// Moves the sun to `new_sun` (unit, toward the sun, camera frame).
pub fn sun_change(
    sc: &Scene,
    new_sun: Vec3A,
    set: &SunSettings,
) -> Result<SunResult, StagingError> {
    let Some(s_old) = sc.sun else {
        return Err(StagingError::NoSun(
            "the input has no sun (sun.json present = false): there is no sunlight to move".into(),
        ));
    };
    let s_new = new_sun.normalize();
    if s_new.z <= 0.0 {
        return Err(StagingError::Edit(
            "the new sun is below the horizon".into(),
        ));
    }
    let env = EnvPatches::new(&sc.hdr, Some(&sc.class), &sc.room, set.env_rows);
    let field = IrradianceField::for_scene(sc, &env, set.grid_step);
    let pts = pixel_points(sc);
    let ratio = sun_ratio_with(sc, &pts, set.min_ratio, set.one_colour);
    let sunlight: Vec<Vec3A> = (0..sc.h * sc.w)
        .into_par_iter()
        .map(|k| {
            let Some((p, n, surf @ (Surface::Floor | Surface::Wall(_)))) = pts[k] else {
                return Vec3A::ZERO;
            };
            if !receives_sun(sc.class[k]) {
                return Vec3A::ZERO;
            }
            let cos_new = n.dot(s_new);
            if cos_new <= 0.0 {
                return Vec3A::ZERO;
            }
            let e0 = window_sun(sc, &field, &ratio, p + n * 1e-3, s_new, s_old, set.min_cos);
            if e0 == Vec3A::ZERO {
                return Vec3A::ZERO;
            }
            let e = field.at(&sc.room, p, surf).max(Vec3A::splat(1e-6));
            sc.a[k] / e * e0 * cos_new
        })
        .collect();
    // Pixels that are not floor or wall (windows, doors, lamps...) keep their sunlight.
    let keep = |k: usize| {
        !receives_sun(sc.class[k])
            || !matches!(pts[k], Some((_, _, Surface::Floor | Surface::Wall(_))))
    };
    // The moved sunlit patches light the room differently.
    let delta: Vec<Vec3A> = (0..sc.h * sc.w)
        .map(|k| {
            if keep(k) {
                Vec3A::ZERO
            } else {
                sunlight[k] - sc.s[k]
            }
        })
        .collect();
    let bounce = bounce_factors(sc, &delta, set.bounce_rows, &BounceOptions::default());
    let lin: Vec<Vec3A> = (0..sc.h * sc.w)
        .map(|k| {
            let s = if keep(k) { sc.s[k] } else { sunlight[k] };
            let a = if reflects(sc.class[k]) {
                sc.a[k] * bounce[k]
            } else {
                sc.a[k]
            };
            a + s + sc.p[k]
        })
        .collect();
    let sunlit_pixels = sunlight.iter().filter(|s| s.max_element() > 1e-3).count();
    Ok(SunResult {
        rgb: encode(&lin, sc.h, sc.w),
        sunlight,
        sunlit_pixels,
    })
}
