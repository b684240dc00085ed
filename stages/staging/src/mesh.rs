//! Inserted objects: OBJ meshes (loaded with `tobj`) placed on the floor per their
//! [`ObjectEdit`], in the camera frame with camera height 1, and a compressed wide BVH
//! (`obvhs`) over all their triangles for closest-hit and any-hit ray queries.

use crate::edit::{ObjectEdit, UpAxis};
use crate::error::StagingError;
use glam::Vec3A;
use obvhs::cwbvh::builder::build_cwbvh_from_tris;
use obvhs::cwbvh::CwBvh;
use obvhs::ray::{Ray, RayHit};
use obvhs::triangle::Triangle;
use obvhs::BvhBuildParams;
use std::time::Duration;

/// All inserted triangles with their BVH.
pub struct Mesh {
    /// Triangles in BVH order.
    tris: Vec<Triangle>,
    /// Unit geometric normal of each triangle (BVH order).
    pub normals: Vec<Vec3A>,
    /// Linear albedo of each triangle (BVH order).
    pub albedo: Vec<Vec3A>,
    bvh: CwBvh,
    /// Bounding sphere of everything (centre, radius).
    pub center: Vec3A,
    pub radius: f32,
}

/// A mesh hit.
#[derive(Clone, Copy, Debug)]
pub struct MeshHit {
    pub t: f32,
    pub tri: usize,
}

/// Loads an OBJ file's triangles (positions only, every model in the file).
pub fn load_obj(path: &std::path::Path) -> Result<Vec<[Vec3A; 3]>, StagingError> {
    let opts = tobj::LoadOptions {
        triangulate: true,
        single_index: true,
        ..Default::default()
    };
    let (models, _) = tobj::load_obj(path, &opts).map_err(|e| StagingError::Mesh {
        path: path.display().to_string(),
        detail: e.to_string(),
    })?;
    let mut tris = Vec::new();
    for m in &models {
        let pos = &m.mesh.positions;
        let at = |i: u32| -> Option<Vec3A> {
            let i = i as usize * 3;
            Some(Vec3A::new(*pos.get(i)?, *pos.get(i + 1)?, *pos.get(i + 2)?))
        };
        for f in m.mesh.indices.chunks_exact(3) {
            match (at(f[0]), at(f[1]), at(f[2])) {
                (Some(a), Some(b), Some(c)) if a.is_finite() && b.is_finite() && c.is_finite() => {
                    tris.push([a, b, c])
                }
                _ => {
                    return Err(StagingError::Mesh {
                        path: path.display().to_string(),
                        detail: "a face indexes a missing or non-finite vertex".into(),
                    })
                }
            }
        }
    }
    if tris.is_empty() {
        return Err(StagingError::Mesh {
            path: path.display().to_string(),
            detail: "no triangles".into(),
        });
    }
    Ok(tris)
}

/// Places an object's triangles: up axis to +Z, scaled, turned about Z around its
/// bounding-box centre, centred at `position`, lowest point on the floor `z = -1`.
pub fn place(tris: &[[Vec3A; 3]], obj: &ObjectEdit) -> Vec<[Vec3A; 3]> {
    let up = |v: Vec3A| match obj.up_axis {
        UpAxis::Y => Vec3A::new(v.x, -v.z, v.y),
        UpAxis::Z => v,
    };
    let mut lo = Vec3A::splat(f32::INFINITY);
    let mut hi = Vec3A::splat(f32::NEG_INFINITY);
    for t in tris {
        for v in t {
            let u = up(*v);
            lo = lo.min(u);
            hi = hi.max(u);
        }
    }
    let c = (lo + hi) * 0.5;
    let (s, r) = (obj.scale, obj.rotation_deg.to_radians());
    let (sn, cs) = r.sin_cos();
    let map = |v: Vec3A| {
        let u = (up(v) - Vec3A::new(c.x, c.y, lo.z)) * s;
        Vec3A::new(
            cs * u.x - sn * u.y + obj.position[0],
            sn * u.x + cs * u.y + obj.position[1],
            u.z - 1.0,
        )
    };
    tris.iter()
        .map(|t| [map(t[0]), map(t[1]), map(t[2])])
        .collect()
}

impl Mesh {
    /// Loads and places every object and builds one BVH over them.
    pub fn from_objects(objects: &[ObjectEdit]) -> Result<Mesh, StagingError> {
        let mut all = Vec::new();
        let mut alb = Vec::new();
        for o in objects {
            o.validate()?;
            let placed = place(&load_obj(&o.mesh)?, o);
            alb.extend(std::iter::repeat_n(Vec3A::from(o.albedo), placed.len()));
            all.extend(placed);
        }
        Mesh::new(all, alb)
    }

