//! `floor_material`: a new texture and BRDF on the floor (paper, section 8). Every floor
//! pixel is re-rendered:
//! - ambient: `albedo / pi * kd * E`, with `E` the irradiance rendered from the HDR map
//!   ([`crate::irradiance`]) and `kd = 1 - F(cos)` the light the specular layer leaves;
//! - direct sun: the same albedo times the sun irradiance `E * S / A` recovered from the
//!   input (the old albedo cancels in the sun-to-ambient ratio: this is the per-pixel sun
//!   scale), times [`SUN_GAIN`];
//! - specular (wood, tile): the GGX lobe integrated over the HDR map seen from the floor
//!   point (room hits of the lobe's directions looked up in the panorama); none on carpet.
//!
//! The HDR map's light sources (windows, lamps) are first rescaled so that the implied
//! albedo of the input floor and walls is uniform ([`source_scale`]): tone curves compress
//! them, and without it the new floor came out about 30% too dark on the dev split
//! (`docs/staging.md`). The irradiance is then raised by [`IRRADIANCE_GAIN`], the light the
//! map still lacks on average (calibrated on the dev split), and so are the glossy floor's
//! reflections of the map. Windows light the room as a
//! uniform sky above the horizon and ground below it, a point receiving the sky from the
//! part of each window above it ([`EnvPatches::with_window_halves`]); the bounce solve's
//! unedited irradiance sees them the same way (the ceiling then receives only the ground).
//! Where the input's diffuse is clipped (a bright sunlit patch), the direct sun is what
//! the HDR map holds beyond the ambient and specular.
//!
//! Other surfaces keep their direct sun and specular; their ambient takes the new floor's
//! changed bounce ([`crate::bounce`]). The change the bounce solve propagates is the one a
//! radiosity solve sees: the new floor's diffuse radiance without the view-dependent
//! Fresnel loss `kd` (which only the camera's view of the floor has), and the floor hidden
//! from the camera by furniture, whose albedo changes too, at its rendered irradiance.

use crate::bounce::{bounce_factors, reflects, BounceOptions, FLOOR_BOUNCE_MAX, FLOOR_BOUNCE_MIN};
use crate::components::{clipped, encode, radiance_at, Scene};
use crate::edit::FloorMaterialEdit;
use crate::error::StagingError;
use crate::ggx::{floor_lobe_sample, schlick};
use crate::irradiance::{pixel_points, window_halves, EnvPatches, IrradianceField};
use crate::room::{dir_pixel, pixel_dir, Surface};
use glam::Vec3A;
use pano_core::Image;
use pano_synth::texture::Texture;
use rayon::prelude::*;
use std::f32::consts::PI;

/// The factor on the floor irradiance rendered from the HDR map (after the source scale):
/// the map misses light the camera does not see (lamp sides, the sky a floor point sees
/// through a window above the camera's view) and its tone curve compresses more than the
/// source scale restores. Chosen on the dev split (seed 7100, 40 scenes, `docs/staging.md`):
/// 1.0 / 1.1 / 1.15 / 1.2 / 1.3 gave 27.06 / 27.87 / 28.03 / 28.03 / 27.23 dB.
pub const IRRADIANCE_GAIN: f32 = 1.15;

/// The factor on the new floor's direct sun, `E * S / A` times the albedo: an empirical
/// correction. Without it the sun comes out too bright on every dev seed (staged /
/// re-rendered floor sun 1.1-1.7). `E` itself is too bright on average (floor ambient 1.02-1.19
/// of the truth across the three seeds), but lowering [`IRRADIANCE_GAIN`] loses the glossy
/// floors, and a camera's highlight shoulder compresses a sunlit patch, the brightest part
/// of the new floor, most. Chosen on 120 dev rooms (seeds 7100, 7200 and 500, `docs/staging.md`,
/// session 21): 0.65 / 0.75 / 0.8 / 0.9 / 1 gave 28.38 / 28.75 / 28.83 / 28.75 / 28.45 dB.
pub const SUN_GAIN: f32 = 0.8;

/// Bounds of the source scale [`source_scale`]. A tone curve's highlight shoulder caps what
/// the camera records of a lamp (`(1 + s) / s` times the pivot for a shoulder `s`: 2.7 at
/// `s = 0.6`), so the sources of a bright room can be compressed well over 4 times (the
/// bound until session 12; `synth_s7100_000023` of the dev split fits 6.6).
pub const SOURCE_SCALE_MIN: f64 = 0.25;
pub const SOURCE_SCALE_MAX: f64 = 16.0;

