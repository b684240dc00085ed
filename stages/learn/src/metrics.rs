//! Evaluation measures: a confusion matrix with per-class IoU and mIoU, mask IoU, and
//! the log-RMSE of HDR estimates.

use pano_core::semantic::{NAMES, NUM_CLASSES};
use pano_core::{Grid, Image};
use serde::Serialize;

/// Counts of (ground truth, prediction) pairs.
#[derive(Clone, Debug, Default)]
pub struct Confusion {
    pub counts: [[u64; NUM_CLASSES]; NUM_CLASSES],
}

/// Per-class IoU (None where the class is in neither map) and their mean.
#[derive(Clone, Debug, Serialize)]
pub struct IouReport {
    pub per_class: Vec<(String, Option<f64>)>,
    pub miou: f64,
    pub pixel_accuracy: f64,
    /// Row-normalised confusion: `confusion[g][p]` is the share of ground-truth class `g`'s
    /// pixels predicted as `p` (rows of absent classes are zero).
    pub confusion: Vec<Vec<f64>>,
}

impl Confusion {
    /// Adds a prediction against the ground truth (same size; ids >= 7 are ignored).
    pub fn add(&mut self, gt: &Grid<u8>, pred: &Grid<u8>) {
        for (&g, &p) in gt.data.iter().zip(&pred.data) {
            if (g as usize) < NUM_CLASSES && (p as usize) < NUM_CLASSES {
                self.counts[g as usize][p as usize] += 1;
            }
        }
    }

    pub fn report(&self) -> IouReport {
        let mut per_class = Vec::with_capacity(NUM_CLASSES);
        let mut sum = 0.0;
        let mut n = 0usize;
        let mut diag = 0u64;
        let mut total = 0u64;
        for (c, name) in NAMES.iter().enumerate() {
            let tp = self.counts[c][c];
            let gt: u64 = self.counts[c].iter().sum();
            let pr: u64 = (0..NUM_CLASSES).map(|g| self.counts[g][c]).sum();
            let union = gt + pr - tp;
            diag += tp;
            total += gt;
            let iou = (union > 0).then(|| tp as f64 / union as f64);
            if let Some(v) = iou {
                sum += v;
                n += 1;
            }
            per_class.push((name.to_string(), iou));
        }
        let confusion = self
            .counts
            .iter()
            .map(|row| {
                let n: u64 = row.iter().sum();
                row.iter()
                    .map(|&k| if n > 0 { k as f64 / n as f64 } else { 0.0 })
                    .collect()
            })
            .collect();
        IouReport {
            per_class,
            confusion,
            miou: if n > 0 { sum / n as f64 } else { 0.0 },
            pixel_accuracy: if total > 0 {
                diag as f64 / total as f64
            } else {
                0.0
            },
        }
    }
}

/// Intersection and union pixel counts of two masks (accumulate, then divide).
pub fn mask_overlap(a: &Grid<bool>, b: &Grid<bool>) -> (u64, u64) {
    let mut i = 0u64;
    let mut u = 0u64;
    for (&x, &y) in a.data.iter().zip(&b.data) {
        i += u64::from(x && y);
        u += u64::from(x || y);
    }
    (i, u)
}

/// Squared difference of `ln(1 + est)` and `ln(1 + gt)` (negative values count as 0).
fn log_sq_diff(e: f32, g: f32) -> f64 {
    let d = (1.0 + e.max(0.0) as f64).ln() - (1.0 + g.max(0.0) as f64).ln();
    d * d
}

/// Sum of squared `ln(1 + est) - ln(1 + gt)` and the number of values (negative values
/// count as 0).
pub fn log_sq_error(est: &Image, gt: &Image) -> (f64, u64) {
    let s = est
        .data
        .iter()
        .zip(&gt.data)
        .map(|(&e, &g)| log_sq_diff(e, g))
        .sum();
    (s, est.data.len().min(gt.data.len()) as u64)
}

/// [`log_sq_error`] over the pixels whose flag in `keep` (one per pixel) is set.
pub fn log_sq_error_masked(est: &Image, gt: &Image, keep: &[bool]) -> (f64, u64) {
    let c = est.channels.max(1);
    let (mut s, mut n) = (0.0f64, 0u64);
    for ((e, g), _) in est
        .data
        .chunks_exact(c)
        .zip(gt.data.chunks_exact(c))
        .zip(keep)
        .filter(|(_, &k)| k)
    {
        s += e
            .iter()
            .zip(g)
            .map(|(&e, &g)| log_sq_diff(e, g))
            .sum::<f64>();
        n += c as u64;
    }
    (s, n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_error_of_known_values_full_and_masked() {
        let gt = Image::from_vec(1, 2, 1, vec![0.0, 1.0]);
        let est = Image::from_vec(1, 2, 1, vec![1.0, -5.0]);
        let l2 = 2f64.ln().powi(2);
        let (s, n) = log_sq_error(&est, &gt);
        assert!((s - 2.0 * l2).abs() < 1e-12 && n == 2, "{s} {n}");
        let (s, n) = log_sq_error_masked(&est, &gt, &[false, true]);
        assert!((s - l2).abs() < 1e-12 && n == 1, "{s} {n}");
    }

    #[test]
    fn iou_of_a_known_confusion() {
        let gt = Grid::from_vec(1, 4, vec![1u8, 1, 3, 3]);
        let pr = Grid::from_vec(1, 4, vec![1u8, 3, 3, 3]);
        let mut c = Confusion::default();
        c.add(&gt, &pr);
        let r = c.report();
        assert_eq!(r.per_class[1].1, Some(0.5));
        assert!((r.per_class[3].1.unwrap() - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(r.per_class[0].1, None);
        assert!((r.miou - (0.5 + 2.0 / 3.0) / 2.0).abs() < 1e-12);
        assert!((r.pixel_accuracy - 0.75).abs() < 1e-12);
    }
}
