//! Coarse direct-sunlight mask (paper section 4): for each of the top-K coarse sun
//! directions, the floor and wall pixels that see a window pixel when looking toward the sun
//! (wall-to-floor and wall-to-wall light paths), united and slightly dilated.
//!
//! It is computed backwards, from every floor/wall pixel toward the sun to the wall the ray
//! leaves the room through, so the mask has no holes where a forward projection of window
//! pixels would spread them apart.

use crate::report::SunCandidate;
use crate::room_model::{SunColumns, SunRay};
use crate::search::{SunSearch, Targets};
use pano_core::filters::{self, Structure};
use pano_core::{semantic, Grid};
use rayon::prelude::*;

/// Parameters of [`SunSearch::sunlight_mask`].
#[derive(Clone, Debug, PartialEq)]
pub struct SunMaskParams {
    /// Wrap-aware dilation of the union in pixels (kept within floor, wall and door pixels).
    pub dilate_px: usize,
}

impl Default for SunMaskParams {
    fn default() -> Self {
        SunMaskParams { dilate_px: 2 }
    }
}

/// Floor, wall and door pixels: where direct sunlight is looked for.
fn is_surface(c: u8) -> bool {
    Targets::FloorAndWalls.contains(c)
}

impl SunSearch {
    /// The union over `candidates` of the floor and wall pixels lit through the windows.
    pub fn sunlight_mask(&self, candidates: &[SunCandidate], p: &SunMaskParams) -> Grid<bool> {
        let sem = &self.semantic;
        let (h, w) = (sem.height, sem.width);
        let model = &self.model;
        let dirs: Vec<SunColumns> = candidates
            .iter()
            .map(|c| c.direction())
            .filter(|s| s[2] > 0.0)
            .map(|s| SunColumns::new(model, s))
            .collect();
        let mut mask = Grid::new(h, w, false);
        if dirs.is_empty() || !self.has_windows() {
            return mask;
        }
        mask.data
            .par_chunks_mut(w)
            .enumerate()
            .for_each(|(i, row)| {
                for (j, out) in row.iter_mut().enumerate() {
                    let c = *sem.get(i, j);
                    if !is_surface(c) {
                        continue;
                    }
                    let Some((q, normal)) = model.surface_point(i, j, c == semantic::FLOOR) else {
                        continue;
                    };
                    *out = dirs.iter().any(|sc| {
                        matches!(model.sun_ray(q, normal, j as f32, sc),
                            SunRay::Exit(px) if sem.data[px] == semantic::WINDOW)
                    });
                }
            });
        if p.dilate_px > 0 {
            let grown = filters::dilate(&mask, p.dilate_px, Structure::Square);
            for (k, m) in mask.data.iter_mut().enumerate() {
                *m = grown.data[k] && is_surface(sem.data[k]);
            }
        }
        mask
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::box_scene::BoxScene;
    use crate::metrics::MaskCounts;
    use pano_core::geometry;

    #[test]
    fn mask_of_the_true_sun_covers_the_sun_patches() {
        let scene = BoxScene::example();
        for &(e, a) in &[(35.0f32, 12.0f32), (24.0, -150.0), (50.0, 80.0)] {
            let r = scene.render(128, Some(geometry::report_angles_to_dir(e, a)));
            let search = SunSearch::new(&r.semantic).expect("search");
            let cand = [SunCandidate {
                elevation_deg: e,
                azimuth_deg: a,
                score: 1.0,
            }];
            assert!(
                r.sun_mask.count() > 200,
                "sun ({e},{a}): patch of {}",
                r.sun_mask.count()
            );
            let m = search.sunlight_mask(&cand, &SunMaskParams::default());
            let counts = MaskCounts::compare(&m, &r.sun_mask);

            assert!(
                counts.recall() > 0.95,
                "sun ({e},{a}) recall {}",
                counts.recall()
            );
            assert!(
                counts.precision() > 0.4,
                "sun ({e},{a}) precision {}",
                counts.precision()
            );
            // Without dilation the mask is a tight match.
            let tight = search.sunlight_mask(&cand, &SunMaskParams { dilate_px: 0 });
            let t = MaskCounts::compare(&tight, &r.sun_mask);
            assert!(t.iou() > 0.7, "sun ({e},{a}) IoU {}", t.iou());
        }
    }

    #[test]
    fn no_candidates_no_mask() {
        let r = BoxScene::example().render(64, None);
        let search = SunSearch::new(&r.semantic).expect("search");
        assert_eq!(
            search.sunlight_mask(&[], &SunMaskParams::default()).count(),
            0
        );
    }
}
