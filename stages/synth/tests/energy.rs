//! Energy consistency of the renderer in linear HDR and in the additive 8-bit space, and
//! conservation of energy by the radiosity solve in a closed room.

mod common;

use common::*;
use pano_core::semantic;
use pano_synth::lighting::polygon_irradiance;
use pano_synth::math::PI;
use pano_synth::{radiosity, SPEC_MASK_THRESHOLD, SUN_MASK_THRESHOLD};

#[test]
fn hdr_components_add_up_to_float_precision() {
    let s = synth(small_config());
    let mut with_sun = 0;
    let mut with_spec = 0;
    for k in 0..5u64 {
        let sc = s.render(11, k).expect("render");
        let n = sc.image_hdr.data.len();
        for i in 0..n {
            let (img, d, a) = (
                sc.image_hdr.data[i],
                sc.diffuse_hdr.data[i],
                sc.ambient_hdr.data[i],
            );
            let (sp, su) = (sc.spec_hdr.data[i], sc.sunlight_hdr.data[i]);
            let tol = 1e-6 * img.abs().max(1.0);
            assert!(
                (img - (d + sp)).abs() <= tol,
                "scene {k} value {i}: image {img} != diffuse {d} + spec {sp}"
            );
            assert!(
                (d - (a + su)).abs() <= tol,
                "scene {k} value {i}: diffuse {d} != ambient {a} + sun {su}"
            );
            assert!(
                a >= 0.0 && sp >= 0.0 && su >= 0.0,
                "negative component at {i}"
            );
            assert!(img.is_finite());
        }
        // The EXR files hold the same values: image - diffuse is the (non-negative) specular,
        // present only on the floor; diffuse - ambient is the direct sun, only in the sun mask.
        let f = files(&sc);
        let (ih, dh, ah) = (
            decode(&f, "image_hdr.exr"),
            decode(&f, "diffuse_hdr.exr"),
            decode(&f, "ambient_hdr.exr"),
        );
        let sem = decode_gray(&f, "semantic.png");
        let sun_mask = decode_gray(&f, "gt_sun_mask.png");
        for p in 0..sem.data.len() {
            for c in 0..3 {
                let i = 3 * p + c;
                let spec = ih.data[i] - dh.data[i];
                let sun = dh.data[i] - ah.data[i];
                let tol = 1e-6 * ih.data[i].abs().max(1.0);
                assert!(
                    spec >= -tol && sun >= -tol,
                    "pixel {p}: spec {spec} sun {sun}"
                );
                // Sub-pixel rays of a pixel on the floor's edge may hit the floor.
                let (r, col) = ((p / sem.width) as isize, (p % sem.width) as isize);
                let near_floor = (-1..=1).any(|dr| {
                    (-1..=1).any(|dc| *sem.get_wrapped(r + dr, col + dc) == semantic::FLOOR)
                });
                if !near_floor {
                    assert!(
                        spec <= tol,
                        "specular {spec} off the floor at pixel {p} (class {})",
                        sem.data[p]
                    );
                }
                if sun_mask.data[p] == 0 {
                    assert!(
                        sun <= 1.5 * SUN_MASK_THRESHOLD,
                        "direct sun {sun} outside the sun mask at {p}"
                    );
                }
            }
        }
        if sc.sunlight_hdr.data.iter().any(|&v| v > 0.0) {
            with_sun += 1;
        } else {
            assert_eq!(
                sc.diffuse_hdr.data, sc.ambient_hdr.data,
                "no sun: diffuse must equal ambient"
            );
        }
        if sc.spec_hdr.data.iter().any(|&v| v > 0.0) {
            with_spec += 1;
        }
    }
    assert!(
        with_sun > 0 && with_spec > 0,
        "the sample must exercise sun ({with_sun}) and specular ({with_spec})"
    );
}

