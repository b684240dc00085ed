//! Room geometry from a semantic map, written as a `layout.json` [`Layout`] normalised to
//! camera height 1: the per-column floor-wall boundary of pano-core's [`RoomGeometry`]
//! gives a wall point per column; the closed wall polyline becomes the floor polygon,
//! either simplified (Douglas-Peucker) or fitted by a Manhattan polygon (dominant
//! orientation, each column assigned to one of two wall directions, runs of columns =
//! walls at their median offset, corners where consecutive walls meet), which
//! straightens the boundaries. Windows, doors and lamps are the connected regions of their
//! classes, placed on the wall of their columns (lamps in the ceiling region on the
//! ceiling plane).

use pano_core::filters::{connected_components, Connectivity};
use pano_core::geometry;
use pano_core::layout::{Lamp, LampKind, Layout, Opening};
use pano_core::room::{RoomError, RoomGeometry, CAMERA_HEIGHT};
use pano_core::semantic::{class_mask, CEILING, DOOR, LAMP, WINDOW};
use pano_core::Grid;
use serde::{Deserialize, Serialize};

/// Layout estimation options.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct LayoutParams {
    /// Fit a Manhattan (axis-aligned in a rotated frame) polygon.
    pub manhattan: bool,
    /// Douglas-Peucker tolerance as a fraction of the median wall distance.
    pub simplify_tolerance: f32,
    /// Ceiling height above the camera used when no ceiling is seen (camera height = 1).
    pub default_ceiling_above_camera: f32,
    /// Regions smaller than this many pixels are ignored.
    pub min_region_px: usize,
}

impl Default for LayoutParams {
    fn default() -> Self {
        LayoutParams {
            manhattan: true,
            simplify_tolerance: 0.04,
            default_ceiling_above_camera: 0.8,
            min_region_px: 6,
        }
    }
}

/// The estimated layout and whether the Manhattan fit was used.
#[derive(Clone, Debug)]
pub struct LayoutEstimate {
    pub layout: Layout,
    pub manhattan: bool,
    /// Per-column wall points `[x, y]` the polygon was fitted to.
    pub wall_points: Vec<[f32; 2]>,
}

fn horizontal_dir(col: usize, w: usize) -> [f32; 2] {
    let t = geometry::col_to_azimuth(col as f32, w);
    [t.sin(), t.cos()]
}

/// Estimates the layout from a class-id panorama.
pub fn estimate_layout(sem: &Grid<u8>, p: &LayoutParams) -> Result<LayoutEstimate, RoomError> {
    let g = RoomGeometry::from_semantic(sem)?;
    let w = sem.width;
    let pts: Vec<[f32; 2]> = (0..w)
        .map(|j| {
            let d = horizontal_dir(j, w);
            [d[0] * g.wall_distance[j], d[1] * g.wall_distance[j]]
        })
        .collect();
    let mut med: Vec<f32> = g.wall_distance.clone();
    med.sort_by(|a, b| a.total_cmp(b));
    let med = med[med.len() / 2];
    let (mut poly, manhattan) = match p.manhattan.then(|| manhattan_fit(&pts)).flatten() {
        Some(poly) => (poly, true),
        None => (simplify_closed(&pts, p.simplify_tolerance * med), false),
    };
    // Columns run clockwise seen from above; the layout is counter-clockwise.
    poly.reverse();
    let ceiling_above = g.ceiling_height().unwrap_or(p.default_ceiling_above_camera);
    let mut layout = Layout {
        camera_height: CAMERA_HEIGHT,
        ceiling_height: CAMERA_HEIGHT + ceiling_above,
        floor_polygon: poly,
        windows: Vec::new(),
        doors: Vec::new(),
        lamps: Vec::new(),
        nadir_occluder_deg: None,
    };
    layout.windows = openings(sem, &layout, WINDOW, p.min_region_px);
    layout.doors = openings(sem, &layout, DOOR, p.min_region_px);
    layout.lamps = lamps(sem, &layout, p.min_region_px);
    Ok(LayoutEstimate {
        layout,
        manhattan,
        wall_points: pts,
    })
}

