//! Box-shaped objects standing in the room (kitchen cabinets and counters, stairs, radiators,
//! vents, outlets, curtains, ceiling fans, pendant lamps): oriented boxes with a semantic
//! class, a surface pattern on their front face, ray intersection, exact blocking of the sun,
//! and small per-face light maps (direct + radiosity gather) for their shading.
//!
//! A box's local frame has `+x` along `yaw`, `+y` = `+x` turned 90° counter-clockwise, `+z`
//! up; its "front" is the local `+y` face (the generator turns it to face into the room).
//! Objects do not take part in the radiosity solve (they are small); they block the sun, so
//! the sunlight ground truth holds their shadows.

use crate::lightmap::NodeGrid;
use crate::math::{cos, sin, DVec2, DVec3};
use crate::noise::{fbm, line_coverage};
use crate::radiosity::Radiosity;
use crate::scene::{Rgb, SceneDesc};
use serde::Serialize;

/// The surface pattern of an object's front face (other faces are plain).
#[derive(Clone, Debug)]
pub enum Pattern {
    Plain,
    /// Cabinet doors of width `door` (grooves between them), an optional drawer row at the
    /// top of height `drawer`, and small dark handles.
    Cabinet {
        door: f64,
        drawer: f64,
    },
    /// Speckled stone (counter tops), applied on every face.
    Stone,
    /// Parallel fins or slats of period `pitch` (vertical when `vertical`).
    Fins {
        pitch: f64,
        vertical: bool,
    },
    /// A wall plate with two dark sockets.
    Outlet,
    /// Soft vertical folds of period `pitch` (curtains).
    Folds {
        pitch: f64,
    },
}

/// An oriented box.
#[derive(Clone, Debug)]
pub struct BoxObject {
    /// What it is (for `scene.json` and the layout's object list).
    pub kind: &'static str,
    pub center: DVec3,
    /// Half extents along the local axes.
    pub half: DVec3,
    /// Rotation about +Z (radians) of the local +x axis.
    pub yaw: f64,
    /// Semantic class id (`other`, or `lamp` for an emitting shade).
    pub class: u8,
    pub albedo: Rgb,
    pub pattern: Pattern,
    /// The face that carries the pattern (usually 2, the local +y face).
    pub front: u8,
    /// Radiance of every face of an emitting object (a lamp shade), if any.
    pub emission: Option<Rgb>,
    pub salt: u64,
}

/// The ground truth of one object, in the camera frame (`layout.json`'s `objects`).
#[derive(Clone, Debug, Serialize)]
pub struct ObjectTruth {
    pub kind: String,
    pub class: u8,
    pub center: [f32; 3],
    pub half: [f32; 3],
    /// Rotation of the local +x axis about +Z, degrees, in the camera frame.
    pub yaw_deg: f32,
}

impl BoxObject {
    /// Local unit axes `(x, y)` in the room frame (z is +Z).
    #[inline]
    pub fn axes(&self) -> (DVec3, DVec3) {
        let (s, c) = (sin(self.yaw), cos(self.yaw));
        (DVec3::new(c, s, 0.0), DVec3::new(-s, c, 0.0))
    }

    /// A room-frame point in local coordinates.
    #[inline]
    pub fn to_local(&self, p: DVec3) -> DVec3 {
        let (ax, ay) = self.axes();
        let q = p - self.center;
        DVec3::new(q.dot(ax), q.dot(ay), q.z)
    }

    /// Outward unit normal of face `f` (0 +x, 1 -x, 2 +y, 3 -y, 4 +z, 5 -z).
    pub fn face_normal(&self, f: u8) -> DVec3 {
        let (ax, ay) = self.axes();
        match f {
            0 => ax,
            1 => -ax,
            2 => ay,
            3 => -ay,
            4 => DVec3::Z,
            _ => -DVec3::Z,
        }
    }

    /// The two in-face coordinates of a local point on face `f`, and their half ranges.
    #[inline]
    fn face_coords(&self, f: u8, l: DVec3) -> (DVec2, DVec2) {
        let h = self.half;
        match f {
            0 | 1 => (DVec2::new(l.y, l.z), DVec2::new(h.y, h.z)),
            2 | 3 => (DVec2::new(l.x, l.z), DVec2::new(h.x, h.z)),
            _ => (DVec2::new(l.x, l.y), DVec2::new(h.x, h.y)),
        }
    }

    /// The room-frame point of face `f` at in-face coordinates `uv`.
    fn face_point(&self, f: u8, uv: DVec2) -> DVec3 {
        let h = self.half;
        let l = match f {
            0 => DVec3::new(h.x, uv.x, uv.y),
            1 => DVec3::new(-h.x, uv.x, uv.y),
            2 => DVec3::new(uv.x, h.y, uv.y),
            3 => DVec3::new(uv.x, -h.y, uv.y),
            4 => DVec3::new(uv.x, uv.y, h.z),
            _ => DVec3::new(uv.x, uv.y, -h.z),
        };
        let (ax, ay) = self.axes();
        self.center + ax * l.x + ay * l.y + DVec3::Z * l.z
    }