/// How much better than `k = 1` another source scale has to fit (relative cost).
pub const SOURCE_SCALE_MARGIN: f64 = 0.01;

/// The floor irradiance the edit uses: the map's `e` with its source part `src` rescaled
/// by `k` ([`source_scale`]), times [`IRRADIANCE_GAIN`].
fn scaled(e: Vec3A, src: Vec3A, k: f32) -> Vec3A {
    (e + src * (k - 1.0)) * IRRADIANCE_GAIN
}

/// Sampling settings.
#[derive(Clone, Copy, Debug)]
pub struct FloorSettings {
    /// Rows of the down-sampled HDR used as light patches.
    pub env_rows: usize,
    /// Irradiance grid spacing (floor units).
    pub grid_step: f32,
    /// Lobe samples per pixel.
    pub spec_samples: usize,
    /// Rows of the grid the bounce correction of the other surfaces is computed on.
    pub bounce_rows: usize,
    /// Whether the HDR map's light sources are rescaled by [`source_scale`] (measured on
    /// the dev split, `docs/staging.md`; off only to compare).
    pub fit_sources: bool,
}

impl Default for FloorSettings {
    fn default() -> Self {
        FloorSettings {
            env_rows: 64,
            grid_step: 0.1,
            spec_samples: 32,
            bounce_rows: 32,
            fit_sources: true,
        }
    }
}

/// The staged image and what was measured on the way.
pub struct FloorResult {
    pub rgb: Image,
    /// The staged linear components per pixel (`ambient + sun + spec` is `rgb` before
    /// encoding): the new floor's, and the other surfaces' with their changed bounce.
    pub ambient: Vec<Vec3A>,
    pub sun: Vec<Vec3A>,
    pub spec: Vec<Vec3A>,
    pub floor_pixels: usize,
    /// The input floor's mean albedo as the HDR map implies it (`pi A / E`), if measured.
    pub albedo_in: Option<[f32; 3]>,
    /// The scale applied to the HDR map's light sources ([`source_scale`]).
    pub source_scale: f32,
    /// Median sun irradiance over the sunlit floor (camera units; 0 without sun).
    pub sun_scale: f32,
}

/// One re-rendered floor pixel: linear ambient, direct sun and specular.
#[derive(Clone, Copy, Default)]
struct FloorPixel {
    amb: Vec3A,
    sun: Vec3A,
    spec: Vec3A,
    /// The diffuse layer's share of the light (`1 - F(cos)`, 1 on a matte floor).
    kd: f32,
}

/// Loads the edit's texture (sRGB JPEG/PNG, converted to linear albedo with its mips).
pub fn load_texture(edit: &FloorMaterialEdit) -> Result<Texture, StagingError> {
    Texture::load(&edit.albedo_texture).map_err(|e| StagingError::Texture {
        path: edit.albedo_texture.display().to_string(),
        detail: e.to_string(),
    })
}

/// Whether pixel `k` is re-rendered as floor (a floor pixel on the layout's floor plane).
fn is_floor(sc: &Scene, pts: &[Option<(Vec3A, Vec3A, Surface)>], k: usize) -> bool {
    matches!(pts[k], Some((_, _, Surface::Floor))) && sc.class[k] == pano_core::semantic::FLOOR
}

/// The input floor's mean albedo as the rendered irradiance `e` of its pixels implies it:
/// the mean of `pi A / E` (clipped pixels left out; `None` with too few pixels).
pub fn implied_albedo(sc: &Scene, e: &[Option<Vec3A>]) -> Option<Vec3A> {
    let (mut sum, mut n) = (Vec3A::ZERO, 0usize);
    for (k, ek) in e.iter().enumerate() {
        let Some(ek) = *ek else { continue };
        let input = sc.a[k] + sc.s[k] + sc.p[k];
        if clipped(input) || ek.min_element() <= 1e-6 {
            continue;
        }
        sum += sc.a[k].max(Vec3A::ZERO) * PI / ek;
        n += 1;
    }
    (n >= 16).then(|| sum / n as f32)
}