/// Nearest wall hit by the horizontal ray from the camera: (wall index, distance).
pub fn ray_hit(poly: &[[f32; 2]], d: [f32; 2]) -> Option<(usize, f32)> {
    let n = poly.len();
    let mut best: Option<(usize, f32)> = None;
    for k in 0..n {
        let (a, b) = (poly[k], poly[(k + 1) % n]);
        let e = [b[0] - a[0], b[1] - a[1]];
        let den = d[0] * e[1] - d[1] * e[0];
        if den.abs() < 1e-9 {
            continue;
        }
        // origin + t d = a + s e
        let t = (a[0] * e[1] - a[1] * e[0]) / den;
        let s = (a[0] * d[1] - a[1] * d[0]) / den;
        if t > 0.0 && (-1e-4..=1.0 + 1e-4).contains(&s) && best.is_none_or(|bb| t < bb.1) {
            best = Some((k, t));
        }
    }
    best
}

/// Per-column wall distance of a layout (the straightened boundary), camera height 1.
pub fn column_distances(layout: &Layout, w: usize) -> Vec<Option<f32>> {
    let s = CAMERA_HEIGHT / layout.camera_height;
    let poly: Vec<[f32; 2]> = layout
        .floor_polygon
        .iter()
        .map(|p| [p[0] * s, p[1] * s])
        .collect();
    (0..w)
        .map(|j| ray_hit(&poly, horizontal_dir(j, w)).map(|(_, t)| t))
        .collect()
}

/// How far a layout is from the ground truth, both scaled to camera height 1, over `w`
/// columns: the median of the per-column relative wall-distance errors (`None` when no
/// column meets both polygons) and the relative error of the ceiling height above the
/// camera.
pub fn layout_errors(est: &Layout, gt: &Layout, w: usize) -> (Option<f64>, f64) {
    let mut rel: Vec<f64> = column_distances(est, w)
        .iter()
        .zip(column_distances(gt, w))
        .filter_map(|(a, b)| Some(((a.as_ref()? - b?) / b?).abs() as f64))
        .collect();
    rel.sort_by(|a, b| a.total_cmp(b));
    let above = |l: &Layout| ((l.ceiling_height - l.camera_height) / l.camera_height) as f64;
    let truth = above(gt);
    (
        rel.get(rel.len() / 2).copied(),
        (above(est) - truth).abs() / truth,
    )
}

/// Douglas-Peucker simplification of a closed polyline, split at its two mutually
/// farthest-apart points (by index: 0 and the point farthest from it).
fn simplify_closed(pts: &[[f32; 2]], tol: f32) -> Vec<[f32; 2]> {
    let n = pts.len();
    if n < 4 {
        return pts.to_vec();
    }
    let d2 = |a: [f32; 2], b: [f32; 2]| (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2);
    let far = (1..n)
        .max_by(|&a, &b| d2(pts[0], pts[a]).total_cmp(&d2(pts[0], pts[b])))
        .unwrap_or(n / 2);
    let mut keep = vec![false; n];
    keep[0] = true;
    keep[far] = true;
    let first: Vec<usize> = (0..=far).collect();
    let second: Vec<usize> = (far..n).chain(std::iter::once(0)).collect();
    dp(pts, &first, tol, &mut keep);
    dp(pts, &second, tol, &mut keep);
    (0..n).filter(|&k| keep[k]).map(|k| pts[k]).collect()
}

fn dp(pts: &[[f32; 2]], idx: &[usize], tol: f32, keep: &mut [bool]) {
    if idx.len() < 3 {
        return;
    }
    let (a, b) = (pts[idx[0]], pts[idx[idx.len() - 1]]);
    let e = [b[0] - a[0], b[1] - a[1]];
    let len = (e[0] * e[0] + e[1] * e[1]).sqrt().max(1e-9);
    let (mut worst, mut wi) = (0.0f32, 0usize);
    for (k, &i) in idx.iter().enumerate().take(idx.len() - 1).skip(1) {
        let q = pts[i];
        let dist = ((q[0] - a[0]) * e[1] - (q[1] - a[1]) * e[0]).abs() / len;
        if dist > worst {
            worst = dist;
            wi = k;
        }
    }
    if worst > tol {
        keep[idx[wi]] = true;
        dp(pts, &idx[..=wi], tol, keep);
        dp(pts, &idx[wi..], tol, keep);
    }
}

fn rot(p: [f32; 2], a: f32) -> [f32; 2] {
    let (s, c) = a.sin_cos();
    [c * p[0] - s * p[1], s * p[0] + c * p[1]]
}

