//! Irradiance "rendered from the HDR map": the HDR panorama, down-sampled by area, becomes
//! a set of emitting patches placed on the room's surfaces (each pixel's direction cast to
//! the layout), so the irradiance at any room point is the form-factor sum
//! `E(p, n) = sum_k L_k cos_p cos_k A_k / r^2` over the patches — deterministic (no
//! sampling noise), energy-preserving for small bright lamps, and exact for an empty convex
//! room up to the patch size. Window patches are special: what lies behind the glass is
//! far away, so its radiance depends on the direction only, and a floor point looking up
//! through a window sees the sky where the camera sees the horizon. A ray toward a window
//! patch therefore takes the panorama's radiance in its own direction when the camera sees
//! a window in that direction too (a distant-environment lookup), and the patch's radiance
//! otherwise. [`IrradianceField`] tabulates it on a grid over the floor and
//! every wall and interpolates bilinearly.

use crate::components::{pixel_point, Scene};
use crate::room::{pixel_dir, Room, Surface};
use glam::Vec3A;
use pano_core::resize::resize_area;
use pano_core::Image;
use rayon::prelude::*;

/// One emitting patch of the environment.
#[derive(Clone, Copy, Debug)]
pub struct Patch {
    pub q: Vec3A,
    pub n: Vec3A,
    pub radiance: Vec3A,
    pub area: f32,
}

/// The HDR panorama as patches on the room.
pub struct EnvPatches {
    pub patches: Vec<Patch>,
    /// Whether each patch is window glass (mostly window pixels).
    pub window: Vec<bool>,
    /// Whether each patch is a light source: window or lamp (mostly such pixels).
    pub emit: Vec<bool>,
    /// The down-sampled panorama and its window mask, for distant lookups.
    small: Image,
    small_window: Vec<bool>,
    /// Per patch, for window patches: the uniform sky and ground radiance of its window
    /// ([`EnvPatches::with_window_halves`]).
    halves: Option<Vec<Option<(Vec3A, Vec3A)>>>,
}

impl EnvPatches {
    /// Patches from the HDR panorama down-sampled to `rows x 2 rows`; `class` (the
    /// semantic ids at the panorama's size) marks the window patches.
    pub fn new(hdr: &Image, class: Option<&[u8]>, room: &Room, rows: usize) -> EnvPatches {
        let (h, w) = (rows.max(4), 2 * rows.max(4));
        let small = resize_area(hdr, h, w);
        let mut win_count = vec![0u32; h * w];
        let mut emit_count = vec![0u32; h * w];
        if let Some(cl) = class {
            for (k, &c) in cl.iter().enumerate().take(hdr.height * hdr.width) {
                let (i, j) = (
                    k / hdr.width * h / hdr.height,
                    k % hdr.width * w / hdr.width,
                );
                if c == pano_core::semantic::WINDOW {
                    win_count[i * w + j] += 1;
                }
                if c == pano_core::semantic::WINDOW || c == pano_core::semantic::LAMP {
                    emit_count[i * w + j] += 1;
                }
            }
        }
        let cell = ((hdr.height / h) * (hdr.width / w)).max(1) as u32;
        let small_window: Vec<bool> = win_count.iter().map(|&c| 2 * c > cell).collect();
        let mut window = Vec::with_capacity(h * w);
        let mut emit = Vec::with_capacity(h * w);
        let dtheta = 2.0 * std::f32::consts::PI / w as f32;
        let dphi = std::f32::consts::PI / h as f32;
        let mut patches = Vec::with_capacity(h * w);
        for i in 0..h {
            for j in 0..w {
                let d = pixel_dir(i, j, h, w);
                let Some(hit) = room.hit(Vec3A::ZERO, d) else {
                    continue;
                };
                let omega = dtheta * dphi * (d.z.clamp(-1.0, 1.0).asin().cos());
                let cos_q = (-d.dot(hit.n)).max(0.05);
                let px = small.pixel(i, j);
                window.push(small_window[i * w + j]);
                emit.push(2 * emit_count[i * w + j] > cell);
                patches.push(Patch {
                    q: hit.p,
                    n: hit.n,
                    radiance: Vec3A::new(px[0], px[1], px[2]).max(Vec3A::ZERO),
                    area: omega * hit.t * hit.t / cos_q,
                });
            }
        }
        EnvPatches {
            patches,
            window,
            emit,
            small,
            small_window,
            halves: None,
        }
    }

