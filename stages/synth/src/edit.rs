//! Ground truth for the staging edits: the same room rendered again after the edit, with
//! the original camera exposure, for evaluating the staging applications.
//! - a new floor material: the floor's pattern and BRDF replaced, the lighting (radiosity,
//!   light maps) solved again, so the floor's changed bounce is in the result;
//! - a new sun: the sun disk (and its glow in the sky) moved, lighting solved again;
//! - inserted objects: the original render with the objects ray traced into it. Object
//!   pixels gather the room's radiance over the hemisphere (the objects occlude it) plus
//!   the exact window sun; room pixels lose the irradiance, sun samples and glossy
//!   reflection rays the objects block and gain the objects' radiance instead.
//!
//! Edits are given in the camera frame of `CONVENTIONS.md` scaled to camera height 1 (as
//! `edit.json`); objects come as an [`Occluder`] in that frame.

use crate::error::SynthError;
use crate::lightmap::Lightmaps;
use crate::materials::{schlick, FloorMaterial, FloorPattern};
use crate::math::{angles_to_dir, basis, pixel_dir, rot_z, DVec2, DVec3, PI};
use crate::render::{hit_radiance, sample_vndf, smith_g1, LinearRender};
use crate::rng::{hash, unit};
use crate::scene::{Rgb, SceneDesc, Surface};
use crate::texture::Texture;
use crate::trace::Hit;
use crate::{camera, generate, render, Scene, Synth};
use pano_core::Image;
use rayon::prelude::*;
use std::sync::Arc;

/// Inserted geometry in the camera frame (camera height 1).
pub trait Occluder: Sync {
    /// Closest hit of `o + t d` for `t < tmax`: `(t, unit normal facing -d, linear albedo)`.
    fn hit(&self, o: DVec3, d: DVec3, tmax: f64) -> Option<(f64, DVec3, Rgb)>;
    /// Bounding sphere `(centre, radius)`.
    fn bounds(&self) -> (DVec3, f64);
}

/// A new floor: texture laid out in the camera frame, one repeat every `tile_size` floor
/// units; GGX width `roughness` and Fresnel `specular` (0 = matte carpet).
pub struct FloorSpec {
    pub texture: Arc<Texture>,
    pub tile_size: f64,
    pub roughness: f64,
    pub specular: f64,
}

/// One edit (any combination).
#[derive(Default)]
pub struct EditSpec<'a> {
    pub floor: Option<FloorSpec>,
    /// New sun `(elevation_deg, azimuth_deg)` toward the sun, camera frame.
    pub sun: Option<(f64, f64)>,
    pub objects: Option<&'a dyn Occluder>,
}

/// Clean 8-bit sRGB image (as `k / 255` floats) of a linear camera-unit image.
pub fn clean_rgb(image_hdr: &Image) -> Image {
    camera::codes_to_image(
        &camera::codes(image_hdr),
        image_hdr.height,
        image_hdr.width,
        3,
    )
}

fn apply_floor(desc: &mut SceneDesc, f: &FloorSpec) {
    let cz = desc.camera.z;
    let mut m = FloorMaterial {
        pattern: FloorPattern::Staged {
            texture: f.texture.clone(),
            tile_m: f.tile_size * cz,
            origin: DVec2::new(desc.camera.x, desc.camera.y),
            yaw: desc.yaw,
        },
        roughness: (f.specular > 0.0).then_some(f.roughness),
        f0: f.specular,
        salt: desc.floor.salt,
        mean_albedo: Rgb::ZERO,
    };
    m.mean_albedo = m.estimate_mean();
    desc.floor = m;
    desc.floor_texture_name = Some(f.texture.name.clone());
}

