//! Indirect light: a radiosity solve on coarse patches of floor, ceiling and walls (direct
//! sky, lamp and sun irradiance as the source, so the sun's bounce is included), iterated
//! to convergence, then gathered at any surface point from the patch radiosities.
//!
//! Form factors are point-to-disk: `F = A cos_i cos_j / (pi r^2 + A)`, which stays bounded
//! for neighbouring patches at a corner. Windows and open doors are holes (albedo 0).

use crate::math::{DVec2, DVec3, PI};
use crate::scene::{Rgb, SceneDesc, Surface};
use crate::trace::Element;
use rayon::prelude::*;

/// A patch: centre, normal, area and (mean) albedo.
#[derive(Clone, Debug)]
pub struct Patch {
    pub c: DVec3,
    pub n: DVec3,
    pub area: f64,
    pub albedo: Rgb,
}

/// The solved radiosity of every patch.
pub struct Radiosity {
    pub patches: Vec<Patch>,
    /// Outgoing radiosity `B` (W/m^2-like units; radiance is `B / pi`).
    pub b: Vec<Rgb>,
    /// Direct irradiance of each patch (sky, lamps, sun).
    pub e0: Vec<Rgb>,
    /// Iterations run.
    pub iterations: usize,
}

fn albedo_of(scene: &SceneDesc, surface: Surface, uv: DVec2) -> Rgb {
    match scene.element_at(surface, uv) {
        Element::Floor => scene.floor.mean_albedo,
        Element::Ceiling => scene.ceiling_material.base,
        Element::Wall(k) => scene.wall_albedo(k, 0.0, 0.0, 1.0, false),
        Element::Lamp(_) | Element::Object(_) => scene.wall_material.base,
        Element::Trim(_) => scene.crown_albedo(),
        Element::Blind(i) => scene.windows[i]
            .blind
            .as_ref()
            .map_or(Rgb::ZERO, |b| b.albedo),
        Element::Baseboard(_) => scene.baseboard_albedo,
        Element::Glass(_) | Element::DoorOpen(_) => Rgb::ZERO,
        Element::Frame(i) => scene.windows[i].frame_albedo,
        Element::DoorLeaf(i) | Element::DoorHandle(i) => scene.doors[i].leaf_albedo,
        Element::DoorCasing(i) => scene.doors[i].casing_albedo,
    }
}

/// Splits the room's surfaces into patches of about `size` metres.
pub fn build_patches(scene: &SceneDesc, size: f64) -> Vec<Patch> {
    let mut out = Vec::new();
    let (lo, hi) = (scene.bbox_min, scene.bbox_max);
    let nx = ((hi.x - lo.x) / size).ceil().max(1.0) as usize;
    let ny = ((hi.y - lo.y) / size).ceil().max(1.0) as usize;
    let (dx, dy) = ((hi.x - lo.x) / nx as f64, (hi.y - lo.y) / ny as f64);
    for (z, surface, n) in [
        (0.0, Surface::Floor, DVec3::Z),
        (scene.height, Surface::Ceiling, -DVec3::Z),
    ] {
        for i in 0..nx {
            for j in 0..ny {
                let x = lo.x + (i as f64 + 0.5) * dx;
                let y = lo.y + (j as f64 + 0.5) * dy;
                if !scene.inside_xy(x, y) {
                    continue;
                }
                out.push(Patch {
                    c: DVec3::new(x, y, z),
                    n,
                    area: dx * dy,
                    albedo: albedo_of(scene, surface, DVec2::new(x, y)),
                });
            }
        }
    }
    for (k, w) in scene.walls.iter().enumerate() {
        let nu = (w.len / size).ceil().max(1.0) as usize;
        let nz = (scene.height / size).ceil().max(1.0) as usize;
        let (du, dz) = (w.len / nu as f64, scene.height / nz as f64);
        for i in 0..nu {
            for j in 0..nz {
                let u = (i as f64 + 0.5) * du;
                let z = (j as f64 + 0.5) * dz;
                out.push(Patch {
                    c: w.point(u, z),
                    n: w.normal3(),
                    area: du * dz,
                    albedo: albedo_of(scene, Surface::Wall(k), DVec2::new(u, z)),
                });
            }
        }
    }
    out
}

