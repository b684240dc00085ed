//! Semantic ids agree with the geometry: an independent ray caster (written here, in the
//! camera frame, with walls at any orientation) intersects the rooms of `layout.json` and
//! must find the class of `semantic.png` on sampled pixels.

mod common;

use common::*;
use pano_core::geometry::pixel_to_dir;
use pano_core::layout::{LampKind, Layout};
use pano_core::semantic;

/// An object box of `layout.json`'s `objects` (camera frame).
struct Obj {
    class: u8,
    c: [f64; 3],
    h: [f64; 3],
    yaw: f64,
}

fn objects(v: &serde_json::Value) -> Vec<Obj> {
    let f = |x: &serde_json::Value| x.as_f64().expect("number");
    v["objects"]
        .as_array()
        .expect("layout.json lists its objects")
        .iter()
        .map(|o| Obj {
            class: o["class"].as_u64().expect("class") as u8,
            c: [f(&o["center"][0]), f(&o["center"][1]), f(&o["center"][2])],
            h: [f(&o["half"][0]), f(&o["half"][1]), f(&o["half"][2])],
            yaw: f(&o["yaw_deg"]).to_radians(),
        })
        .collect()
}

/// Entry distance of the ray from the origin along `d` into an oriented box (slabs).
fn box_t(o: &Obj, d: [f64; 3]) -> Option<f64> {
    let (s, c) = o.yaw.sin_cos();
    let axes = [[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]];
    let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
    for (k, a) in axes.iter().enumerate() {
        let lo = -(o.c[0] * a[0] + o.c[1] * a[1] + o.c[2] * a[2]);
        let ld = d[0] * a[0] + d[1] * a[1] + d[2] * a[2];
        if ld.abs() < 1e-14 {
            if lo.abs() > o.h[k] {
                return None;
            }
            continue;
        }
        let (ta, tb) = ((-o.h[k] - lo) / ld, (o.h[k] - lo) / ld);
        t0 = t0.max(ta.min(tb));
        t1 = t1.min(ta.max(tb));
    }
    (t0 <= t1 && t0 > 0.0).then_some(t0)
}

/// Distance from the camera to the room's floor, ceiling or walls along `d`.
fn room_t(layout: &Layout, d: [f64; 3]) -> f64 {
    let mut best = f64::INFINITY;
    if d[2] < 0.0 {
        best = layout.floor_z() as f64 / d[2];
    } else if d[2] > 0.0 {
        best = layout.ceiling_z() as f64 / d[2];
    }
    let n = layout.floor_polygon.len();
    for k in 0..n {
        let a = layout.floor_polygon[k];
        let b = layout.floor_polygon[(k + 1) % n];
        let (ax, ay, ex, ey) = (
            a[0] as f64,
            a[1] as f64,
            (b[0] - a[0]) as f64,
            (b[1] - a[1]) as f64,
        );
        let den = d[0] * ey - d[1] * ex;
        if den.abs() < 1e-12 {
            continue;
        }
        let t = (ax * ey - ay * ex) / den;
        let s = (ax * d[1] - ay * d[0]) / den;
        if t > 0.0 && (0.0..=1.0).contains(&s) {
            best = best.min(t);
        }
    }
    best
}

/// The class along `d`: the tripod, else the nearest object in front of the room's
/// surfaces, else what [`cast`] finds on those surfaces.
fn cast_all(layout: &Layout, objs: &[Obj], d: [f32; 3]) -> u8 {
    let d64 = [d[0] as f64, d[1] as f64, d[2] as f64];
    if let Some(a) = layout.nadir_occluder_deg {
        if (-d64[2]).clamp(-1.0, 1.0).acos().to_degrees() < a as f64 {
            return semantic::OTHER;
        }
    }
    let wall = room_t(layout, d64);
    let near = objs
        .iter()
        .filter_map(|o| box_t(o, d64).map(|t| (t, o.class)))
        .filter(|(t, _)| *t < wall)
        .min_by(|a, b| a.0.total_cmp(&b.0));
    match near {
        Some((_, class)) => class,
        None => cast(layout, d),
    }
}