fn apply_sun(desc: &mut SceneDesc, el_deg: f64, az_deg: f64) {
    let dir = rot_z(
        angles_to_dir(az_deg.to_radians(), el_deg.to_radians()),
        desc.yaw,
    );
    if let Some(s) = &mut desc.sun {
        s.dir = dir;
        s.samples = generate::sun_disk_samples(dir, s.radius, s.samples.len());
    }
    if let Some((d, _)) = &mut desc.outdoor.sun {
        *d = dir;
    }
    let outdoor = desc.outdoor.clone();
    for i in 0..desc.windows.len() {
        let n_out = -desc.walls[desc.windows[i].wall].normal3();
        desc.windows[i].sky_radiance = outdoor.window_mean(n_out, true);
        desc.windows[i].ground_radiance = outdoor.window_mean(n_out, false);
    }
}

/// One edited re-render in camera units (the original's exposure and camera look).
pub struct EditedRender {
    /// `ambient + sun + spec`.
    pub total: Image,
    /// The components `[ambient, sun, spec]` (floor or sun edit, or none); `None` for
    /// inserted objects, whose render is not split.
    pub parts: Option<[Image; 3]>,
}

impl Synth {
    /// Renders scene `(seed, index)` once and the same room after each edit; returns the
    /// original scene (with all its ground truth) and each edited clean-camera HDR image
    /// (camera units: the original's exposure, and its camera look with the original's
    /// tone-curve pivot, so that an edit that changes nothing reproduces `image_hdr`).
    pub fn render_edits(
        &self,
        seed: u64,
        index: u64,
        edits: &[EditSpec],
    ) -> Result<(Scene, Vec<Image>), SynthError> {
        let (scene, out) = self.render_edit_parts(seed, index, edits)?;
        Ok((scene, out.into_iter().map(|r| r.total).collect()))
    }

    /// [`Synth::render_edits`] with the components of each relit room, each passed through
    /// the same per-pixel camera gain as the total.
    pub fn render_edit_parts(
        &self,
        seed: u64,
        index: u64,
        edits: &[EditSpec],
    ) -> Result<(Scene, Vec<EditedRender>), SynthError> {
        let mut orig_lin = None;
        let (orig, pivot) = self.render_parts(seed, index, |l| orig_lin = Some(l.clone()))?;
        let orig_lin = orig_lin
            .ok_or_else(|| SynthError::BadConfig("the render kept no linear components".into()))?;
        let (h, w) = (self.cfg.height, self.cfg.width);
        let mut out = Vec::with_capacity(edits.len());
        for edit in edits {
            let relight = edit.floor.is_some() || edit.sun.is_some();
            if relight && edit.objects.is_some() {
                return Err(SynthError::BadConfig(
                    "objects are inserted into an otherwise unedited room".into(),
                ));
            }
            let (desc, _rad, lm) = self.prepare_with(seed, index, |d| {
                if let Some(f) = &edit.floor {
                    apply_floor(d, f);
                }
                if let Some((el, az)) = edit.sun {
                    apply_sun(d, el, az);
                }
            });
            let parts: [Vec<Rgb>; 3] = if let Some(obj) = edit.objects {
                let total = insert_objects(&desc, &lm, obj, &orig_lin, h, w);
                [total, vec![Rgb::ZERO; h * w], vec![Rgb::ZERO; h * w]]
            } else if relight {
                let lin = render::render(&desc, &lm, &self.render_params());
                [lin.ambient, lin.sun, lin.spec]
            } else {
                let l = &orig_lin;
                [l.ambient.clone(), l.sun.clone(), l.spec.clone()]
            };
            // The same camera: look (lens, tone curve about the original pivot), exposure.
            let gain = desc.camera_params.white_balance * orig.info.exposure;
            let target = desc.camera_params.exposure_target;
            let mut imgs: [Vec<f32>; 4] = Default::default();
            for v in imgs.iter_mut() {
                v.reserve(h * w * 3);
            }
            let [pa, ps, pp] = &parts;
            for (k, ((a, s), p)) in pa.iter().zip(ps).zip(pp).enumerate() {
                let t = *a + *s + *p;
                let g = desc
                    .camera_fx
                    .pixel_gain((k / w, k % w, h, w), t, pivot, target)
                    * gain;
                for (img, c) in imgs.iter_mut().zip([t, *a, *s, *p]) {
                    let v = c * g;
                    img.extend_from_slice(&[v.x, v.y, v.z]);
                }
            }
            let [t, a, s, p] = imgs.map(|v| Image::from_vec(h, w, 3, v));
            out.push(EditedRender {
                total: t,
                parts: edit.objects.is_none().then_some([a, s, p]),
            });
        }
        Ok((orig, out))
    }
}

