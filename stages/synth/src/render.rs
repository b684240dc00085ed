//! The per-pixel renderer: the centre ray of each pixel gives its semantic class, an
//! `ss x ss` grid of sub-pixel rays gives its linear radiance split into ambient (all light
//! but the direct sun), direct sun and specular. Diffuse surfaces read the light maps and
//! the exact sun visibility; the glossy floor traces stratified GGX reflection rays into the
//! scene. All sample positions come from per-pixel hashes, so the result does not depend on
//! the number of threads.

use crate::lightmap::Lightmaps;
use crate::materials::schlick;
use crate::math::{cos, pixel_dir, rot_z, sin, smoothstep, DVec3, PI};
use crate::rng::{hash, unit};
use crate::scene::{Rect, Rgb, SceneDesc, Surface, Wall};
use crate::trace::{Element, Hit};
use pano_core::semantic;
use rayon::prelude::*;

/// Sampling parameters of a render.
#[derive(Clone, Copy, Debug)]
pub struct RenderParams {
    pub height: usize,
    pub width: usize,
    /// Sub-pixel rays per axis.
    pub ss: usize,
    /// GGX reflection rays per sub-pixel ray on glossy surfaces.
    pub spec_samples: usize,
}

/// The linear render, in scene radiance units, one value per pixel.
#[derive(Clone)]
pub struct LinearRender {
    pub ambient: Vec<Rgb>,
    pub sun: Vec<Rgb>,
    pub spec: Vec<Rgb>,
    pub semantic: Vec<u8>,
}

/// Radiance of one ray split into components.
#[derive(Clone, Copy, Default)]
struct Shade {
    amb: Rgb,
    sun: Rgb,
    spec: Rgb,
}

/// Van der Corput radical inverse in base 2.
#[inline]
fn radical_inverse(mut k: u32) -> f64 {
    k = k.rotate_right(16);
    k = ((k & 0x5555_5555) << 1) | ((k & 0xAAAA_AAAA) >> 1);
    k = ((k & 0x3333_3333) << 2) | ((k & 0xCCCC_CCCC) >> 2);
    k = ((k & 0x0F0F_0F0F) << 4) | ((k & 0xF0F0_F0F0) >> 4);
    k = ((k & 0x00FF_00FF) << 8) | ((k & 0xFF00_FF00) >> 8);
    k as f64 * (1.0 / 4_294_967_296.0)
}

/// Samples a GGX microfacet normal from the distribution of visible normals (Heitz 2018)
/// for view `v` (local frame, z = surface normal) and width `alpha`.
#[inline]
pub(crate) fn sample_vndf(v: DVec3, alpha: f64, u1: f64, u2: f64) -> DVec3 {
    let vh = DVec3::new(alpha * v.x, alpha * v.y, v.z).normalize();
    let lensq = vh.x * vh.x + vh.y * vh.y;
    let t1 = if lensq > 1e-14 {
        DVec3::new(-vh.y, vh.x, 0.0) / lensq.sqrt()
    } else {
        DVec3::X
    };
    let t2 = vh.cross(t1);
    let r = u1.sqrt();
    let phi = 2.0 * PI * u2;
    let p1 = r * cos(phi);
    let mut p2 = r * sin(phi);
    let s = 0.5 * (1.0 + vh.z);
    p2 = (1.0 - s) * (1.0 - p1 * p1).max(0.0).sqrt() + s * p2;
    let nh = t1 * p1 + t2 * p2 + vh * (1.0 - p1 * p1 - p2 * p2).max(0.0).sqrt();
    DVec3::new(alpha * nh.x, alpha * nh.y, nh.z.max(1e-9)).normalize()
}

/// Smith's masking term `G1` of GGX for direction `l` (local frame).
#[inline]
pub(crate) fn smith_g1(l: DVec3, alpha: f64) -> f64 {
    let c2 = (l.z * l.z).max(1e-12);
    let tan2 = (1.0 - c2) / c2;
    2.0 / (1.0 + (1.0 + alpha * alpha * tan2).sqrt())
}

struct Ctx<'a> {
    scene: &'a SceneDesc,
    lm: &'a Lightmaps,
    spec_n: usize,
    lights: Vec<LightRect>,
}

