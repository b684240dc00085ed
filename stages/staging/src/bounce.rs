//! The changed inter-reflection of an edit. An edit changes the light leaving some
//! surfaces (a new floor albedo, a moved sunlit patch); every surface then receives a
//! different indirect irradiance, and passes part of that change on. This is a small
//! radiosity solve of the *change* on the HDR map's patches ([`crate::irradiance`], on the
//! panorama grid): each patch's reflectance is `L / E` of the unedited map (albedo-free:
//! its radiance over the irradiance the other patches give it; zero for windows and
//! lamps, which emit), the edit's radiance change is propagated for a few bounces, and a
//! point's ambient scales by `(E + dE) / E`. The factor is smooth, so it lives on the patch
//! grid and is interpolated per pixel.
//!
//! [`BounceOptions`] says how the unedited irradiance `E` is gathered: the floor edit takes
//! it from the diffuse part of the map only (the synthetic renderer's radiosity, like any
//! radiosity solve, bounces diffuse light; a glossy floor's reflections of the windows are
//! not a light source of the room), with windows of a uniform sky and ground radiance as the
//! radiosity lights the room (a ceiling point sees only the ground through a window below
//! it), and lets the factor range over `[0.25, 4]`; the sun edit
//! keeps its measured settings. Light sources count at their radiance in the map (the floor
//! edit's source scale, tried here too, made the dev split's bounce worse).

use crate::components::{sample_field, Scene};
use crate::irradiance::{EnvPatches, WindowGroups};
use crate::room::{dir_pixel, pixel_dir};
use glam::Vec3A;
use pano_core::resize::resize_area;
use pano_core::{semantic, Image};
use rayon::prelude::*;

/// Bounces of the change that are propagated.
const BOUNCES: usize = 4;

/// Bounds of the ambient factor: an edit of some surfaces may at most double or halve the
/// ambient light of another. A physical edit of a room stays well inside them; a
/// decomposition that is off (a predicted ambient far darker than the HDR map implies) no
/// longer turns a whole room several times brighter (it could grow 5x before).
pub const BOUNCE_MIN: f32 = 0.5;
pub const BOUNCE_MAX: f32 = 2.0;

/// How [`bounce_factors`] gathers the unedited irradiance and bounds the factor.
#[derive(Clone, Copy, Debug)]
pub struct BounceOptions<'a> {
    /// Gather `E` from the diffuse part of the map only: each pixel's HDR radiance times
    /// its `(A + S) / (A + S + P)`, so that specular reflections (of windows, on a glossy
    /// floor) are not counted as light the room reflects diffusely.
    pub diffuse_only: bool,
    /// Bounds of the per-channel factor.
    pub min: f32,
    pub max: f32,
    /// Gather `E` with windows of a uniform sky and ground radiance, these
    /// ([`EnvPatches::with_window_halves`]), as the room's radiosity sees them.
    pub window_halves: Option<&'a WindowGroups>,
}

impl Default for BounceOptions<'_> {
    /// The sun edit's settings (`docs/staging.md`): the map as it is, `[0.5, 2]`.
    fn default() -> Self {
        BounceOptions {
            diffuse_only: false,
            min: BOUNCE_MIN,
            max: BOUNCE_MAX,
            window_halves: None,
        }
    }
}

/// The floor edit's bounds of the factor (`docs/staging.md`, dev split): a new floor can
/// change the ceiling's ambient by more than [`BOUNCE_MIN`]..[`BOUNCE_MAX`] (a dark wood
/// replacing a bright floor leaves the ceiling a third of its light in the re-render).
pub const FLOOR_BOUNCE_MIN: f32 = 0.25;
pub const FLOOR_BOUNCE_MAX: f32 = 4.0;

/// The diffuse part of the HDR map (`hdr * (A + S) / (A + S + P)` per pixel and channel).
fn diffuse_hdr(sc: &Scene) -> Image {
    let mut d = sc.hdr.clone();
    for (k, px) in d.data.chunks_exact_mut(3).enumerate() {
        let (Some(a), Some(s), Some(p)) = (sc.a.get(k), sc.s.get(k), sc.p.get(k)) else {
            break;
        };
        let t = *a + *s + *p;
        let dif = (*a + *s).max(Vec3A::ZERO);
        for (c, v) in px.iter_mut().enumerate() {
            if t[c] > 1e-6 && p[c] > 0.0 {
                *v *= (dif[c] / t[c]).clamp(0.0, 1.0);
            }
        }
    }
    d
}

fn to_image(v: &[Vec3A], h: usize, w: usize) -> Image {
    let mut data = Vec::with_capacity(h * w * 3);
    for x in v {
        data.extend_from_slice(&[x.x, x.y, x.z]);
    }
    Image::from_vec(h, w, 3, data)
}

