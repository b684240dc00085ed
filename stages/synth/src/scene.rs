//! The description of one synthetic room in its own "room frame": floor `z = 0`, ceiling
//! `z = height`, walls axis-aligned, metres. The camera stands at `camera` and is turned by
//! `yaw` about +Z: a direction `v` of the camera frame is `rot_z(v, yaw)` in the room frame.

use crate::materials::{FloorMaterial, SurfaceMaterial};
use crate::math::{DVec2, DVec3};
use crate::outdoor::Outdoor;
use glam::Vec3;

/// Linear RGB radiance, irradiance or albedo.
pub type Rgb = Vec3;

/// Which plane of the room a point lies on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Surface {
    Floor,
    Ceiling,
    Wall(usize),
    /// Face `f` of object `i` ([`crate::objects::BoxObject::face_normal`]).
    Object(usize, u8),
}

/// One wall: the segment `a -> b` of the counter-clockwise floor polygon.
#[derive(Clone, Debug)]
pub struct Wall {
    pub a: DVec2,
    pub b: DVec2,
    /// Unit tangent `a -> b`.
    pub t: DVec2,
    /// Unit inward normal (the room lies on this side).
    pub n: DVec2,
    pub len: f64,
}

impl Wall {
    pub fn new(a: DVec2, b: DVec2) -> Wall {
        let d = b - a;
        let len = d.length();
        let t = d / len;
        Wall {
            a,
            b,
            t,
            n: DVec2::new(-t.y, t.x),
            len,
        }
    }

    /// The 3D point at wall coordinates `(u, z)`.
    #[inline]
    pub fn point(&self, u: f64, z: f64) -> DVec3 {
        let q = self.a + self.t * u;
        DVec3::new(q.x, q.y, z)
    }

    /// The corners of a wall rectangle, counter-clockwise from `(u0, z0)`:
    /// `(u0, z0), (u1, z0), (u1, z1), (u0, z1)`.
    #[inline]
    pub fn corners(&self, r: &Rect) -> [DVec3; 4] {
        [
            self.point(r.u0, r.z0),
            self.point(r.u1, r.z0),
            self.point(r.u1, r.z1),
            self.point(r.u0, r.z1),
        ]
    }

    /// Inward unit normal in 3D.
    #[inline]
    pub fn normal3(&self) -> DVec3 {
        DVec3::new(self.n.x, self.n.y, 0.0)
    }

    /// Wall coordinates `(u, z)` of a 3D point (its projection onto the wall plane).
    #[inline]
    pub fn uv(&self, p: DVec3) -> DVec2 {
        DVec2::new((DVec2::new(p.x, p.y) - self.a).dot(self.t), p.z)
    }

    /// Signed distance of a point in front of the wall (positive inside).
    #[inline]
    pub fn distance(&self, p: DVec3) -> f64 {
        (DVec2::new(p.x, p.y) - self.a).dot(self.n)
    }
}

/// An axis-aligned rectangle in wall coordinates.
#[derive(Clone, Copy, Debug)]
pub struct Rect {
    pub u0: f64,
    pub u1: f64,
    pub z0: f64,
    pub z1: f64,
}

impl Rect {
    #[inline]
    pub fn contains(&self, u: f64, z: f64) -> bool {
        u >= self.u0 && u <= self.u1 && z >= self.z0 && z <= self.z1
    }
    /// The rectangle shrunk by `m` on every side.
    pub fn inset(&self, m: f64) -> Rect {
        Rect {
            u0: self.u0 + m,
            u1: self.u1 - m,
            z0: self.z0 + m,
            z1: self.z1 - m,
        }
    }
    pub fn area(&self) -> f64 {
        (self.u1 - self.u0).max(0.0) * (self.z1 - self.z0).max(0.0)
    }
    /// Whether two rectangles overlap after growing this one by `gap`.
    pub fn overlaps(&self, o: &Rect, gap: f64) -> bool {
        self.u0 - gap < o.u1 && o.u0 < self.u1 + gap && self.z0 - gap < o.z1 && o.z0 < self.z1 + gap
    }
}