impl Ctx<'_> {
    /// Radiance leaving a diffuse point: ambient and sun parts.
    #[inline]
    fn diffuse(&self, albedo: Rgb, e: Rgb, p: DVec3, n: DVec3, kd: f32) -> (Rgb, Rgb) {
        let s = self.scene.sun_irradiance(p + n * 1e-6, n);
        let f = albedo * (kd / PI as f32);
        (f * e, f * s)
    }

    /// Radiance seen through an open door: a dim space with a floor and a back wall.
    fn dim_space(&self, i: usize, hit: &Hit, d: DVec3) -> Rgb {
        let door = &self.scene.doors[i];
        let n = self.scene.walls[door.wall].normal3();
        let depth_rate = (-d.dot(n)).max(1e-3);
        let back_t = hit.t + door.depth / depth_rate;
        let floor_t = if d.z < -1e-9 {
            -self.scene.camera.z / d.z
        } else {
            f64::INFINITY
        };
        let (t, on_floor) = if floor_t < back_t {
            (floor_t, true)
        } else {
            (back_t, false)
        };
        let beyond = ((t - hit.t) * depth_rate).max(0.0);
        let fall = 1.0 - 0.45 * smoothstep(0.0, door.depth + 0.5, beyond);
        let tint = if on_floor {
            // The same floor runs on into the next room.
            let q = self.scene.camera + d * t;
            let albedo = self.scene.floor.albedo(q.x, q.y, 0.004 * t);
            albedo / self.scene.wall_material.base.max(Rgb::splat(0.05)) * 0.8
        } else {
            Rgb::ONE
        };
        door.dim_radiance * tint * fall as f32
    }

    /// Shades the hit of a ray along `d`; `fw` is the footprint (metres); `spec_key` asks
    /// for the glossy reflection (primary rays only) with that sample key.
    fn shade(&self, hit: &Hit, d: DVec3, fw: f64, spec_key: Option<u64>) -> Shade {
        let sc = self.scene;
        let p = hit.p;
        let mut out = Shade::default();
        match sc.element_at(hit.surface, hit.uv) {
            Element::Floor => {
                let albedo = sc.floor.albedo(p.x, p.y, fw);
                let e = self.lm.floor.sample(p.x, p.y);
                let v = -d;
                let mut kd = 1.0f32;
                if let Some(alpha) = sc.floor.roughness {
                    kd = 1.0 - schlick(sc.floor.f0, v.z.max(0.0)) as f32;
                    if let Some(key) = spec_key {
                        out.spec = self.specular(p, v, alpha, sc.floor.f0, key);
                    }
                }
                let (a, s) = self.diffuse(albedo, e, p, DVec3::Z, kd);
                out.amb = a;
                out.sun = s;
            }
            Element::Ceiling => {
                let albedo = if spec_key.is_some() {
                    sc.ceiling_material.albedo(p.x, p.y, fw)
                } else {
                    sc.ceiling_material.base // seen in a blurry reflection: no detail needed
                };
                let e = self.lm.ceiling.sample(p.x, p.y);
                out.amb = albedo * (1.0 / PI as f32) * e;
            }
            Element::Glass(_) => {
                out.amb = sc.outdoor.radiance(d) * sc.glass_transmission;
            }
            Element::DoorOpen(i) => {
                out.amb = self.dim_space(i, hit, d);
            }
            Element::Lamp(i) => {
                out.amb = sc.lamps[i].radiance;
            }
            Element::Object(i) => {
                let ob = &sc.objects[i];
                if let Some(e) = ob.emission {
                    out.amb = e;
                    return out;
                }
                let Surface::Object(_, f) = hit.surface else {
                    return out;
                };
                let l = ob.to_local(p);
                let albedo = if spec_key.is_some() {
                    ob.albedo_at(f, l, fw)
                } else {
                    ob.albedo
                };
                let e = self.lm.objects[i].sample(ob, f, l);
                let (a, s) = self.diffuse(albedo, e, p, ob.face_normal(f), 1.0);
                out.amb = a;
                out.sun = s;
            }
            Element::Blind(i) => {
                let Surface::Wall(k) = hit.surface else {
                    return out;
                };
                let (u, z) = (hit.uv.x, hit.uv.y);
                if let Some(b) = &sc.windows[i].blind {
                    let e = self.lm.walls[k].sample(u, z);
                    // Lit from the room, and glowing with the light between the slats.
                    out.amb = b.albedo(z, fw) * (1.0 / PI as f32) * e
                        + sc.outdoor.radiance(d) * (sc.glass_transmission * b.openness);
                }
            }
            el => {
                let Surface::Wall(k) = hit.surface else {
                    return out;
                };
                let (u, z) = (hit.uv.x, hit.uv.y);
                let albedo = match el {
                    Element::Wall(_) => sc.wall_albedo(k, u, z, fw, spec_key.is_some()),
                    Element::Trim(_) => {
                        // A shadow line at the trim's lower edge.
                        let h = sc.height - z;
                        let crown = sc.wall_finish.crown.map_or(0.0, |c| c.0);
                        let edge = smoothstep(crown - 0.015, crown, h) as f32;
                        sc.crown_albedo() * (1.0 - 0.3 * edge)
                    }
                    Element::Baseboard(_) => {
                        // A slightly darker lip along the top edge of the board.
                        let lip =
                            smoothstep(sc.baseboard_height - 0.012, sc.baseboard_height, z) as f32;
                        sc.baseboard_albedo * (1.0 - 0.25 * lip)
                    }
                    Element::Frame(i) => sc.windows[i].frame_albedo,
                    Element::DoorLeaf(i) => crate::fittings::leaf_albedo(&sc.doors[i], u, z, fw),
                    Element::DoorCasing(i) => sc.doors[i].casing_albedo,
                    Element::DoorHandle(_) => Rgb::splat(0.12),
                    _ => Rgb::splat(0.5),
                };
                let n = sc.walls[k].normal3();
                let e = self.lm.walls[k].sample(u, z);
                let (a, s) = self.diffuse(albedo, e, p, n, 1.0);
                out.amb = a;
                out.sun = s;
            }
        }
        out
    }

    /// The sampled lights for the glossy floor: window glass and lamps, as rectangles
    /// `(origin, edge_u, edge_v, normal)` and the element a ray must hit to count.
    fn lights(&self) -> Vec<LightRect> {
        let sc = self.scene;
        let mut v = Vec::new();
        // Windows are large: GGX sampling alone finds them unless the floor is rough.
        let rough = sc.floor.roughness.unwrap_or(0.0) > 0.05;
        for (i, w) in sc.windows.iter().enumerate().filter(|_| rough) {
            v.push(LightRect::on_wall(
                &sc.walls[w.wall],
                &w.rect,
                Element::Glass(i),
            ));
        }
        for (i, ob) in sc.objects.iter().enumerate() {
            if ob.emission.is_some() {
                // The underside of a pendant shade.
                let (ax, ay) = ob.axes();
                let h = ob.half;
                let o = ob.center - ax * h.x - ay * h.y - DVec3::Z * h.z;
                v.push(LightRect::new(
                    o,
                    ax * (2.0 * h.x),
                    ay * (2.0 * h.y),
                    -DVec3::Z,
                    Element::Object(i),
                ));
            }
        }
        for (i, l) in sc.lamps.iter().enumerate() {
            match (l.mount, l.rect) {
                (crate::scene::LampMount::Sconce(k), Some(r)) => {
                    v.push(LightRect::on_wall(&sc.walls[k], &r, Element::Lamp(i)));
                }
                _ => {
                    let (mut lo, mut hi) =
                        (DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY));
                    for q in &l.polygon {
                        lo = lo.min(*q);
                        hi = hi.max(*q);
                    }
                    v.push(LightRect::new(
                        DVec3::new(lo.x, lo.y, sc.height),
                        DVec3::new(hi.x - lo.x, 0.0, 0.0),
                        DVec3::new(0.0, hi.y - lo.y, 0.0),
                        -DVec3::Z,
                        Element::Lamp(i),
                    ));
                }
            }
        }
        v
    }

    /// Glossy reflection at floor point `p` seen from direction `v` (toward the camera):
    /// GGX visible-normal sampling combined by multiple importance sampling (power
    /// heuristic) with sampling points on the windows and lamps, all stratified and rotated
    /// by the sample key (deterministic).
    fn specular(&self, p: DVec3, v: DVec3, alpha: f64, f0: f64, key: u64) -> Rgb {
        let nb = self.spec_n as f64;
        let nl = LIGHT_SAMPLES as f64;
        let g1v = smith_g1(v, alpha);
        let a2 = alpha * alpha;
        let ggx_d = |h: DVec3| {
            let c = h.z;
            let t = c * c * (a2 - 1.0) + 1.0;
            a2 / (PI * t * t)
        };
        // pdf (solid angle) of a reflected direction under visible-normal sampling.
        let pdf_b = |l: DVec3| {
            let h = (v + l).normalize_or_zero();
            if h.z <= 0.0 {
                return 0.0;
            }
            g1v * ggx_d(h) / (4.0 * v.z.max(1e-6))
        };
        let pdf_light = |lr: &LightRect, hit: &Hit, l: DVec3| {
            let c = lr.n.dot(-l).max(1e-9);
            hit.t * hit.t / (lr.area * c)
        };
        let lights = &self.lights;
        let (r1, r2) = (unit(hash(&[key, 1])), unit(hash(&[key, 2])));
        let mut sum = Rgb::ZERO;
        // BRDF samples.
        for k in 0..self.spec_n {
            let u1 = ((k as f64 + 0.5) / nb + r1).fract();
            let u2 = (radical_inverse(k as u32) + r2).fract();
            let h = sample_vndf(v, alpha, u1, u2);
            let vh = v.dot(h);
            let l = h * (2.0 * vh) - v;
            if l.z <= 1e-6 {
                continue;
            }
            let Some(hit) = self.scene.trace(p, l) else {
                continue;
            };
            let el = self.scene.element_at(hit.surface, hit.uv);
            let mut w = 1.0;
            if let Some(lr) = lights.iter().find(|lr| lr.target == el) {
                let pb = nb * pdf_b(l);
                let pl = nl * pdf_light(lr, &hit, l);
                w = pb * pb / (pb * pb + pl * pl).max(1e-300);
            }
            let s = self.shade(&hit, l, 0.01 + hit.t * (0.02 + alpha), None);
            sum +=
                (s.amb + s.sun) * (w * schlick(f0, vh.max(0.0)) * smith_g1(l, alpha) / nb) as f32;
        }
        // Light samples.
        for (li, lr) in lights.iter().enumerate() {
            for m in 0..LIGHT_SAMPLES {
                let hk = hash(&[key, 3, li as u64, m as u64]);
                let su = ((m as f64 + unit(hk)) / nl).fract();
                let sv = unit(hash(&[hk, 4]));
                let q = lr.o + lr.eu * su + lr.ev * sv;
                let l = (q - p).normalize_or_zero();
                if l.z <= 1e-6 || lr.n.dot(-l) <= 1e-9 {
                    continue;
                }
                let Some(hit) = self.scene.trace(p, l) else {
                    continue;
                };
                if self.scene.element_at(hit.surface, hit.uv) != lr.target {
                    continue;
                }
                let h = (v + l).normalize_or_zero();
                if h.z <= 0.0 {
                    continue;
                }
                let pl = pdf_light(lr, &hit, l);
                let pb = pdf_b(l);
                let w = (nl * pl) * (nl * pl)
                    / ((nl * pl) * (nl * pl) + (nb * pb) * (nb * pb)).max(1e-300);
                let fcos = schlick(f0, v.dot(h).max(0.0)) * g1v * smith_g1(l, alpha) * ggx_d(h)
                    / (4.0 * v.z.max(1e-6));
                let s = self.shade(&hit, l, 0.05, None);
                sum += (s.amb + s.sun) * (w * fcos / (pl * nl)) as f32;
            }
        }
        sum
    }
}