/// Per-pixel ambient scale factors for a radiance change `delta` (linear, per pixel, zero
/// where nothing changed), on a patch grid of `rows x 2 rows`, gathered and bounded as `opt`
/// says.
pub fn bounce_factors(sc: &Scene, delta: &[Vec3A], rows: usize, opt: &BounceOptions) -> Vec<Vec3A> {
    let (h, w) = (sc.h, sc.w);
    let (gh, gw) = (rows.clamp(8, h), 2 * rows.clamp(8, h));
    let l_img = if opt.diffuse_only {
        resize_area(&diffuse_hdr(sc), gh, gw)
    } else {
        resize_area(&sc.hdr, gh, gw)
    };
    let d_img = resize_area(&to_image(delta, h, w), gh, gw);
    // Emitting patches (mostly window or lamp pixels) reflect nothing.
    let mut emit = vec![0u32; gh * gw];
    for k in 0..h * w {
        let c = sc.class[k];
        if c == semantic::WINDOW || c == semantic::LAMP {
            let (i, j) = (k / w * gh / h, k % w * gw / w);
            emit[i * gw + j] += 1;
        }
    }
    let cell = ((h / gh) * (w / gw)).max(1) as u32;
    // Patch geometry (the grid's pixels cast to the room).
    let mut geo = Vec::with_capacity(gh * gw);
    let mut env = EnvPatches::new(&sc.hdr, Some(&sc.class), &sc.room, gh);
    if let Some(groups) = opt.window_halves {
        env = env.with_window_halves(groups);
    }
    let mut idx = 0;
    for k in 0..gh * gw {
        let d = pixel_dir(k / gw, k % gw, gh, gw);
        let ok = sc.room.hit(Vec3A::ZERO, d).is_some();
        geo.push(if ok {
            idx += 1;
            Some(idx - 1)
        } else {
            None
        });
    }
    let patches = &env.patches;
    let px = |img: &Image, k: usize| {
        Vec3A::new(img.data[3 * k], img.data[3 * k + 1], img.data[3 * k + 2])
    };
    let gather = |vals: &[Vec3A], halves: bool| -> Vec<Vec3A> {
        (0..gh * gw)
            .into_par_iter()
            .map(|k| {
                let Some(pi) = geo[k] else { return Vec3A::ZERO };
                let p = patches[pi].q + patches[pi].n * 1e-3;
                let n = patches[pi].n;
                let mut e = Vec3A::ZERO;
                for (m, pm) in geo.iter().enumerate() {
                    if let Some(j) = pm {
                        let (g, _, _) = EnvPatches::form_factor(&patches[*j], p, n);
                        if g <= 0.0 {
                            continue;
                        }
                        let v = if halves {
                            env.half_radiance(*j, p.z).unwrap_or(vals[m])
                        } else {
                            vals[m]
                        };
                        e += v * g;
                    }
                }
                e
            })
            .collect()
    };
    let l: Vec<Vec3A> = (0..gh * gw)
        .map(|k| px(&l_img, k).max(Vec3A::ZERO))
        .collect();
    let dl0: Vec<Vec3A> = (0..gh * gw).map(|k| px(&d_img, k)).collect();
    let e = gather(&l, opt.window_halves.is_some());
    // Reflectance over pi of each patch, after the edit.
    let refl: Vec<Vec3A> = (0..gh * gw)
        .map(|k| {
            if emit[k] * 2 > cell || geo[k].is_none() {
                return Vec3A::ZERO;
            }
            let f = |l: f32, e: f32| {
                if e > 1e-6 {
                    (l / e).clamp(0.0, 0.3)
                } else {
                    0.0
                }
            };
            let lk = (l[k] + dl0[k]).max(Vec3A::ZERO);
            Vec3A::new(f(lk.x, e[k].x), f(lk.y, e[k].y), f(lk.z, e[k].z))
        })
        .collect();
    let mut de_total = vec![Vec3A::ZERO; gh * gw];
    let mut dl = dl0;
    for _ in 0..BOUNCES {
        let de = gather(&dl, false);
        for k in 0..gh * gw {
            de_total[k] += de[k];
        }
        dl = (0..gh * gw).map(|k| refl[k] * de[k]).collect();
    }
    let grid: Vec<Vec3A> = (0..gh * gw)
        .map(|k| {
            let f = |e: f32, de: f32| {
                if e > 1e-6 {
                    ((e + de) / e).clamp(opt.min, opt.max)
                } else {
                    1.0
                }
            };
            Vec3A::new(
                f(e[k].x, de_total[k].x),
                f(e[k].y, de_total[k].y),
                f(e[k].z, de_total[k].z),
            )
        })
        .collect();
    (0..h * w)
        .into_par_iter()
        .map(|k| {
            let d = pixel_dir(k / w, k % w, h, w);
            let (r, c) = dir_pixel(d, gh, gw);
            sample_field(&grid, gh, gw, r, c)
        })
        .collect()
}

/// Whether a class's pixels are diffuse surfaces whose ambient a bounce change affects
/// (not windows and lamps, which emit).
pub fn reflects(class: u8) -> bool {
    use pano_core::semantic::{LAMP, WINDOW};
    !matches!(class, WINDOW | LAMP)
}