/// Conversions between the room frame (metres) and the edit frame (camera height 1).
struct Frames<'a> {
    desc: &'a SceneDesc,
    cz: f64,
}

impl Frames<'_> {
    fn to_edit(&self, p: DVec3) -> DVec3 {
        self.desc.to_camera(p) / self.cz
    }
    fn dir_to_edit(&self, d: DVec3) -> DVec3 {
        self.desc.dir_to_camera(d)
    }
    fn dir_to_room(&self, d: DVec3) -> DVec3 {
        rot_z(d, self.desc.yaw)
    }
}

struct Inserter<'a> {
    desc: &'a SceneDesc,
    lm: &'a Lightmaps,
    obj: &'a dyn Occluder,
    fr: Frames<'a>,
    /// Bounding sphere in the room frame.
    center: DVec3,
    radius: f64,
}

impl Inserter<'_> {
    /// The object's hit along a room-frame ray: room-frame distance, room-frame normal,
    /// albedo.
    fn obj_hit(&self, p: DVec3, d: DVec3, tmax: f64) -> Option<(f64, DVec3, Rgb)> {
        let cz = self.fr.cz;
        self.obj
            .hit(self.fr.to_edit(p), self.fr.dir_to_edit(d), tmax / cz)
            .map(|(t, n, a)| (t * cz, self.fr.dir_to_room(n), a))
    }

    /// Radiance of the object at `p` (normal `n`, albedo `a`): the room gathered over the
    /// hemisphere with `gather` cosine-weighted rays (other object parts count as dark) and
    /// the window sun where the object does not shadow it.
    fn object_radiance(&self, p: DVec3, n: DVec3, a: Rgb, gather: usize, key: u64) -> Rgb {
        // Off the surface by a thousandth of the camera height: ten times the inserted
        // mesh's own ray `t` floor (1e-4 in edit units), so that a gather ray never starts
        // inside that floor's reach of the triangle it leaves (a fixed 1e-4 m did, and left
        // speckle on the objects).
        let q = p + n * (1e-3 * self.fr.cz);
        let (t, b) = basis(n);
        let m = gather.max(1);
        let mut e = Rgb::ZERO;
        for k in 0..m {
            let u1 = ((k as f64 + 0.5) / m as f64 + unit(hash(&[key, 11]))).fract();
            let u2 = (k as f64 * 0.618_034 + unit(hash(&[key, 12]))).fract();
            let (r, phi) = (u1.sqrt(), 2.0 * PI * u2);
            let d = t * (r * phi.cos()) + b * (r * phi.sin()) + n * (1.0 - u1).max(0.0).sqrt();
            let Some(hit) = self.desc.trace(q, d) else {
                continue;
            };
            if self.obj_hit(q, d, hit.t).is_some() {
                continue;
            }
            e += hit_radiance(self.desc, self.lm, &hit, d);
        }
        let e_amb = e * (PI / m as f64) as f32;
        let mut e_sun = Rgb::ZERO;
        if let Some(s) = &self.desc.sun {
            if n.dot(s.dir) > 0.0 && self.obj_hit(q, s.dir, 1e3).is_none() {
                e_sun = self.desc.sun_irradiance(q, n);
            }
        }
        a * (1.0 / PI as f32) * (e_amb + e_sun)
    }

    /// Room-frame distance-to-sphere test along a ray.
    fn may_hit(&self, p: DVec3, d: DVec3, spread: f64) -> bool {
        let oc = self.center - p;
        let dist = oc.length();
        if dist <= self.radius {
            return true;
        }
        let ang = (self.radius / dist).asin() + spread;
        d.dot(oc / dist).clamp(-1.0, 1.0).acos() < ang
    }

    /// Irradiance the object removes at room point `p` (normal `n`): cone samples toward
    /// its bounding sphere; blocked ones swap the room behind for the object.
    fn delta_irradiance(&self, p: DVec3, n: DVec3, key: u64) -> Option<Rgb> {
        let oc = self.center - p;
        let dist = oc.length();
        if n.dot(oc) < -self.radius {
            return None;
        }
        let sin_c = (self.radius / dist.max(1e-9)).min(1.0);
        if sin_c < 0.02 {
            return None;
        }
        let inside = dist <= self.radius;
        let cos_c = if inside {
            -1.0
        } else {
            (1.0 - sin_c * sin_c).sqrt()
        };
        let axis = if inside { n } else { oc / dist };
        let (t, b) = basis(axis);
        let m = 32;
        let omega = 2.0 * PI * (1.0 - cos_c);
        let mut de = Rgb::ZERO;
        for k in 0..m {
            let u1 = ((k as f64 + 0.5) / m as f64 + unit(hash(&[key, 21]))).fract();
            let u2 = (k as f64 * 0.618_034 + unit(hash(&[key, 22]))).fract();
            let cz = 1.0 - u1 * (1.0 - cos_c);
            let sz = (1.0 - cz * cz).max(0.0).sqrt();
            let phi = 2.0 * PI * u2;
            let d = t * (sz * phi.cos()) + b * (sz * phi.sin()) + axis * cz;
            let c = n.dot(d);
            if c <= 0.0 {
                continue;
            }
            let Some(hit) = self.desc.trace(p, d) else {
                continue;
            };
            let Some((to, no, ao)) = self.obj_hit(p, d, hit.t) else {
                continue;
            };
            let behind = hit_radiance(self.desc, self.lm, &hit, d);
            let lobj = self.object_radiance(p + d * to, no, ao, 12, hash(&[key, k as u64]));
            de += (behind - lobj) * (c * omega / m as f64) as f32;
        }
        Some(de)
    }

    /// Room-frame irradiance of the light maps at a hit (everything but the direct sun).
    fn lightmap_irradiance(&self, hit: &Hit) -> Rgb {
        match hit.surface {
            Surface::Floor => self.lm.floor.sample(hit.p.x, hit.p.y),
            Surface::Ceiling => self.lm.ceiling.sample(hit.p.x, hit.p.y),
            Surface::Wall(k) => self.lm.walls[k].sample(hit.uv.x, hit.uv.y),
            Surface::Object(i, f) => {
                let ob = &self.desc.objects[i];
                self.lm.objects[i].sample(ob, f, ob.to_local(hit.p))
            }
        }
    }

    /// Edited radiance (camera units) of a room pixel whose original components are
    /// `(amb, sun, spec)`, hit at `hit` along room direction `d`.
    fn room_pixel(&self, hit: &Hit, d: DVec3, comps: [Rgb; 3], key: u64) -> Rgb {
        let [mut amb, mut sun, mut spec] = comps;
        let n = self.desc.normal(hit.surface);
        let p = hit.p + n * 1e-5;
        if let Some(de) = self.delta_irradiance(p, n, key) {
            let e = self.lightmap_irradiance(hit);
            let f = |e: f32, de: f32| {
                if e > 1e-9 {
                    (1.0 - de / e).clamp(0.0, 1.5)
                } else {
                    1.0
                }
            };
            amb *= Rgb::new(f(e.x, de.x), f(e.y, de.y), f(e.z, de.z));
        }
        if let Some(s) = &self.desc.sun {
            if sun.max_element() > 0.0 && self.may_hit(p, s.dir, s.radius) {
                let blocked = s
                    .samples
                    .iter()
                    .filter(|sd| self.obj_hit(p, **sd, 1e3).is_some())
                    .count();
                sun *= 1.0 - blocked as f32 / s.samples.len() as f32;
            }
        }
        if let (Surface::Floor, Some(alpha)) = (hit.surface, self.desc.floor.roughness) {
            let v = -d;
            let mirror = DVec3::new(d.x, d.y, -d.z);
            if self.may_hit(p, mirror, 3.0 * alpha + 0.05) {
                let f0 = self.desc.floor.f0;
                let k_n = 16;
                let mut ds = Rgb::ZERO;
                for k in 0..k_n {
                    let u1 = ((k as f64 + 0.5) / k_n as f64 + unit(hash(&[key, 31]))).fract();
                    let u2 = (k as f64 * 0.618_034 + unit(hash(&[key, 32]))).fract();
                    let hm = sample_vndf(v, alpha, u1, u2);
                    let vh = v.dot(hm);
                    let l = hm * (2.0 * vh) - v;
                    if l.z <= 1e-6 {
                        continue;
                    }
                    let Some(rh) = self.desc.trace(p, l) else {
                        continue;
                    };
                    let Some((to, no, ao)) = self.obj_hit(p, l, rh.t) else {
                        continue;
                    };
                    let behind = hit_radiance(self.desc, self.lm, &rh, l);
                    let lobj = self.object_radiance(p + l * to, no, ao, 12, hash(&[key, 40 + k]));
                    let wgt = schlick(f0, vh.max(0.0)) * smith_g1(l, alpha) / k_n as f64;
                    ds += (lobj - behind) * wgt as f32;
                }
                spec = (spec + ds).max(Rgb::ZERO);
            }
        }
        amb + sun + spec
    }
}