/// Manhattan polygon through per-column wall points (in column order), or `None` when
/// fewer than four walls are found.
fn manhattan_fit(pts: &[[f32; 2]]) -> Option<Vec<[f32; 2]>> {
    let n = pts.len();
    let step = (n / 64).max(1);
    // Dominant orientation: length-weighted circular mean of 4 * segment angle.
    let (mut sx, mut sy) = (0.0f32, 0.0f32);
    let seg = |j: usize| {
        let (a, b) = (pts[(j + n - step) % n], pts[(j + step) % n]);
        [b[0] - a[0], b[1] - a[1]]
    };
    for j in 0..n {
        let s = seg(j);
        let len = (s[0] * s[0] + s[1] * s[1]).sqrt();
        let ang = s[1].atan2(s[0]);
        sx += len * (4.0 * ang).cos();
        sy += len * (4.0 * ang).sin();
    }
    let alpha = sy.atan2(sx) / 4.0;
    let q: Vec<[f32; 2]> = pts.iter().map(|&p| rot(p, -alpha)).collect();
    // Label: true = wall along y (x = const), false = along x (y = const).
    let mut label: Vec<bool> = (0..n)
        .map(|j| {
            let s = rot(seg(j), -alpha);
            s[1].abs() > s[0].abs()
        })
        .collect();
    let min_run = (n / 48).max(2);
    for _ in 0..8 {
        let runs = circular_runs(&label);
        if runs.len() < 2 {
            break;
        }
        let Some(&(start, len)) = runs.iter().filter(|r| r.1 < min_run).min_by_key(|r| r.1) else {
            break;
        };
        let v = !label[start];
        for k in 0..len {
            label[(start + k) % n] = v;
        }
    }
    let runs = circular_runs(&label);
    if runs.len() < 4 || !runs.len().is_multiple_of(2) {
        return None;
    }
    let offsets: Vec<f32> = runs
        .iter()
        .map(|&(start, len)| {
            let along_y = label[start];
            let mut v: Vec<f32> = (0..len)
                .map(|k| {
                    let p = q[(start + k) % n];
                    if along_y {
                        p[0]
                    } else {
                        p[1]
                    }
                })
                .collect();
            v.sort_by(|a, b| a.total_cmp(b));
            v[v.len() / 2]
        })
        .collect();
    let m = runs.len();
    let mut poly = Vec::with_capacity(m);
    for k in 0..m {
        let k2 = (k + 1) % m;
        let corner = if label[runs[k].0] {
            [offsets[k], offsets[k2]]
        } else {
            [offsets[k2], offsets[k]]
        };
        poly.push(rot(corner, alpha));
    }
    Some(poly)
}

/// Maximal runs `(start, len)` of equal labels around a circular sequence.
fn circular_runs(label: &[bool]) -> Vec<(usize, usize)> {
    let n = label.len();
    let Some(first) = (0..n).find(|&j| label[j] != label[(j + n - 1) % n]) else {
        return vec![(0, n)];
    };
    let mut runs = Vec::new();
    let mut start = first;
    let mut len = 0;
    for k in 0..n {
        let j = (first + k) % n;
        if k > 0 && label[j] != label[(j + n - 1) % n] {
            runs.push((start, len));
            start = j;
            len = 0;
        }
        len += 1;
    }
    runs.push((start, len));
    runs
}

/// Columns of a region as a circular span `(first, last)` (last may be < first).
fn column_span(cols: &[bool]) -> Option<(usize, usize)> {
    let n = cols.len();
    if !cols.iter().any(|&c| c) {
        return None;
    }
    if cols.iter().all(|&c| c) {
        return Some((0, n - 1));
    }
    // The largest run of empty columns; the span is its complement.
    let (mut best, mut best_len) = (0usize, 0usize);
    let start = (0..n).find(|&j| cols[j]).unwrap_or(0);
    let mut k = 0;
    while k < n {
        let j = (start + k) % n;
        if !cols[j] {
            let mut l = 0;
            while l < n && !cols[(j + l) % n] {
                l += 1;
            }
            if l > best_len {
                best = j;
                best_len = l;
            }
            k += l;
        } else {
            k += 1;
        }
    }
    Some(((best + best_len) % n, (best + n - 1) % n))
}

struct Region {
    rows: (usize, usize),
    cols: (usize, usize),
    centre_col: usize,
    pixels: Vec<(usize, usize)>,
}