    /// Windows as the synthetic renderer (and a simple model of a real window) lights the
    /// room: each window's glass has one radiance above the horizon (the sky) and one below
    /// (the ground), and a point of the room receives the sky from the part of the window
    /// above it and the ground from the part below. The two radiances of a window are the
    /// means of the panorama's window pixels above and below the camera's horizon, pooled
    /// over the windows that face the same way (parallel walls see the same outdoors).
    /// Window patches then take them instead of the distant lookup; a window whose view
    /// lacks one half keeps the lookup. `groups` is [`window_halves`] of the panorama (it
    /// does not depend on the patch grid: one edit computes it once for all its grids).
    pub fn with_window_halves(mut self, groups: &WindowGroups) -> EnvPatches {
        let halves = self
            .patches
            .iter()
            .zip(&self.window)
            .map(|(p, &win)| {
                if !win {
                    return None;
                }
                halves_of(groups, p.n)
            })
            .collect();
        self.halves = Some(halves);
        self
    }

    /// The same patches with every light source's radiance scaled by `k` (a source scale,
    /// see `floor::source_scale`), or, with `others` false, everything else dark.
    pub fn scaled_sources(&self, k: f32, others: bool) -> EnvPatches {
        let mut small = self.small.clone();
        let patches = self
            .patches
            .iter()
            .zip(&self.emit)
            .map(|(p, &e)| Patch {
                radiance: if e {
                    p.radiance * k
                } else if others {
                    p.radiance
                } else {
                    Vec3A::ZERO
                },
                ..*p
            })
            .collect();
        // The distant lookups through windows are light sources too.
        for (v, &win) in small.data.chunks_exact_mut(3).zip(&self.small_window) {
            if win {
                v.iter_mut().for_each(|x| *x *= k);
            }
        }
        let halves = self
            .halves
            .as_ref()
            .map(|hv| hv.iter().map(|x| x.map(|(a, b)| (a * k, b * k))).collect());
        EnvPatches {
            patches,
            window: self.window.clone(),
            emit: self.emit.clone(),
            small,
            small_window: self.small_window.clone(),
            halves,
        }
    }

    /// The radiance of window patch `k` seen from a point at height `z`: its window's sky
    /// above `z`, its ground below ([`EnvPatches::with_window_halves`]); `None` for other
    /// patches or without the halves.
    #[inline]
    pub fn half_radiance(&self, k: usize, z: f32) -> Option<Vec3A> {
        let (sky, ground) = self.halves.as_ref()?.get(k).copied().flatten()?;
        Some(if self.patches[k].q.z > z { sky } else { ground })
    }

    /// Radiance of patch `k` seen along `u` (distant lookup through windows).
    #[inline]
    pub fn radiance_toward(&self, k: usize, u: Vec3A) -> Vec3A {
        if !self.window[k] {
            return self.patches[k].radiance;
        }
        let (h, w) = (self.small.height, self.small.width);
        let (r, c) = crate::room::dir_pixel(u, h, w);
        let (i, j) = ((r as usize).min(h - 1), (c as usize).min(w - 1));
        if self.small_window[i * w + j] {
            crate::components::sample_rgb(&self.small, r, c).max(Vec3A::ZERO)
        } else {
            self.patches[k].radiance
        }
    }

