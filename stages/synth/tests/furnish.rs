//! The domain-randomised elements keep the ground truth exact: closets are labelled door
//! (or "other" where an object stands in front), objects are "other" or "lamp", the sun of a
//! real outdoor panorama lines up with the scene's sun, and the components stay additive
//! with the outdoor panoramas, blinds, objects and the camera's look in the picture.

mod common;

use common::*;
use pano_core::geometry::pixel_to_dir;
use pano_core::semantic;
use pano_synth::fittings::DoorStyle;
use std::path::PathBuf;

fn outdoor_dir() -> Option<PathBuf> {
    let p = PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../../shared/data/outdoor"
    ));
    p.is_dir().then_some(p)
}

#[test]
fn closet_pixels_are_door_or_other_and_objects_carry_their_class() {
    let s = synth(small_config());
    // The first scenes of seed 31 with a closet (the description is cheap to draw).
    let picks: Vec<u64> = (0..200u64)
        .filter(|&k| {
            s.describe(31, k)
                .doors
                .iter()
                .any(|d| matches!(d.style, DoorStyle::Closet { .. }))
        })
        .take(3)
        .collect();
    assert_eq!(picks.len(), 3, "closets must occur in the distribution");
    let mut closet_px = 0usize;
    for k in picks {
        let desc = s.describe(31, k);
        let sc = s.render(31, k).expect("render");
        let (h, w) = (sc.semantic.height, sc.semantic.width);
        for (di, door) in desc.doors.iter().enumerate() {
            if !matches!(door.style, DoorStyle::Closet { .. }) {
                continue;
            }
            let o = &sc.layout.doors[di];
            let [c0, c1, _, c3] = o.corners;
            let eu = [c1[0] - c0[0], c1[1] - c0[1], c1[2] - c0[2]];
            let ev = [c3[0] - c0[0], c3[1] - c0[1], c3[2] - c0[2]];
            let n = [
                eu[1] * ev[2] - eu[2] * ev[1],
                eu[2] * ev[0] - eu[0] * ev[2],
                eu[0] * ev[1] - eu[1] * ev[0],
            ];
            let dot = |a: [f32; 3], b: [f32; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
            for i in 0..h {
                for j in 0..w {
                    let d = pixel_to_dir(i, j, h, w);
                    let t = dot(c0, n) / dot(d, n);
                    if t.is_nan() || t <= 0.0 {
                        continue;
                    }
                    let q = [d[0] * t - c0[0], d[1] * t - c0[1], d[2] * t - c0[2]];
                    let (a, b) = (dot(q, eu) / dot(eu, eu), dot(q, ev) / dot(ev, ev));
                    // Well inside the closet's rectangle, off its edges.
                    if !(0.05..0.95).contains(&a) || !(0.05..0.95).contains(&b) {
                        continue;
                    }
                    // Nothing but the room's own surfaces can stand nearer than the wall.
                    let class = *sc.semantic.get(i, j);
                    if class == semantic::FLOOR || class == semantic::CEILING {
                        continue; // the ray meets the floor or ceiling first (other wall)
                    }
                    if class == semantic::WALL {
                        // Only possible when another wall hides this one (L-shaped rooms).
                        assert!(
                            sc.info.l_shaped,
                            "scene {k}: closet pixel ({i},{j}) is wall"
                        );
                        continue;
                    }
                    assert!(
                        class == semantic::DOOR || class == semantic::OTHER,
                        "scene {k}: closet pixel ({i},{j}) has class {class}"
                    );
                    closet_px += 1;
                }
            }
        }
        for (o, t) in desc.objects.iter().zip(&sc.objects) {
            assert_eq!(o.class, t.class);
            let want = if o.emission.is_some() {
                semantic::LAMP
            } else {
                semantic::OTHER
            };
            assert_eq!(o.class, want, "{}", o.kind);
        }
    }
    assert!(closet_px > 30, "only {closet_px} closet pixels checked");
}

#[test]
fn outdoor_panorama_sun_lines_up_with_the_scene_sun() {
    let Some(dir) = outdoor_dir() else {
        eprintln!("skipped: ../shared/data/outdoor is absent");
        return;
    };
    let mut cfg = small_config();
    cfg.outdoor_dir = Some(dir);
    let s = synth(cfg);
    assert!(s.outdoor_names().len() >= 2, "outdoor panoramas loaded");
    let mut sunny = 0;
    let mut with_env = 0;
    for k in 0..60u64 {
        let desc = s.describe(41, k);
        let Some(env) = &desc.outdoor.env else {
            continue;
        };
        with_env += 1;
        let Some(sun) = &desc.sun else { continue };
        let env_sun = env
            .sun_dir()
            .expect("a sunny scene uses a panorama with a sun");
        assert!(
            (env_sun - sun.dir).length() < 1e-9,
            "scene {k}: panorama sun {env_sun:?} vs scene sun {:?}",
            sun.dir
        );
        // The picture is brightest toward the sun: no direction on a 2° grid beats it.
        let peak = env.radiance(sun.dir).max_element();
        for a in 0..180 {
            for e in 0..45 {
                let d = pano_synth::math::angles_to_dir(
                    (a as f64 * 2.0).to_radians(),
                    (e as f64 * 2.0).to_radians(),
                );
                assert!(env.radiance(d).max_element() <= peak * 1.0001 + 1e-6);
            }
        }
        sunny += 1;
    }
    assert!(
        with_env >= 10 && sunny >= 3,
        "{with_env} scenes with a panorama, {sunny} sunny"
    );
}

#[test]
fn components_stay_additive_with_panoramas_objects_and_the_camera_look() {
    let Some(dir) = outdoor_dir() else {
        eprintln!("skipped: ../shared/data/outdoor is absent");
        return;
    };
    let mut cfg = small_config();
    cfg.outdoor_dir = Some(dir);
    let s = synth(cfg);
    // Scenes with a panorama behind the windows, objects and a camera look.
    let picks: Vec<u64> = (0..100u64)
        .filter(|&k| {
            let d = s.describe(43, k);
            d.outdoor.env.is_some() && !d.objects.is_empty() && !d.camera_fx.is_identity()
        })
        .take(3)
        .collect();
    assert_eq!(picks.len(), 3);
    for k in picks {
        let sc = s.render(43, k).expect("render");
        for i in 0..sc.image_hdr.data.len() {
            let (img, d, a) = (
                sc.image_hdr.data[i],
                sc.diffuse_hdr.data[i],
                sc.ambient_hdr.data[i],
            );
            let (sp, su) = (sc.spec_hdr.data[i], sc.sunlight_hdr.data[i]);
            let tol = 1e-6 * img.abs().max(1.0);
            assert!(img.is_finite() && a >= 0.0 && sp >= 0.0 && su >= 0.0);
            assert!((img - (d + sp)).abs() <= tol && (d - (a + su)).abs() <= tol);
        }
        let f = files(&sc);
        let d8 = codes(&decode(&f, "diffuse.png"));
        let a8 = codes(&decode(&f, "ambient.png"));
        let u8_ = codes(&decode(&f, "sunlight.png"));
        for i in 0..d8.len() {
            assert_eq!(d8[i], a8[i] + u8_[i]);
        }
    }
}
