//! Domain randomisation on top of the base room of [`crate::generate`], drawn from a stream
//! of its own (so the base room is unchanged): floor, wall and door finishes, closets,
//! blinds, curtains, kitchen runs, radiators, vents, outlets, stairs, ceiling fans and
//! pendant lamps, the tripod, a real outdoor HDR behind the windows with its sun, and the
//! 360° camera's look. Everything placed here is geometry the renderer traces, so the
//! semantic, component and mask ground truth stays exact.

use crate::camera_fx::CameraFx;
use crate::env::{yaw_for_sun, EnvMap, EnvView};
use crate::fittings::{Blind, DoorStyle};
use crate::generate::{sun_disk_samples, SUN_SAMPLES};
use crate::math::{atan2, cos, sin, DVec2, DVec3, PI};
use crate::objects::{BoxObject, Pattern};
use crate::rng::hash;
use crate::scene::{Door, Emitter, LampMount, Rect, Rgb, SceneDesc, Sun, Wall};
use crate::walls::{WallFinish, WallTexture};
use pano_core::semantic;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Arc;

fn rgb(r: f64, g: f64, b: f64) -> Rgb {
    Rgb::new(r as f32, g as f32, b as f32)
}

fn pick_rgb(rng: &mut ChaCha8Rng, palette: &[[f64; 3]]) -> Rgb {
    let c = palette[rng.random_range(0..palette.len())];
    let f = rng.random_range(0.9..1.1);
    rgb(c[0] * f, c[1] * f, c[2] * f)
}

/// What the walls already hold, per wall, as wall rectangles.
fn occupancy(scene: &SceneDesc) -> Vec<Vec<Rect>> {
    let mut taken = vec![vec![]; scene.walls.len()];
    for w in &scene.windows {
        taken[w.wall].push(w.rect);
    }
    for d in &scene.doors {
        taken[d.wall].push(d.rect);
    }
    for l in &scene.lamps {
        if let (LampMount::Sconce(k), Some(r)) = (l.mount, l.rect) {
            taken[k].push(r);
        }
    }
    taken
}

/// Draws everything of this module into `scene`.
pub fn furnish(scene: &mut SceneDesc, salt: u64, envs: &[Arc<EnvMap>]) {
    let mut rng = ChaCha8Rng::seed_from_u64(hash(&[salt, 0xF0_2A15]));
    let rng = &mut rng;
    if crate::floors::randomise(&mut scene.floor, rng)
        && !matches!(
            scene.floor.pattern,
            crate::materials::FloorPattern::Image { .. }
        )
    {
        scene.floor_texture_name = None;
    }
    finish_walls(scene, rng);
    style_doors(scene, rng);
    let mut taken = occupancy(scene);
    add_closet(scene, rng, &mut taken);
    add_blinds(scene, rng);
    add_curtains(scene, rng, &mut taken);
    add_kitchen(scene, rng, &mut taken);
    add_radiators(scene, rng, &mut taken);
    add_wall_details(scene, rng, &mut taken);
    add_stairs(scene, rng, &mut taken);
    add_ceiling_things(scene, rng);
    outdoor_env(scene, rng, envs);
    camera_look(scene, rng);
}