/// A window (or a glass door when `rect.z0 == 0`): a frame, mullions and glass panes.
#[derive(Clone, Debug)]
pub struct Window {
    pub wall: usize,
    /// The labelled opening, frame included.
    pub rect: Rect,
    pub frame: f64,
    pub panes_u: usize,
    pub panes_z: usize,
    pub bar: f64,
    pub frame_albedo: Rgb,
    /// Mean outdoor radiance through this window above and below the horizon (lighting).
    pub sky_radiance: Rgb,
    pub ground_radiance: Rgb,
    /// Glass area over the opening area.
    pub glass_fraction: f64,
    /// Blinds lowered over the upper part of the glass, if any.
    pub blind: Option<crate::fittings::Blind>,
}

impl Window {
    /// Whether wall coordinates `(u, z)` fall on glass (not on the frame or a mullion).
    pub fn is_glass(&self, u: f64, z: f64) -> bool {
        let inner = self.rect.inset(self.frame);
        if !inner.contains(u, z) {
            return false;
        }
        if self.blind.as_ref().is_some_and(|b| z >= b.bottom) {
            return false;
        }
        let pu = (inner.u1 - inner.u0) / self.panes_u as f64;
        let pz = (inner.z1 - inner.z0) / self.panes_z as f64;
        let half = 0.5 * self.bar;
        for k in 1..self.panes_u {
            if (u - (inner.u0 + pu * k as f64)).abs() < half {
                return false;
            }
        }
        for k in 1..self.panes_z {
            if (z - (inner.z0 + pz * k as f64)).abs() < half {
                return false;
            }
        }
        true
    }

    /// Exact glass area over opening area.
    pub fn compute_glass_fraction(&self) -> f64 {
        let inner = self.rect.inset(self.frame);
        let w = inner.u1 - inner.u0;
        let h = inner.z1 - inner.z0;
        let gw = (w - self.bar * (self.panes_u as f64 - 1.0)).max(0.0);
        let gh = (h - self.bar * (self.panes_z as f64 - 1.0)).max(0.0);
        // Blinds cover the glass above their lower edge (proportionally, mullions aside).
        let open = match &self.blind {
            Some(b) => ((b.bottom - inner.z0) / h.max(1e-9)).clamp(0.0, 1.0),
            None => 1.0,
        };
        gw * gh * open / self.rect.area()
    }
}

/// A door: casing, then either a closed leaf (with a handle) or an opening onto a dim space.
#[derive(Clone, Debug)]
pub struct Door {
    pub wall: usize,
    pub rect: Rect,
    pub casing: f64,
    pub open: bool,
    pub leaf_albedo: Rgb,
    pub casing_albedo: Rgb,
    /// Radiance of the dim space seen through an open door (set after the radiosity solve).
    pub dim_radiance: Rgb,
    /// Depth of the dim space behind an open door (metres).
    pub depth: f64,
    /// Which side the handle is on (u near `u0` when false).
    pub handle_right: bool,
    /// Leaf style (flat, panelled, closet) and what an open door shows beyond.
    pub style: crate::fittings::DoorStyle,
}

/// How a lamp hangs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LampMount {
    Ceiling,
    Sconce(usize),
}

/// A lamp: its visible flush polygon and the emitting polygons that light the room.
#[derive(Clone, Debug)]
pub struct Lamp {
    pub mount: LampMount,
    /// Visible polygon (room frame), in the ceiling or a wall plane.
    pub polygon: Vec<DVec3>,
    /// For sconces, the wall rectangle of the polygon.
    pub rect: Option<Rect>,
    pub radiance: Rgb,
}

/// A one-sided planar polygon emitting uniform radiance toward `normal`.
#[derive(Clone, Debug)]
pub struct Emitter {
    pub polygon: Vec<DVec3>,
    pub normal: DVec3,
    pub radiance: Rgb,
}

/// The sun: a disk of angular radius `radius` toward `dir`, sampled at `samples`.
#[derive(Clone, Debug)]
pub struct Sun {
    pub dir: DVec3,
    pub radius: f64,
    /// Irradiance on a surface facing the sun, after the window glass.
    pub irradiance: Rgb,
    /// Stratified unit directions covering the disk (equal weights).
    pub samples: Vec<DVec3>,
}