/// The scale of the HDR map's light sources (windows, lamps) that makes the implied albedo
/// of the input floor and walls uniform. An HDR map is least reliable where it is
/// brightest: a camera's tone curve compresses its highlights, an LDR-to-HDR estimate
/// guesses them, and sources the camera does not see are missing; the reflecting surfaces
/// are mid-tones and trustworthy. With `E = E_r + E_s` (reflected and source parts of the
/// rendered irradiance) and `f = E_s / E` the source fraction, the implied albedo
/// `pi A / E` of a surface of albedo `rho` lit by `E_r + k E_s` is `rho (1 + (k - 1) f)`.
/// One `k` is shared by the floor (`e`, `e_src` per floor pixel) and every wall (its
/// pixels, from the fields `field` and `src`), each surface with its own `rho`: `k`
/// minimises the squared residual of every surface relative to its mean implied albedo,
/// searched on a log grid over [`SOURCE_SCALE_MIN`, `SOURCE_SCALE_MAX`]. A joint fit is
/// steadier than the floor's alone, whose slope over intercept could run to its clamp
/// (`k = 5`, a floor 3x too bright on `synth_s7100_000026` of the dev split). Clipped pixels
/// are left out; surfaces with fewer than 64 pixels too; 1 when nothing is left or no `k`
/// fits [`SOURCE_SCALE_MARGIN`] better than 1 (a cost that hardly depends on `k`: a source
/// fraction that hardly varies within the surfaces; this replaces session 10's guard on
/// that fraction's spread, which also turned away rooms whose lamps a strong shoulder had
/// compressed several times, `docs/staging.md`).
pub fn source_scale(
    sc: &Scene,
    pts: &[Option<(Vec3A, Vec3A, Surface)>],
    e: &[Option<Vec3A>],
    e_src: &[Option<Vec3A>],
    field: &IrradianceField,
    src: &IrradianceField,
) -> f32 {
    let lum = |v: Vec3A| 0.2126 * v.x + 0.7152 * v.y + 0.0722 * v.z;
    // (source fraction, implied albedo) per pixel; group 0 the floor, 1 + k wall k.
    let mut groups: Vec<Vec<(f64, f64)>> = vec![Vec::new(); sc.room.wall_count() + 1];
    for (k, pt) in pts.iter().enumerate() {
        let input = sc.a[k] + sc.s[k] + sc.p[k];
        if clipped(input) {
            continue;
        }
        let (g, ek, sk) = match (e.get(k).copied().flatten(), e_src.get(k).copied().flatten()) {
            (Some(ek), Some(sk)) => (0, ek, sk),
            _ => match *pt {
                Some((p, _, Surface::Wall(wk))) if sc.class[k] == pano_core::semantic::WALL => (
                    wk + 1,
                    field.at(&sc.room, p, Surface::Wall(wk)),
                    src.at(&sc.room, p, Surface::Wall(wk)),
                ),
                _ => continue,
            },
        };
        let le = lum(ek);
        if le <= 1e-6 {
            continue;
        }
        let x = (lum(sk) / le).clamp(0.0, 1.0) as f64;
        let y = (PI * lum(sc.a[k].max(Vec3A::ZERO)) / le) as f64;
        if let Some(group) = groups.get_mut(g) {
            group.push((x, y));
        }
    }
    groups.retain(|g| g.len() >= 64);
    let n: usize = groups.iter().map(Vec::len).sum();
    if n < 64 {
        return 1.0;
    }
    // Residual of the shared `k`, each surface's `rho` fitted in closed form.
    let cost = |k: f64| -> f64 {
        let c = k - 1.0;
        let mut total = 0.0;
        for g in &groups {
            let (mut num, mut den, mut sum) = (0.0, 0.0, 0.0);
            for &(x, y) in g {
                let m = 1.0 + c * x;
                num += y * m;
                den += m * m;
                sum += y;
            }
            let rho = num / den.max(1e-12);
            let mean = sum / g.len() as f64;
            let r: f64 = g
                .iter()
                .map(|&(x, y)| (y - rho * (1.0 + c * x)).powi(2))
                .sum();
            total += r / (mean * mean).max(1e-12);
        }
        total
    };
    let steps = 160;
    let (lo, hi) = (SOURCE_SCALE_MIN.ln(), SOURCE_SCALE_MAX.ln());
    // Another `k` has to fit clearly better than 1.
    let mut best = (cost(1.0) * (1.0 - SOURCE_SCALE_MARGIN), 1.0);
    for i in 0..=steps {
        let k = (lo + (hi - lo) * i as f64 / steps as f64).exp();
        let v = cost(k);
        if v < best.0 {
            best = (v, k);
        }
    }
    best.1 as f32
}

