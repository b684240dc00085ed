//! `floor_material`: a new texture and BRDF on the floor (paper, section 8). Every floor
//! pixel is re-rendered:
//! - ambient: `albedo / pi * kd * E`, with `E` the irradiance rendered from the HDR map
//!   ([`crate::irradiance`]) and `kd = 1 - F(cos)` the light the specular layer leaves;
//! - direct sun: the same albedo times the sun irradiance `E * S / A` recovered from the
//!   input (the old albedo cancels in the sun-to-ambient ratio: this is the per-pixel sun
//!   scale);
//! - specular (wood, tile): the GGX lobe integrated over the HDR map seen from the floor
//!   point (room hits of the lobe's directions looked up in the panorama); none on carpet.
//!
//! Other surfaces keep their direct sun and specular; their ambient takes the new floor's
//! changed bounce ([`crate::bounce`]).

use crate::bounce::{bounce_factors, reflects};
use crate::components::{encode, linear_input, radiance_at, Scene};
use crate::edit::FloorMaterialEdit;
use crate::error::StagingError;
use crate::ggx::{floor_lobe_sample, schlick};
use crate::irradiance::{pixel_points, EnvPatches, IrradianceField};
use crate::room::{pixel_dir, Surface};
use glam::Vec3A;
use pano_core::Image;
use pano_synth::texture::Texture;
use rayon::prelude::*;
use std::f32::consts::PI;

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
}

impl Default for FloorSettings {
    fn default() -> Self {
        FloorSettings {
            env_rows: 64,
            grid_step: 0.1,
            spec_samples: 32,
            bounce_rows: 32,
        }
    }
}

/// The staged image and what was measured on the way.
pub struct FloorResult {
    pub rgb: Image,
    pub floor_pixels: usize,
    /// Median sun irradiance over the sunlit floor (camera units; 0 without sun).
    pub sun_scale: f32,
}

/// Loads the edit's texture (sRGB JPEG/PNG, converted to linear albedo with its mips).
pub fn load_texture(edit: &FloorMaterialEdit) -> Result<Texture, StagingError> {
    Texture::load(&edit.albedo_texture).map_err(|e| StagingError::Texture {
        path: edit.albedo_texture.display().to_string(),
        detail: e.to_string(),
    })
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
    let env = EnvPatches::new(&sc.hdr, Some(&sc.class), &sc.room, set.env_rows);
    let field = IrradianceField::for_scene(sc, &env, set.grid_step);
    let pts = pixel_points(sc);
    let base = linear_input(sc);
    let ang = PI / h as f32;
    let alpha = edit.roughness;
    let f0 = edit.specular;
    let tile = edit.tile_size;
    let out: Vec<(Vec3A, Option<f32>, Vec3A, Vec3A)> = (0..h * w)
        .into_par_iter()
        .map(|k| {
            let Some((p, _, Surface::Floor)) = pts[k] else {
                return (base[k], None, Vec3A::ZERO, Vec3A::ZERO);
            };
            if sc.class[k] != pano_core::semantic::FLOOR {
                return (base[k], None, Vec3A::ZERO, Vec3A::ZERO);
            }
            let (i, j) = (k / w, k % w);
            let d = pixel_dir(i, j, h, w);
            let t = p.length();
            let v = -d;
            let fw = t * ang / v.z.max(0.05).sqrt();
            let a = tex.sample((p.x / tile) as f64, (p.y / tile) as f64, (fw / tile) as f64);
            let albedo = Vec3A::new(a.x, a.y, a.z);
            let e = field.at(&sc.room, p, Surface::Floor);
            // Sun irradiance from the sun-to-ambient ratio of the input (albedo-free).
            let (am, s) = (sc.a[k], sc.s[k]);
            let ratio = Vec3A::new(
                if am.x > 1e-4 {
                    (s.x / am.x).max(0.0)
                } else {
                    0.0
                },
                if am.y > 1e-4 {
                    (s.y / am.y).max(0.0)
                } else {
                    0.0
                },
                if am.z > 1e-4 {
                    (s.z / am.z).max(0.0)
                } else {
                    0.0
                },
            );
            let e_sun = e * ratio;
            let kd = if edit.glossy() {
                1.0 - schlick(f0, v.z.max(0.0))
            } else {
                1.0
            };
            let diffuse = albedo * (kd / PI) * (e + e_sun);
            let mut c = diffuse;
            if edit.glossy() {
                let n = set.spec_samples.max(1);
                let key = k as u64 ^ 0x5EC0_F100;
                let mut acc = Vec3A::ZERO;
                for m in 0..n {
                    let Some((l, wgt)) = floor_lobe_sample(v, alpha, f0, m, n, key) else {
                        continue;
                    };
                    if let Some(hit) = sc.room.hit(p, l) {
                        acc += radiance_at(&sc.hdr, hit.p) * wgt;
                    }
                }
                c += acc / n as f32;
            }
            let lum_sun = e_sun.x + e_sun.y + e_sun.z;
            (
                c,
                (lum_sun > 1e-3).then_some(lum_sun / 3.0),
                diffuse - (sc.a[k] + sc.s[k]),
                albedo * (kd / PI) * e,
            )
        })
        .collect();
    // The other surfaces receive the new floor's bounce.
    let delta: Vec<Vec3A> = out.iter().map(|o| o.2).collect();
    let bounce = bounce_factors(sc, &delta, set.bounce_rows);
    let mut sun: Vec<f32> = out.iter().filter_map(|o| o.1).collect();
    sun.sort_by(f32::total_cmp);
    let floor_pixels = pts
        .iter()
        .zip(&sc.class)
        .filter(|(p, &c)| {
            matches!(p, Some((_, _, Surface::Floor))) && c == pano_core::semantic::FLOOR
        })
        .count();
    let lin: Vec<Vec3A> = (0..h * w)
        .map(|k| {
            let floor = matches!(pts[k], Some((_, _, Surface::Floor)))
                && sc.class[k] == pano_core::semantic::FLOOR;
            if floor {
                // The new floor's ambient part also receives the changed bounce.
                out[k].0 + out[k].3 * (bounce[k] - Vec3A::ONE)
            } else if !reflects(sc.class[k]) {
                out[k].0
            } else {
                sc.a[k] * bounce[k] + sc.s[k] + sc.p[k]
            }
        })
        .collect();
    Ok(FloorResult {
        rgb: encode(&lin, h, w),
        floor_pixels,
        sun_scale: sun.get(sun.len() / 2).copied().unwrap_or(0.0),
    })
}
