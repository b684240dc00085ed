//! The procedural scene generator: draws one room (rectangular or L-shaped), its camera,
//! windows, doors, lamps, materials, sky and sun from the scene's random stream.

use crate::materials::{FloorMaterial, FloorPattern, SurfaceMaterial};
use crate::math::{atan2, cos, sin, DVec2, DVec3, PI};
use crate::outdoor::{Outdoor, Wave};
use crate::rng::hash;
use crate::scene::{
    CameraParams, Door, Emitter, Lamp, LampMount, Rect, Rgb, SceneDesc, Sun, Wall, Window,
};
use crate::texture::Texture;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

/// Number of stratified directions sampling the sun disk.
pub const SUN_SAMPLES: usize = 32;

/// A large open space's scale on the drawn room: its plan, its height, and the extra
/// windows and ceiling lamps a space of that size has.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hall {
    pub plan: f64,
    pub height: f64,
    pub extra_windows: usize,
    pub extra_lamps: usize,
}

/// Whether scene `salt` is a large open space (with probability `fraction`), and its
/// scale. Real panoramas show floors that reach close to the horizon and high ceilings,
/// which the 3-8 m rooms never do (issue 13). The training sets of session 14 use 0.2
/// (`synth --hall-fraction`); the default 0 renders every split recorded before halls.
/// The draw comes from the scene's own stream, so the other scenes of a run draw exactly
/// what they draw without halls.
pub fn hall_of(salt: u64, fraction: f64) -> Option<Hall> {
    if fraction <= 0.0 {
        return None;
    }
    let mut r = ChaCha8Rng::seed_from_u64(hash(&[salt, 0x4A11_5CA1E]));
    if !r.random_bool(fraction.min(1.0)) {
        return None;
    }
    Some(Hall {
        plan: r.random_range(1.6..2.8),
        height: r.random_range(1.15..1.8),
        extra_windows: r.random_range(1..=4),
        extra_lamps: r.random_range(2..=7),
    })
}

fn rgb(r: f64, g: f64, b: f64) -> Rgb {
    Rgb::new(r as f32, g as f32, b as f32)
}

fn jitter(rng: &mut ChaCha8Rng, c: Rgb, amount: f64) -> Rgb {
    let mut f = || 1.0 + rng.random_range(-amount..amount) as f32;
    Rgb::new(c.x * f(), c.y * f(), c.z * f())
}

/// Picks an index with probability proportional to `weights`.
fn pick(rng: &mut ChaCha8Rng, weights: &[f64]) -> usize {
    let total: f64 = weights.iter().sum();
    let mut x = rng.random_range(0.0..total.max(1e-12));
    for (i, w) in weights.iter().enumerate() {
        if x < *w {
            return i;
        }
        x -= w;
    }
    weights.len() - 1
}

/// Stratified directions on a disk of angular radius `r` around `dir` (Vogel spiral).
pub fn sun_disk_samples(dir: DVec3, r: f64, k: usize) -> Vec<DVec3> {
    let (t, b) = crate::math::basis(dir);
    let golden = PI * (3.0 - 5.0f64.sqrt());
    (0..k)
        .map(|i| {
            let rho = r * ((i as f64 + 0.5) / k as f64).sqrt();
            let phi = i as f64 * golden;
            (dir + t * (rho * cos(phi)) + b * (rho * sin(phi))).normalize()
        })
        .collect()
}