fn finish_walls(scene: &mut SceneDesc, rng: &mut ChaCha8Rng) {
    const PAINTS: [[f64; 3]; 10] = [
        [0.80, 0.79, 0.76],
        [0.70, 0.70, 0.70],
        [0.55, 0.55, 0.54],
        [0.66, 0.62, 0.55],
        [0.52, 0.58, 0.50],
        [0.50, 0.58, 0.66],
        [0.74, 0.66, 0.52],
        [0.35, 0.36, 0.38],
        [0.62, 0.52, 0.48],
        [0.85, 0.84, 0.80],
    ];
    if rng.random_bool(0.4) {
        scene.wall_material.base = pick_rgb(rng, &PAINTS);
    }
    let n = scene.walls.len();
    let mut tints = vec![Rgb::ONE; n];
    if rng.random_bool(0.25) {
        let k = rng.random_range(0..n);
        let accent = pick_rgb(rng, &PAINTS);
        tints[k] = accent / scene.wall_material.base.max(Rgb::splat(0.05));
    }
    let texture = match rng.random_range(0..20) {
        0..=8 => WallTexture::Smooth,
        9..=14 => WallTexture::Plaster {
            amount: rng.random_range(0.03..0.12),
        },
        15..=16 => WallTexture::Stripes {
            pitch: rng.random_range(0.05..0.3),
            contrast: rng.random_range(0.05..0.25),
        },
        _ => WallTexture::Brick {
            course: rng.random_range(0.065..0.085),
            brick: rng.random_range(0.2..0.26),
        },
    };
    let crown = rng.random_bool(0.35).then(|| {
        (
            rng.random_range(0.05..0.16),
            rgb(0.84, 0.84, 0.82) * rng.random_range(0.85..1.05) as f32,
        )
    });
    scene.wall_finish = WallFinish {
        tints,
        texture,
        crown,
    };
    if rng.random_bool(0.5) {
        scene.baseboard_height = rng.random_range(0.04..0.22);
        scene.baseboard_albedo = match rng.random_range(0..3) {
            0 => rgb(0.85, 0.85, 0.83),
            1 => scene.wall_material.base * 0.85,
            _ => scene.floor.mean_albedo * 0.7,
        };
    }
}

fn style_doors(scene: &mut SceneDesc, rng: &mut ChaCha8Rng) {
    for d in &mut scene.doors {
        if rng.random_bool(0.45) {
            d.style = DoorStyle::Panels {
                rows: rng.random_range(1..4),
            };
        }
        d.casing_albedo = if rng.random_bool(0.7) {
            rgb(0.82, 0.82, 0.80) * rng.random_range(0.9..1.05) as f32
        } else {
            d.leaf_albedo * 0.9
        };
    }
}

/// Finds `[u0, u0 + width]` on wall `k`, `end_gap` from its ends, whose rectangle
/// `z0..z1` keeps `gap` from everything already on the wall.
fn free_span(
    rng: &mut ChaCha8Rng,
    wall: &Wall,
    taken: &[Rect],
    width: f64,
    (z0, z1): (f64, f64),
    (end_gap, gap): (f64, f64),
) -> Option<Rect> {
    if wall.len < width + 2.0 * end_gap {
        return None;
    }
    for _ in 0..16 {
        let u0 = rng.random_range(end_gap..=(wall.len - end_gap - width));
        let r = Rect {
            u0,
            u1: u0 + width,
            z0,
            z1,
        };
        if taken.iter().all(|t| !r.overlaps(t, gap)) {
            return Some(r);
        }
    }
    None
}

/// A box standing against wall `k` over wall rectangle `r`, `offset` off the wall and
/// `depth` deep, its front (+y) facing into the room.
fn wall_box(wall: &Wall, r: &Rect, offset: f64, depth: f64) -> (DVec3, DVec3, f64) {
    let mid = wall.point(0.5 * (r.u0 + r.u1), 0.5 * (r.z0 + r.z1));
    let c = mid + wall.normal3() * (offset + 0.5 * depth);
    let half = DVec3::new(0.5 * (r.u1 - r.u0), 0.5 * depth, 0.5 * (r.z1 - r.z0));
    (c, half, atan2(wall.t.y, wall.t.x))
}

/// Whether a box's footprint lies inside the room and keeps `clear` metres from the camera
/// (boxes entirely above the camera's head need no clearance).
fn fits(scene: &SceneDesc, c: DVec3, half: DVec3, yaw: f64, clear: f64) -> bool {
    let (ax, ay) = (
        DVec2::new(cos(yaw), sin(yaw)),
        DVec2::new(-sin(yaw), cos(yaw)),
    );
    let c2 = DVec2::new(c.x, c.y);
    for (a, b) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
        let q = c2 + ax * (a * half.x * 0.999) + ay * (b * half.y * 0.999);
        if !scene.inside_xy(q.x, q.y) {
            return false;
        }
    }
    if c.z - half.z > scene.camera.z + 0.25 {
        return true;
    }
    // Distance from the camera to the footprint (in the box frame).
    let q = DVec2::new(scene.camera.x, scene.camera.y) - c2;
    let (lx, ly) = (q.dot(ax).abs() - half.x, q.dot(ay).abs() - half.y);
    DVec2::new(lx.max(0.0), ly.max(0.0)).length() >= clear
}

