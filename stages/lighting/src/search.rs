//! Brute-force sun-direction search (paper sections 4 and 8).
//!
//! For a candidate direction `s` (toward the sun) every window sample is projected along
//! `-s` into the room ([`RoomModel::project_into_room`]), and so is every sample of the wall
//! ring just outside the window. The matching score is the mean image value at the projected
//! window points minus the mean at the projected ring points: a sun patch is bright inside
//! and dark just outside. Projected points count only where they land on a target class.
//!
//! - [`SunSearch::coarse`]: 5 deg steps on the input image, floor only; per elevation the best
//!   azimuth, the top-K elevations returned.
//! - [`SunSearch::fine`]: 1 deg steps on a sunlight image, floor and walls, giving `sun.json`.
//!
//! Geometry and samples are computed once in [`SunSearch::new`]; directions are scored in
//! parallel with rayon (the caller's pool: run inside a 1-thread pool to measure one core).

use crate::error::LightingError;
use crate::report::{SunCandidate, SunReport};
use crate::room_model::{RoomModel, SunColumns, SunRay};
use crate::samples::{sunlit_samples, window_samples, SampleParams, Samples, SunlitSamples};
use pano_core::geometry::{self, Vec3};
use pano_core::room::RoomGeometry;
use pano_core::{semantic, Grid, Image};
use rayon::prelude::*;

/// Which classes a projected point may land on to count.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Targets {
    /// Floor only (the coarse search).
    Floor,
    /// Floor, walls and doors (the fine search).
    FloorAndWalls,
}

impl Targets {
    /// Whether a projected point landing on class `c` counts.
    #[inline]
    pub fn contains(self, c: u8) -> bool {
        match self {
            Targets::Floor => c == semantic::FLOOR,
            Targets::FloorAndWalls => {
                c == semantic::FLOOR || c == semantic::WALL || c == semantic::DOOR
            }
        }
    }
}

/// Parameters of the coarse search.
#[derive(Clone, Debug, PartialEq)]
pub struct CoarseParams {
    /// Step of the elevation/azimuth grid in degrees.
    pub step_deg: f32,
    /// Number of elevations kept (each with its best azimuth).
    pub top_k: usize,
    /// Minimum number of projected window points and of ring points on the floor.
    pub min_hits: usize,
}

impl Default for CoarseParams {
    fn default() -> Self {
        CoarseParams {
            step_deg: 5.0,
            top_k: 5,
            min_hits: 8,
        }
    }
}

/// Parameters of the fine search and of the sunlight-presence decision.
#[derive(Clone, Debug, PartialEq)]
pub struct FineParams {
    /// Step of the elevation/azimuth grid in degrees.
    pub step_deg: f32,
    /// Minimum number of projected window points and of ring points on floor or walls.
    pub min_hits: usize,
    /// A pixel counts as sunlit when the sunlight value exceeds this.
    pub sunlit_threshold: f32,
    /// Sunlight is present only with at least this fraction of floor/wall pixels sunlit.
    pub min_sunlit_fraction: f32,
    /// Sunlight is present only when the best score reaches this.
    pub min_score: f32,
    /// At most this many sunlit pixels are traced toward the sun per direction.
    pub max_sunlit_samples: usize,
    /// Directions whose screening share (explained share of a subset of the sunlit
    /// samples) is below this fraction of the best one are not scored in full.
    pub screen_keep: f32,
}

impl Default for FineParams {
    fn default() -> Self {
        FineParams {
            step_deg: 1.0,
            min_hits: 8,
            sunlit_threshold: 0.03,
            min_sunlit_fraction: 0.001,
            min_score: 0.02,
            max_sunlit_samples: 300,
            screen_keep: 0.5,
        }
    }
}

/// The precomputed search of one panorama: room model, semantic map and window samples.
#[derive(Clone, Debug)]
pub struct SunSearch {
    pub(crate) model: RoomModel,
    pub(crate) semantic: Grid<u8>,
    inner: Samples,
    ring: Samples,
}