fn floor_material(
    rng: &mut ChaCha8Rng,
    textures: &[Arc<Texture>],
    salt: u64,
) -> (FloorMaterial, Option<String>) {
    let mut weights = vec![0.40, 0.25, 0.15];
    if !textures.is_empty() {
        weights.push(0.20);
    }
    let kind = pick(rng, &weights);
    let (pattern, roughness, name) = match kind {
        0 => {
            let woods = [
                rgb(0.42, 0.27, 0.15),
                rgb(0.30, 0.18, 0.09),
                rgb(0.16, 0.09, 0.05),
                rgb(0.48, 0.38, 0.27),
                rgb(0.33, 0.29, 0.24),
            ];
            let pick_c = woods[rng.random_range(0..woods.len())];
            let base = jitter(rng, pick_c, 0.08);
            (
                FloorPattern::Wood {
                    plank_width: rng.random_range(0.09..0.22),
                    plank_length: rng.random_range(0.7..2.2),
                    along_x: rng.random_bool(0.5),
                    base,
                    variation: rng.random_range(0.06..0.2),
                    grain: rng.random_range(0.1..0.3),
                },
                Some(rng.random_range(0.04..0.3)),
                None,
            )
        }
        1 => {
            let tiles = [
                rgb(0.70, 0.68, 0.64),
                rgb(0.55, 0.52, 0.47),
                rgb(0.35, 0.34, 0.33),
                rgb(0.62, 0.55, 0.45),
                rgb(0.78, 0.78, 0.77),
            ];
            let pick_c = tiles[rng.random_range(0..tiles.len())];
            let base = jitter(rng, pick_c, 0.05);
            let grout = base * rng.random_range(0.5..0.9) as f32;
            (
                FloorPattern::Tiles {
                    size: rng.random_range(0.3..0.8),
                    grout_width: rng.random_range(0.002..0.006),
                    grout,
                    base,
                    variation: rng.random_range(0.01..0.05),
                    marble: rng.random_range(0.0..0.25),
                },
                Some(rng.random_range(0.02..0.15)),
                None,
            )
        }
        2 => {
            let carpets = [
                rgb(0.45, 0.40, 0.33),
                rgb(0.30, 0.30, 0.31),
                rgb(0.55, 0.50, 0.42),
                rgb(0.22, 0.24, 0.28),
            ];
            let pick_c = carpets[rng.random_range(0..carpets.len())];
            let base = jitter(rng, pick_c, 0.06);
            (
                FloorPattern::Carpet {
                    base,
                    variation: rng.random_range(0.03..0.08),
                },
                None,
                None,
            )
        }
        _ => {
            let tex = textures[rng.random_range(0..textures.len())].clone();
            let name = tex.name.clone();
            let tint = jitter(rng, Rgb::ONE, 0.08) * rng.random_range(0.8..1.1) as f32;
            (
                FloorPattern::Image {
                    texture: tex,
                    tile_m: rng.random_range(1.2..2.5),
                    tint,
                    rotate: rng.random_bool(0.5),
                },
                Some(rng.random_range(0.04..0.3)),
                Some(name),
            )
        }
    };
    let mut m = FloorMaterial {
        pattern,
        roughness,
        f0: rng.random_range(0.03..0.05),
        salt,
        mean_albedo: Rgb::ZERO,
    };
    m.mean_albedo = m.estimate_mean();
    (m, name)
}

/// Tries to place a rectangle of width `w` on wall `k` between `z0` and `z1`, clear of
/// everything already on that wall.
fn place_on_wall(
    rng: &mut ChaCha8Rng,
    wall: &Wall,
    taken: &[Rect],
    w: f64,
    (z0, z1): (f64, f64),
    (end_gap, gap): (f64, f64),
) -> Option<Rect> {
    if wall.len < w + 2.0 * end_gap {
        return None;
    }
    for _ in 0..12 {
        let u0 = rng.random_range(end_gap..=(wall.len - end_gap - w));
        let r = Rect {
            u0,
            u1: u0 + w,
            z0,
            z1,
        };
        if taken.iter().all(|t| !r.overlaps(t, gap)) {
            return Some(r);
        }
    }
    None
}