/// The original linear render (before the camera) with the objects inserted.
fn insert_objects(
    desc: &SceneDesc,
    lm: &Lightmaps,
    obj: &dyn Occluder,
    lin: &LinearRender,
    h: usize,
    w: usize,
) -> Vec<Rgb> {
    let cz = desc.camera.z;
    let (c, r) = obj.bounds();
    let ins = Inserter {
        desc,
        lm,
        obj,
        fr: Frames { desc, cz },
        center: desc.camera + rot_z(c * cz, desc.yaw),
        radius: r * cz,
    };
    let rows: Vec<Vec<Rgb>> = (0..h)
        .into_par_iter()
        .map(|i| {
            let mut out = Vec::with_capacity(w);
            for j in 0..w {
                let k = i * w + j;
                let key = hash(&[desc.salt, 0xED17, k as u64]);
                let d = rot_z(pixel_dir(i as f64 + 0.5, j as f64 + 0.5, h, w), desc.yaw);
                let comps = [lin.ambient[k], lin.sun[k], lin.spec[k]];
                let orig = comps[0] + comps[1] + comps[2];
                let near = ins.may_hit(desc.camera, d, 2.0 * PI / w as f64);
                let mut v = orig;
                let hit = desc.trace(desc.camera, d);
                if let Some(hit) = &hit {
                    // Room part, if the objects can affect this point at all.
                    let n = desc.normal(hit.surface);
                    let affected = (ins.center - hit.p).dot(n) > -ins.radius;
                    if affected {
                        v = ins.room_pixel(hit, d, comps, key);
                    }
                }
                if near {
                    // 2x2 rays for the objects' coverage.
                    let mut acc = Rgb::ZERO;
                    let mut covered = 0;
                    for s in 0..4u64 {
                        let row = i as f64 + 0.25 + 0.5 * (s / 2) as f64;
                        let col = j as f64 + 0.25 + 0.5 * (s % 2) as f64;
                        let ds = rot_z(pixel_dir(row, col, h, w), desc.yaw);
                        let tmax = desc.trace(desc.camera, ds).map_or(1e3, |hh| hh.t);
                        if let Some((t, n, a)) = ins.obj_hit(desc.camera, ds, tmax) {
                            acc += ins.object_radiance(
                                desc.camera + ds * t,
                                n,
                                a,
                                48,
                                hash(&[key, s]),
                            );
                            covered += 1;
                        }
                    }
                    if covered > 0 {
                        v = (acc + v * (4 - covered) as f32) / 4.0;
                    }
                }
                out.push(v);
            }
            out
        })
        .collect();
    rows.concat()
}