/// The connected regions of `class` with at least `min_px` pixels, in label order.
fn regions(sem: &Grid<u8>, class: u8, min_px: usize) -> Vec<Region> {
    let (labels, sizes) = connected_components(&class_mask(sem, class), Connectivity::Eight);
    let w = sem.width;
    // One pass over the labels gathers the pixels of every region large enough.
    let mut members: Vec<Vec<(usize, usize)>> = sizes
        .iter()
        .map(|&n| Vec::with_capacity(if n >= min_px { n } else { 0 }))
        .collect();
    for (k, &l) in labels.data.iter().enumerate() {
        let l = l as usize;
        if l > 0 && sizes[l] >= min_px {
            members[l].push((k / w, k % w));
        }
    }
    members
        .into_iter()
        .filter(|p| !p.is_empty())
        .filter_map(|pixels| {
            let mut cols = vec![false; w];
            let mut rows = (usize::MAX, 0usize);
            for &(i, j) in &pixels {
                cols[j] = true;
                rows = (rows.0.min(i), rows.1.max(i));
            }
            let (a, b) = column_span(&cols)?;
            let span = (b + w - a) % w;
            Some(Region {
                rows,
                cols: (a, b),
                centre_col: (a + span / 2) % w,
                pixels,
            })
        })
        .collect()
}

/// Point of the wall of column `col` at edge row `row` (continuous) in the layout frame.
fn wall_point(
    layout: &Layout,
    col: usize,
    w: usize,
    h: usize,
    row: f32,
) -> Option<(usize, [f32; 3])> {
    let d = horizontal_dir(col, w);
    let (k, t) = ray_hit(&layout.floor_polygon, d)?;
    let phi = geometry::row_to_elevation(row, h);
    Some((k, [d[0] * t, d[1] * t, t * phi.tan()]))
}

fn openings(sem: &Grid<u8>, layout: &Layout, class: u8, min_px: usize) -> Vec<Opening> {
    let (h, w) = (sem.height, sem.width);
    let zf = layout.floor_z();
    let zc = layout.ceiling_z();
    let mut out = Vec::new();
    for r in regions(sem, class, min_px) {
        let Some((wall, _)) = ray_hit(&layout.floor_polygon, horizontal_dir(r.centre_col, w))
        else {
            continue;
        };
        let top_row = r.rows.0 as f32 - 0.5;
        let bottom_row = r.rows.1 as f32 + 0.5;
        let (Some((_, a)), Some((_, b))) = (
            wall_point(layout, r.cols.0, w, h, top_row),
            wall_point(layout, r.cols.1, w, h, top_row),
        ) else {
            continue;
        };
        let (Some((_, ab)), Some((_, bb))) = (
            wall_point(layout, r.cols.0, w, h, bottom_row),
            wall_point(layout, r.cols.1, w, h, bottom_row),
        ) else {
            continue;
        };
        let top = ((a[2] + b[2]) / 2.0).clamp(zf, zc);
        let bottom = ((ab[2] + bb[2]) / 2.0).clamp(zf, zc);
        let Some((p0, p1)) = layout.wall_endpoints(wall) else {
            continue;
        };
        let e = [p1[0] - p0[0], p1[1] - p0[1]];
        let len = (e[0] * e[0] + e[1] * e[1]).sqrt().max(1e-6);
        let u = |p: [f32; 3]| ((p[0] - p0[0]) * e[0] + (p[1] - p0[1]) * e[1]) / len;
        let (mut u0, mut u1) = (u(a), u(b));
        if u0 > u1 {
            std::mem::swap(&mut u0, &mut u1);
        }
        let (u0, u1) = (u0.clamp(0.0, len), u1.clamp(0.0, len));
        let at = |uu: f32, z: f32| [p0[0] + e[0] / len * uu, p0[1] + e[1] / len * uu, z];
        out.push(Opening {
            wall,
            u0,
            u1,
            bottom: bottom - zf,
            top: top - zf,
            open: false,
            corners: [at(u0, bottom), at(u1, bottom), at(u1, top), at(u0, top)],
        });
    }
    out
}