/// The direct sun of pixel `k`: the decomposition's, or, where its 8-bit diffuse is clipped
/// (a bright sunlit patch), what the HDR map holds beyond its ambient and specular: the
/// clip cuts the sunlight short, and a darker new floor is not clipped, nor is the light
/// the patch bounces onto the room.
fn unclipped_sun(sc: &Scene, k: usize) -> Vec3A {
    let s = sc.s[k];
    // The diffuse (ambient + sun), not only the specular, reaches the clip: a clipped
    // highlight of a glossy floor is not sunlight.
    let diffuse = sc.a[k] + s;
    if !clipped(diffuse) || sc.hdr.data.len() < 3 * k + 3 {
        return s;
    }
    let px = &sc.hdr.data[3 * k..3 * k + 3];
    let hdr = Vec3A::new(px[0], px[1], px[2]);
    s.max(hdr - sc.a[k] - sc.p[k].max(Vec3A::ZERO))
}

/// HDR radiance of room point `q` seen by a reflection ray: the panorama at `q`, light
/// sources (window and lamp pixels) times the source scale `k`.
fn reflected_radiance(sc: &Scene, q: Vec3A, k: f32) -> Vec3A {
    use pano_core::semantic::{LAMP, WINDOW};
    let (r, c) = dir_pixel(q, sc.h, sc.w);
    let (i, j) = ((r as usize).min(sc.h - 1), (c as usize).min(sc.w - 1));
    let class = sc.class[i * sc.w + j];
    let gain = if class == WINDOW || class == LAMP {
        k
    } else {
        1.0
    };
    radiance_at(&sc.hdr, q) * gain
}