/// A direction grid `(elevation_deg, azimuth_deg)`: elevations `step, 2 step, ... <= 90`,
/// azimuths in `(-180, 180]`.
pub fn direction_grid(step_deg: f32) -> Result<Vec<(f32, f32)>, LightingError> {
    if !(step_deg > 0.0 && step_deg <= 90.0) {
        return Err(LightingError::Param {
            name: "step_deg",
            reason: format!("{step_deg} is not in (0, 90]"),
        });
    }
    let n_el = (90.0 / step_deg + 1e-4).floor() as usize;
    let n_az = (360.0 / step_deg).round().max(1.0) as usize;
    let az_step = 360.0 / n_az as f32;
    let mut v = Vec::with_capacity(n_el * n_az);
    for e in 1..=n_el {
        for a in 1..=n_az {
            v.push((e as f32 * step_deg, -180.0 + a as f32 * az_step));
        }
    }
    Ok(v)
}

impl SunSearch {
    /// Precomputes the room model and the window samples with default sampling.
    pub fn new(sem: &Grid<u8>) -> Result<SunSearch, LightingError> {
        SunSearch::with_params(sem, &SampleParams::default())
    }

    /// Precomputes the room model and the window samples.
    pub fn with_params(sem: &Grid<u8>, p: &SampleParams) -> Result<SunSearch, LightingError> {
        if sem.width != 2 * sem.height || sem.height == 0 {
            return Err(LightingError::NotPanorama {
                height: sem.height,
                width: sem.width,
            });
        }
        let k = (p.wall_fit_fraction.max(0.0) * sem.width as f32).round() as usize;
        let model = RoomModel::with_straightening(RoomGeometry::from_semantic(sem)?, k);
        let (inner, ring) = window_samples(sem, &model, p);
        Ok(SunSearch {
            model,
            semantic: sem.clone(),
            inner,
            ring,
        })
    }

    /// The room model the search projects with.
    pub fn model(&self) -> &RoomModel {
        &self.model
    }

    /// Number of window-region and ring samples.
    pub fn sample_counts(&self) -> (usize, usize) {
        (self.inner.len(), self.ring.len())
    }

    /// Whether the semantic map has any window to search with.
    pub fn has_windows(&self) -> bool {
        !self.inner.is_empty()
    }

    fn check_size(&self, what: &'static str, h: usize, w: usize) -> Result<(), LightingError> {
        if h != self.semantic.height || w != self.semantic.width {
            return Err(LightingError::SizeMismatch {
                what,
                height: h,
                width: w,
                expected_height: self.semantic.height,
                expected_width: self.semantic.width,
            });
        }
        Ok(())
    }

    /// Values where the class is a target, NaN elsewhere.
    fn target_values(&self, values: &Grid<f32>, targets: Targets) -> Vec<f32> {
        values
            .data
            .iter()
            .zip(&self.semantic.data)
            .map(|(&v, &c)| {
                if targets.contains(c) && v.is_finite() {
                    v
                } else {
                    f32::NAN
                }
            })
            .collect()
    }

    #[inline]
    fn sum_hits(&self, smp: &Samples, vals: &[f32], sc: &SunColumns, walls: bool) -> (f32, usize) {
        let mut sum = 0.0f32;
        let mut n = 0usize;
        for k in 0..smp.len() {
            let p = [smp.x[k], smp.y[k], smp.z[k]];
            let nrm = [smp.nx[k], smp.ny[k]];
            if let Some(px) = self.model.project_pixel(p, nrm, smp.col[k], sc, walls) {
                let v = vals[px];
                if !v.is_nan() {
                    sum += v;
                    n += 1;
                }
            }
        }
        (sum, n)
    }

    fn score_prepared(
        &self,
        vals: &[f32],
        s: Vec3,
        targets: Targets,
        min_hits: usize,
    ) -> Option<f32> {
        let walls = targets == Targets::FloorAndWalls;
        let sc = SunColumns::new(&self.model, s);
        let (si, ni) = self.sum_hits(&self.inner, vals, &sc, walls);
        if ni < min_hits.max(1) {
            return None;
        }
        let (sr, nr) = self.sum_hits(&self.ring, vals, &sc, walls);
        if nr < min_hits.max(1) {
            return None;
        }
        Some(si / ni as f32 - sr / nr as f32)
    }

