//! The room as the sun search sees it: the per-column wall polygon of
//! [`pano_core::room::RoomGeometry`] (camera height 1, floor `z = -1`), precomputed once, with
//! the ray casts the search and the masks need:
//! - [`RoomModel::project_into_room`]: from a wall point along `-s` (away from the sun) to the
//!   floor or the opposite wall;
//! - [`RoomModel::exit_to_sun`]: from a floor or wall point along `s` to the wall it leaves
//!   the room through;
//! - [`RoomModel::pixel_of`]: a 3D point back to its panorama pixel.
//!
//! The wall polygon has one vertex per column, at the column's azimuth and wall distance.
//! Walls are vertical; the polygon is star-shaped around the camera (it is built from what the
//! camera sees). Ray exits are found by a binary search over the columns the ray sweeps,
//! which is exact for convex rooms; in a concave room a ray that leaves and re-enters the
//! polygon may be placed on a later crossing.

use crate::fastmath;
use crate::wall_smoothing;
use pano_core::geometry::{self, Vec3};
use pano_core::room::RoomGeometry;

/// Smallest horizontal component of a sun direction (or its cosine with a wall normal) for
/// which light through a vertical window is considered to travel into the room.
const MIN_HORIZONTAL: f32 = 1e-3;

/// Largest relative change of a wall distance by straightening.
const MAX_STRAIGHTEN: f32 = 0.15;

/// Relative change of wall distance between neighbouring columns above which the polygon
/// edge between them is a depth jump, not a wall (a real wall changes by more only when
/// seen within 3 deg of edge-on at 512 columns).
const JUMP_RATIO: f32 = 0.25;

/// Precomputed wall polygon and per-column data of a panorama's room.
#[derive(Clone, Debug)]
pub struct RoomModel {
    pub height: usize,
    pub width: usize,
    /// Geometry the model was built from.
    pub room: RoomGeometry,
    /// Polygon vertex of each column: wall distance times the column's horizontal unit vector.
    vertex: Vec<[f32; 2]>,
    /// Horizontal outward normal (unit) of the wall at each column.
    normal: Vec<[f32; 2]>,
    /// Whether the edge from vertex `k` to `k + 1` is a depth jump (an occluding corner of
    /// a concave room seen edge-on) rather than a wall: a ray leaving through it enters
    /// space the camera does not see.
    jump: Vec<bool>,
}

/// Outcome of casting a ray from a floor or wall point toward the sun.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum SunRay {
    /// It leaves the room through the wall seen at this pixel index.
    Exit(usize),
    /// It leaves what the camera sees through a depth jump: unknown.
    Hidden,
    /// No ray: the point's wall faces away from the sun, or the sun is at the zenith.
    Blocked,
}

/// Per-direction constants of the ray casts: the sun direction and the continuous columns
/// of its horizontal direction and opposite (where rays toward and away from the sun head).
#[derive(Clone, Copy, Debug)]
pub(crate) struct SunColumns {
    pub s: Vec3,
    pub away_col: f32,
    pub toward_col: f32,
}

impl SunColumns {
    pub fn new(model: &RoomModel, s: Vec3) -> SunColumns {
        SunColumns {
            s,
            away_col: model.col_of(-s[0], -s[1]),
            toward_col: model.col_of(s[0], s[1]),
        }
    }
}

#[inline]
fn cross2(a: [f32; 2], b: [f32; 2]) -> f32 {
    a[0] * b[1] - a[1] * b[0]
}