#[allow(clippy::too_many_arguments)]
fn push_box(
    scene: &mut SceneDesc,
    kind: &'static str,
    (center, half, yaw): (DVec3, DVec3, f64),
    class: u8,
    albedo: Rgb,
    pattern: Pattern,
    front: u8,
    emission: Option<Rgb>,
) {
    let salt = hash(&[scene.salt, 0x0B, scene.objects.len() as u64]);
    let ob = BoxObject {
        kind,
        center,
        half,
        yaw,
        class,
        albedo,
        pattern,
        front,
        emission,
        salt,
    };
    if let Some(e) = emission {
        for (polygon, normal) in ob.emitting_faces() {
            scene.emitters.push(Emitter {
                polygon,
                normal,
                radiance: e,
            });
        }
    }
    scene.objects.push(ob);
}

fn long_walls(scene: &SceneDesc, min: f64) -> Vec<f64> {
    scene
        .walls
        .iter()
        .map(|w| if w.len >= min { w.len } else { 0.0 })
        .collect()
}

fn pick_wall(rng: &mut ChaCha8Rng, weights: &[f64]) -> Option<usize> {
    let total: f64 = weights.iter().sum();
    if total <= 0.0 {
        return None;
    }
    let mut x = rng.random_range(0.0..total);
    for (i, w) in weights.iter().enumerate() {
        if x < *w {
            return Some(i);
        }
        x -= w;
    }
    None
}

fn add_closet(scene: &mut SceneDesc, rng: &mut ChaCha8Rng, taken: &mut [Vec<Rect>]) {
    if !rng.random_bool(0.3) {
        return;
    }
    let weights = long_walls(scene, 1.8);
    for _ in 0..6 {
        let Some(k) = pick_wall(rng, &weights) else {
            return;
        };
        let width = rng.random_range(1.1..2.6f64).min(scene.walls[k].len - 0.3);
        let top = rng.random_range(2.0..2.35f64).min(scene.height - 0.08);
        let wall = scene.walls[k].clone();
        let Some(rect) = free_span(rng, &wall, &taken[k], width, (0.0, top), (0.1, 0.12)) else {
            continue;
        };
        taken[k].push(rect);
        const LEAVES: [[f64; 3]; 4] = [
            [0.80, 0.80, 0.78],
            [0.70, 0.69, 0.66],
            [0.40, 0.28, 0.17],
            [0.60, 0.50, 0.38],
        ];
        let leaf = pick_rgb(rng, &LEAVES);
        scene.doors.push(Door {
            wall: k,
            rect,
            casing: rng.random_range(0.04..0.07),
            open: false,
            leaf_albedo: leaf,
            casing_albedo: rgb(0.82, 0.82, 0.80),
            dim_radiance: Rgb::ZERO,
            depth: 0.6,
            handle_right: false,
            style: DoorStyle::Closet {
                leaves: rng.random_range(2..5),
                louvred: rng.random_bool(0.3),
            },
        });
        return;
    }
}

fn add_blinds(scene: &mut SceneDesc, rng: &mut ChaCha8Rng) {
    for w in &mut scene.windows {
        if w.rect.z0 <= 0.0 || !rng.random_bool(0.3) {
            continue;
        }
        let inner = w.rect.inset(w.frame);
        let bottom = inner.z0 + (inner.z1 - inner.z0) * rng.random_range(0.2..0.95);
        w.blind = Some(Blind {
            bottom,
            pitch: rng.random_range(0.025..0.06),
            albedo: if rng.random_bool(0.7) {
                rgb(0.80, 0.80, 0.78)
            } else {
                rgb(0.45, 0.36, 0.26)
            },
            openness: rng.random_range(0.03..0.15),
        });
        w.glass_fraction = w.compute_glass_fraction();
    }
}