    /// Weighted share of the sunlit samples (every `stride`-th) whose ray toward the sun
    /// leaves the room through a window pixel, among those whose ray stays in view.
    fn explained_share(&self, lit: &SunlitSamples, sc: &SunColumns, stride: usize) -> f32 {
        let (mut hit, mut total) = (0.0f32, 0.0f32);
        for k in (0..lit.len()).step_by(stride.max(1)) {
            let q = [lit.x[k], lit.y[k], lit.z[k]];
            match self.model.sun_ray(q, lit.normal[k], lit.col[k], sc) {
                SunRay::Exit(px) => {
                    total += lit.weight[k];
                    if self.semantic.data[px] == semantic::WINDOW {
                        hit += lit.weight[k];
                    }
                }
                // What lies beyond a depth jump is unknown: the sample does not count.
                SunRay::Hidden => {}
                SunRay::Blocked => total += lit.weight[k],
            }
        }
        if total > 0.0 {
            hit / total
        } else {
            0.0
        }
    }

    /// Whether the sun `s` is in front of (outside) the wall of any window sample: light
    /// can enter the room through some window.
    fn any_window_faces(&self, s: Vec3) -> bool {
        (0..self.inner.len()).any(|k| s[0] * self.inner.nx[k] + s[1] * self.inner.ny[k] > 1e-3)
    }

    /// Stride of the sunlit samples in the screening pass of the fine search.
    const SCREEN_STRIDE: usize = 8;

    /// Screening value of a direction for the fine search: the explained share of a spread
    /// eighth of the sunlit samples (all of them when there are few), `None` when no window
    /// faces the sun.
    fn fine_screen(&self, lit: &SunlitSamples, s: Vec3) -> Option<f32> {
        if !self.any_window_faces(s) {
            return None;
        }
        let sc = SunColumns::new(&self.model, s);
        let stride = if lit.len() >= 8 * Self::SCREEN_STRIDE {
            Self::SCREEN_STRIDE
        } else {
            1
        };
        Some(self.explained_share(lit, &sc, stride))
    }

    /// The fine score: the window/ring contrast of the projected window times the share of
    /// the sunlit pixels the direction explains (light reaching them through a window).
    /// The contrast alone cannot tell a window projection that fits inside the sun patch
    /// from one that covers it (a window reaching the ceiling has no ring above it); the
    /// explained share penalises the part of the patch left unexplained.
    fn fine_score(
        &self,
        vals: &[f32],
        lit: &SunlitSamples,
        s: Vec3,
        min_hits: usize,
    ) -> Option<f32> {
        let contrast = self.score_prepared(vals, s, Targets::FloorAndWalls, min_hits)?;
        if contrast <= 0.0 {
            return None;
        }
        let sc = SunColumns::new(&self.model, s);
        let share = self.explained_share(lit, &sc, 1);
        (share > 0.0).then_some(contrast * share)
    }

    /// The matching score of one direction `s` (toward the sun) on `values`, or `None` when
    /// too few projected points land on the targets.
    pub fn score_direction(
        &self,
        values: &Grid<f32>,
        s: Vec3,
        targets: Targets,
        min_hits: usize,
    ) -> Result<Option<f32>, LightingError> {
        self.check_size("value image", values.height, values.width)?;
        let vals = self.target_values(values, targets);
        Ok(self.score_prepared(&vals, geometry::normalize(s), targets, min_hits))
    }

    /// Scores every direction of a grid in parallel.
    fn score_grid(
        &self,
        vals: &[f32],
        grid: &[(f32, f32)],
        targets: Targets,
        min_hits: usize,
    ) -> Vec<Option<f32>> {
        grid.par_iter()
            .with_min_len(16)
            .map(|&(e, a)| {
                let s = geometry::report_angles_to_dir(e, a);
                self.score_prepared(vals, s, targets, min_hits)
            })
            .collect()
    }

    /// Coarse search on the input image (sRGB, any channel count): top-K elevations with
    /// their best azimuths, best first. Empty when there is no window or no direction puts
    /// enough window points on the floor.
    pub fn coarse(
        &self,
        rgb: &Image,
        p: &CoarseParams,
    ) -> Result<Vec<SunCandidate>, LightingError> {
        self.check_size("input image", rgb.height, rgb.width)?;
        self.coarse_from_luminance(&rgb.luminance(), p)
    }