/// Applies a new floor material.
pub fn floor_material(
    sc: &Scene,
    edit: &FloorMaterialEdit,
    tex: &Texture,
    set: &FloorSettings,
) -> Result<FloorResult, StagingError> {
    edit.validate()?;
    let (h, w) = (sc.h, sc.w);
    let halves = window_halves(&sc.hdr, &sc.class, &sc.room);
    let env = EnvPatches::new(&sc.hdr, Some(&sc.class), &sc.room, set.env_rows)
        .with_window_halves(&halves);
    let field = IrradianceField::for_scene(sc, &env, set.grid_step);
    let pts = pixel_points(sc);
    let ang = PI / h as f32;
    let alpha = edit.roughness;
    let f0 = edit.specular;
    let tile = edit.tile_size;
    let floor_e = |field: &IrradianceField| -> Vec<Option<Vec3A>> {
        (0..h * w)
            .into_par_iter()
            .map(|k| {
                let (p, _, _) = pts[k].filter(|_| is_floor(sc, &pts, k))?;
                Some(field.at(&sc.room, p, Surface::Floor))
            })
            .collect()
    };
    let mut e_floor = floor_e(&field);
    let mut k_src = 1.0;
    let mut src_field = None;
    if set.fit_sources {
        let src = IrradianceField::for_scene(sc, &env.scaled_sources(1.0, false), set.grid_step);
        let e_src = floor_e(&src);
        k_src = source_scale(sc, &pts, &e_floor, &e_src, &field, &src);
        for (e, s) in e_floor.iter_mut().zip(&e_src) {
            if let (Some(e), Some(s)) = (e.as_mut(), s) {
                *e = scaled(*e, *s, k_src);
            }
        }
        src_field = Some(src);
    } else {
        for e in e_floor.iter_mut().flatten() {
            *e = scaled(*e, Vec3A::ZERO, k_src);
        }
    }
    // The irradiance at any floor point, as the floor pixels got it.
    let floor_irradiance = |p: Vec3A| {
        let src = src_field
            .as_ref()
            .map_or(Vec3A::ZERO, |f| f.at(&sc.room, p, Surface::Floor));
        scaled(field.at(&sc.room, p, Surface::Floor), src, k_src)
    };
    let albedo_in = implied_albedo(sc, &e_floor);
    let floor: Vec<Option<FloorPixel>> = (0..h * w)
        .into_par_iter()
        .map(|k| {
            let e = e_floor[k]?;
            let (p, _, _) = pts[k]?;
            let (i, j) = (k / w, k % w);
            let d = pixel_dir(i, j, h, w);
            let t = p.length();
            let v = -d;
            let fw = t * ang / v.z.max(0.05).sqrt();
            let a = tex.sample((p.x / tile) as f64, (p.y / tile) as f64, (fw / tile) as f64);
            let albedo = Vec3A::new(a.x, a.y, a.z);
            // Sun irradiance from the sun-to-ambient ratio of the input (albedo-free).
            let (am, s) = (sc.a[k], unclipped_sun(sc, k));
            let r = |s: f32, a: f32| if a > 1e-4 { (s / a).max(0.0) } else { 0.0 };
            let ratio = Vec3A::new(r(s.x, am.x), r(s.y, am.y), r(s.z, am.z));
            let e_sun = e * ratio * SUN_GAIN;
            let kd = if edit.glossy() {
                1.0 - schlick(f0, v.z.max(0.0))
            } else {
                1.0
            };
            let mut spec = Vec3A::ZERO;
            if edit.glossy() {
                let n = set.spec_samples.max(1);
                let key = k as u64 ^ 0x5EC0_F100;
                for m in 0..n {
                    let Some((l, wgt)) = floor_lobe_sample(v, alpha, f0, m, n, key) else {
                        continue;
                    };
                    if let Some(hit) = sc.room.hit(p, l) {
                        spec += reflected_radiance(sc, hit.p, k_src) * wgt;
                    }
                }
                // The light the map lacks (IRRADIANCE_GAIN) is missing from what the
                // floor reflects too.
                spec *= IRRADIANCE_GAIN / n as f32;
            }
            Some(FloorPixel {
                amb: albedo * (kd / PI) * e,
                sun: albedo * (kd / PI) * e_sun,
                spec,
                kd,
            })
        })
        .collect();
    // The other surfaces receive the new floor's bounce: its diffuse radiance change
    // without the camera's Fresnel loss, and on the floor furniture hides from the camera
    // the change of the mean albedo at the rendered irradiance.
    let tex_mean = Vec3A::new(tex.mean.x, tex.mean.y, tex.mean.z);
    let delta: Vec<Vec3A> = (0..h * w)
        .into_par_iter()
        .map(|k| match floor[k] {
            Some(f) => (f.amb + f.sun) / f.kd.max(0.2) - (sc.a[k] + unclipped_sun(sc, k)),
            None if sc.class[k] == pano_core::semantic::OTHER => {
                let hidden = sc
                    .room
                    .hit(Vec3A::ZERO, pixel_dir(k / w, k % w, h, w))
                    .filter(|hit| hit.surface == Surface::Floor);
                match (albedo_in, hidden) {
                    (Some(a_in), Some(hit)) => (tex_mean - a_in) * (floor_irradiance(hit.p) / PI),
                    _ => Vec3A::ZERO,
                }
            }
            None => Vec3A::ZERO,
        })
        .collect();
    let bounce = bounce_factors(
        sc,
        &delta,
        set.bounce_rows,
        &BounceOptions {
            diffuse_only: true,
            min: FLOOR_BOUNCE_MIN,
            max: FLOOR_BOUNCE_MAX,
            window_halves: Some(&halves),
        },
    );
    let mut sun: Vec<f32> = floor
        .iter()
        .flatten()
        .filter_map(|f| {
            let l = f.sun.x + f.sun.y + f.sun.z;
            (l > 1e-3).then_some(l / 3.0)
        })
        .collect();
    sun.sort_by(f32::total_cmp);
    let n = h * w;
    let (mut amb, mut sunl, mut spec) = (
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    );
    for k in 0..n {
        let (a, s, p) = match floor[k] {
            // The new floor's ambient part also receives the changed bounce.
            Some(f) => (f.amb * bounce[k], f.sun, f.spec),
            None if reflects(sc.class[k]) => (sc.a[k] * bounce[k], sc.s[k], sc.p[k]),
            None => (sc.a[k], sc.s[k], sc.p[k]),
        };
        amb.push(a);
        sunl.push(s);
        spec.push(p);
    }
    let lin: Vec<Vec3A> = (0..n).map(|k| amb[k] + sunl[k] + spec[k]).collect();
    Ok(FloorResult {
        rgb: encode(&lin, h, w),
        ambient: amb,
        sun: sunl,
        spec,
        floor_pixels: floor.iter().flatten().count(),
        albedo_in: albedo_in.map(|a| a.to_array()),
        source_scale: k_src,
        sun_scale: sun.get(sun.len() / 2).copied().unwrap_or(0.0),
    })
}