/// Radiance (ambient + direct sun, without the glossy reflection) leaving the room at
/// `hit` toward `-d`, as a reflection or a gather ray sees it.
pub fn hit_radiance(scene: &SceneDesc, lm: &Lightmaps, hit: &Hit, d: DVec3) -> Rgb {
    let ctx = Ctx {
        scene,
        lm,
        spec_n: 1,
        lights: vec![],
    };
    let s = ctx.shade(hit, d, 0.05, None);
    s.amb + s.sun
}

/// One rendered row: ambient, sun, specular, semantic.
type RowOut = (Vec<Rgb>, Vec<Rgb>, Vec<Rgb>, Vec<u8>);

/// Light samples per window or lamp per sub-pixel ray on the glossy floor.
const LIGHT_SAMPLES: usize = 2;

/// A rectangle sampled as a light for the glossy reflection.
struct LightRect {
    o: DVec3,
    eu: DVec3,
    ev: DVec3,
    n: DVec3,
    /// `|eu x ev|`.
    area: f64,
    target: Element,
}

impl LightRect {
    fn new(o: DVec3, eu: DVec3, ev: DVec3, n: DVec3, target: Element) -> LightRect {
        LightRect {
            o,
            eu,
            ev,
            n,
            area: eu.cross(ev).length(),
            target,
        }
    }