/// Camera response parameters.
#[derive(Clone, Debug)]
pub struct CameraParams {
    /// Linear value the median luminance is exposed to.
    pub exposure_target: f32,
    /// White-balance gains.
    pub white_balance: Rgb,
    /// Noise variance `a x + b` in linear camera units.
    pub noise_a: f32,
    pub noise_b: f32,
    pub jpeg_quality: u8,
}

/// Everything needed to render one room.
#[derive(Clone, Debug)]
pub struct SceneDesc {
    /// Hash used for per-pixel and per-texel values of this scene.
    pub salt: u64,
    pub polygon: Vec<DVec2>,
    pub walls: Vec<Wall>,
    pub convex: bool,
    /// Ceiling height above the floor.
    pub height: f64,
    /// Bounding box of the floor polygon.
    pub bbox_min: DVec2,
    pub bbox_max: DVec2,
    pub camera: DVec3,
    pub yaw: f64,
    pub windows: Vec<Window>,
    pub doors: Vec<Door>,
    pub lamps: Vec<Lamp>,
    /// Lamp and open-door emitters (windows are handled separately, split at the horizon).
    pub emitters: Vec<Emitter>,
    pub floor: FloorMaterial,
    pub wall_material: SurfaceMaterial,
    pub ceiling_material: SurfaceMaterial,
    pub baseboard_height: f64,
    pub baseboard_albedo: Rgb,
    /// Half-angle (radians from the nadir) of the tripod blob and its albedo.
    pub tripod: Option<(f64, Rgb)>,
    pub sun: Option<Sun>,
    pub outdoor: Outdoor,
    /// Transmission of the window glass.
    pub glass_transmission: f32,
    pub camera_params: CameraParams,
    /// Whether a CC0 image texture was used for the floor.
    pub floor_texture_name: Option<String>,
    /// Objects standing in the room (labelled "other", or "lamp" for pendant shades).
    pub objects: Vec<crate::objects::BoxObject>,
    /// Paint tints per wall, wall texture and crown trim.
    pub wall_finish: crate::walls::WallFinish,
    /// Vignetting, tone curve and stitching seams of the 360° camera.
    pub camera_fx: crate::camera_fx::CameraFx,
}

impl SceneDesc {
    /// Whether a floor point lies inside the polygon (even-odd).
    pub fn inside_xy(&self, x: f64, y: f64) -> bool {
        let p = &self.polygon;
        let n = p.len();
        let mut inside = false;
        let mut j = n - 1;
        for i in 0..n {
            let (a, b) = (p[i], p[j]);
            if (a.y > y) != (b.y > y) && x < (b.x - a.x) * (y - a.y) / (b.y - a.y) + a.x {
                inside = !inside;
            }
            j = i;
        }
        inside
    }

    /// Distance from a floor point to the nearest wall segment.
    pub fn wall_clearance(&self, x: f64, y: f64) -> f64 {
        let q = DVec2::new(x, y);
        self.walls
            .iter()
            .map(|w| {
                let s = (q - w.a).dot(w.t).clamp(0.0, w.len);
                (q - (w.a + w.t * s)).length()
            })
            .fold(f64::INFINITY, f64::min)
    }

    /// Whether the straight segment `p -> q` between two points of the room crosses a wall
    /// (only possible in a non-convex room). Walls the end points lie on do not count.
    pub fn blocked(&self, p: DVec3, q: DVec3) -> bool {
        if self.convex {
            return false;
        }
        let p2 = DVec2::new(p.x, p.y);
        let d = DVec2::new(q.x, q.y) - p2;
        for w in &self.walls {
            let e = w.b - w.a;
            let den = d.perp_dot(e);
            if den.abs() < 1e-12 {
                continue;
            }
            let ap = w.a - p2;
            let s = ap.perp_dot(e) / den; // along p -> q
            let r = ap.perp_dot(d) / den; // along the wall, 0..1
            if s > 1e-6 && s < 1.0 - 1e-6 && r > 1e-6 && r < 1.0 - 1e-6 {
                return true;
            }
        }
        false
    }
}