#[test]
fn eight_bit_components_are_additive_and_rgb_is_the_noisy_camera_image() {
    let s = synth(small_config());
    for k in 0..3u64 {
        let sc = s.render(12, k).expect("render");
        let f = files(&sc);
        let d8 = codes(&decode(&f, "diffuse.png"));
        let a8 = codes(&decode(&f, "ambient.png"));
        let s8 = codes(&decode(&f, "spec.png"));
        let u8_ = codes(&decode(&f, "sunlight.png"));
        let rgb = codes(&decode(&f, "rgb.png"));
        let ih = decode(&f, "image_hdr.exr");
        let dh = decode(&f, "diffuse_hdr.exr");
        let ah = decode(&f, "ambient_hdr.exr");
        // The clean 8-bit image, recomputed independently from the EXR with pano-core's
        // sRGB curve: I8 = q(sRGB(clip(image_hdr))).
        let q = |v: f32| (pano_core::color::linear_to_srgb(v) * 255.0).round() as i32;
        let n = d8.len();
        let mut off_by_one = 0;
        for i in 0..n {
            assert_eq!(d8[i], a8[i] + u8_[i], "diffuse = ambient + sunlight at {i}");
            let (i8c, d8c, a8c) = (q(ih.data[i]), q(dh.data[i]), q(ah.data[i]));
            let diffs = [
                (i8c - (d8[i] + s8[i])).abs(),
                (d8c - d8[i]).abs(),
                (a8c - a8[i]).abs(),
            ];
            assert!(
                diffs.iter().all(|&x| x <= 1),
                "value {i}: codes differ by more than rounding: {diffs:?}"
            );
            if diffs.contains(&1) {
                off_by_one += 1;
            }
        }
        assert!(
            off_by_one * 1000 <= n,
            "{off_by_one} of {n} codes off by one (rounding ties only)"
        );
        // rgb.png = clean image + camera noise + JPEG: close to diffuse + spec, not equal.
        let mut abs: Vec<i32> = (0..n).map(|i| (rgb[i] - (d8[i] + s8[i])).abs()).collect();
        let mean = abs.iter().sum::<i32>() as f64 / n as f64;
        abs.sort_unstable();
        let p99 = abs[n * 99 / 100];
        assert!(
            mean > 0.05 && mean < 4.0,
            "scene {k}: mean |rgb - (diffuse + spec)| = {mean} codes"
        );
        assert!(
            p99 <= 20,
            "scene {k}: 99th percentile difference {p99} codes"
        );
        // The spec mask is the thresholded 3x3 mean of the largest specular channel.
        let spec_mask = decode_gray(&f, "gt_spec_mask.png");
        let (h, w) = (spec_mask.height, spec_mask.width);
        let maxc: Vec<f32> = (0..h * w)
            .map(|p| *s8[3 * p..3 * p + 3].iter().max().unwrap_or(&0) as f32)
            .collect();
        for i in 0..h {
            for j in 0..w {
                let mut sum = 0.0;
                for di in -1i64..=1 {
                    for dj in -1i64..=1 {
                        let r = (i as i64 + di).clamp(0, h as i64 - 1) as usize;
                        let c = (j as i64 + dj).rem_euclid(w as i64) as usize;
                        sum += maxc[r * w + c];
                    }
                }
                let on = sum / 9.0 >= SPEC_MASK_THRESHOLD - 0.01;
                let near = (sum / 9.0 - SPEC_MASK_THRESHOLD).abs() < 0.01;
                if !near {
                    assert_eq!(
                        *spec_mask.get(i, j) == 255,
                        on,
                        "spec mask at ({i},{j}): mean {}",
                        sum / 9.0
                    );
                }
            }
        }
    }
}

#[test]
fn radiosity_conserves_energy_in_a_closed_room() {
    // Take a generated room, close every opening, drop the sun, make every surface the same
    // grey and light it by one lamp: the power absorbed by the walls, floor and ceiling
    // (sum of A (1 - rho) E) must equal the power the lamp emits (pi L A).
    let s = synth(small_config());
    let (mut desc, _, _) = s.prepare(21, 0);
    desc.windows.clear();
    desc.doors.clear();
    desc.sun = None;
    desc.lamps.clear();
    desc.emitters.clear();
    let rho = 0.6f32;
    desc.floor.mean_albedo = pano_synth::scene::Rgb::splat(rho);
    desc.wall_material.base = pano_synth::scene::Rgb::splat(rho);
    desc.ceiling_material.base = pano_synth::scene::Rgb::splat(rho);
    desc.baseboard_albedo = pano_synth::scene::Rgb::splat(rho);
    // A 0.6 m square panel in the middle of the ceiling (room-frame polygon).
    let c = (desc.bbox_min + desc.bbox_max) * 0.5;
    let z = desc.height - 1e-4;
    let poly = vec![
        glam::DVec3::new(c.x - 0.3, c.y - 0.3, z),
        glam::DVec3::new(c.x + 0.3, c.y - 0.3, z),
        glam::DVec3::new(c.x + 0.3, c.y + 0.3, z),
        glam::DVec3::new(c.x - 0.3, c.y + 0.3, z),
    ];
    assert!(
        desc.inside_xy(c.x, c.y),
        "room 21/0 must have its bounding-box centre inside"
    );
    let l = 10.0f32;
    desc.emitters.push(pano_synth::scene::Emitter {
        polygon: poly.clone(),
        normal: -glam::DVec3::Z,
        radiance: pano_synth::scene::Rgb::splat(l),
    });
    let patches = radiosity::build_patches(&desc, 0.2);
    let rad = radiosity::solve(&desc, patches);
    let mut absorbed = 0.0f64;
    for (p, (b, e0)) in rad.patches.iter().zip(rad.b.iter().zip(&rad.e0)) {
        // Total irradiance E = B / rho; absorbed = A (1 - rho) E.
        let e = b.x as f64 / rho as f64;
        assert!(
            e >= e0.x as f64 * 0.999,
            "indirect light cannot be negative"
        );
        absorbed += p.area * (1.0 - rho as f64) * e;
    }
    let emitted = PI * l as f64 * 0.36;
    let rel = (absorbed - emitted).abs() / emitted;
    eprintln!(
        "closed room: absorbed {absorbed:.4}, emitted {emitted:.4}, {} patches, {} iterations",
        rad.patches.len(),
        rad.iterations
    );
    assert!(
        rel < 0.08,
        "absorbed {absorbed:.3} vs emitted {emitted:.3} ({:.1}% off)",
        rel * 100.0
    );
    // And the direct part alone: the lamp's flux reaching the floor below it matches the
    // analytic irradiance at the point straight below.
    let below = glam::DVec3::new(c.x, c.y, 1e-3);
    let e = polygon_irradiance(below, glam::DVec3::Z, &poly) * l as f64;
    let direct = desc.direct_ambient(below, glam::DVec3::Z).x as f64;
    assert!((e - direct).abs() < 1e-6 * e.max(1.0));
}
