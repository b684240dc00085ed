//! The real development set: hand-made polygon annotations of real panoramas stored as JSON
//! (`data/real_labels/*.json`), rendered into label maps at any size, and loaded with their
//! tone-mapped photos as evaluation [`Scene`]s.
//!
//! A label file names its image (looked up by file name in the given image folders, never
//! copied into the repository), a `fill` class for pixels no polygon covers (or `ignore`),
//! and polygons painted in order, later over earlier. Vertices are `[u, v]` with
//! `u = column / width` and `v = row / height` (both 0..1, `v = 0` at the zenith); a polygon
//! that crosses the panorama's seam simply runs past `u = 1` (or below 0): it is tested at
//! `u`, `u + 1` and `u - 1`, so it wraps. Class `ignore` (id 255) leaves pixels out of the
//! evaluation.

use crate::data::{read_real_hdr, resize_srgb, tonemap_ldr, Scene};
use crate::error::{LearnError, Result};
use pano_core::semantic::{COLORS, NAMES};
use pano_core::{resize, Grid, Image};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The id of pixels left out of the evaluation.
pub const IGNORE: u8 = 255;

/// One annotated polygon.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Region {
    /// A class name of CONVENTIONS (`floor`, `wall`, ...) or `ignore`.
    pub class: String,
    /// Vertices `[u, v]` in order around the polygon.
    pub polygon: Vec<[f32; 2]>,
    /// Free text (what the region is).
    #[serde(default)]
    pub note: String,
}

/// One annotated panorama.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RealLabel {
    /// File name of the panorama (searched in the image folders).
    pub image: String,
    /// Where the image comes from and its licence.
    pub source: String,
    pub licence: String,
    /// How the labels were made.
    pub method: String,
    /// Class of pixels no polygon covers (`ignore` by default).
    #[serde(default = "ignore_name")]
    pub fill: String,
    pub regions: Vec<Region>,
}

fn ignore_name() -> String {
    "ignore".into()
}

/// The id of a class name (`ignore` -> [`IGNORE`]).
pub fn class_id(name: &str) -> Option<u8> {
    if name == "ignore" {
        return Some(IGNORE);
    }
    NAMES.iter().position(|n| *n == name).map(|i| i as u8)
}

/// Even-odd point-in-polygon test.
fn inside(poly: &[[f32; 2]], x: f32, y: f32) -> bool {
    let n = poly.len();
    let mut c = false;
    let mut j = n.wrapping_sub(1);
    for i in 0..n {
        let (a, b) = (poly[i], poly[j]);
        if (a[1] > y) != (b[1] > y) && x < (b[0] - a[0]) * (y - a[1]) / (b[1] - a[1]) + a[0] {
            c = !c;
        }
        j = i;
    }
    c
}

impl RealLabel {
    /// Reads and checks a label file (known classes, at least 3 vertices, finite values).
    pub fn load(path: &Path) -> Result<RealLabel> {
        let s = std::fs::read_to_string(path).map_err(|e| LearnError::io(path, e))?;
        let l: RealLabel = serde_json::from_str(&s).map_err(|e| LearnError::BadFile {
            path: path.into(),
            reason: e.to_string(),
        })?;
        let bad = |reason: String| LearnError::BadFile {
            path: path.into(),
            reason,
        };
        if class_id(&l.fill).is_none() {
            return Err(bad(format!("unknown fill class `{}`", l.fill)));
        }
        for (k, r) in l.regions.iter().enumerate() {
            if class_id(&r.class).is_none() {
                return Err(bad(format!("region {k}: unknown class `{}`", r.class)));
            }
            if r.polygon.len() < 3 {
                return Err(bad(format!("region {k}: fewer than 3 vertices")));
            }
            if r.polygon
                .iter()
                .any(|p| !p[0].is_finite() || !p[1].is_finite() || p[0] < -1.0 || p[0] > 2.0)
            {
                return Err(bad(format!("region {k}: vertex outside u in [-1, 2]")));
            }
        }
        Ok(l)
    }

    /// The label map at `h x w` (pixel centres tested against every polygon, wrapping).
    pub fn render(&self, h: usize, w: usize) -> Grid<u8> {
        let fill = class_id(&self.fill).unwrap_or(IGNORE);
        let mut g = Grid::new(h, w, fill);
        for r in &self.regions {
            let id = class_id(&r.class).unwrap_or(IGNORE);
            let (mut v0, mut v1) = (f32::INFINITY, f32::NEG_INFINITY);
            for p in &r.polygon {
                v0 = v0.min(p[1]);
                v1 = v1.max(p[1]);
            }
            let i0 = ((v0 * h as f32 - 0.5).floor().max(0.0)) as usize;
            let i1 = ((v1 * h as f32 + 0.5).ceil() as usize).min(h);
            for i in i0..i1 {
                let y = (i as f32 + 0.5) / h as f32;
                for j in 0..w {
                    let x = (j as f32 + 0.5) / w as f32;
                    if inside(&r.polygon, x, y)
                        || inside(&r.polygon, x + 1.0, y)
                        || inside(&r.polygon, x - 1.0, y)
                    {
                        g.set(i, j, id);
                    }
                }
            }
        }
        g
    }
}

