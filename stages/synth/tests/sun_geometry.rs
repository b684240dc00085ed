//! Every ground-truth sunlit floor pixel must lie on the projection of a window aperture
//! along the sun direction. Checked independently of the renderer: only `layout.json`,
//! `sun.json`, `semantic.png` and `gt_sun_mask.png` are read, with pano-core's geometry.

mod common;

use common::*;
use pano_core::geometry::{
    angles_to_dir, col_to_azimuth, cross, dot, norm as len, report_angles_to_dir, row_to_elevation,
    sub, Vec3,
};
use pano_core::layout::Layout;
use pano_core::semantic;
use pano_synth::SunTruth;

/// Floor point (camera frame) seen along a continuous pixel position.
fn floor_point(row: f32, col: f32, h: usize, w: usize, cam_h: f32) -> Option<Vec3> {
    let d = angles_to_dir(col_to_azimuth(col, w), row_to_elevation(row, h));
    (d[2] < -1e-4).then(|| {
        let t = -cam_h / d[2];
        [d[0] * t, d[1] * t, -cam_h]
    })
}

/// Where the ray from `p` toward the sun `s` meets each window: `(a, b, margin_a, margin_b)`
/// with `(a, b)` in [0,1]^2 on the window rectangle; the margins turn a tolerance in metres
/// into rectangle units.
fn window_hits(
    layout: &Layout,
    p: Vec3,
    s: Vec3,
    tol_floor: f32,
    sun_radius: f32,
) -> Vec<(f32, f32, f32, f32, usize)> {
    let mut out = Vec::new();
    for (wi, win) in layout.windows.iter().enumerate() {
        let [c0, c1, _, c3] = win.corners;
        let eu = sub(c1, c0);
        let ev = sub(c3, c0);
        let n = cross(eu, ev);
        let nn = len(n);
        let n = [n[0] / nn, n[1] / nn, n[2] / nn];
        let sn = dot(s, n);
        if sn.abs() < 1e-4 {
            continue;
        }
        let t = dot(sub(c0, p), n) / sn;
        if t <= 0.0 {
            continue;
        }
        let q = [p[0] + s[0] * t, p[1] + s[1] * t, p[2] + s[2] * t];
        let r = sub(q, c0);
        let (lu, lv) = (len(eu), len(ev));
        let a = dot(r, eu) / (lu * lu);
        let b = dot(r, ev) / (lv * lv);
        // Floor displacement delta moves the projection by at most delta (1 + 1/|s.n|); the
        // sun disk spreads it by t tan(radius) / |s.n|.
        let tol = tol_floor * (1.0 + 1.0 / sn.abs())
            + 1.2 * t * (sun_radius + 0.001).tan() / sn.abs()
            + 0.003;
        out.push((a, b, tol / lu, tol / lv, wi));
    }
    out
}

#[test]
fn sunlit_floor_pixels_project_onto_window_apertures() {
    let mut cfg = small_config();
    cfg.height = 128;
    cfg.width = 256;
    let s = synth(cfg);
    let mut checked_scenes = 0;
    let mut checked_pixels = 0;
    for k in 0..10u64 {
        let sc = s.render(5, k).expect("render");
        let f = files(&sc);
        let layout: Layout = json(&f, "layout.json");
        // Blinds cover the glass above their lower edge: the open part of each window, as a
        // fraction of its height.
        let open_top: Vec<f32> = {
            let v: serde_json::Value = json(&f, "layout.json");
            let mut t = vec![1.0f32; layout.windows.len()];
            for b in v["blinds"].as_array().expect("blinds listed") {
                let i = b["window"].as_u64().expect("window") as usize;
                let z = b["bottom"].as_f64().expect("bottom") as f32;
                let w = &layout.windows[i];
                t[i] = ((z - w.bottom) / (w.top - w.bottom)).clamp(0.0, 1.0);
            }
            t
        };
        let sun: SunTruth = json(&f, "sun.json");
        let sem = decode_gray(&f, "semantic.png");
        let mask = decode_gray(&f, "gt_sun_mask.png");
        let (h, w) = (sem.height, sem.width);
        let lit = mask.data.iter().filter(|&&m| m > 0).count();
        assert_eq!(lit, sun.sunlit_pixels, "sun.json counts the sun mask");
        if !sun.present {
            assert_eq!(lit, 0, "scene {k}: sun absent but {lit} sunlit pixels");
            continue;
        }
        assert!(
            (0.0..=90.0).contains(&sun.elevation_deg)
                && sun.azimuth_deg > -180.0
                && sun.azimuth_deg <= 180.0
        );
        let sdir = report_angles_to_dir(sun.elevation_deg, sun.azimuth_deg);
        let radius = sun.angular_radius_deg.to_radians();
        let cam_h = layout.camera_height;
        let convex = layout.floor_polygon.len() == 4;
        let mut inside_lit = (0usize, 0usize);
        for i in 0..h {
            for j in 0..w {
                if *sem.get(i, j) != semantic::FLOOR {
                    continue;
                }
                let (r, c) = (i as f32, j as f32);
                // The renderer averages 2x2 sub-pixel rays (at +-0.25 px); the pixel is in the
                // mask when the sun reaches any of them, so one of those floor points must
                // project onto a window (within the spread of the sun disk).
                let mut on_window = false;
                let mut deep_inside = false;
                for (dr, dc) in [(-0.25, -0.25), (-0.25, 0.25), (0.25, -0.25), (0.25, 0.25)] {
                    let Some(p) = floor_point(r + dr, c + dc, h, w, cam_h) else {
                        continue;
                    };
                    let hits = window_hits(&layout, p, sdir, 0.0, radius);
                    on_window |= hits.iter().any(|&(a, b, ma, mb, _)| {
                        a >= -ma && a <= 1.0 + ma && b >= -mb && b <= 1.0 + mb
                    });
                    let pad = 0.25; // well inside: a quarter of the window away from its edges
                    deep_inside |= hits.iter().any(|&(a, b, ma, mb, wi)| {
                        let top = open_top[wi];
                        a >= pad + ma
                            && a <= 1.0 - pad - ma
                            && b >= pad * top + mb
                            && b <= top * (1.0 - pad) - mb
                    });
                }
                let sunlit = *mask.get(i, j) > 0;
                if sunlit {
                    checked_pixels += 1;
                    assert!(
                        on_window,
                        "scene {k}: sunlit floor pixel ({i},{j}) does not project onto any window"
                    );
                }
                if deep_inside && convex {
                    inside_lit.0 += 1;
                    if sunlit {
                        inside_lit.1 += 1;
                    }
                }
            }
        }
        // The converse, loosely (mullions and frames shade part of every window): floor
        // pixels that project well inside a window of a convex room are mostly sunlit.
        if inside_lit.0 > 20 {
            assert!(
                inside_lit.1 * 2 >= inside_lit.0,
                "scene {k}: only {} of {} floor pixels projecting into a window are sunlit",
                inside_lit.1,
                inside_lit.0
            );
        }
        checked_scenes += 1;
    }
    assert!(
        checked_scenes >= 3 && checked_pixels > 100,
        "{checked_scenes} sunny scenes, {checked_pixels} sunlit floor pixels"
    );
}