    /// A rectangle of wall coordinates on `wall`, facing into the room.
    fn on_wall(wall: &Wall, r: &Rect, target: Element) -> LightRect {
        let [o, u, _, v] = wall.corners(r);
        LightRect::new(o, u - o, v - o, wall.normal3(), target)
    }
}

/// Renders the scene: semantic class from the centre ray, components averaged over the
/// sub-pixel rays. Rows run in parallel; every pixel is independent of the others.
pub fn render(scene: &SceneDesc, lm: &Lightmaps, prm: &RenderParams) -> LinearRender {
    let (h, w, ss) = (prm.height, prm.width, prm.ss.max(1));
    let mut ctx = Ctx {
        scene,
        lm,
        spec_n: prm.spec_samples.max(1),
        lights: vec![],
    };
    ctx.lights = ctx.lights();
    let ang = PI / h as f64 / ss as f64;
    let cam = scene.camera;
    let rows: Vec<RowOut> = (0..h)
        .into_par_iter()
        .map(|i| {
            let mut amb = Vec::with_capacity(w);
            let mut sun = Vec::with_capacity(w);
            let mut spec = Vec::with_capacity(w);
            let mut sem = Vec::with_capacity(w);
            for j in 0..w {
                // Semantic class of the centre ray.
                let dc = pixel_dir(i as f64 + 0.5, j as f64 + 0.5, h, w);
                let class = if ctx.on_tripod(dc) {
                    semantic::OTHER
                } else {
                    match scene.trace(cam, rot_z(dc, scene.yaw)) {
                        Some(hit) => scene.class_of(scene.element_at(hit.surface, hit.uv)),
                        None => semantic::OTHER,
                    }
                };
                sem.push(class);
                let mut acc = Shade::default();
                for a in 0..ss {
                    for b in 0..ss {
                        let row = i as f64 + (a as f64 + 0.5) / ss as f64;
                        let col = j as f64 + (b as f64 + 0.5) / ss as f64;
                        let d_cam = pixel_dir(row, col, h, w);
                        let key = hash(&[scene.salt, i as u64, j as u64, (a * ss + b) as u64]);
                        let s = ctx.primary(d_cam, ang, key);
                        acc.amb += s.amb;
                        acc.sun += s.sun;
                        acc.spec += s.spec;
                    }
                }
                let inv = 1.0 / (ss * ss) as f32;
                amb.push(acc.amb * inv);
                sun.push(acc.sun * inv);
                spec.push(acc.spec * inv);
            }
            (amb, sun, spec, sem)
        })
        .collect();
    let mut out = LinearRender {
        ambient: Vec::with_capacity(h * w),
        sun: Vec::with_capacity(h * w),
        spec: Vec::with_capacity(h * w),
        semantic: Vec::with_capacity(h * w),
    };
    for (a, s, p, c) in rows {
        out.ambient.extend(a);
        out.sun.extend(s);
        out.spec.extend(p);
        out.semantic.extend(c);
    }
    out
}