fn add_curtains(scene: &mut SceneDesc, rng: &mut ChaCha8Rng, taken: &mut [Vec<Rect>]) {
    const CLOTH: [[f64; 3]; 6] = [
        [0.80, 0.78, 0.72],
        [0.65, 0.62, 0.55],
        [0.40, 0.40, 0.42],
        [0.25, 0.30, 0.42],
        [0.45, 0.22, 0.18],
        [0.55, 0.50, 0.35],
    ];
    for i in 0..scene.windows.len() {
        if !rng.random_bool(0.25) {
            continue;
        }
        let (k, r) = (scene.windows[i].wall, scene.windows[i].rect);
        let wall = scene.walls[k].clone();
        let cw = rng.random_range(0.2..0.5);
        let z0 = if rng.random_bool(0.6) {
            0.0
        } else {
            (r.z0 - 0.15).max(0.0)
        };
        let z1 = (r.z1 + rng.random_range(0.05..0.25)).min(scene.height - 0.03);
        let albedo = pick_rgb(rng, &CLOTH);
        let pitch = rng.random_range(0.07..0.15);
        for (u0, u1) in [
            (r.u0 - cw + 0.06, r.u0 + 0.06),
            (r.u1 - 0.06, r.u1 + cw - 0.06),
        ] {
            let panel = Rect { u0, u1, z0, z1 };
            if u0 < 0.03 || u1 > wall.len - 0.03 {
                continue;
            }
            // Keep clear of everything on the wall but this window.
            let clash = taken[k].iter().any(|t| {
                !(t.u0 == r.u0 && t.u1 == r.u1 && t.z0 == r.z0) && panel.overlaps(t, 0.03)
            });
            if clash {
                continue;
            }
            let b = wall_box(&wall, &panel, 0.06, 0.05);
            if !fits(scene, b.0, b.1, b.2, 0.3) {
                continue;
            }
            taken[k].push(panel);
            push_box(
                scene,
                "curtain",
                b,
                semantic::OTHER,
                albedo,
                Pattern::Folds { pitch },
                2,
                None,
            );
        }
    }
}

fn add_kitchen(scene: &mut SceneDesc, rng: &mut ChaCha8Rng, taken: &mut [Vec<Rect>]) {
    if !rng.random_bool(0.25) {
        return;
    }
    const FRONTS: [[f64; 3]; 6] = [
        [0.82, 0.82, 0.80],
        [0.60, 0.60, 0.58],
        [0.30, 0.20, 0.12],
        [0.50, 0.38, 0.25],
        [0.12, 0.16, 0.25],
        [0.30, 0.36, 0.30],
    ];
    const TOPS: [[f64; 3]; 4] = [
        [0.85, 0.85, 0.83],
        [0.10, 0.10, 0.10],
        [0.45, 0.32, 0.20],
        [0.55, 0.55, 0.53],
    ];
    let weights = long_walls(scene, 2.0);
    for _ in 0..6 {
        let Some(k) = pick_wall(rng, &weights) else {
            return;
        };
        let wall = scene.walls[k].clone();
        let width = rng.random_range(1.4..3.6f64).min(wall.len - 0.2);
        let Some(base) = free_span(rng, &wall, &taken[k], width, (0.0, 0.92), (0.05, 0.02)) else {
            continue;
        };
        let depth = rng.random_range(0.56..0.64);
        let b = wall_box(&wall, &Rect { z1: 0.88, ..base }, 0.0, depth);
        let top_r = Rect {
            u0: base.u0 - 0.01,
            u1: base.u1 + 0.01,
            z0: 0.88,
            z1: 0.92,
        };
        let t = wall_box(&wall, &top_r, 0.0, depth + 0.03);
        if !fits(scene, b.0, b.1, b.2, 0.35) || !fits(scene, t.0, t.1, t.2, 0.35) {
            continue;
        }
        taken[k].push(base);
        let front = pick_rgb(rng, &FRONTS);
        let door = rng.random_range(0.4..0.62);
        let drawer = if rng.random_bool(0.7) {
            rng.random_range(0.14..0.2)
        } else {
            0.0
        };
        push_box(
            scene,
            "cabinet",
            b,
            semantic::OTHER,
            front,
            Pattern::Cabinet { door, drawer },
            2,
            None,
        );
        let top = pick_rgb(rng, &TOPS);
        push_box(
            scene,
            "counter",
            t,
            semantic::OTHER,
            top,
            Pattern::Stone,
            2,
            None,
        );
        // Upper cabinets where the wall above is free.
        let z1 = rng.random_range(2.0..2.3f64).min(scene.height - 0.03);
        let upper = Rect {
            z0: rng.random_range(1.4..1.55),
            z1,
            ..base
        };
        if rng.random_bool(0.7) && taken[k].iter().all(|r| !upper.overlaps(r, 0.02)) {
            let u = wall_box(&wall, &upper, 0.0, rng.random_range(0.3..0.36));
            if fits(scene, u.0, u.1, u.2, 0.35) {
                taken[k].push(upper);
                push_box(
                    scene,
                    "upper_cabinet",
                    u,
                    semantic::OTHER,
                    front,
                    Pattern::Cabinet { door, drawer: 0.0 },
                    2,
                    None,
                );
            }
        }
        // An outlet above the counter.
        let ou = 0.5 * (base.u0 + base.u1) + rng.random_range(-0.3..0.3);
        let plate = Rect {
            u0: ou - 0.035,
            u1: ou + 0.035,
            z0: 1.05,
            z1: 1.165,
        };
        if taken[k].iter().all(|r| !plate.overlaps(r, 0.01)) {
            let o = wall_box(&wall, &plate, 0.0, 0.008);
            push_box(
                scene,
                "outlet",
                o,
                semantic::OTHER,
                rgb(0.82, 0.82, 0.8),
                Pattern::Outlet,
                2,
                None,
            );
        }
        return;
    }
}