    /// The form factor `cos_p cos_k A_k / r^2` of patch `k` seen from `(p, n)` and the unit
    /// direction toward it (0 when behind either surface).
    #[inline]
    pub fn form_factor(pt: &Patch, p: Vec3A, n: Vec3A) -> (f32, Vec3A, f32) {
        let d = pt.q - p;
        let r2 = d.length_squared();
        let r = r2.sqrt();
        if r < 1e-6 {
            return (0.0, Vec3A::Z, 0.0);
        }
        let u = d / r;
        let cp = n.dot(u);
        let cq = -pt.n.dot(u);
        if cp <= 0.0 || cq <= 0.0 {
            return (0.0, u, r);
        }
        // Near a patch the point-source formula diverges; cap at the patch's own area.
        (cp * cq * pt.area / r2.max(pt.area), u, r)
    }

    /// Irradiance at `p` with normal `n` (no occluders: an empty room).
    pub fn irradiance(&self, p: Vec3A, n: Vec3A) -> Vec3A {
        let mut e = Vec3A::ZERO;
        for (k, pt) in self.patches.iter().enumerate() {
            let (g, u, _) = Self::form_factor(pt, p, n);
            if g > 0.0 {
                e += match self.half_radiance(k, p.z) {
                    Some(l) => l * g,
                    None => self.radiance_toward(k, u) * g,
                };
            }
        }
        e
    }
}

/// The windows' sky and ground radiance, by the way they face
/// ([`EnvPatches::with_window_halves`]): `(outward normal, sky sum, sky weight, ground
/// sum, ground weight)` per group of parallel window walls.
pub type WindowGroups = Vec<(Vec3A, Vec3A, f32, Vec3A, f32)>;

/// The [`WindowGroups`] of a panorama: its window pixels above and below the horizon,
/// weighted by the cosine of their elevation, pooled by the wall they lie on (parallel
/// walls together).
pub fn window_halves(hdr: &Image, class: &[u8], room: &Room) -> WindowGroups {
    let (h, w) = (hdr.height, hdr.width);
    // Groups by outward normal: (normal, sky sum, sky weight, ground sum, ground weight).
    let mut groups: WindowGroups = Vec::new();
    for (k, &c) in class.iter().enumerate().take(h * w) {
        if c != pano_core::semantic::WINDOW {
            continue;
        }
        let (i, j) = (k / w, k % w);
        let d = pixel_dir(i, j, h, w);
        let Some(hit) = room.hit(Vec3A::ZERO, d) else {
            continue;
        };
        if hit.n.z.abs() > 0.5 {
            continue;
        }
        let px = &hdr.data[3 * k..3 * k + 3];
        let v = Vec3A::new(px[0], px[1], px[2]).max(Vec3A::ZERO);
        let wt = (1.0 - d.z * d.z).max(0.0).sqrt();
        let g = match groups.iter().position(|g| g.0.dot(hit.n) > 0.95) {
            Some(g) => g,
            None => {
                groups.push((hit.n, Vec3A::ZERO, 0.0, Vec3A::ZERO, 0.0));
                groups.len() - 1
            }
        };
        let gr = &mut groups[g];
        if d.z > 0.0 {
            gr.1 += v * wt;
            gr.2 += wt;
        } else {
            gr.3 += v * wt;
            gr.4 += wt;
        }
    }
    groups
}

/// The `(sky, ground)` radiance of the windows facing along `n`, when both halves were seen.
pub fn halves_of(groups: &WindowGroups, n: Vec3A) -> Option<(Vec3A, Vec3A)> {
    let g = groups.iter().find(|g| g.0.dot(n) > 0.95)?;
    (g.2 > 0.0 && g.4 > 0.0).then(|| (g.1 / g.2, g.3 / g.4))
}

/// Irradiance tabulated over the floor (an x-y grid) and each wall (a u-z grid).
pub struct IrradianceField {
    step: f32,
    floor_min: [f32; 2],
    floor_n: [usize; 2],
    floor: Vec<Vec3A>,
    /// Per wall: columns along u, rows along z, values.
    walls: Vec<(usize, usize, Vec<Vec3A>)>,
    floor_z0: f32,
}