#[inline]
fn sub2(a: [f32; 2], b: [f32; 2]) -> [f32; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

impl RoomModel {
    /// Builds the polygon from room geometry as it is.
    pub fn new(room: RoomGeometry) -> RoomModel {
        RoomModel::with_straightening(room, 0)
    }

    /// Builds the polygon, first straightening the wall distances over `k` neighbouring
    /// columns on each side ([`wall_smoothing::straighten`]; 0 = as they are).
    pub fn with_straightening(mut room: RoomGeometry, k: usize) -> RoomModel {
        let (h, w) = (room.height, room.width);
        if k > 0 {
            let theta: Vec<f32> = (0..w)
                .map(|j| geometry::col_to_azimuth(j as f32, w))
                .collect();
            room.wall_distance =
                wall_smoothing::straighten(&room.wall_distance, &theta, k, MAX_STRAIGHTEN);
        }
        let vertex: Vec<[f32; 2]> = (0..w)
            .map(|j| {
                let theta = geometry::col_to_azimuth(j as f32, w);
                let r = room.wall_distance[j];
                [r * theta.sin(), r * theta.cos()]
            })
            .collect();
        let normal = (0..w)
            .map(|j| {
                let prev = vertex[(j + w - 1) % w];
                let next = vertex[(j + 1) % w];
                let e = sub2(next, prev);
                let mut n = [e[1], -e[0]];
                if n[0] * vertex[j][0] + n[1] * vertex[j][1] < 0.0 {
                    n = [-n[0], -n[1]];
                }
                let len = (n[0] * n[0] + n[1] * n[1]).sqrt();
                if len > 0.0 {
                    [n[0] / len, n[1] / len]
                } else {
                    let l = (vertex[j][0].powi(2) + vertex[j][1].powi(2))
                        .sqrt()
                        .max(1e-6);
                    [vertex[j][0] / l, vertex[j][1] / l]
                }
            })
            .collect();
        let jump = (0..w)
            .map(|k| {
                let (a, b) = (room.wall_distance[k], room.wall_distance[(k + 1) % w]);
                (a - b).abs() > JUMP_RATIO * a.min(b)
            })
            .collect();
        RoomModel {
            height: h,
            width: w,
            room,
            vertex,
            normal,
            jump,
        }
    }

    /// Outward unit normal of the wall at column `col`.
    #[inline]
    pub fn wall_normal(&self, col: usize) -> [f32; 2] {
        self.normal[col]
    }

    /// 3D point of pixel `(row, col)` on the wall of its column.
    #[inline]
    pub fn wall_point(&self, row: usize, col: usize) -> Vec3 {
        self.room.wall_point(row, col)
    }

    /// The 3D point of pixel `(row, col)`: on the floor plane for a floor pixel (`None` when
    /// its ray does not point down), else on the wall of its column together with that
    /// wall's outward normal.
    #[inline]
    pub fn surface_point(
        &self,
        row: usize,
        col: usize,
        floor: bool,
    ) -> Option<(Vec3, Option<[f32; 2]>)> {
        if floor {
            self.room.floor_point(row, col).map(|q| (q, None))
        } else {
            Some((self.wall_point(row, col), Some(self.wall_normal(col))))
        }
    }

    /// Continuous column coordinate (pixel centres at integers) of a horizontal position,
    /// in `[-0.5, width - 0.5)`.
    #[inline]
    pub(crate) fn col_of(&self, x: f32, y: f32) -> f32 {
        let w = self.width as f32;
        let c = geometry::azimuth_to_col(fastmath::atan2(x, y), self.width);
        if c < -0.5 {
            c + w
        } else if c >= w - 0.5 {
            c - w
        } else {
            c
        }
    }

    #[inline]
    fn wrap(&self, k: isize) -> usize {
        k.rem_euclid(self.width as isize) as usize
    }

    /// Panorama pixel index (`row * width + col`) of a 3D point seen from the camera.
    #[inline]
    pub fn pixel_of(&self, p: Vec3) -> usize {
        self.pixel_with_col(p, self.col_of(p[0], p[1]))
    }

    /// [`RoomModel::pixel_of`] with the point's continuous column already known.
    #[inline]
    fn pixel_with_col(&self, p: Vec3, c: f32) -> usize {
        let rho = (p[0] * p[0] + p[1] * p[1]).sqrt();
        let phi = fastmath::atan2(p[2], rho);
        let r = geometry::elevation_to_row(phi, self.height);
        let ri = (r + 0.5).floor().clamp(0.0, self.height as f32 - 1.0) as usize;
        let ci = self.wrap((c + 0.5).floor() as isize);
        ri * self.width + ci
    }

    /// Whether a horizontal position lies inside the wall polygon (on the camera's side of
    /// the polygon edge at its azimuth).
    #[inline]
    pub fn inside(&self, x: f32, y: f32) -> bool {
        self.inside_with_col(x, y, self.col_of(x, y))
    }

    #[inline]
    fn inside_with_col(&self, x: f32, y: f32, c: f32) -> bool {
        let a = c.floor() as isize;
        let va = self.vertex[self.wrap(a)];
        let vb = self.vertex[self.wrap(a + 1)];
        let e = sub2(vb, va);
        // The camera (origin) is inside; compare sides of the edge line.
        let side_p = cross2(e, sub2([x, y], va));
        let side_o = cross2(e, [-va[0], -va[1]]);
        side_p * side_o > 0.0
    }

    /// Radius of the wall polygon along the horizontal direction `d` (need not be unit).
    fn radius_along(&self, d: [f32; 2]) -> f32 {
        let c = self.col_of(d[0], d[1]);
        let a = c.floor() as isize;
        let va = self.vertex[self.wrap(a)];
        let vb = self.vertex[self.wrap(a + 1)];
        let e = sub2(vb, va);
        let len = (d[0] * d[0] + d[1] * d[1]).sqrt().max(1e-12);
        let u = [d[0] / len, d[1] / len];
        // va + lambda e = rho u  =>  rho = cross(va, e) / cross(u, e)
        let den = cross2(u, e);
        if den.abs() < 1e-12 {
            return (va[0] * va[0] + va[1] * va[1]).sqrt();
        }
        cross2(va, e) / den
    }

    /// Parameter `t > 0` at which the horizontal ray `q + t d` (from a point inside the
    /// polygon or on its boundary) leaves the wall polygon.
    pub fn exit_2d(&self, q: [f32; 2], d: [f32; 2]) -> Option<f32> {
        self.exit_2d_cols(q, d, self.col_of(q[0], q[1]), self.col_of(d[0], d[1]))
            .map(|(t, _)| t)
    }

    /// [`RoomModel::exit_2d`] with the continuous columns of `q` and of the direction `d`
    /// already known (they are per-sample and per-direction constants in the search), and
    /// whether the exit edge is a depth jump.
    #[inline]
    fn exit_2d_cols(&self, q: [f32; 2], d: [f32; 2], cq: f32, cinf: f32) -> Option<(f32, bool)> {
        let w = self.width;
        let dn2 = d[0] * d[0] + d[1] * d[1];
        if dn2 < 1e-12 {
            return None;
        }
        let qn = (q[0] * q[0] + q[1] * q[1]).sqrt();
        let cr = cross2(q, d);
        if qn < 1e-6 || cr.abs() <= 1e-6 * qn * dn2.sqrt() {
            // Radial ray: it leaves along its own direction, at the polygon radius there.
            let rho = self.radius_along(d);
            let dl = dn2.sqrt();
            let e = [rho * d[0] / dl, rho * d[1] / dl];
            let t = ((e[0] - q[0]) * d[0] + (e[1] - q[1]) * d[1]) / dn2;
            return (t > 0.0).then_some((t, false));
        }
        // Azimuth (atan2(x, y)) grows along the ray when cross(q, d) < 0.
        let dir: isize = if cr < 0.0 { 1 } else { -1 };
        let wf = w as f32;
        let first: isize = if dir > 0 {
            (cq + 1e-3).floor() as isize + 1
        } else {
            (cq - 1e-3).ceil() as isize - 1
        };
        let span = if dir > 0 {
            (cinf - cq).rem_euclid(wf)
        } else {
            (cq - cinf).rem_euclid(wf)
        };
        let dist_first = if dir > 0 {
            first as f32 - cq
        } else {
            cq - first as f32
        };
        let n = span - dist_first;
        let count = if n > 0.0 { n.ceil() as usize } else { 0 };
        // A vertex the ray has not yet passed at its azimuth lies beyond the ray's line, on
        // the far side from the camera; the first vertex that does not marks the exit edge.
        let inside_at = |i: usize| -> bool {
            let v = self.vertex[self.wrap(first + i as isize * dir)];
            cross2(d, sub2(v, q)) * cr < 0.0
        };
        let (mut lo, mut hi) = (0usize, count);
        while lo < hi {
            let mid = (lo + hi) / 2;
            if inside_at(mid) {
                lo = mid + 1;
            } else {
                hi = mid;
            }
        }
        let a = first + (lo as isize - 1) * dir;
        let va = self.vertex[self.wrap(a)];
        let vb = self.vertex[self.wrap(a + dir)];
        let e = sub2(vb, va);
        let den = cross2(d, e);
        if den.abs() < 1e-12 {
            return None;
        }
        let t = cross2(sub2(va, q), e) / den;
        let edge = if dir > 0 { a } else { a - 1 };
        Some((t.max(0.0), self.jump[self.wrap(edge)]))
    }

    /// Where the ray from wall point `p` (with outward wall normal `n`) travelling away from
    /// the sun (`p - t s`, `s` toward the sun, `s_z > 0`) meets the room: the floor, or with
    /// `walls` the wall it reaches first. `None` when the sun is behind the wall of `p`, the
    /// ray misses, or (without `walls`) it reaches a wall first.
    pub fn project_into_room(&self, p: Vec3, n: [f32; 2], s: Vec3, walls: bool) -> Option<Vec3> {
        let sc = SunColumns::new(self, s);
        self.project_hit(p, n, self.col_of(p[0], p[1]), &sc, walls)
            .map(|(h, _)| h)
    }

    /// [`RoomModel::project_into_room`] giving the pixel index of the hit; `col_p` is the
    /// continuous column of `p`.
    #[inline]
    pub(crate) fn project_pixel(
        &self,
        p: Vec3,
        n: [f32; 2],
        col_p: f32,
        sc: &SunColumns,
        walls: bool,
    ) -> Option<usize> {
        self.project_hit(p, n, col_p, sc, walls)
            .map(|(h, c)| self.pixel_with_col(h, c))
    }

    /// The hit point and its continuous column.
    #[inline]
    fn project_hit(
        &self,
        p: Vec3,
        n: [f32; 2],
        col_p: f32,
        sc: &SunColumns,
        walls: bool,
    ) -> Option<(Vec3, f32)> {
        let s = sc.s;
        if s[0] * n[0] + s[1] * n[1] <= MIN_HORIZONTAL || s[2] <= 0.0 || p[2] <= -1.0 {
            return None;
        }
        let tf = (p[2] + 1.0) / s[2];
        let f = [p[0] - tf * s[0], p[1] - tf * s[1], -1.0];
        let cf = self.col_of(f[0], f[1]);
        if self.inside_with_col(f[0], f[1], cf) {
            return Some((f, cf));
        }
        if !walls {
            return None;
        }
        let (t, hidden) = self.exit_2d_cols([p[0], p[1]], [-s[0], -s[1]], col_p, sc.away_col)?;
        if hidden {
            // The light travels into space the camera does not see.
            return None;
        }
        let t = t.min(tf);
        let h = [p[0] - t * s[0], p[1] - t * s[1], p[2] - t * s[2]];
        Some((h, self.col_of(h[0], h[1])))
    }

    /// The point where the ray `q + t s` from a floor or wall point toward the sun leaves the
    /// room through a wall. `wall_normal` is the outward normal for a wall point (`None` for
    /// a floor point): a wall facing away from the sun gets no ray. `None` also when the ray
    /// leaves what the camera sees through a depth jump.
    pub fn exit_to_sun(&self, q: Vec3, wall_normal: Option<[f32; 2]>, s: Vec3) -> Option<Vec3> {
        let sc = SunColumns::new(self, s);
        match self.exit_to_sun_hit(q, wall_normal, self.col_of(q[0], q[1]), &sc) {
            Ok((e, _)) => Some(e),
            Err(_) => None,
        }
    }

    /// [`RoomModel::exit_to_sun`] as a [`SunRay`]; `col_q` is the continuous column of `q`.
    #[inline]
    pub(crate) fn sun_ray(
        &self,
        q: Vec3,
        wall_normal: Option<[f32; 2]>,
        col_q: f32,
        sc: &SunColumns,
    ) -> SunRay {
        match self.exit_to_sun_hit(q, wall_normal, col_q, sc) {
            Ok((e, c)) => SunRay::Exit(self.pixel_with_col(e, c)),
            Err(r) => r,
        }
    }

    #[inline]
    fn exit_to_sun_hit(
        &self,
        q: Vec3,
        wall_normal: Option<[f32; 2]>,
        col_q: f32,
        sc: &SunColumns,
    ) -> Result<(Vec3, f32), SunRay> {
        let s = sc.s;
        if let Some(n) = wall_normal {
            if s[0] * n[0] + s[1] * n[1] >= -MIN_HORIZONTAL {
                return Err(SunRay::Blocked);
            }
        }
        if s[0] * s[0] + s[1] * s[1] < MIN_HORIZONTAL * MIN_HORIZONTAL {
            return Err(SunRay::Blocked);
        }
        let Some((t, hidden)) = self.exit_2d_cols([q[0], q[1]], [s[0], s[1]], col_q, sc.toward_col)
        else {
            return Err(SunRay::Blocked);
        };
        if hidden {
            return Err(SunRay::Hidden);
        }
        let e = [q[0] + t * s[0], q[1] + t * s[1], q[2] + t * s[2]];
        Ok((e, self.col_of(e[0], e[1])))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::box_scene::BoxScene;

    fn model() -> (RoomModel, BoxScene) {
        let scene = BoxScene::example();
        let sem = scene.render_semantic(256);
        let room = RoomGeometry::from_semantic(&sem).expect("floor");
        (RoomModel::new(room), scene)
    }

    #[test]
    fn ray_exits_match_the_analytic_box() {
        let (m, scene) = model();
        let (mut worst_on_wall, mut worst_point) = (0.0f32, 0.0f32);
        for k in 0..400 {
            let a = k as f32 * 0.731;
            let q = [
                0.9 * scene.half_x * (k as f32 * 0.37).sin(),
                0.9 * scene.half_y * (k as f32 * 0.53).cos(),
            ];
            let d = [a.sin(), a.cos()];
            let t = m.exit_2d(q, d).expect("exit");
            let p = [q[0] + t * d[0], q[1] + t * d[1]];
            // The exit lies on the box outline (wall distances come from pixel boundaries,
            // half a pixel of elevation: about 1-2 % at these distances).
            let on_wall = (p[0].abs() / scene.half_x).max(p[1].abs() / scene.half_y);
            worst_on_wall = worst_on_wall.max((on_wall - 1.0).abs());
            // Away from grazing incidence it is the right point.
            let truth = scene.exit_t_2d(q, d);
            let pt = [q[0] + truth * d[0], q[1] + truth * d[1]];
            let normal_cos = if (pt[0].abs() - scene.half_x).abs() < 1e-4 {
                d[0].abs()
            } else {
                d[1].abs()
            };
            if normal_cos > 0.5 {
                let err = ((p[0] - pt[0]).powi(2) + (p[1] - pt[1]).powi(2)).sqrt();
                worst_point = worst_point.max(err / (pt[0] * pt[0] + pt[1] * pt[1]).sqrt());
            }
        }
        assert!(
            worst_on_wall < 0.025,
            "exit off the wall by {worst_on_wall}"
        );
        assert!(worst_point < 0.03, "exit point error {worst_point}");
    }

    #[test]
    fn inside_test_agrees_with_the_box() {
        let (m, scene) = model();
        let mut wrong = 0;
        let mut total = 0;
        for i in -40..=40 {
            for j in -40..=40 {
                let x = i as f32 / 40.0 * scene.half_x * 1.3;
                let y = j as f32 / 40.0 * scene.half_y * 1.3;
                let truth = x.abs() < scene.half_x && y.abs() < scene.half_y;
                // Skip a band around the walls where pixel quantisation decides.
                let margin = (x.abs() - scene.half_x)
                    .abs()
                    .min((y.abs() - scene.half_y).abs());
                if margin < 0.1 * scene.half_x.max(scene.half_y) {
                    continue;
                }
                total += 1;
                if m.inside(x, y) != truth {
                    wrong += 1;
                }
            }
        }
        assert_eq!(wrong, 0, "{wrong} of {total} wrong");
    }

    #[test]
    fn pixel_of_inverts_pixel_directions() {
        let (m, _) = model();
        for &(r, c) in &[(3usize, 0usize), (64, 128), (100, 255), (127, 17)] {
            let d = geometry::pixel_to_dir(r, c, m.height, m.width);
            let p = geometry::scale(d, 2.7);
            assert_eq!(m.pixel_of(p), r * m.width + c);
        }
    }

    #[test]
    fn sun_behind_the_wall_projects_nothing() {
        let (m, _) = model();
        // A wall point in the centre column (+Y wall), sun in front of it (inside the room).
        let col = m.width / 2;
        let p = m.wall_point(m.height / 2 - 5, col);
        let n = m.wall_normal(col);
        let s_inside = geometry::report_angles_to_dir(30.0, 180.0);
        assert!(m.project_into_room(p, n, s_inside, true).is_none());
        let s_outside = geometry::report_angles_to_dir(30.0, 0.0);
        let hit = m.project_into_room(p, n, s_outside, true).expect("hit");
        assert!(hit[1] < p[1]);
    }
}