fn add_radiators(scene: &mut SceneDesc, rng: &mut ChaCha8Rng, taken: &mut [Vec<Rect>]) {
    for i in 0..scene.windows.len() {
        let (k, r) = (scene.windows[i].wall, scene.windows[i].rect);
        if r.z0 < 0.5 || !rng.random_bool(0.3) {
            continue;
        }
        let width = rng.random_range(0.6..1.4f64).min(r.u1 - r.u0 - 0.1);
        if width < 0.4 {
            continue;
        }
        let u0 = 0.5 * (r.u0 + r.u1 - width);
        let rad = Rect {
            u0,
            u1: u0 + width,
            z0: 0.12,
            z1: (r.z0 - 0.08).min(0.8),
        };
        if rad.z1 - rad.z0 < 0.25
            || taken[k]
                .iter()
                .any(|t| rad.overlaps(t, 0.01) && t.z0 < r.z0)
        {
            continue;
        }
        let wall = scene.walls[k].clone();
        let b = wall_box(&wall, &rad, 0.04, rng.random_range(0.06..0.11));
        if !fits(scene, b.0, b.1, b.2, 0.3) {
            continue;
        }
        taken[k].push(rad);
        let albedo = rgb(0.8, 0.8, 0.78) * rng.random_range(0.8..1.05) as f32;
        let pitch = rng.random_range(0.04..0.08);
        push_box(
            scene,
            "radiator",
            b,
            semantic::OTHER,
            albedo,
            Pattern::Fins {
                pitch,
                vertical: true,
            },
            2,
            None,
        );
    }
}