    /// [`SunSearch::coarse`] on a precomputed luminance grid.
    pub fn coarse_from_luminance(
        &self,
        lum: &Grid<f32>,
        p: &CoarseParams,
    ) -> Result<Vec<SunCandidate>, LightingError> {
        self.check_size("luminance image", lum.height, lum.width)?;
        let grid = direction_grid(p.step_deg)?;
        if !self.has_windows() || p.top_k == 0 {
            return Ok(Vec::new());
        }
        let vals = self.target_values(lum, Targets::Floor);
        let scores = self.score_grid(&vals, &grid, Targets::Floor, p.min_hits);
        // Best azimuth per elevation (the grid is elevation-major).
        let mut per_el: Vec<SunCandidate> = Vec::new();
        for (&(e, a), sc) in grid.iter().zip(&scores) {
            let Some(sc) = *sc else { continue };
            match per_el.iter_mut().find(|c| c.elevation_deg == e) {
                Some(c) if sc > c.score => {
                    c.azimuth_deg = a;
                    c.score = sc;
                }
                Some(_) => {}
                None => per_el.push(SunCandidate {
                    elevation_deg: e,
                    azimuth_deg: a,
                    score: sc,
                }),
            }
        }
        per_el.sort_by(|x, y| y.score.total_cmp(&x.score));
        per_el.truncate(p.top_k);
        Ok(per_el)
    }

    /// Share of the floor and wall pixels whose sunlight exceeds `threshold` (0 without
    /// any): with the best score, what [`SunSearch::fine`] decides presence from.
    pub fn sunlit_fraction(
        &self,
        sunlight: &Grid<f32>,
        threshold: f32,
    ) -> Result<f32, LightingError> {
        self.check_size("sunlight image", sunlight.height, sunlight.width)?;
        let vals = self.target_values(sunlight, Targets::FloorAndWalls);
        let surfaces = vals.iter().filter(|v| !v.is_nan()).count();
        let sunlit = vals.iter().filter(|&&v| v > threshold).count();
        Ok(if surfaces == 0 {
            0.0
        } else {
            sunlit as f32 / surfaces as f32
        })
    }