    /// Entry distance and face of the ray `o + t d` (`t > 1e-9`), slab method in the local
    /// frame; `None` when it misses or starts inside.
    pub fn intersect(&self, o: DVec3, d: DVec3) -> Option<(f64, u8)> {
        let (ax, ay) = self.axes();
        let q = o - self.center;
        let lo = [q.dot(ax), q.dot(ay), q.z];
        let ld = [d.dot(ax), d.dot(ay), d.z];
        let h = [self.half.x, self.half.y, self.half.z];
        let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
        let mut face = 0u8;
        for k in 0..3 {
            if ld[k].abs() < 1e-14 {
                if lo[k].abs() > h[k] {
                    return None;
                }
                continue;
            }
            let inv = 1.0 / ld[k];
            let (mut ta, mut tb) = ((-h[k] - lo[k]) * inv, (h[k] - lo[k]) * inv);
            // Entering through the face on the side the ray comes from.
            let mut f = 2 * k as u8 + 1;
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
                f = 2 * k as u8;
            }
            if ta > t0 {
                t0 = ta;
                face = f;
            }
            t1 = t1.min(tb);
            if t0 > t1 {
                return None;
            }
        }
        (t0 > 1e-9).then_some((t0, face))
    }

    /// Albedo at local point `l` of face `f` for a pixel footprint `fw` (metres).
    pub fn albedo_at(&self, f: u8, l: DVec3, fw: f64) -> Rgb {
        let (uv, hr) = self.face_coords(f, l);
        let base = self.albedo;
        match self.pattern {
            Pattern::Stone => {
                let n = fbm(uv.x * 9.0, uv.y * 9.0, self.salt, 4, fw * 9.0);
                let s = fbm(uv.x * 80.0, uv.y * 80.0, self.salt ^ 0x5, 2, fw * 80.0);
                base * (1.0 + 0.25 * n + 0.15 * s) as f32
            }
            _ if f != self.front => base,
            Pattern::Plain => base,
            Pattern::Cabinet { door, drawer } => {
                let a = uv.x + hr.x; // 0 .. width from the left end
                let b = hr.y - uv.y; // 0 .. height from the top
                let n = ((2.0 * hr.x) / door).round().max(1.0);
                let dw = 2.0 * hr.x / n;
                let fa = a - (a / dw).floor() * dw;
                let groove_v = line_coverage(fa.min(dw - fa), 0.006, fw);
                let groove_h = if drawer > 0.0 {
                    line_coverage((b - drawer).abs(), 0.006, fw)
                } else {
                    0.0
                };
                // Handles: short bars near the top of each door, and centred on drawers.
                let handle = if drawer > 0.0 && b < drawer {
                    (fa - 0.5 * dw).abs() < 0.06 && (b - 0.5 * drawer).abs() < 0.008
                } else {
                    let hx = if (a / dw).floor() as i64 % 2 == 0 {
                        dw - 0.05
                    } else {
                        0.05
                    };
                    (fa - hx).abs() < 0.008 && (b - drawer - 0.12).abs() < 0.05
                };
                let g = (groove_v + groove_h - groove_v * groove_h) as f32;
                if handle {
                    Rgb::splat(0.08)
                } else {
                    base * (1.0 - 0.7 * g)
                }
            }
            Pattern::Fins { pitch, vertical } => {
                let x = if vertical { uv.x } else { uv.y };
                let t = (x / pitch).fract().abs();
                // Box-filter toward the mean when a fin is below the footprint.
                let blur = crate::math::smoothstep(0.3, 1.0, fw / pitch) as f32;
                let stripe = if t < 0.5 { 1.0 } else { 0.55 };
                base * (stripe * (1.0 - blur) + 0.775 * blur)
            }
            Pattern::Outlet => {
                let socket = |c: f64| (uv.x).abs() < 0.006 && (uv.y - c).abs() < 0.01;
                if socket(0.025) || socket(-0.025) {
                    Rgb::splat(0.05)
                } else {
                    base
                }
            }
            Pattern::Folds { pitch } => {
                let c = cos(uv.x / pitch * 2.0 * crate::math::PI);
                base * (0.72 + 0.28 * c) as f32
            }
        }
    }

    /// The camera-frame ground truth of this object.
    pub fn truth(&self, scene: &SceneDesc) -> ObjectTruth {
        let c = scene.to_camera(self.center);
        let mut yaw = (self.yaw - scene.yaw).to_degrees() % 360.0;
        if yaw < 0.0 {
            yaw += 360.0;
        }
        ObjectTruth {
            kind: self.kind.to_string(),
            class: self.class,
            center: [c.x as f32, c.y as f32, c.z as f32],
            half: [self.half.x as f32, self.half.y as f32, self.half.z as f32],
            yaw_deg: yaw as f32,
        }
    }

    /// The faces of an emitting object as polygons with outward normals (for the lights),
    /// all but the top.
    pub fn emitting_faces(&self) -> Vec<(Vec<DVec3>, DVec3)> {
        (0..6u8)
            .filter(|&f| f != 4)
            .map(|f| {
                let (_, hr) = self.face_coords(f, DVec3::ZERO);
                let n = self.face_normal(f);
                let mut poly: Vec<DVec3> = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
                    .iter()
                    .map(|&(a, b)| self.face_point(f, DVec2::new(a * hr.x, b * hr.y)))
                    .collect();
                // Counter-clockwise seen from outside.
                let e = (poly[1] - poly[0]).cross(poly[2] - poly[1]);
                if e.dot(n) < 0.0 {
                    poly.reverse();
                }
                (poly, n)
            })
            .collect()
    }
}