fn add_wall_details(scene: &mut SceneDesc, rng: &mut ChaCha8Rng, taken: &mut [Vec<Rect>]) {
    let weights = long_walls(scene, 0.8);
    // Vents low or high on the walls, sometimes on the ceiling.
    for _ in 0..rng.random_range(0..3) {
        let Some(k) = pick_wall(rng, &weights) else {
            break;
        };
        let (vw, vh) = (rng.random_range(0.22..0.45), rng.random_range(0.1..0.2));
        let z0 = if rng.random_bool(0.5) {
            rng.random_range(0.05..0.3)
        } else {
            scene.height - vh - rng.random_range(0.08..0.3)
        };
        let wall = scene.walls[k].clone();
        if let Some(r) = free_span(rng, &wall, &taken[k], vw, (z0, z0 + vh), (0.1, 0.05)) {
            taken[k].push(r);
            let b = wall_box(&wall, &r, 0.0, 0.012);
            let albedo = if rng.random_bool(0.7) {
                rgb(0.8, 0.8, 0.78)
            } else {
                rgb(0.3, 0.3, 0.3)
            };
            let pitch = rng.random_range(0.012..0.025);
            push_box(
                scene,
                "vent",
                b,
                semantic::OTHER,
                albedo,
                Pattern::Fins {
                    pitch,
                    vertical: false,
                },
                2,
                None,
            );
        }
    }
    if rng.random_bool(0.25) {
        for _ in 0..10 {
            let x = rng.random_range(scene.bbox_min.x + 0.4..scene.bbox_max.x - 0.4);
            let y = rng.random_range(scene.bbox_min.y + 0.4..scene.bbox_max.y - 0.4);
            if !scene.inside_xy(x, y) || scene.wall_clearance(x, y) < 0.4 {
                continue;
            }
            let s = rng.random_range(0.12..0.22);
            let c = DVec3::new(x, y, scene.height - 0.006);
            let half = DVec3::new(s, s, 0.006);
            if scene
                .objects
                .iter()
                .any(|o| (o.center - c).truncate().length() < 0.8)
            {
                continue;
            }
            if scene.lamps.iter().any(|l| {
                l.polygon
                    .iter()
                    .any(|q| (DVec2::new(q.x, q.y) - DVec2::new(x, y)).length() < s + 0.5)
            }) {
                continue;
            }
            push_box(
                scene,
                "ceiling_vent",
                (c, half, 0.0),
                semantic::OTHER,
                rgb(0.8, 0.8, 0.78),
                Pattern::Fins {
                    pitch: 0.02,
                    vertical: false,
                },
                5,
                None,
            );
            break;
        }
    }
    // Outlets and switches near the floor and beside doors.
    for _ in 0..rng.random_range(0..5) {
        let Some(k) = pick_wall(rng, &weights) else {
            break;
        };
        let z0 = if rng.random_bool(0.7) {
            rng.random_range(0.2..0.4)
        } else {
            rng.random_range(1.0..1.25)
        };
        let wall = scene.walls[k].clone();
        if let Some(r) = free_span(rng, &wall, &taken[k], 0.07, (z0, z0 + 0.115), (0.1, 0.03)) {
            taken[k].push(r);
            let b = wall_box(&wall, &r, 0.0, 0.008);
            push_box(
                scene,
                "outlet",
                b,
                semantic::OTHER,
                rgb(0.82, 0.82, 0.8),
                Pattern::Outlet,
                2,
                None,
            );
        }
    }
}

fn add_stairs(scene: &mut SceneDesc, rng: &mut ChaCha8Rng, taken: &mut [Vec<Rect>]) {
    if !rng.random_bool(0.08) {
        return;
    }
    let weights = long_walls(scene, 3.0);
    let Some(k) = pick_wall(rng, &weights) else {
        return;
    };
    let wall = scene.walls[k].clone();
    let rise = rng.random_range(0.16..0.19);
    let run = rng.random_range(0.25..0.3);
    let steps = (((scene.height - 0.1) / rise) as usize).min(((wall.len - 0.3) / run) as usize);
    if steps < 4 {
        return;
    }
    let width = rng.random_range(0.8..1.1);
    let total = Rect {
        u0: 0.0,
        u1: steps as f64 * run,
        z0: 0.0,
        z1: steps as f64 * rise,
    };
    let Some(span) = free_span(
        rng,
        &wall,
        &taken[k],
        total.u1,
        (0.0, total.z1),
        (0.1, 0.05),
    ) else {
        return;
    };
    let ascending = rng.random_bool(0.5);
    let tread = rgb(0.35, 0.22, 0.12) * rng.random_range(0.7..1.3) as f32;
    let mut boxes = Vec::new();
    for s in 0..steps {
        let i = if ascending { s } else { steps - 1 - s };
        let r = Rect {
            u0: span.u0 + i as f64 * run,
            u1: span.u0 + (i + 1) as f64 * run,
            z0: 0.0,
            z1: (s + 1) as f64 * rise,
        };
        let b = wall_box(&wall, &r, 0.0, width);
        if !fits(scene, b.0, b.1, b.2, 0.4) {
            return;
        }
        boxes.push(b);
    }
    taken[k].push(span);
    for b in boxes {
        push_box(
            scene,
            "stair",
            b,
            semantic::OTHER,
            tread,
            Pattern::Plain,
            2,
            None,
        );
    }
}