    /// A BVH over placed triangles with per-triangle albedo.
    pub fn new(tris: Vec<[Vec3A; 3]>, albedo: Vec<Vec3A>) -> Result<Mesh, StagingError> {
        if tris.is_empty() || tris.len() != albedo.len() {
            return Err(StagingError::Edit("no triangles to insert".into()));
        }
        let prims: Vec<Triangle> = tris
            .iter()
            .map(|t| Triangle {
                v0: t[0],
                v1: t[1],
                v2: t[2],
            })
            .collect();
        let bvh = build_cwbvh_from_tris(
            &prims,
            BvhBuildParams::medium_build(),
            &mut Duration::default(),
        );
        // Reorder the primitives into BVH order so that hits index them directly.
        let order: Vec<usize> = bvh.primitive_indices.iter().map(|&i| i as usize).collect();
        let tris_o: Vec<Triangle> = order.iter().map(|&i| prims[i]).collect();
        let normals = tris_o.iter().map(|t| t.compute_normal()).collect();
        let albedo = order.iter().map(|&i| albedo[i]).collect();
        let mut lo = Vec3A::splat(f32::INFINITY);
        let mut hi = Vec3A::splat(f32::NEG_INFINITY);
        for t in &tris_o {
            for v in [t.v0, t.v1, t.v2] {
                lo = lo.min(v);
                hi = hi.max(v);
            }
        }
        let center = (lo + hi) * 0.5;
        let radius = tris_o
            .iter()
            .flat_map(|t| [t.v0, t.v1, t.v2])
            .map(|v| (v - center).length())
            .fold(0.0, f32::max)
            * 1.001;
        Ok(Mesh {
            tris: tris_o,
            normals,
            albedo,
            bvh,
            center,
            radius,
        })
    }

    /// Number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.tris.len()
    }

    /// Whether the ray `o + t d` (unit `d`) can meet the bounding sphere within `tmax`.
    #[inline]
    pub fn may_hit(&self, o: Vec3A, d: Vec3A, tmax: f32) -> bool {
        let oc = self.center - o;
        let b = oc.dot(d);
        let c = oc.length_squared() - self.radius * self.radius;
        if c <= 0.0 {
            return true;
        }
        if b <= 0.0 {
            return false;
        }
        let disc = b * b - c;
        disc >= 0.0 && b - disc.sqrt() < tmax
    }

    /// Closest hit of the ray `o + t d`, `t` in `(1e-4, tmax)`.
    pub fn hit(&self, o: Vec3A, d: Vec3A, tmax: f32) -> Option<MeshHit> {
        if !self.may_hit(o, d, tmax) {
            return None;
        }
        let ray = Ray::new(o, d, 1e-4, tmax);
        let mut hit = RayHit::none();
        if self
            .bvh
            .ray_traverse(ray, &mut hit, |r, id| self.tris[id].intersect(r))
        {
            Some(MeshHit {
                t: hit.t,
                tri: hit.primitive_id as usize,
            })
        } else {
            None
        }
    }

    /// Whether anything blocks the ray before `tmax`.
    pub fn occluded(&self, o: Vec3A, d: Vec3A, tmax: f32) -> bool {
        if !self.may_hit(o, d, tmax) {
            return false;
        }
        let ray = Ray::new(o, d, 1e-4, tmax);
        !self
            .bvh
            .ray_traverse_miss(ray, |r, id| self.tris[id].intersect(r))
    }

    /// The normal of a hit triangle facing against the ray direction `d`.
    pub fn facing_normal(&self, tri: usize, d: Vec3A) -> Vec3A {
        let n = self.normals[tri];
        if n.dot(d) > 0.0 {
            -n
        } else {
            n
        }
    }
}

/// The meshes as the synthetic renderer's inserted geometry (ground truth of `eval
/// staging`), in the same camera frame.
impl pano_synth::edit::Occluder for Mesh {
    fn hit(
        &self,
        o: pano_synth::math::DVec3,
        d: pano_synth::math::DVec3,
        tmax: f64,
    ) -> Option<(f64, pano_synth::math::DVec3, pano_synth::scene::Rgb)> {
        let o = Vec3A::new(o.x as f32, o.y as f32, o.z as f32);
        let d = Vec3A::new(d.x as f32, d.y as f32, d.z as f32);
        let h = Mesh::hit(self, o, d, tmax.min(1e6) as f32)?;
        let n = self.facing_normal(h.tri, d);
        let a = self.albedo[h.tri];
        Some((
            h.t as f64,
            pano_synth::math::DVec3::new(n.x as f64, n.y as f64, n.z as f64),
            pano_synth::scene::Rgb::new(a.x, a.y, a.z),
        ))
    }

    fn bounds(&self) -> (pano_synth::math::DVec3, f64) {
        let c = self.center;
        (
            pano_synth::math::DVec3::new(c.x as f64, c.y as f64, c.z as f64),
            self.radius as f64,
        )
    }
}