fn lamps(sem: &Grid<u8>, layout: &Layout, min_px: usize) -> Vec<Lamp> {
    let (h, w) = (sem.height, sem.width);
    let zc = layout.ceiling_z();
    let mut out = Vec::new();
    for r in regions(sem, LAMP, min_px) {
        // A lamp is on the ceiling when ceiling surrounds it more than anything else.
        let ceiling_nbrs = r
            .pixels
            .iter()
            .filter(|&&(i, j)| {
                i > 0 && *sem.get(i - 1, j) == CEILING || i + 1 < h && *sem.get(i + 1, j) == CEILING
            })
            .count();
        let on_ceiling = r.rows.1 < h / 2 && ceiling_nbrs * 4 >= r.pixels.len().min(40);
        if on_ceiling && zc > 0.0 {
            let pts: Vec<[f32; 2]> = r
                .pixels
                .iter()
                .filter_map(|&(i, j)| {
                    let d = geometry::pixel_to_dir(i, j, h, w);
                    (d[2] > 1e-3).then(|| [d[0] * zc / d[2], d[1] * zc / d[2]])
                })
                .collect();
            let hull = convex_hull(&pts);
            if hull.len() >= 3 {
                out.push(Lamp {
                    kind: LampKind::Ceiling,
                    wall: None,
                    polygon: hull.iter().map(|p| [p[0], p[1], zc]).collect(),
                });
            }
        } else if let Some((wall, _)) =
            ray_hit(&layout.floor_polygon, horizontal_dir(r.centre_col, w))
        {
            let corners = [
                (r.cols.0, r.rows.1 as f32 + 0.5),
                (r.cols.1, r.rows.1 as f32 + 0.5),
                (r.cols.1, r.rows.0 as f32 - 0.5),
                (r.cols.0, r.rows.0 as f32 - 0.5),
            ];
            let poly: Vec<[f32; 3]> = corners
                .iter()
                .filter_map(|&(c, row)| wall_point(layout, c, w, h, row).map(|x| x.1))
                .collect();
            if poly.len() == 4 {
                out.push(Lamp {
                    kind: LampKind::Sconce,
                    wall: Some(wall),
                    polygon: poly,
                });
            }
        }
    }
    out
}

/// Convex hull (Andrew's monotone chain), counter-clockwise.
fn convex_hull(pts: &[[f32; 2]]) -> Vec<[f32; 2]> {
    let mut p = pts.to_vec();
    p.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    p.dedup();
    if p.len() < 3 {
        return p;
    }
    let cross = |o: [f32; 2], a: [f32; 2], b: [f32; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut lower: Vec<[f32; 2]> = Vec::new();
    for &q in &p {
        while lower.len() >= 2 && cross(lower[lower.len() - 2], lower[lower.len() - 1], q) <= 0.0 {
            lower.pop();
        }
        lower.push(q);
    }
    let mut upper: Vec<[f32; 2]> = Vec::new();
    for &q in p.iter().rev() {
        while upper.len() >= 2 && cross(upper[upper.len() - 2], upper[upper.len() - 1], q) <= 0.0 {
            upper.pop();
        }
        upper.push(q);
    }
    lower.pop();
    upper.pop();
    lower.extend(upper);
    lower
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_wrap_around() {
        let l = [true, true, false, false, false, true];
        let r = circular_runs(&l);
        assert_eq!(r, vec![(2, 3), (5, 3)]);
    }

    #[test]
    fn span_across_the_seam() {
        let mut c = vec![false; 10];
        c[8] = true;
        c[9] = true;
        c[0] = true;
        assert_eq!(column_span(&c), Some((8, 0)));
    }

    fn room(half_side: f32, camera: f32, ceiling: f32) -> Layout {
        let s = half_side;
        Layout {
            camera_height: camera,
            ceiling_height: ceiling,
            floor_polygon: vec![[-s, -s], [s, -s], [s, s], [-s, s]],
            windows: Vec::new(),
            doors: Vec::new(),
            lamps: Vec::new(),
            nadir_occluder_deg: None,
        }
    }

    #[test]
    fn layout_errors_are_relative_and_scale_free() {
        let gt = room(2.0, 1.0, 2.5);
        let (wall, ceiling) = layout_errors(&gt, &gt, 64);
        assert_eq!((wall, ceiling), (Some(0.0), 0.0));
        // The same room measured with camera height 2 is the same room.
        let (wall, ceiling) = layout_errors(&room(4.0, 2.0, 5.0), &gt, 64);
        assert!(
            wall.is_some_and(|e| e < 1e-6) && ceiling < 1e-6,
            "{wall:?} {ceiling}"
        );
        // Walls 10% farther, ceiling 0.3 higher above the camera (1.5 -> 1.8).
        let (wall, ceiling) = layout_errors(&room(2.2, 1.0, 2.8), &gt, 64);
        let wall = wall.expect("columns");
        assert!((wall - 0.1).abs() < 1e-5, "{wall}");
        assert!((ceiling - 0.2).abs() < 1e-5, "{ceiling}");
    }

    #[test]
    fn hull_of_a_square_with_interior_point() {
        let h = convex_hull(&[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0], [0.5, 0.5]]);
        assert_eq!(h.len(), 4);
    }
}
