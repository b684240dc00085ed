//! The room of `layout.json` as ray-castable geometry, scaled to camera height 1 (floor
//! `z = -1`, camera at the origin): the floor and ceiling planes and one vertical wall per
//! polygon edge, with the panorama's pixel <-> point mapping of `CONVENTIONS.md`.

use crate::error::StagingError;
use glam::{Vec2, Vec3A};
use pano_core::geometry::{pixel_to_dir, Vec3};
use pano_core::layout::Layout;

/// Which surface a point lies on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Surface {
    Floor,
    Ceiling,
    Wall(usize),
}

/// A ray's first hit of the room.
#[derive(Clone, Copy, Debug)]
pub struct RoomHit {
    pub t: f32,
    pub p: Vec3A,
    /// Unit normal pointing into the room.
    pub n: Vec3A,
    pub surface: Surface,
}

#[derive(Clone, Debug)]
struct Wall {
    a: Vec2,
    t: Vec2,
    n: Vec2,
    len: f32,
}

/// The room's planes.
#[derive(Clone, Debug)]
pub struct Room {
    pub ceiling_z: f32,
    walls: Vec<Wall>,
}

/// `f32` triple to a vector.
pub fn v3(a: Vec3) -> Vec3A {
    Vec3A::new(a[0], a[1], a[2])
}

impl Room {
    /// The room of a layout, rescaled so that the camera height is 1.
    pub fn from_layout(l: &Layout) -> Result<Room, StagingError> {
        let s = l.camera_height;
        if !(s.is_finite() && s > 1e-3) {
            return Err(StagingError::Layout(format!("camera height {s}")));
        }
        let n = l.floor_polygon.len();
        if n < 3 {
            return Err(StagingError::Layout(format!(
                "floor polygon with {n} corners"
            )));
        }
        let ceiling_z = l.ceiling_z() / s;
        if !(ceiling_z.is_finite() && ceiling_z > 0.0) {
            return Err(StagingError::Layout(format!(
                "ceiling {} above the camera",
                ceiling_z
            )));
        }
        let ccw = l.signed_area() > 0.0;
        let mut walls = Vec::with_capacity(n);
        for k in 0..n {
            let (p, q) = (l.floor_polygon[k], l.floor_polygon[(k + 1) % n]);
            let a = Vec2::new(p[0], p[1]) / s;
            let b = Vec2::new(q[0], q[1]) / s;
            let d = b - a;
            let len = d.length();
            if !(len.is_finite() && len > 1e-6) {
                return Err(StagingError::Layout(format!("wall {k} has length {len}")));
            }
            let t = d / len;
            // The interior is on the left of a counter-clockwise polygon.
            let n = if ccw {
                Vec2::new(-t.y, t.x)
            } else {
                Vec2::new(t.y, -t.x)
            };
            walls.push(Wall { a, t, n, len });
        }
        Ok(Room { ceiling_z, walls })
    }

    /// Bounding box `(min, max)` of the floor polygon.
    pub fn bbox(&self) -> ([f32; 2], [f32; 2]) {
        let mut lo = [f32::INFINITY; 2];
        let mut hi = [f32::NEG_INFINITY; 2];
        for w in &self.walls {
            lo = [lo[0].min(w.a.x), lo[1].min(w.a.y)];
            hi = [hi[0].max(w.a.x), hi[1].max(w.a.y)];
        }
        (lo, hi)
    }

    /// Number of walls.
    pub fn wall_count(&self) -> usize {
        self.walls.len()
    }

    /// Wall coordinates `(u along the wall, z)` of a point.
    pub fn wall_uv(&self, k: usize, p: Vec3A) -> (f32, f32) {
        let w = &self.walls[k];
        ((Vec2::new(p.x, p.y) - w.a).dot(w.t), p.z)
    }

    /// Length of wall `k`.
    pub fn wall_len(&self, k: usize) -> f32 {
        self.walls[k].len
    }