impl Ctx<'_> {
    /// Whether a camera-frame direction falls on the tripod blob at the nadir.
    #[inline]
    fn on_tripod(&self, d_cam: DVec3) -> bool {
        match self.scene.tripod {
            Some((half, _)) => crate::math::acos(-d_cam.z) < half,
            None => false,
        }
    }

    /// One primary ray from the camera along camera-frame direction `d_cam`.
    fn primary(&self, d_cam: DVec3, ang: f64, key: u64) -> Shade {
        let sc = self.scene;
        if let (true, Some((_, albedo))) = (self.on_tripod(d_cam), sc.tripod) {
            // The tripod stands in the floor's light, shadowing itself: a dim blob.
            let e = self.lm.floor.sample(sc.camera.x, sc.camera.y);
            let shade = 0.35 + 0.3 * (1.0 + d_cam.x * 0.7 + d_cam.y * 0.3) as f32;
            return Shade {
                amb: albedo * e * (shade / PI as f32),
                ..Default::default()
            };
        }
        let d = rot_z(d_cam, sc.yaw);
        let Some(hit) = sc.trace(sc.camera, d) else {
            return Shade::default();
        };
        let n = sc.normal(hit.surface);
        let c = (-d.dot(n)).max(0.05);
        let fw = hit.t * ang / c.sqrt();
        self.shade(&hit, d, fw, Some(key))
    }
}