    /// Fine search on a sunlight image (e.g. the luminance of the direct-sunlight component),
    /// floor and walls. `coarse` is copied into the report.
    pub fn fine(
        &self,
        sunlight: &Grid<f32>,
        coarse: &[SunCandidate],
        p: &FineParams,
    ) -> Result<SunReport, LightingError> {
        self.check_size("sunlight image", sunlight.height, sunlight.width)?;
        let grid = direction_grid(p.step_deg)?;
        let fallback = coarse.first().copied();
        let mut report = SunReport {
            present: false,
            elevation_deg: fallback.map_or(90.0, |c| c.elevation_deg),
            azimuth_deg: fallback.map_or(0.0, |c| c.azimuth_deg),
            score: 0.0,
            coarse: coarse.to_vec(),
        };
        let vals = self.target_values(sunlight, Targets::FloorAndWalls);
        let surfaces = vals.iter().filter(|v| !v.is_nan()).count();
        let sunlit = vals.iter().filter(|&&v| v > p.sunlit_threshold).count();
        let enough_sun =
            surfaces > 0 && sunlit as f32 >= p.min_sunlit_fraction * surfaces as f32 && sunlit > 0;
        if !self.has_windows() || !enough_sun {
            return Ok(report);
        }
        let lit = sunlit_samples(
            &self.semantic,
            &vals,
            &self.model,
            p.sunlit_threshold,
            p.max_sunlit_samples,
        );
        // Screening: every direction's explained share on a subset of the sunlit samples
        // (cheap: no window projections). Only directions explaining at least
        // `screen_keep` of the best share are scored in full; the others' score, contrast
        // times share, could only win with an implausibly higher contrast.
        let screen: Vec<Option<f32>> = grid
            .par_iter()
            .with_min_len(64)
            .map(|&(e, a)| self.fine_screen(&lit, geometry::report_angles_to_dir(e, a)))
            .collect();
        let best_screen = screen.iter().flatten().fold(0.0f32, |m, &v| m.max(v));
        if best_screen <= 0.0 {
            return Ok(report);
        }
        let keep = best_screen * p.screen_keep.clamp(0.0, 1.0);
        let scores: Vec<Option<f32>> = grid
            .par_iter()
            .zip(&screen)
            .with_min_len(16)
            .map(|(&(e, a), sc)| match sc {
                Some(v) if *v > 0.0 && *v >= keep => self.fine_score(
                    &vals,
                    &lit,
                    geometry::report_angles_to_dir(e, a),
                    p.min_hits,
                ),
                _ => None,
            })
            .collect();
        let best = grid
            .iter()
            .zip(&scores)
            .filter_map(|(&(e, a), s)| s.map(|s| (e, a, s)))
            .max_by(|x, y| x.2.total_cmp(&y.2));
        if let Some((e, a, s)) = best {
            report.elevation_deg = e;
            report.azimuth_deg = a;
            report.score = s;
            report.present = s >= p.min_score;
        }
        Ok(report)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::box_scene::BoxScene;

    #[test]
    fn direction_grids_have_the_documented_sizes() {
        let g = direction_grid(5.0).expect("grid");
        assert_eq!(g.len(), 18 * 72);
        assert!(g
            .iter()
            .all(|&(e, a)| e > 0.0 && e <= 90.0 && a > -180.0 && a <= 180.0));
        assert_eq!(direction_grid(1.0).expect("grid").len(), 90 * 360);
        assert!(direction_grid(0.0).is_err());
    }

    /// The fine search recovers known suns of the analytic box from its sunlight image.
    #[test]
    fn fine_search_recovers_box_room_suns_within_two_degrees() {
        let scene = BoxScene::example();
        for &(e, a) in &[
            (35.0f32, 12.0f32),
            (22.0, 97.0),
            (58.0, 160.0),
            (14.0, -25.0),
        ] {
            let truth = geometry::report_angles_to_dir(e, a);
            let r = scene.render(128, Some(truth));
            let search = SunSearch::new(&r.semantic).expect("search");
            let rep = search
                .fine(&r.sunlight, &[], &FineParams::default())
                .expect("fine");
            assert!(rep.present, "sun ({e}, {a}) not detected: {rep:?}");
            let err = geometry::angle_between_deg(rep.direction(), truth);
            assert!(
                err <= 2.0,
                "sun ({e}, {a}): found ({}, {}) err {err}",
                rep.elevation_deg,
                rep.azimuth_deg
            );
        }
    }

    #[test]
    fn coarse_search_ranks_a_candidate_near_the_true_sun() {
        let scene = BoxScene::example();
        for &(e, a) in &[(35.0f32, 12.0f32), (28.0, 100.0)] {
            let truth = geometry::report_angles_to_dir(e, a);
            let r = scene.render(128, Some(truth));
            let search = SunSearch::new(&r.semantic).expect("search");
            let c = search
                .coarse_from_luminance(&r.luminance, &CoarseParams::default())
                .expect("coarse");
            assert!(!c.is_empty() && c.len() <= 5);
            let best = c
                .iter()
                .map(|c| geometry::angle_between_deg(c.direction(), truth))
                .fold(f32::INFINITY, f32::min);
            assert!(
                best <= 6.0,
                "sun ({e}, {a}): best of top-K {best} deg: {c:?}"
            );
            assert!(c.windows(2).all(|w| w[0].score >= w[1].score));
        }
    }

    #[test]
    fn no_sunlight_or_no_window_is_not_present() {
        let scene = BoxScene::example();
        let r = scene.render(64, None);
        let search = SunSearch::new(&r.semantic).expect("search");
        let rep = search
            .fine(&r.sunlight, &[], &FineParams::default())
            .expect("fine");
        assert!(!rep.present);
        let mut no_win = scene.clone();
        no_win.windows.clear();
        let r2 = no_win.render(64, Some(geometry::report_angles_to_dir(30.0, 0.0)));
        let s2 = SunSearch::new(&r2.semantic).expect("search");
        assert!(!s2.has_windows());
        assert!(s2
            .coarse_from_luminance(&r2.luminance, &CoarseParams::default())
            .expect("c")
            .is_empty());
        let bright = Grid::new(64, 128, 1.0f32);
        assert!(
            !s2.fine(&bright, &[], &FineParams::default())
                .expect("fine")
                .present
        );
    }

    #[test]
    fn mismatched_sizes_are_errors() {
        let r = BoxScene::example().render(32, None);
        let search = SunSearch::new(&r.semantic).expect("search");
        let small = Grid::new(16, 32, 0.0f32);
        assert!(matches!(
            search.fine(&small, &[], &FineParams::default()),
            Err(LightingError::SizeMismatch { .. })
        ));
        let bad = Grid::new(10, 10, semantic::FLOOR);
        assert!(matches!(
            SunSearch::new(&bad),
            Err(LightingError::NotPanorama { .. })
        ));
    }
}
