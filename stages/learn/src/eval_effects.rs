//! The paper's Table 1: specular and sunlight mask IoU on the floor.
//!
//! A method gives, per scene, a score map per effect (the luminance of a predicted
//! component, or 0/1 for a coarse mask); it is binarised at a threshold and compared with
//! the renderer's ground-truth mask (`gt_spec_mask.png`, `gt_sun_mask.png`) on the
//! ground-truth floor pixels. The figure is the mean over scenes of the per-scene IoU;
//! scenes where neither the ground truth nor the binarised prediction has a floor pixel
//! are left out of that mean (nothing to find, nothing found). As in the paper, every
//! method is reported at its best threshold of [`THRESHOLDS`]; the curve is kept so that
//! a threshold chosen on a development split can be reported as well.

use pano_core::{semantic, Grid};
use serde::Serialize;

/// Binarisation thresholds (component luminance, sRGB scale 0..1).
pub const THRESHOLDS: [f32; 15] = [
    0.001, 0.002, 0.003, 0.005, 0.01, 0.02, 0.03, 0.05, 0.075, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5,
];

/// One scene's score maps and ground truth.
pub struct FloorCase<'a> {
    pub score: &'a Grid<f32>,
    pub truth: &'a Grid<bool>,
    pub gt_semantic: &'a Grid<u8>,
}

/// Mean floor IoU at every threshold.
#[derive(Clone, Debug, Serialize)]
pub struct IouCurve {
    pub thresholds: Vec<f32>,
    /// Mean IoU (%) per threshold.
    pub miou: Vec<f64>,
    /// Scenes counted per threshold.
    pub scenes: Vec<usize>,
}

impl IouCurve {
    /// `(threshold, mIoU %)` at the best threshold.
    pub fn best(&self) -> (f32, f64) {
        self.thresholds
            .iter()
            .zip(&self.miou)
            .fold((f32::NAN, f64::NEG_INFINITY), |a, (&t, &m)| {
                if m > a.1 {
                    (t, m)
                } else {
                    a
                }
            })
    }

    /// mIoU (%) at the threshold closest to `t`.
    pub fn at(&self, t: f32) -> f64 {
        let k = self
            .thresholds
            .iter()
            .enumerate()
            .min_by(|a, b| (a.1 - t).abs().total_cmp(&(b.1 - t).abs()))
            .map(|(k, _)| k)
            .unwrap_or(0);
        self.miou.get(k).copied().unwrap_or(f64::NAN)
    }
}

/// Floor IoU of one scene at threshold `t`: `None` when the union is empty.
pub fn floor_iou(c: &FloorCase<'_>, t: f32) -> Option<f64> {
    let (mut inter, mut union) = (0u64, 0u64);
    for k in 0..c.truth.data.len() {
        if c.gt_semantic.data[k] != semantic::FLOOR {
            continue;
        }
        let p = c.score.data[k] > t;
        let g = c.truth.data[k];
        inter += u64::from(p && g);
        union += u64::from(p || g);
    }
    (union > 0).then(|| inter as f64 / union as f64)
}

/// What one scene's floor shows at a threshold: the ground-truth and the binarised
/// prediction's pixel counts, and the score's upper quantiles (to study presence rules).
#[derive(Clone, Debug, Serialize)]
pub struct FloorStats {
    pub floor_pixels: usize,
    pub truth_pixels: usize,
    pub predicted_pixels: usize,
    /// The score's 99th and 99.9th percentiles and maximum over the floor.
    pub score_p99: f32,
    pub score_p999: f32,
    pub score_max: f32,
}

/// [`FloorStats`] of one scene at threshold `t`.
pub fn floor_stats(c: &FloorCase<'_>, t: f32) -> FloorStats {
    let mut v: Vec<f32> = Vec::new();
    let mut truth_pixels = 0;
    for k in 0..c.truth.data.len() {
        if c.gt_semantic.data[k] == semantic::FLOOR {
            v.push(c.score.data[k]);
            truth_pixels += usize::from(c.truth.data[k]);
        }
    }
    v.sort_by(f32::total_cmp);
    let q = |p: f64| {
        v.get(((v.len() as f64 - 1.0) * p).round() as usize)
            .copied()
            .unwrap_or(0.0)
    };
    FloorStats {
        floor_pixels: v.len(),
        truth_pixels,
        predicted_pixels: v.iter().filter(|&&x| x > t).count(),
        score_p99: q(0.99),
        score_p999: q(0.999),
        score_max: v.last().copied().unwrap_or(0.0),
    }
}

/// Per-scene floor IoU (%) at threshold `t`, `None` where the union is empty.
pub fn per_scene(cases: &[FloorCase<'_>], t: f32) -> Vec<Option<f64>> {
    cases
        .iter()
        .map(|c| floor_iou(c, t).map(|v| 100.0 * v))
        .collect()
}

/// The mean floor IoU curve of a method over scenes.
pub fn iou_curve(cases: &[FloorCase<'_>], thresholds: &[f32]) -> IouCurve {
    let mut miou = Vec::new();
    let mut scenes = Vec::new();
    for &t in thresholds {
        let v: Vec<f64> = cases.iter().filter_map(|c| floor_iou(c, t)).collect();
        scenes.push(v.len());
        miou.push(if v.is_empty() {
            0.0
        } else {
            100.0 * v.iter().sum::<f64>() / v.len() as f64
        });
    }
    IouCurve {
        thresholds: thresholds.to_vec(),
        miou,
        scenes,
    }
}
