//! `insert`: furniture (OBJ meshes) on the floor at the layout's scale (paper, section 8).
//! Ambient, direct sunlight and specular are re-rendered separately by ray tracing the
//! inserted meshes (BVH, [`crate::mesh`]) against the room of the layout, then combined:
//! - ambient: the input's ambient times the fraction of the irradiance the objects leave
//!   (ambient occlusion: the HDR map's patches ([`crate::irradiance`]) hidden behind an
//!   object are replaced by the object's own radiance);
//! - sunlight: the input's sunlight times the fraction of the sun disk the objects leave
//!   (their shadows through the windows);
//! - specular: the floor's reflection with the lobe directions that now meet an object
//!   reflecting the object instead of the room;
//! - the objects themselves: `albedo / pi * (E_env AO + E_sun)`, `E_env` from spherical
//!   harmonics of the room around each object, `E_sun` the window sun recovered from the
//!   input ([`crate::sun::window_sun`]) where the object is not in its own shadow.

use crate::components::{encode, radiance_at, sample_field, Scene};
use crate::error::StagingError;
use crate::ggx::{floor_lobe_sample, hash01};
use crate::irradiance::{pixel_points, EnvPatches, IrradianceField};
use crate::mesh::Mesh;
use crate::room::{dir_pixel, pixel_dir, Surface};
use crate::sh::ShIrradiance;
use crate::sun::{receives_sun, sun_ratio, window_sun};
use glam::Vec3A;
use pano_core::Image;
use rayon::prelude::*;
use std::f32::consts::PI;

/// Sampling settings of an insertion.
#[derive(Clone, Copy, Debug)]
pub struct InsertSettings {
    /// Rows of the down-sampled HDR for the occlusion patches.
    pub env_rows: usize,
    /// Irradiance grid spacing (for the window sun on objects).
    pub grid_step: f32,
    /// Rows of the grid the ambient occlusion of room surfaces is computed on.
    pub ao_rows: usize,
    /// Rays for the objects' self-occlusion.
    pub ao_rays: usize,
    /// Rays over the sun disk for shadows.
    pub sun_rays: usize,
    /// Angular radius of the sun disk (degrees).
    pub sun_radius_deg: f32,
    /// GGX width assumed for the floor's reflection, and its lobe samples.
    pub spec_roughness: f32,
    pub spec_samples: usize,
}

impl Default for InsertSettings {
    fn default() -> Self {
        InsertSettings {
            env_rows: 32,
            grid_step: 0.1,
            ao_rows: 128,
            ao_rays: 12,
            sun_rays: 4,
            sun_radius_deg: 1.0,
            spec_roughness: 0.1,
            spec_samples: 8,
        }
    }
}

/// The staged image and counts.
pub struct InsertResult {
    pub rgb: Image,
    pub object_pixels: usize,
}

/// Unit vectors perpendicular to `n`.
fn frame(n: Vec3A) -> (Vec3A, Vec3A) {
    let a = if n.z.abs() < 0.9 { Vec3A::Z } else { Vec3A::X };
    let t = a.cross(n).normalize();
    (t, n.cross(t))
}

struct Shading<'a> {
    sc: &'a Scene,
    mesh: &'a Mesh,
    sh: ShIrradiance,
    field: Option<IrradianceField>,
    ratio: Vec<Vec3A>,
    set: InsertSettings,
}

impl Shading<'_> {
    /// Radiance of the object at the hit of triangle `tri` at `p` seen along `d`.
    fn object_radiance(&self, p: Vec3A, tri: usize, d: Vec3A, key: u64) -> Vec3A {
        let n = self.mesh.facing_normal(tri, d);
        let q = p + n * 1e-3;
        // Self-occlusion: cosine-weighted rays against the objects.
        let (t, b) = frame(n);
        let m = self.set.ao_rays.max(1);
        let mut open = 0usize;
        for k in 0..m {
            let u1 = ((k as f32 + 0.5) / m as f32 + hash01(key, 7)).fract();
            let u2 = (k as f32 * 0.618_034 + hash01(key, 8)).fract();
            let (r, phi) = (u1.sqrt(), 2.0 * PI * u2);
            let dir = t * (r * phi.cos()) + b * (r * phi.sin()) + n * (1.0 - u1).max(0.0).sqrt();
            if !self.mesh.occluded(q, dir, 100.0) {
                open += 1;
            }
        }
        let e_env = self.sh.irradiance(n) * (open as f32 / m as f32);
        let mut e_sun = Vec3A::ZERO;
        if let (Some(s), Some(field)) = (self.sc.sun, &self.field) {
            let c = n.dot(s);
            if c > 0.0 && !self.mesh.occluded(q, s, 100.0) {
                e_sun = window_sun(self.sc, field, &self.ratio, q, s, s, 0.08) * c;
            }
        }
        self.mesh.albedo[tri] / PI * (e_env + e_sun)
    }
}