/// Point-to-patch form factor (irradiance at `p`, normal `n`, per unit radiosity of `q`).
#[inline]
fn form_factor(scene: &SceneDesc, p: DVec3, n: DVec3, q: &Patch) -> f64 {
    let d = q.c - p;
    let r2 = d.length_squared();
    if r2 < 1e-12 {
        return 0.0;
    }
    let r = r2.sqrt();
    let ci = n.dot(d) / r;
    let cj = -q.n.dot(d) / r;
    if ci <= 0.0 || cj <= 0.0 {
        return 0.0;
    }
    if scene.blocked(p, q.c) {
        return 0.0;
    }
    q.area * ci * cj / (PI * r2 + q.area)
}

/// Solves `B = rho (E0 + F B)` by Jacobi iteration until the largest change is below
/// `1e-5` of the largest radiosity (at most 200 iterations).
pub fn solve(scene: &SceneDesc, patches: Vec<Patch>) -> Radiosity {
    let n = patches.len();
    let e0: Vec<Rgb> = patches
        .par_iter()
        .map(|pt| {
            let p = pt.c + pt.n * 1e-4;
            let mut e = scene.direct_ambient(p, pt.n);
            if scene.sun.is_some() {
                // Average the sun over 3x3 points of the patch (its edges are sharp).
                let (t, b) = crate::math::basis(pt.n);
                let half = 0.5 * pt.area.sqrt();
                let mut s = Rgb::ZERO;
                for a in 0..3 {
                    for c in 0..3 {
                        let q = p
                            + t * (half * (a as f64 - 1.0) * 0.667)
                            + b * (half * (c as f64 - 1.0) * 0.667);
                        s += scene.sun_irradiance(q, pt.n);
                    }
                }
                e += s / 9.0;
            }
            e
        })
        .collect();
    let ff: Vec<Vec<f32>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let pi = &patches[i];
            (0..n)
                .map(|j| {
                    if i == j {
                        0.0
                    } else {
                        form_factor(scene, pi.c, pi.n, &patches[j]) as f32
                    }
                })
                .collect()
        })
        .collect();
    let mut b: Vec<Rgb> = patches
        .iter()
        .zip(&e0)
        .map(|(p, e)| p.albedo * *e)
        .collect();
    let mut iterations = 0;
    for it in 0..200 {
        iterations = it + 1;
        let next: Vec<Rgb> = (0..n)
            .into_par_iter()
            .map(|i| {
                let mut g = Rgb::ZERO;
                for (f, bj) in ff[i].iter().zip(&b) {
                    g += *bj * *f;
                }
                patches[i].albedo * (e0[i] + g)
            })
            .collect();
        let mut maxb = 0.0f32;
        let mut maxd = 0.0f32;
        for (a, c) in next.iter().zip(&b) {
            maxb = maxb.max(a.max_element());
            maxd = maxd.max((*a - *c).abs().max_element());
        }
        b = next;
        if maxd <= 1e-5 * maxb.max(1e-20) {
            break;
        }
    }
    Radiosity {
        patches,
        b,
        e0,
        iterations,
    }
}

impl Radiosity {
    /// Indirect irradiance at `p` with normal `n`, gathered from every patch.
    pub fn gather(&self, scene: &SceneDesc, p: DVec3, n: DVec3) -> Rgb {
        let mut e = Rgb::ZERO;
        for (q, b) in self.patches.iter().zip(&self.b) {
            let f = form_factor(scene, p, n, q);
            if f > 0.0 {
                e += *b * f as f32;
            }
        }
        e
    }

    /// Mean radiance `B / pi` of the wall patches (to set the brightness of dim spaces).
    pub fn mean_wall_radiance(&self) -> Rgb {
        let mut s = Rgb::ZERO;
        let mut a = 0.0;
        for (p, b) in self.patches.iter().zip(&self.b) {
            if p.n.z.abs() < 0.5 && p.albedo.max_element() > 0.0 {
                s += *b * p.area as f32;
                a += p.area;
            }
        }
        s / (PI * a.max(1e-9)) as f32
    }
}