/// Light maps of one object: one node grid per face over its in-face coordinates.
#[derive(Clone, Debug)]
pub struct ObjectLight {
    pub faces: Vec<NodeGrid>,
}

impl ObjectLight {
    /// Irradiance (all but the direct sun) at local point `l` of face `f`.
    pub fn sample(&self, obj: &BoxObject, f: u8, l: DVec3) -> Rgb {
        let (uv, _) = obj.face_coords(f, l);
        self.faces[f as usize].sample(uv.x, uv.y)
    }
}

/// Builds the light maps of every object: direct light and the radiosity gather at nodes
/// about `step` metres apart (at least 2 x 2 per face).
pub fn light_maps(scene: &SceneDesc, rad: &Radiosity, step: f64) -> Vec<ObjectLight> {
    scene
        .objects
        .iter()
        .map(|o| {
            let faces = (0..6u8)
                .map(|f| {
                    let (_, hr) = o.face_coords(f, DVec3::ZERO);
                    let mut g = NodeGrid::covering(-hr, hr, step.min(hr.x).min(hr.y).max(0.01));
                    if o.emission.is_none() {
                        let n = o.face_normal(f);
                        g.fill(|uv| {
                            let p = o.face_point(f, uv) + n * 1e-3;
                            scene.direct_ambient(p, n) + rad.gather(scene, p, n)
                        });
                    }
                    g
                })
                .collect();
            ObjectLight { faces }
        })
        .collect()
}

impl SceneDesc {
    /// The nearest object hit closer than `tmax`: `(t, object, face)`.
    pub fn trace_objects(&self, o: DVec3, d: DVec3, tmax: f64) -> Option<(f64, usize, u8)> {
        let mut best = None;
        let mut tb = tmax;
        for (i, ob) in self.objects.iter().enumerate() {
            if let Some((t, f)) = ob.intersect(o, d) {
                if t < tb {
                    tb = t;
                    best = Some((t, i, f));
                }
            }
        }
        best
    }

    /// Whether an object lies on the open segment `p -> q`.
    pub fn objects_block(&self, p: DVec3, q: DVec3) -> bool {
        let d = q - p;
        self.objects
            .iter()
            .any(|ob| matches!(ob.intersect(p, d), Some((t, _)) if t < 1.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cube(yaw: f64) -> BoxObject {
        BoxObject {
            kind: "test",
            center: DVec3::new(2.0, 0.0, 0.5),
            half: DVec3::new(0.5, 0.25, 0.5),
            yaw,
            class: 0,
            albedo: Rgb::splat(0.5),
            pattern: Pattern::Plain,
            front: 2,
            emission: None,
            salt: 1,
        }
    }

    #[test]
    fn rays_enter_through_the_facing_face() {
        let b = cube(0.0);
        let (t, f) = b
            .intersect(DVec3::new(0.0, 0.0, 0.5), DVec3::X)
            .expect("hit");
        assert!((t - 1.5).abs() < 1e-12 && f == 1, "{t} {f}");
        // Turned by 90° (local +y = room -x), the box is 0.5 wide along x: entered at
        // x = 1.75 through its local +y face.
        let b = cube(std::f64::consts::FRAC_PI_2);
        let (t, f) = b
            .intersect(DVec3::new(0.0, 0.0, 0.5), DVec3::X)
            .expect("hit");
        assert!((t - 1.75).abs() < 1e-9 && f == 2, "{t} {f}");
        assert!(b.intersect(DVec3::new(0.0, 0.0, 1.2), DVec3::X).is_none());
        assert!(
            b.intersect(DVec3::new(2.0, 0.0, 0.5), DVec3::X).is_none(),
            "inside"
        );
        let n = b.face_normal(f);
        assert!((n - DVec3::new(-1.0, 0.0, 0.0)).length() < 1e-12);
    }

    #[test]
    fn emitting_faces_wind_counter_clockwise_outward() {
        for (poly, n) in cube(0.7).emitting_faces() {
            let e = (poly[1] - poly[0]).cross(poly[2] - poly[1]);
            assert!(e.dot(n) > 0.0);
        }
    }
}
