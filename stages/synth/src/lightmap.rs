//! Light maps: irradiance (everything but the direct sun) stored on a regular grid of nodes
//! on each surface (floor, ceiling, every wall) and interpolated bilinearly. The direct part
//! is evaluated at every node of a fine grid; the indirect part (radiosity gather, smooth)
//! on a coarse grid and interpolated into the fine one.

use crate::math::{DVec2, DVec3};
use crate::radiosity::Radiosity;
use crate::scene::{Rgb, SceneDesc};
use rayon::prelude::*;

/// Values on the nodes of a regular grid over `[u0, u0 + (nu-1) du] x [v0, ...]`.
#[derive(Clone, Debug)]
pub struct NodeGrid {
    pub u0: f64,
    pub v0: f64,
    pub du: f64,
    pub dv: f64,
    pub nu: usize,
    pub nv: usize,
    pub data: Vec<Rgb>,
}

impl NodeGrid {
    /// A grid covering `[lo, hi]` with spacing at most `step`.
    pub(crate) fn covering(lo: DVec2, hi: DVec2, step: f64) -> NodeGrid {
        let nu = ((hi.x - lo.x) / step).ceil().max(1.0) as usize + 1;
        let nv = ((hi.y - lo.y) / step).ceil().max(1.0) as usize + 1;
        NodeGrid {
            u0: lo.x,
            v0: lo.y,
            du: (hi.x - lo.x) / (nu - 1) as f64,
            dv: (hi.y - lo.y) / (nv - 1) as f64,
            nu,
            nv,
            data: vec![Rgb::ZERO; nu * nv],
        }
    }

    /// Fills every node with `f(u, v)` (in parallel over rows of nodes).
    pub(crate) fn fill(&mut self, f: impl Fn(DVec2) -> Rgb + Sync) {
        let (u0, v0, du, dv) = (self.u0, self.v0, self.du, self.dv);
        self.data
            .par_chunks_mut(self.nu)
            .enumerate()
            .for_each(|(j, row)| {
                for (i, v) in row.iter_mut().enumerate() {
                    *v = f(DVec2::new(u0 + i as f64 * du, v0 + j as f64 * dv));
                }
            });
    }

    /// Bilinear interpolation (clamped to the grid).
    #[inline]
    pub fn sample(&self, u: f64, v: f64) -> Rgb {
        let x = ((u - self.u0) / self.du).clamp(0.0, (self.nu - 1) as f64);
        let y = ((v - self.v0) / self.dv).clamp(0.0, (self.nv - 1) as f64);
        let (i, j) = ((x as usize).min(self.nu - 2), (y as usize).min(self.nv - 2));
        let (fx, fy) = ((x - i as f64) as f32, (y - j as f64) as f32);
        let k = j * self.nu + i;
        let a = self.data[k] * (1.0 - fx) + self.data[k + 1] * fx;
        let b = self.data[k + self.nu] * (1.0 - fx) + self.data[k + self.nu + 1] * fx;
        a * (1.0 - fy) + b * fy
    }
}

/// Irradiance maps of all surfaces.
pub struct Lightmaps {
    pub floor: NodeGrid,
    pub ceiling: NodeGrid,
    pub walls: Vec<NodeGrid>,
    /// One map per object of the scene ([`crate::objects::light_maps`]).
    pub objects: Vec<crate::objects::ObjectLight>,
}

/// Moves a floor/ceiling node to a point strictly inside the polygon (nodes outside an
/// L-shaped room's notch or exactly on a wall are evaluated just inside it).
fn interior_xy(scene: &SceneDesc, q: DVec2) -> DVec2 {
    let eps = 1e-3;
    if scene.inside_xy(q.x, q.y) && scene.wall_clearance(q.x, q.y) >= eps {
        return q;
    }
    let mut best = q;
    let mut bd = f64::INFINITY;
    for w in &scene.walls {
        let s = (q - w.a).dot(w.t).clamp(eps, w.len - eps);
        let c = w.a + w.t * s + w.n * eps;
        let d = (c - q).length();
        if d < bd && scene.inside_xy(c.x, c.y) {
            bd = d;
            best = c;
        }
    }
    best
}

/// Builds the light maps: direct irradiance every `fine` metres, indirect every `coarse`.
pub fn build(scene: &SceneDesc, rad: &Radiosity, fine: f64, coarse: f64) -> Lightmaps {
    let eps = 1e-3;
    let h = scene.height;
    let planar = |z: f64, n: DVec3| {
        let (lo, hi) = (scene.bbox_min, scene.bbox_max);
        let mut ind = NodeGrid::covering(lo, hi, coarse);
        ind.fill(|q| {
            let c = interior_xy(scene, q);
            rad.gather(scene, DVec3::new(c.x, c.y, z), n)
        });
        let mut g = NodeGrid::covering(lo, hi, fine);
        g.fill(|q| {
            let c = interior_xy(scene, q);
            scene.direct_ambient(DVec3::new(c.x, c.y, z), n) + ind.sample(q.x, q.y)
        });
        g
    };
    let floor = planar(eps, DVec3::Z);
    let ceiling = planar(h - eps, -DVec3::Z);
    let walls = scene
        .walls
        .iter()
        .map(|w| {
            let n = w.normal3();
            let lo = DVec2::new(0.0, 0.0);
            let hi = DVec2::new(w.len, h);
            let at =
                |q: DVec2| w.point(q.x.clamp(eps, w.len - eps), q.y.clamp(eps, h - eps)) + n * eps;
            let mut ind = NodeGrid::covering(lo, hi, coarse);
            ind.fill(|q| rad.gather(scene, at(q), n));
            let mut g = NodeGrid::covering(lo, hi, fine);
            g.fill(|q| scene.direct_ambient(at(q), n) + ind.sample(q.x, q.y));
            g
        })
        .collect();
    Lightmaps {
        floor,
        ceiling,
        walls,
        objects: crate::objects::light_maps(scene, rad, 2.0 * fine),
    }
}