/// The class seen along camera-frame direction `d`, from the layout alone.
fn cast(layout: &Layout, d: [f32; 3]) -> u8 {
    let d = [d[0] as f64, d[1] as f64, d[2] as f64];
    if let Some(a) = layout.nadir_occluder_deg {
        if (-d[2]).clamp(-1.0, 1.0).acos().to_degrees() < a as f64 {
            return semantic::OTHER;
        }
    }
    let fz = layout.floor_z() as f64;
    let cz = layout.ceiling_z() as f64;
    let mut best_t = f64::INFINITY;
    let mut best = semantic::OTHER;
    let mut plane_hit = None;
    if d[2] < 0.0 {
        best_t = fz / d[2];
        best = semantic::FLOOR;
    } else if d[2] > 0.0 {
        best_t = cz / d[2];
        best = semantic::CEILING;
        plane_hit = Some([d[0] * best_t, d[1] * best_t]);
    }
    let n = layout.floor_polygon.len();
    let mut wall_hit = None;
    for k in 0..n {
        let a = layout.floor_polygon[k];
        let b = layout.floor_polygon[(k + 1) % n];
        let (ax, ay, bx, by) = (a[0] as f64, a[1] as f64, b[0] as f64, b[1] as f64);
        // Solve t d_xy = a + s (b - a).
        let (ex, ey) = (bx - ax, by - ay);
        let den = d[0] * ey - d[1] * ex;
        if den.abs() < 1e-12 {
            continue;
        }
        let t = (ax * ey - ay * ex) / den;
        let s = (ax * d[1] - ay * d[0]) / den;
        if t > 0.0 && t < best_t && (0.0..=1.0).contains(&s) {
            best_t = t;
            best = semantic::WALL;
            wall_hit = Some((k, s * (ex * ex + ey * ey).sqrt(), d[2] * t - fz));
        }
    }
    if let Some((k, u, h)) = wall_hit {
        for o in &layout.windows {
            if o.wall == k
                && (o.u0 as f64..=o.u1 as f64).contains(&u)
                && (o.bottom as f64..=o.top as f64).contains(&h)
            {
                return semantic::WINDOW;
            }
        }
        for o in &layout.doors {
            if o.wall == k
                && (o.u0 as f64..=o.u1 as f64).contains(&u)
                && (o.bottom as f64..=o.top as f64).contains(&h)
            {
                return semantic::DOOR;
            }
        }
        let a = layout.floor_polygon[k];
        let b = layout.floor_polygon[(k + 1) % n];
        let len = (((b[0] - a[0]) as f64).powi(2) + ((b[1] - a[1]) as f64).powi(2)).sqrt();
        for l in layout
            .lamps
            .iter()
            .filter(|l| l.kind == LampKind::Sconce && l.wall == Some(k))
        {
            // The sconce's extent along the wall and in height, from its corners.
            let us: Vec<f64> = l
                .polygon
                .iter()
                .map(|q| {
                    ((q[0] - a[0]) as f64 * (b[0] - a[0]) as f64
                        + (q[1] - a[1]) as f64 * (b[1] - a[1]) as f64)
                        / len
                })
                .collect();
            let zs: Vec<f64> = l.polygon.iter().map(|q| q[2] as f64 - fz).collect();
            let (u0, u1) = (
                us.iter().cloned().fold(f64::INFINITY, f64::min),
                us.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
            );
            let (z0, z1) = (
                zs.iter().cloned().fold(f64::INFINITY, f64::min),
                zs.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
            );
            if (u0..=u1).contains(&u) && (z0..=z1).contains(&h) {
                return semantic::LAMP;
            }
        }
        return semantic::WALL;
    }
    if best == semantic::CEILING {
        if let Some([x, y]) = plane_hit {
            for l in layout.lamps.iter().filter(|l| l.kind == LampKind::Ceiling) {
                let m = l.polygon.len();
                let mut inside = true;
                let mut sign = 0.0;
                for i in 0..m {
                    let p = l.polygon[i];
                    let q = l.polygon[(i + 1) % m];
                    let c = (q[0] - p[0]) as f64 * (y - p[1] as f64)
                        - (q[1] - p[1]) as f64 * (x - p[0] as f64);
                    if sign == 0.0 {
                        sign = c.signum();
                    } else if c * sign < 0.0 {
                        inside = false;
                    }
                }
                if inside {
                    return semantic::LAMP;
                }
            }
        }
    }
    best
}

#[test]
fn semantic_ids_match_an_independent_ray_cast_of_the_layout() {
    let s = synth(small_config());
    let mut seen = [0usize; 7];
    for k in 0..8u64 {
        let sc = s.render(9, k).expect("render");
        let f = files(&sc);
        let layout: Layout = json(&f, "layout.json");
        let objs = objects(&json::<serde_json::Value>(&f, "layout.json"));
        assert!(
            layout.signed_area() > 0.0,
            "floor polygon must be counter-clockwise"
        );
        assert!(layout.contains_xy(0.0, 0.0), "camera inside the room");
        let sem = decode_gray(&f, "semantic.png");
        let (h, w) = (sem.height, sem.width);
        let (mut agree, mut total) = (0usize, 0usize);
        let mut mismatches = Vec::new();
        for i in (0..h).step_by(2) {
            for j in (0..w).step_by(2) {
                let want = cast_all(&layout, &objs, pixel_to_dir(i, j, h, w));
                let got = *sem.get(i, j);
                seen[got as usize] += 1;
                total += 1;
                if want == got {
                    agree += 1;
                } else {
                    mismatches.push((i, j, got, want));
                }
            }
        }
        eprintln!("scene {k}: {agree}/{total} sampled pixels agree");
        // Only ties on class boundaries may differ (f32 layout vs f64 renderer).
        assert!(
            agree * 1000 >= total * 998,
            "scene {k}: {agree}/{total} agree; first mismatches {:?}",
            &mismatches[..mismatches.len().min(8)]
        );
    }
    for class in [
        semantic::FLOOR,
        semantic::CEILING,
        semantic::WALL,
        semantic::WINDOW,
        semantic::DOOR,
    ] {
        assert!(
            seen[class as usize] > 0,
            "class {class} never seen: the check would be weak"
        );
    }
}