/// Draws scene `index` of run `seed` (the stream must be the scene's own); a share
/// `hall_fraction` of the scenes are large open spaces ([`hall_of`]).
pub fn generate(
    rng: &mut ChaCha8Rng,
    salt: u64,
    textures: &[Arc<Texture>],
    hall_fraction: f64,
) -> SceneDesc {
    // Room shape.
    let hall = hall_of(salt, hall_fraction);
    let (plan, tall) = hall.map_or((1.0, 1.0), |h| (h.plan, h.height));
    let w: f64 = rng.random_range(3.0..8.0) * plan;
    let d: f64 = rng.random_range(3.0..8.0) * plan;
    let height: f64 = rng.random_range(2.4..3.2) * tall;
    let l_shape = rng.random_bool(0.3) && w > 3.6 && d > 3.6;
    let polygon: Vec<DVec2> = if l_shape {
        let a = rng.random_range(1.2..(w - 2.0).max(1.3));
        let b = rng.random_range(1.2..(d - 2.0).max(1.3));
        vec![
            DVec2::new(0.0, 0.0),
            DVec2::new(w, 0.0),
            DVec2::new(w, d - b),
            DVec2::new(w - a, d - b),
            DVec2::new(w - a, d),
            DVec2::new(0.0, d),
        ]
    } else {
        vec![
            DVec2::new(0.0, 0.0),
            DVec2::new(w, 0.0),
            DVec2::new(w, d),
            DVec2::new(0.0, d),
        ]
    };
    let n = polygon.len();
    let walls: Vec<Wall> = (0..n)
        .map(|k| Wall::new(polygon[k], polygon[(k + 1) % n]))
        .collect();

    let (floor, floor_texture_name) = floor_material(rng, textures, hash(&[salt, 0xF100]));
    let mut scene = SceneDesc {
        salt,
        polygon,
        walls,
        convex: !l_shape,
        height,
        bbox_min: DVec2::new(0.0, 0.0),
        bbox_max: DVec2::new(w, d),
        camera: DVec3::ZERO,
        yaw: rng.random_range(-PI..PI),
        windows: vec![],
        doors: vec![],
        lamps: vec![],
        emitters: vec![],
        floor,
        wall_material: SurfaceMaterial {
            base: Rgb::ONE,
            variation: 0.0,
            salt: 0,
        },
        ceiling_material: SurfaceMaterial {
            base: Rgb::ONE,
            variation: 0.0,
            salt: 0,
        },
        baseboard_height: 0.0,
        baseboard_albedo: Rgb::ONE,
        tripod: None,
        sun: None,
        outdoor: Outdoor {
            zenith: Rgb::ONE,
            horizon: Rgb::ONE,
            ground: Rgb::ONE,
            skyline_base: 0.0,
            skyline: vec![],
            skyline_color: Rgb::ONE,
            sun: None,
            salt,
            env: None,
        },
        glass_transmission: 0.88,
        camera_params: CameraParams {
            exposure_target: 0.2,
            white_balance: Rgb::ONE,
            noise_a: 0.0,
            noise_b: 0.0,
            jpeg_quality: 90,
        },
        floor_texture_name,
        objects: vec![],
        wall_finish: crate::walls::WallFinish::default(),
        camera_fx: crate::camera_fx::CameraFx::default(),
    };

    // Camera: inside, at least 0.6 m from every wall.
    let mut cam = DVec2::new(0.5 * w, 0.5 * d.min(2.0));
    for _ in 0..200 {
        let x = rng.random_range(0.6..(w - 0.6));
        let y = rng.random_range(0.6..(d - 0.6));
        if scene.inside_xy(x, y) && scene.wall_clearance(x, y) >= 0.6 {
            cam = DVec2::new(x, y);
            break;
        }
    }
    let cam_h = rng.random_range(1.2..1.7f64).min(height - 0.5);
    scene.camera = DVec3::new(cam.x, cam.y, cam_h);

    // Paint.
    let paints = [
        rgb(0.80, 0.79, 0.76),
        rgb(0.80, 0.75, 0.66),
        rgb(0.66, 0.68, 0.70),
        rgb(0.72, 0.65, 0.53),
        rgb(0.56, 0.56, 0.55),
        rgb(0.78, 0.77, 0.72),
    ];
    let paint = paints[rng.random_range(0..paints.len())];
    scene.wall_material = SurfaceMaterial {
        base: jitter(rng, paint, 0.03) * rng.random_range(0.85..1.05) as f32,
        variation: rng.random_range(0.01..0.05),
        salt: hash(&[salt, 0xA11]),
    };
    scene.ceiling_material = SurfaceMaterial {
        base: jitter(rng, rgb(0.84, 0.84, 0.82), 0.02) * rng.random_range(0.9..1.03) as f32,
        variation: rng.random_range(0.005..0.03),
        salt: hash(&[salt, 0xCE1]),
    };
    scene.baseboard_height = rng.random_range(0.06..0.14);
    scene.baseboard_albedo = if rng.random_bool(0.7) {
        rgb(0.82, 0.82, 0.80)
    } else {
        scene.floor.mean_albedo * 0.8
    };

    // Windows (1-3), a glass door sometimes.
    let mut taken: Vec<Vec<Rect>> = vec![vec![]; n];
    let n_windows = 1 + pick(rng, &[0.4, 0.4, 0.2]) + hall.map_or(0, |h| h.extra_windows);
    let lengths: Vec<f64> = scene
        .walls
        .iter()
        .map(|w| if w.len >= 1.2 { w.len } else { 0.0 })
        .collect();
    let frame_colors = [
        rgb(0.82, 0.82, 0.80),
        rgb(0.05, 0.05, 0.05),
        rgb(0.30, 0.19, 0.10),
    ];
    let frame_albedo = frame_colors[pick(rng, &[0.6, 0.25, 0.15])];
    for _ in 0..n_windows {
        for _attempt in 0..6 {
            let k = pick(rng, &lengths);
            let wall = &scene.walls[k];
            let glass_door = rng.random_bool(0.25);
            let (width, z0, z1) = if glass_door {
                let width = rng.random_range(0.8..1.9f64).min(wall.len - 0.4);
                (width, 0.0, rng.random_range(2.0..2.4f64).min(height - 0.1))
            } else {
                let width = rng.random_range(0.8..3.0f64).min(wall.len - 0.4);
                let sill = rng.random_range(0.2..1.0);
                let top = rng
                    .random_range((sill + 0.9f64).max(1.9)..=(height - 0.12))
                    .min(height - 0.12);
                (width, sill, top)
            };
            if width < 0.5 || z1 - z0 < 0.6 {
                continue;
            }
            if let Some(rect) = place_on_wall(rng, wall, &taken[k], width, (z0, z1), (0.15, 0.2)) {
                let panes_u = ((width / rng.random_range(0.45..1.3)).round() as usize).clamp(1, 5);
                let panes_z = if z1 - z0 > 1.3 && rng.random_bool(0.4) {
                    2
                } else {
                    1
                };
                let mut win = Window {
                    wall: k,
                    rect,
                    frame: rng.random_range(0.035..0.07),
                    panes_u,
                    panes_z,
                    bar: rng.random_range(0.025..0.05),
                    frame_albedo,
                    sky_radiance: Rgb::ZERO,
                    ground_radiance: Rgb::ZERO,
                    glass_fraction: 1.0,
                    blind: None,
                };
                win.glass_fraction = win.compute_glass_fraction();
                taken[k].push(rect);
                scene.windows.push(win);
                break;
            }
        }
    }

    // Doors (0-2).
    let n_doors = pick(rng, &[0.3, 0.5, 0.2]);
    let leafs = [
        rgb(0.78, 0.78, 0.76),
        rgb(0.32, 0.20, 0.11),
        rgb(0.55, 0.42, 0.30),
        rgb(0.45, 0.47, 0.50),
    ];
    for _ in 0..n_doors {
        for _attempt in 0..6 {
            let k = pick(rng, &lengths);
            let width = rng.random_range(0.75..0.95);
            let top = rng.random_range(2.0..2.15f64).min(height - 0.15);
            if let Some(rect) = place_on_wall(
                rng,
                &scene.walls[k],
                &taken[k],
                width,
                (0.0, top),
                (0.1, 0.15),
            ) {
                taken[k].push(rect);
                let leaf = leafs[pick(rng, &[0.55, 0.2, 0.15, 0.1])];
                scene.doors.push(Door {
                    wall: k,
                    rect,
                    casing: rng.random_range(0.05..0.08),
                    open: rng.random_bool(0.4),
                    leaf_albedo: jitter(rng, leaf, 0.03),
                    casing_albedo: rgb(0.80, 0.80, 0.78),
                    dim_radiance: Rgb::ZERO,
                    depth: rng.random_range(1.0..3.5),
                    handle_right: rng.random_bool(0.5),
                    style: crate::fittings::DoorStyle::Flat,
                });
                break;
            }
        }
    }

    // Lamps (0-3): ceiling panels or wall sconces.
    let n_lamps = pick(rng, &[0.35, 0.3, 0.2, 0.15]) + hall.map_or(0, |h| h.extra_lamps);
    let warmth = rng.random_range(0.0..1.0f64);
    let lamp_color = rgb(1.0, 0.86 - 0.12 * warmth, 0.70 - 0.25 * warmth);
    let lamp_power = rng.random_range(0.6..2.0);
    for _ in 0..n_lamps {
        if rng.random_bool(0.7) {
            for _attempt in 0..20 {
                let x = rng.random_range(0.5..(w - 0.5));
                let y = rng.random_range(0.5..(d - 0.5));
                if !scene.inside_xy(x, y) || scene.wall_clearance(x, y) < 0.5 {
                    continue;
                }
                let far = scene.lamps.iter().all(|l| {
                    let c =
                        l.polygon.iter().fold(DVec3::ZERO, |s, q| s + *q) / l.polygon.len() as f64;
                    (DVec2::new(c.x, c.y) - DVec2::new(x, y)).length() > 1.0
                });
                if !far {
                    continue;
                }
                let z = height - 1e-4;
                let shape = pick(rng, &[0.4, 0.4, 0.2]);
                let poly: Vec<DVec3> = match shape {
                    0 => {
                        let r = rng.random_range(0.1..0.28);
                        (0..12)
                            .map(|i| {
                                let a = i as f64 / 12.0 * 2.0 * PI;
                                DVec3::new(x + r * cos(a), y + r * sin(a), z)
                            })
                            .collect()
                    }
                    1 => {
                        let s = rng.random_range(0.12..0.3);
                        vec![
                            DVec3::new(x - s, y - s, z),
                            DVec3::new(x + s, y - s, z),
                            DVec3::new(x + s, y + s, z),
                            DVec3::new(x - s, y + s, z),
                        ]
                    }
                    _ => {
                        let (a, b) = if rng.random_bool(0.5) {
                            (0.6, 0.15)
                        } else {
                            (0.15, 0.6)
                        };
                        vec![
                            DVec3::new(x - a, y - b, z),
                            DVec3::new(x + a, y - b, z),
                            DVec3::new(x + a, y + b, z),
                            DVec3::new(x - a, y + b, z),
                        ]
                    }
                };
                if poly
                    .iter()
                    .any(|q| !scene.inside_xy(q.x, q.y) || scene.wall_clearance(q.x, q.y) < 0.2)
                {
                    continue;
                }
                let area = polygon_area_xy(&poly);
                let radiance = lamp_color * (lamp_power / (PI * area)).clamp(4.0, 80.0) as f32;
                scene.emitters.push(Emitter {
                    polygon: poly.clone(),
                    normal: -DVec3::Z,
                    radiance,
                });
                scene.lamps.push(Lamp {
                    mount: LampMount::Ceiling,
                    polygon: poly,
                    rect: None,
                    radiance,
                });
                break;
            }
        } else {
            for _attempt in 0..8 {
                let k = pick(rng, &lengths);
                let sw = rng.random_range(0.12..0.22);
                let sh = rng.random_range(0.15..0.32);
                let zc = rng.random_range(1.55..(height - 0.5).clamp(1.6, 2.0));
                let wall = scene.walls[k].clone();
                let Some(rect) = place_on_wall(
                    rng,
                    &wall,
                    &taken[k],
                    sw,
                    (zc - 0.5 * sh, zc + 0.5 * sh),
                    (0.3, 0.25),
                ) else {
                    continue;
                };
                taken[k].push(rect);
                let n3 = wall.normal3();
                let off = n3 * 1e-4;
                let poly: Vec<DVec3> = wall.corners(&rect).iter().map(|&q| q + off).collect();
                let area = sw * sh;
                let radiance =
                    lamp_color * (0.35 * lamp_power / (PI * area)).clamp(4.0, 60.0) as f32;
                // Front face, plus glowing top and bottom faces 6 cm deep that wash the wall.
                let depth = n3 * 0.06;
                scene.emitters.push(Emitter {
                    polygon: poly.iter().map(|q| *q + depth).collect(),
                    normal: n3,
                    radiance,
                });
                for (za, up) in [(rect.z1, 1.0), (rect.z0, -1.0)] {
                    let face = vec![
                        wall.point(rect.u0, za) + off,
                        wall.point(rect.u1, za) + off,
                        wall.point(rect.u1, za) + off + depth,
                        wall.point(rect.u0, za) + off + depth,
                    ];
                    scene.emitters.push(Emitter {
                        polygon: face,
                        normal: DVec3::Z * up,
                        radiance: radiance * 1.5,
                    });
                }
                scene.lamps.push(Lamp {
                    mount: LampMount::Sconce(k),
                    polygon: poly,
                    rect: Some(rect),
                    radiance,
                });
                break;
            }
        }
    }

    // Sky, outdoors and sun.
    let sunny = rng.random_bool(0.7) && !scene.windows.is_empty();
    let sky_scale = if sunny {
        rng.random_range(0.9..1.8)
    } else {
        rng.random_range(0.6..1.4)
    };
    let (zenith, horizon) = if sunny {
        (rgb(0.30, 0.48, 0.95), rgb(0.85, 0.92, 1.0))
    } else {
        let g = rng.random_range(0.9..1.0);
        (rgb(1.0, 1.0, 1.02) * 1.3, rgb(g, g, g + 0.02))
    };
    // Lawn, paving, earth; sunlit ground is about half as bright as the horizon sky.
    let ground_tints = [
        rgb(0.24, 0.27, 0.19),
        rgb(0.30, 0.29, 0.27),
        rgb(0.27, 0.25, 0.21),
    ];
    let ground_gain: f32 = if sunny {
        rng.random_range(1.6..2.6)
    } else {
        rng.random_range(0.8..1.3)
    };
    let ground = ground_tints[rng.random_range(0..3)] * ground_gain;
    let mut skyline = Vec::new();
    for _ in 0..4 {
        skyline.push(Wave {
            freq: rng.random_range(1..12) as f64,
            amp: rng.random_range(0.005..0.035),
            phase: rng.random_range(0.0..2.0 * PI),
        });
    }
    let sk_colors = [
        rgb(0.10, 0.14, 0.07),
        rgb(0.22, 0.21, 0.20),
        rgb(0.16, 0.17, 0.12),
    ];
    let skyline_color = sk_colors[rng.random_range(0..3)] * if sunny { 2.2 } else { 1.3 };
    let mut sun_dir = None;
    if sunny {
        // Aim the sun at a window (weighted by area) so that its light enters.
        let areas: Vec<f64> = scene.windows.iter().map(|w| w.rect.area()).collect();
        let wi = pick(rng, &areas);
        let nin = scene.walls[scene.windows[wi].wall].n;
        let out_az = atan2(-nin.x, -nin.y);
        let az = out_az + rng.random_range(-1.0..1.0);
        let el = rng.random_range(15.0f64..70.0).to_radians();
        let dir = crate::math::angles_to_dir(az, el);
        let radius = rng.random_range(0.5f64..1.6).to_radians();
        let strength = rng.random_range(3.0..10.0) * sky_scale;
        scene.sun = Some(Sun {
            dir,
            radius,
            irradiance: rgb(1.0, 0.95, 0.87) * (strength * scene.glass_transmission as f64) as f32,
            samples: sun_disk_samples(dir, radius, SUN_SAMPLES),
        });
        sun_dir = Some(dir);
    }
    scene.outdoor = Outdoor {
        zenith: zenith * sky_scale as f32,
        horizon: horizon * sky_scale as f32,
        ground: ground * sky_scale as f32,
        skyline_base: rng.random_range(0.0..0.06),
        skyline,
        skyline_color: skyline_color * sky_scale as f32,
        sun: sun_dir.map(|s| (s, rgb(1.0, 0.95, 0.85) * (0.8 * sky_scale) as f32)),
        salt: hash(&[salt, 0x0D]),
        env: None,
    };
    let outdoor = scene.outdoor.clone();
    for win in &mut scene.windows {
        let n_out = -scene.walls[win.wall].normal3();
        win.sky_radiance = outdoor.window_mean(n_out, true);
        win.ground_radiance = outdoor.window_mean(n_out, false);
    }

    // Tripod blob at the nadir sometimes.
    if rng.random_bool(0.35) {
        let r = rng.random_range(0.1..0.28);
        scene.tripod = Some((crate::math::atan2(r, cam_h), rgb(0.04, 0.04, 0.045)));
    }

    scene.camera_params = CameraParams {
        exposure_target: rng.random_range(0.16..0.38),
        white_balance: Rgb::new(
            rng.random_range(0.93..1.07),
            1.0,
            rng.random_range(0.93..1.07),
        ),
        noise_a: rng.random_range(0.0002..0.0012),
        noise_b: rng.random_range(1e-6..1e-5),
        jpeg_quality: rng.random_range(82..=95),
    };
    scene
}

fn polygon_area_xy(p: &[DVec3]) -> f64 {
    let n = p.len();
    let mut a = 0.0;
    for k in 0..n {
        let (q0, q1) = (p[k], p[(k + 1) % n]);
        a += q0.x * q1.y - q1.x * q0.y;
    }
    0.5 * a.abs()
}