/// Inserts the meshes into the scene.
pub fn insert(sc: &Scene, mesh: &Mesh, set: &InsertSettings) -> Result<InsertResult, StagingError> {
    let (h, w) = (sc.h, sc.w);
    let pts = pixel_points(sc);
    let env = EnvPatches::new(&sc.hdr, Some(&sc.class), &sc.room, set.env_rows);
    // Radiance around the objects: the room seen from their centre, as the camera sees it.
    let c = mesh.center;
    let sh = ShIrradiance::project(16, |d| match sc.room.hit(c, d) {
        Some(hit) => radiance_at(&sc.hdr, hit.p).max(Vec3A::ZERO),
        None => Vec3A::ZERO,
    });
    let field = sc
        .sun
        .map(|_| IrradianceField::for_scene(sc, &env, set.grid_step));
    let ratio = sun_ratio(sc, &pts);
    let shade = Shading {
        sc,
        mesh,
        sh,
        field,
        ratio,
        set: *set,
    };
    // Mean object radiance (what an occluded patch is replaced by).
    let mean_albedo =
        mesh.albedo.iter().fold(Vec3A::ZERO, |a, b| a + *b) / mesh.albedo.len() as f32;
    let l_obj = mean_albedo / PI
        * ([Vec3A::X, -Vec3A::X, Vec3A::Y, -Vec3A::Y, Vec3A::Z]
            .iter()
            .map(|n| shade.sh.irradiance(*n))
            .fold(Vec3A::ZERO, |a, b| a + b)
            / 5.0);

    // 1. Ambient occlusion of the room's surfaces on a coarse grid.
    let (ah, aw) = (set.ao_rows.min(h).max(8), 2 * set.ao_rows.min(h).max(8));
    let ao: Vec<Vec3A> = (0..ah * aw)
        .into_par_iter()
        .map(|k| {
            let (i, j) = (k / aw, k % aw);
            let d = pixel_dir(i, j, ah, aw);
            let Some(hit) = sc.room.hit(Vec3A::ZERO, d) else {
                return Vec3A::ONE;
            };
            let (p, n) = (hit.p + hit.n * 1e-3, hit.n);
            let to_c = mesh.center - p;
            let dist = to_c.length();
            if n.dot(to_c) < -mesh.radius {
                return Vec3A::ONE;
            }
            let sin_cone = (mesh.radius / dist.max(1e-6)).min(1.0);
            if sin_cone < 0.02 {
                return Vec3A::ONE;
            }
            let cos_cone = (1.0 - sin_cone * sin_cone).max(0.0).sqrt();
            let axis = to_c / dist.max(1e-6);
            let mut e = Vec3A::ZERO;
            let mut de = Vec3A::ZERO;
            for pt in &env.patches {
                let (g, u, r) = EnvPatches::form_factor(pt, p, n);
                if g <= 0.0 {
                    continue;
                }
                e += pt.radiance * g;
                if (dist <= mesh.radius || u.dot(axis) >= cos_cone) && mesh.occluded(p, u, r) {
                    de += (pt.radiance - l_obj) * g;
                }
            }
            let f = |e: f32, de: f32| {
                if e > 1e-6 {
                    (1.0 - de / e).clamp(0.0, 1.5)
                } else {
                    1.0
                }
            };
            Vec3A::new(f(e.x, de.x), f(e.y, de.y), f(e.z, de.z))
        })
        .collect();

    // 2. Primary rays against the objects (only inside their angular bounding box).
    let sun = sc.sun;
    let (sun_t, sun_b) = sun.map(frame).unwrap_or((Vec3A::X, Vec3A::Y));
    let rad = set.sun_radius_deg.to_radians();
    let spec_n = set.spec_samples.max(1);
    let pix: Vec<(Vec3A, bool)> = (0..h * w)
        .into_par_iter()
        .map(|k| {
            let (i, j) = (k / w, k % w);
            let d = pixel_dir(i, j, h, w);
            let room_t = match pts[k] {
                Some((p, _, _)) => p.length(),
                None => 1e6,
            };
            let key = (k as u64).wrapping_mul(0x9E37_79B9) ^ 0x1A5E;
            if let Some(mh) = mesh.hit(Vec3A::ZERO, d, room_t) {
                return (shade.object_radiance(d * mh.t, mh.tri, d, key), true);
            }
            let Some((p, n, surf)) = pts[k] else {
                return (sc.a[k] + sc.s[k] + sc.p[k], false);
            };
            let q = p + n * 1e-3;
            let (r, cl) = dir_pixel(p, ah, aw);
            let amb = sc.a[k] * sample_field(&ao, ah, aw, r, cl);
            // Shadows of the sun disk.
            let mut s = sc.s[k];
            if let Some(sd) = sun {
                if s.max_element() > 1e-4 && receives_sun(sc.class[k]) {
                    let m = set.sun_rays.max(1);
                    let mut blocked = 0;
                    for a in 0..m {
                        let rr = rad * ((a as f32 + 0.5) / m as f32).sqrt();
                        let ph = 2.4 * a as f32 + std::f32::consts::TAU * hash01(key, 3);
                        let dir =
                            (sd + sun_t * (rr * ph.cos()) + sun_b * (rr * ph.sin())).normalize();
                        if mesh.occluded(q, dir, 100.0) {
                            blocked += 1;
                        }
                    }
                    s *= 1.0 - blocked as f32 / m as f32;
                }
            }
            // Blocked specular reflections on the floor.
            let mut spec = sc.p[k];
            if surf == Surface::Floor && spec.max_element() > 2e-3 {
                let v = -d;
                let mirror = Vec3A::new(d.x, d.y, -d.z);
                // Quick reject: the lobe's central direction far from the objects.
                let to_c = (mesh.center - q).normalize_or_zero();
                let reach = (mesh.radius / (mesh.center - q).length().max(1e-6))
                    .min(1.0)
                    .asin();
                let spread = 3.0 * set.spec_roughness;
                if mirror.dot(to_c).clamp(-1.0, 1.0).acos() < reach + spread {
                    let (mut all, mut now) = (Vec3A::ZERO, Vec3A::ZERO);
                    for m in 0..spec_n {
                        let Some((l, wgt)) =
                            floor_lobe_sample(v, set.spec_roughness, 0.04, m, spec_n, key)
                        else {
                            continue;
                        };
                        let Some(rh) = sc.room.hit(q, l) else {
                            continue;
                        };
                        let lr = radiance_at(&sc.hdr, rh.p) * wgt;
                        all += lr;
                        match mesh.hit(q, l, rh.t) {
                            Some(mh) => {
                                now +=
                                    shade.object_radiance(q + l * mh.t, mh.tri, l, key ^ m as u64)
                                        * wgt
                            }
                            None => now += lr,
                        }
                    }
                    let f = |n: f32, a: f32| {
                        if a > 1e-5 {
                            (n / a).clamp(0.0, 4.0)
                        } else {
                            1.0
                        }
                    };
                    spec *= Vec3A::new(f(now.x, all.x), f(now.y, all.y), f(now.z, all.z));
                }
            }
            (amb + s + spec, false)
        })
        .collect();

    // 3. Anti-aliased silhouettes: 2x2 rays on pixels whose neighbour differs.
    let edge: Vec<usize> = (0..h * w)
        .filter(|&k| {
            let (i, j) = (k / w, k % w);
            let o = pix[k].1;
            let nb = [
                (i, (j + 1) % w),
                (i, (j + w - 1) % w),
                (i.saturating_sub(1), j),
                ((i + 1).min(h - 1), j),
            ];
            nb.iter().any(|&(a, b)| pix[a * w + b].1 != o)
        })
        .collect();
    let fixed: Vec<(usize, Vec3A)> = edge
        .par_iter()
        .map(|&k| {
            let (i, j) = (k / w, k % w);
            let room = if pix[k].1 {
                sc.a[k] + sc.s[k] + sc.p[k]
            } else {
                pix[k].0
            };
            let mut acc = Vec3A::ZERO;
            for sub in 0..4 {
                let (dy, dx) = ((sub / 2) as f32 * 0.5 - 0.25, (sub % 2) as f32 * 0.5 - 0.25);
                let row = i as f32 + 0.5 + dy;
                let col = j as f32 + 0.5 + dx;
                let th = (col / w as f32) * 2.0 * PI - PI;
                let ph = PI / 2.0 - (row / h as f32) * PI;
                let d = Vec3A::new(ph.cos() * th.sin(), ph.cos() * th.cos(), ph.sin());
                let room_t = pts[k].map(|(p, _, _)| p.length()).unwrap_or(1e6);
                acc += match mesh.hit(Vec3A::ZERO, d, room_t) {
                    Some(mh) => shade.object_radiance(d * mh.t, mh.tri, d, k as u64 ^ sub),
                    None => room,
                };
            }
            (k, acc / 4.0)
        })
        .collect();
    let mut lin: Vec<Vec3A> = pix.iter().map(|p| p.0).collect();
    for (k, v) in fixed {
        lin[k] = v;
    }
    Ok(InsertResult {
        rgb: encode(&lin, h, w),
        object_pixels: pix.iter().filter(|p| p.1).count(),
    })
}