/// Every `*.json` label file of a folder, sorted by name.
pub fn label_paths(dir: &Path) -> Result<Vec<PathBuf>> {
    let rd = std::fs::read_dir(dir).map_err(|e| LearnError::io(dir, e))?;
    let mut v: Vec<PathBuf> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .collect();
    v.sort();
    Ok(v)
}

/// The labelled real panoramas found in `image_dirs`, as scenes of `h x w`: the photo is
/// the HDR tone-mapped as the `decode` stage does it, `hdr` the real HDR (same scaling),
/// `semantic` the rendered labels (255 = ignored). Label files whose image is in none of
/// the folders are returned by name in the second list (skipped).
pub fn load_real_set(
    labels_dir: &Path,
    image_dirs: &[PathBuf],
    h: usize,
    w: usize,
) -> Result<(Vec<Scene>, Vec<String>)> {
    let mut scenes = Vec::new();
    let mut missing = Vec::new();
    for p in label_paths(labels_dir)? {
        let l = RealLabel::load(&p)?;
        let Some(img) = image_dirs
            .iter()
            .map(|d| d.join(&l.image))
            .find(|q| q.is_file())
        else {
            missing.push(l.image.clone());
            continue;
        };
        let hdr = read_real_hdr(&img)?;
        let hdr = resize::resize_area(&hdr, h, w);
        let rgb = resize_srgb(&tonemap_ldr(&hdr), h, w);
        let id = p
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        scenes.push(Scene {
            id,
            rgb,
            semantic: l.render(h, w),
            hdr: Some(hdr),
            layout: None,
        });
    }
    Ok((scenes, missing))
}

/// The photo with a label map blended in (ignored pixels left as they are) and the class
/// boundaries drawn dark, for checking an annotation by eye.
pub fn overlay(rgb: &Image, labels: &Grid<u8>, alpha: f32) -> Image {
    let (h, w) = (rgb.height, rgb.width);
    let mut out = rgb.clone();
    for i in 0..h {
        for j in 0..w {
            let c = *labels.get(i, j);
            if (c as usize) >= COLORS.len() {
                continue;
            }
            let col = COLORS[c as usize];
            let edge = [(0isize, 1isize), (1, 0)].iter().any(|&(di, dj)| {
                let ii = (i as isize + di).min(h as isize - 1) as usize;
                *labels.get_wrapped(ii as isize, j as isize + dj) != c
            });
            let p = out.pixel_mut(i, j);
            for k in 0..3 {
                let v = col[k] as f32 / 255.0;
                p[k] = if edge {
                    0.0
                } else {
                    p[k] * (1.0 - alpha) + v * alpha
                };
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn polygons_paint_in_order_and_wrap_across_the_seam() {
        let l = RealLabel {
            image: "x.hdr".into(),
            source: String::new(),
            licence: String::new(),
            method: String::new(),
            fill: "wall".into(),
            regions: vec![
                Region {
                    class: "floor".into(),
                    polygon: vec![[0.0, 0.5], [1.0, 0.5], [1.0, 1.0], [0.0, 1.0]],
                    note: String::new(),
                },
                // A door across the seam: u from 0.9 to 1.1.
                Region {
                    class: "door".into(),
                    polygon: vec![[0.9, 0.25], [1.1, 0.25], [1.1, 0.75], [0.9, 0.75]],
                    note: String::new(),
                },
            ],
        };
        let g = l.render(8, 20);
        assert_eq!(*g.get(0, 10), class_id("wall").unwrap());
        assert_eq!(*g.get(7, 10), class_id("floor").unwrap());
        // Columns 18, 19 (u 0.925, 0.975) and 0, 1 (u 0.025, 0.075) are door in rows 2-5.
        for j in [18, 19, 0, 1] {
            assert_eq!(*g.get(3, j), class_id("door").unwrap(), "col {j}");
            assert_eq!(*g.get(5, j), class_id("door").unwrap(), "col {j}");
        }
        assert_eq!(
            *g.get(6, 0),
            class_id("floor").unwrap(),
            "door ends at v 0.75"
        );
        assert_eq!(*g.get(3, 3), class_id("wall").unwrap());
        assert_eq!(class_id("ignore"), Some(IGNORE));
        assert_eq!(class_id("sofa"), None);
    }
}