fn ceiling_spot(scene: &SceneDesc, rng: &mut ChaCha8Rng, clear: f64) -> Option<DVec2> {
    for _ in 0..20 {
        let x = rng.random_range(
            scene.bbox_min.x + clear
                ..(scene.bbox_max.x - clear).max(scene.bbox_min.x + clear + 0.01),
        );
        let y = rng.random_range(
            scene.bbox_min.y + clear
                ..(scene.bbox_max.y - clear).max(scene.bbox_min.y + clear + 0.01),
        );
        if !scene.inside_xy(x, y) || scene.wall_clearance(x, y) < clear {
            continue;
        }
        let q = DVec2::new(x, y);
        let near_lamp = scene.lamps.iter().any(|l| {
            l.polygon
                .iter()
                .any(|p| (DVec2::new(p.x, p.y) - q).length() < 0.7)
        });
        let near_obj = scene
            .objects
            .iter()
            .any(|o| o.center.z > scene.height - 1.2 && (o.center.truncate() - q).length() < 1.6);
        if !near_lamp && !near_obj {
            return Some(q);
        }
    }
    None
}

fn add_ceiling_things(scene: &mut SceneDesc, rng: &mut ChaCha8Rng) {
    let h = scene.height;
    let head = scene.camera.z + 0.3;
    if rng.random_bool(0.2) && h - 0.5 > head {
        if let Some(q) = ceiling_spot(scene, rng, 1.0) {
            let zf = h - rng.random_range(0.3..0.5f64).min(h - head);
            let body = if rng.random_bool(0.6) {
                rgb(0.8, 0.8, 0.78)
            } else {
                rgb(0.15, 0.12, 0.1)
            };
            let rod = 0.5 * (h - zf);
            push_box(
                scene,
                "fan_rod",
                (
                    DVec3::new(q.x, q.y, h - rod),
                    DVec3::new(0.012, 0.012, rod),
                    0.0,
                ),
                semantic::OTHER,
                body,
                Pattern::Plain,
                2,
                None,
            );
            push_box(
                scene,
                "fan_hub",
                (DVec3::new(q.x, q.y, zf), DVec3::new(0.09, 0.09, 0.05), 0.0),
                semantic::OTHER,
                body,
                Pattern::Plain,
                2,
                None,
            );
            let n = rng.random_range(3..6);
            let len = rng.random_range(0.4..0.65);
            let phase = rng.random_range(0.0..2.0 * PI);
            let blade = if rng.random_bool(0.5) {
                body
            } else {
                rgb(0.35, 0.22, 0.12)
            };
            for b in 0..n {
                let a = phase + b as f64 * 2.0 * PI / n as f64;
                let dir = DVec3::new(cos(a), sin(a), 0.0);
                let c = DVec3::new(q.x, q.y, zf) + dir * (0.08 + 0.5 * len);
                push_box(
                    scene,
                    "fan_blade",
                    (c, DVec3::new(0.5 * len, 0.065, 0.006), a),
                    semantic::OTHER,
                    blade,
                    Pattern::Plain,
                    2,
                    None,
                );
            }
        }
    }
    if rng.random_bool(0.18) && h - 0.6 > head {
        if let Some(q) = ceiling_spot(scene, rng, 0.7) {
            let drop = rng.random_range(0.35..0.9f64).min(h - head - 0.2);
            let s = rng.random_range(0.1..0.22);
            let sh = rng.random_range(0.08..0.18);
            let zc = h - drop;
            push_box(
                scene,
                "pendant_cord",
                (
                    DVec3::new(q.x, q.y, zc + 0.5 * drop),
                    DVec3::new(0.006, 0.006, 0.5 * drop - 0.5 * sh),
                    0.0,
                ),
                semantic::OTHER,
                rgb(0.1, 0.1, 0.1),
                Pattern::Plain,
                2,
                None,
            );
            let warm = rng.random_range(0.0..1.0f64);
            let e = rgb(1.0, 0.86 - 0.12 * warm, 0.7 - 0.25 * warm)
                * rng.random_range(3.0..14.0) as f32;
            push_box(
                scene,
                "pendant_shade",
                (
                    DVec3::new(q.x, q.y, zc),
                    DVec3::new(s, s, 0.5 * sh),
                    rng.random_range(0.0..PI),
                ),
                semantic::LAMP,
                Rgb::ONE,
                Pattern::Plain,
                2,
                Some(e),
            );
        }
    }
    // The tripod or camera base at the nadir: more often, darker or lighter.
    let cam_h = scene.camera.z;
    if scene.tripod.is_none() && rng.random_bool(0.4) {
        let r = rng.random_range(0.06..0.3);
        let albedo = if rng.random_bool(0.75) {
            Rgb::splat(rng.random_range(0.02..0.1))
        } else {
            Rgb::splat(rng.random_range(0.25..0.6))
        };
        scene.tripod = Some((atan2(r, cam_h), albedo));
    }
}