    /// The point at wall coordinates `(u, z)` of wall `k` and its normal.
    pub fn wall_point(&self, k: usize, u: f32, z: f32) -> (Vec3A, Vec3A) {
        let w = &self.walls[k];
        let q = w.a + w.t * u;
        (Vec3A::new(q.x, q.y, z), Vec3A::new(w.n.x, w.n.y, 0.0))
    }

    /// First hit of the ray `o + t d` (t > `eps`) with the room's surfaces.
    pub fn hit(&self, o: Vec3A, d: Vec3A) -> Option<RoomHit> {
        let eps = 1e-4;
        let mut best: Option<(f32, Vec3A, Surface)> = None;
        if d.z < -1e-9 {
            let t = (-1.0 - o.z) / d.z;
            if t > eps {
                best = Some((t, Vec3A::Z, Surface::Floor));
            }
        } else if d.z > 1e-9 {
            let t = (self.ceiling_z - o.z) / d.z;
            if t > eps {
                best = Some((t, -Vec3A::Z, Surface::Ceiling));
            }
        }
        let o2 = Vec2::new(o.x, o.y);
        let d2 = Vec2::new(d.x, d.y);
        for (k, w) in self.walls.iter().enumerate() {
            let den = d2.dot(w.n);
            if den >= -1e-9 {
                continue; // parallel or leaving through the back of the wall
            }
            let t = (w.a - o2).dot(w.n) / den;
            if t <= eps || best.is_some_and(|b| t >= b.0) {
                continue;
            }
            let u = (o2 + d2 * t - w.a).dot(w.t);
            if u < -1e-4 || u > w.len + 1e-4 {
                continue;
            }
            best = Some((t, Vec3A::new(w.n.x, w.n.y, 0.0), Surface::Wall(k)));
        }
        best.map(|(t, n, surface)| RoomHit {
            t,
            p: o + d * t,
            n,
            surface,
        })
    }
}

/// Unit camera direction of pixel `(row, col)` of an `h x w` panorama.
pub fn pixel_dir(row: usize, col: usize, h: usize, w: usize) -> Vec3A {
    v3(pixel_to_dir(row, col, h, w))
}

/// Continuous pixel coordinates `(row, col)` of a camera direction (pixel centres at
/// `+0.5`), inverse of [`pixel_dir`].
pub fn dir_pixel(d: Vec3A, h: usize, w: usize) -> (f32, f32) {
    let d = d.normalize_or_zero();
    let theta = d.x.atan2(d.y);
    let phi = d.z.clamp(-1.0, 1.0).asin();
    let col = (theta + std::f32::consts::PI) / (2.0 * std::f32::consts::PI) * w as f32;
    let row = (std::f32::consts::FRAC_PI_2 - phi) / std::f32::consts::PI * h as f32;
    (row, col)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> Layout {
        Layout {
            camera_height: 1.5,
            ceiling_height: 2.7,
            floor_polygon: vec![[-3.0, -3.0], [3.0, -3.0], [3.0, 3.0], [-3.0, 3.0]],
            windows: vec![],
            doors: vec![],
            lamps: vec![],
            nadir_occluder_deg: None,
        }
    }

    #[test]
    fn rays_hit_the_planes_of_the_rescaled_room() {
        let r = Room::from_layout(&square()).unwrap();
        assert!((r.ceiling_z - 0.8).abs() < 1e-6);
        let down = r.hit(Vec3A::ZERO, Vec3A::new(0.0, 0.6, -0.8)).unwrap();
        assert_eq!(down.surface, Surface::Floor);
        assert!((down.p.z + 1.0).abs() < 1e-6 && (down.p.y - 0.75).abs() < 1e-5);
        let side = r.hit(Vec3A::ZERO, Vec3A::X).unwrap();
        assert!(matches!(side.surface, Surface::Wall(_)));
        assert!((side.t - 2.0).abs() < 1e-5 && (side.n.x + 1.0).abs() < 1e-6);
        let (row, col) = dir_pixel(pixel_dir(10, 300, 256, 512), 256, 512);
        assert!((row - 10.5).abs() < 1e-3 && (col - 300.5).abs() < 1e-3);
    }
}
