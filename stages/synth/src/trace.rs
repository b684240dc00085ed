//! Ray casting in the room frame: the nearest of floor, ceiling and wall planes (walls as
//! finite segments), and what lies at a hit point (wall, baseboard, window glass or frame,
//! door leaf, casing or opening, lamp), which gives the semantic class.

use crate::math::{DVec2, DVec3};
use crate::scene::{SceneDesc, Surface};
use pano_core::semantic;

/// A ray hit on one of the room's planes.
#[derive(Clone, Copy, Debug)]
pub struct Hit {
    pub t: f64,
    pub p: DVec3,
    pub surface: Surface,
    /// Surface coordinates: `(x, y)` on floor and ceiling, `(u, z)` on a wall.
    pub uv: DVec2,
}

/// What a point of the room's surfaces belongs to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Element {
    Floor,
    Ceiling,
    Wall(usize),
    Baseboard(usize),
    Glass(usize),
    Frame(usize),
    DoorLeaf(usize),
    DoorCasing(usize),
    DoorHandle(usize),
    DoorOpen(usize),
    Lamp(usize),
    /// Blinds over the glass of window `i`.
    Blind(usize),
    /// Crown trim along the top of wall `k`.
    Trim(usize),
    /// Object `i` ([`crate::objects`]).
    Object(usize),
}

impl Element {
    /// The semantic class id of `CONVENTIONS.md`.
    pub fn class(self) -> u8 {
        match self {
            Element::Floor => semantic::FLOOR,
            Element::Ceiling => semantic::CEILING,
            Element::Wall(_) | Element::Baseboard(_) | Element::Trim(_) => semantic::WALL,
            Element::Glass(_) | Element::Frame(_) | Element::Blind(_) => semantic::WINDOW,
            Element::DoorLeaf(_)
            | Element::DoorCasing(_)
            | Element::DoorHandle(_)
            | Element::DoorOpen(_) => semantic::DOOR,
            Element::Lamp(_) => semantic::LAMP,
            // The class of an object is stored with it; see `SceneDesc::class_of`.
            Element::Object(_) => semantic::OTHER,
        }
    }
}

/// Whether `(x, y)` lies inside a convex polygon given counter-clockwise.
fn in_convex_xy(poly: &[DVec3], x: f64, y: f64) -> bool {
    let n = poly.len();
    for k in 0..n {
        let a = poly[k];
        let b = poly[(k + 1) % n];
        if (b.x - a.x) * (y - a.y) - (b.y - a.y) * (x - a.x) < 0.0 {
            return false;
        }
    }
    true
}

impl SceneDesc {
    /// The semantic class of an element (objects carry their own class).
    pub fn class_of(&self, el: Element) -> u8 {
        match el {
            Element::Object(i) => self.objects[i].class,
            e => e.class(),
        }
    }

    /// The nearest hit of the ray `o + t d` (`t > 1e-9`) from a point inside the room.
    pub fn trace(&self, o: DVec3, d: DVec3) -> Option<Hit> {
        let mut best: Option<Hit> = None;
        let mut tmax = f64::INFINITY;
        if d.z < -1e-12 {
            let t = -o.z / d.z;
            if t > 1e-9 {
                tmax = t;
                let p = o + d * t;
                best = Some(Hit {
                    t,
                    p: DVec3::new(p.x, p.y, 0.0),
                    surface: Surface::Floor,
                    uv: DVec2::new(p.x, p.y),
                });
            }
        } else if d.z > 1e-12 {
            let t = (self.height - o.z) / d.z;
            if t > 1e-9 {
                tmax = t;
                let p = o + d * t;
                best = Some(Hit {
                    t,
                    p: DVec3::new(p.x, p.y, self.height),
                    surface: Surface::Ceiling,
                    uv: DVec2::new(p.x, p.y),
                });
            }
        }
        let o2 = DVec2::new(o.x, o.y);
        let d2 = DVec2::new(d.x, d.y);
        for (k, w) in self.walls.iter().enumerate() {
            let den = d2.dot(w.n);
            if den >= -1e-12 {
                continue; // parallel, or seen from behind
            }
            let t = (w.a - o2).dot(w.n) / den;
            if t <= 1e-9 || t >= tmax {
                continue;
            }
            let q = o2 + d2 * t;
            let u = (q - w.a).dot(w.t);
            if u < -1e-9 || u > w.len + 1e-9 {
                continue;
            }
            tmax = t;
            let z = o.z + d.z * t;
            best = Some(Hit {
                t,
                p: DVec3::new(q.x, q.y, z),
                surface: Surface::Wall(k),
                uv: DVec2::new(u, z),
            });
        }
        if let Some((t, i, f)) = self.trace_objects(o, d, tmax) {
            let p = o + d * t;
            best = Some(Hit {
                t,
                p,
                surface: Surface::Object(i, f),
                uv: DVec2::new(p.x, p.y),
            });
        }
        best
    }

    /// What lies at surface coordinates `uv` of `surface`.
    pub fn element_at(&self, surface: Surface, uv: DVec2) -> Element {
        match surface {
            Surface::Object(i, _) => Element::Object(i),
            Surface::Floor => Element::Floor,
            Surface::Ceiling => {
                for (i, l) in self.lamps.iter().enumerate() {
                    if l.rect.is_none() && in_convex_xy(&l.polygon, uv.x, uv.y) {
                        return Element::Lamp(i);
                    }
                }
                Element::Ceiling
            }
            Surface::Wall(k) => {
                let (u, z) = (uv.x, uv.y);
                for (i, w) in self.windows.iter().enumerate() {
                    if w.wall == k && w.rect.contains(u, z) {
                        let on_blind = w.blind.as_ref().is_some_and(|b| z >= b.bottom)
                            && w.rect.inset(w.frame).contains(u, z);
                        if on_blind {
                            return Element::Blind(i);
                        }
                        return if w.is_glass(u, z) {
                            Element::Glass(i)
                        } else {
                            Element::Frame(i)
                        };
                    }
                }
                for (i, dr) in self.doors.iter().enumerate() {
                    if dr.wall == k && dr.rect.contains(u, z) {
                        let r = dr.rect;
                        let c = dr.casing;
                        if u < r.u0 + c || u > r.u1 - c || z > r.z1 - c {
                            return Element::DoorCasing(i);
                        }
                        if dr.open {
                            return Element::DoorOpen(i);
                        }
                        let hu = if dr.handle_right {
                            r.u1 - c - 0.08
                        } else {
                            r.u0 + c + 0.08
                        };
                        if (u - hu).abs() < 0.018 && (0.93..1.07).contains(&z) {
                            return Element::DoorHandle(i);
                        }
                        return Element::DoorLeaf(i);
                    }
                }
                for (i, l) in self.lamps.iter().enumerate() {
                    if let (crate::scene::LampMount::Sconce(wk), Some(r)) = (l.mount, l.rect) {
                        if wk == k && r.contains(u, z) {
                            return Element::Lamp(i);
                        }
                    }
                }
                if self.on_crown(z) {
                    Element::Trim(k)
                } else if z < self.baseboard_height {
                    Element::Baseboard(k)
                } else {
                    Element::Wall(k)
                }
            }
        }
    }

    /// The unit normal of a surface (pointing into the room).
    pub fn normal(&self, surface: Surface) -> DVec3 {
        match surface {
            Surface::Floor => DVec3::Z,
            Surface::Ceiling => -DVec3::Z,
            Surface::Wall(k) => self.walls[k].normal3(),
            Surface::Object(i, f) => self.objects[i].face_normal(f),
        }
    }
}