fn outdoor_env(scene: &mut SceneDesc, rng: &mut ChaCha8Rng, envs: &[Arc<EnvMap>]) {
    if envs.is_empty() || scene.windows.is_empty() || !rng.random_bool(0.6) {
        return;
    }
    let map = envs[rng.random_range(0..envs.len())].clone();
    let night = map.name.starts_with("night");
    let target = if night {
        rng.random_range(0.03..0.12)
    } else {
        rng.random_range(0.5..1.5)
    };
    let gain = (target / map.sky_mean.max(1e-6) as f64) as f32;
    let sun_el = map
        .sun
        .map(|s| crate::math::dir_to_angles(s).1.to_degrees());
    let sunny = !night && matches!(sun_el, Some(e) if (4.0..80.0).contains(&e));
    let yaw = if sunny {
        let areas: Vec<f64> = scene.windows.iter().map(|w| w.rect.area()).collect();
        let wi = pick_wall(rng, &areas).unwrap_or(0);
        let nin = scene.walls[scene.windows[wi].wall].n;
        let az = atan2(-nin.x, -nin.y) + rng.random_range(-1.0..1.0);
        yaw_for_sun(&map, az)
    } else {
        rng.random_range(-PI..PI)
    };
    let view = EnvView { map, yaw, gain };
    scene.sun = match (sunny, view.sun_dir()) {
        (true, Some(dir)) => {
            let radius = rng.random_range(0.5f64..1.6).to_radians();
            let strength = rng.random_range(3.0..10.0) * target;
            Some(Sun {
                dir,
                radius,
                irradiance: rgb(1.0, 0.95, 0.87)
                    * (strength * scene.glass_transmission as f64) as f32,
                samples: sun_disk_samples(dir, radius, SUN_SAMPLES),
            })
        }
        _ => None,
    };
    scene.outdoor.sun = None;
    scene.outdoor.env = Some(view);
    let outdoor = scene.outdoor.clone();
    for win in &mut scene.windows {
        let n_out = -scene.walls[win.wall].normal3();
        win.sky_radiance = outdoor.window_mean(n_out, true);
        win.ground_radiance = outdoor.window_mean(n_out, false);
    }
}

fn camera_look(scene: &mut SceneDesc, rng: &mut ChaCha8Rng) {
    let mut fx = CameraFx::default();
    if rng.random_bool(0.7) {
        fx.vignette = rng.random_range(0.0..0.35);
    }
    if rng.random_bool(0.5) {
        fx.lens_azimuth = rng.random_range(-PI..PI);
        fx.seam_gain = rng.random_range(0.93..1.07);
        fx.seam_tint = Rgb::new(
            rng.random_range(0.97..1.03),
            1.0,
            rng.random_range(0.97..1.03),
        );
    }
    if rng.random_bool(0.6) {
        fx.gamma = rng.random_range(0.8..1.15);
    }
    if rng.random_bool(0.5) {
        fx.shoulder = rng.random_range(0.0..0.6);
    }
    scene.camera_fx = fx;
    let cp = &mut scene.camera_params;
    if rng.random_bool(0.5) {
        cp.white_balance = Rgb::new(
            rng.random_range(0.85..1.15),
            1.0,
            rng.random_range(0.85..1.15),
        );
    }
    if rng.random_bool(0.5) {
        cp.exposure_target = rng.random_range(0.1..0.5);
    }
    if rng.random_bool(0.4) {
        cp.jpeg_quality = rng.random_range(72..=95);
    }
    if rng.random_bool(0.3) {
        cp.noise_a *= rng.random_range(1.0..2.5);
    }
}