impl IrradianceField {
    /// Tabulates the irradiance of `env` with nodes every `step` floor units.
    pub fn new(
        env: &EnvPatches,
        room: &Room,
        poly_min: [f32; 2],
        poly_max: [f32; 2],
        step: f32,
    ) -> Self {
        let nx = (((poly_max[0] - poly_min[0]) / step).ceil() as usize + 1).clamp(2, 400);
        let ny = (((poly_max[1] - poly_min[1]) / step).ceil() as usize + 1).clamp(2, 400);
        let floor: Vec<Vec3A> = (0..nx * ny)
            .into_par_iter()
            .map(|k| {
                let (ix, iy) = (k % nx, k / nx);
                let p = Vec3A::new(
                    poly_min[0] + ix as f32 * step,
                    poly_min[1] + iy as f32 * step,
                    -1.0 + 1e-3,
                );
                env.irradiance(p, Vec3A::Z)
            })
            .collect();
        let zn = ((room.ceiling_z + 1.0) / step).ceil() as usize + 1;
        let walls = (0..room.wall_count())
            .map(|k| {
                let un = ((room.wall_len(k) / step).ceil() as usize + 1).clamp(2, 400);
                let v: Vec<Vec3A> = (0..un * zn)
                    .into_par_iter()
                    .map(|m| {
                        let (iu, iz) = (m % un, m / un);
                        let u = (iu as f32 * step).min(room.wall_len(k));
                        let z = (-1.0 + iz as f32 * step).min(room.ceiling_z);
                        let (p, n) = room.wall_point(k, u, z);
                        env.irradiance(p + n * 1e-3, n)
                    })
                    .collect();
                (un, zn, v)
            })
            .collect();
        IrradianceField {
            step,
            floor_min: poly_min,
            floor_n: [nx, ny],
            floor,
            walls,
            floor_z0: -1.0,
        }
    }

    /// The field for a scene's room (its floor polygon's bounding box).
    pub fn for_scene(sc: &Scene, env: &EnvPatches, step: f32) -> IrradianceField {
        let (lo, hi) = sc.room.bbox();
        IrradianceField::new(env, &sc.room, lo, hi, step)
    }

    fn bilinear(v: &[Vec3A], nu: usize, nv: usize, u: f32, w: f32) -> Vec3A {
        let u = u.clamp(0.0, (nu - 1) as f32);
        let w = w.clamp(0.0, (nv - 1) as f32);
        let (u0, w0) = (u.floor() as usize, w.floor() as usize);
        let (u1, w1) = ((u0 + 1).min(nu - 1), (w0 + 1).min(nv - 1));
        let (fu, fw) = (u - u0 as f32, w - w0 as f32);
        let a = v[w0 * nu + u0] * (1.0 - fu) + v[w0 * nu + u1] * fu;
        let b = v[w1 * nu + u0] * (1.0 - fu) + v[w1 * nu + u1] * fu;
        a * (1.0 - fw) + b * fw
    }

    /// Irradiance at a floor or wall point (zero on the ceiling, which no edit needs).
    pub fn at(&self, room: &Room, p: Vec3A, surface: Surface) -> Vec3A {
        match surface {
            Surface::Floor => Self::bilinear(
                &self.floor,
                self.floor_n[0],
                self.floor_n[1],
                (p.x - self.floor_min[0]) / self.step,
                (p.y - self.floor_min[1]) / self.step,
            ),
            Surface::Wall(k) => {
                let (u, z) = room.wall_uv(k, p);
                let (nu, nz, v) = &self.walls[k];
                Self::bilinear(v, *nu, *nz, u / self.step, (z - self.floor_z0) / self.step)
            }
            Surface::Ceiling => Vec3A::ZERO,
        }
    }
}

/// Per-pixel surface point, normal and surface of every floor and wall pixel (`None`
/// elsewhere), the geometry all applications share.
pub fn pixel_points(sc: &Scene) -> Vec<Option<(Vec3A, Vec3A, Surface)>> {
    (0..sc.h * sc.w)
        .into_par_iter()
        .map(|k| {
            let (i, j) = (k / sc.w, k % sc.w);
            pixel_point(&sc.room, sc.class[k], i, j, sc.h, sc.w)
        })
        .collect()
}
