//! Held-out evaluation of the removal stages: the paper's Table 2 for the diffuse image
//! (PSNR over all scenes, PSNR over the "strong" scenes with the highest peak specular,
//! SSIM) and the ambient image against the naive `I_diff - I_sunl` (PSNR inside the
//! sunlit region and over the whole image). Scores are means over scenes of per-scene
//! values.

use crate::ambient::SUN_THRESHOLD;
use crate::components::{component_mask, Components};
use crate::image_metrics::{psnr, ssim};
use pano_core::{Grid, Image};
use serde::Serialize;

/// Share of the split that counts as "strong" (the paper's 5%) ...
pub const STRONG_FRACTION: f64 = 0.05;
/// ... but at least this many scenes, so that a small split still averages a few.
pub const MIN_STRONG: usize = 3;

/// Peak specular of a ground-truth specular image: the 99.9th percentile of the
/// per-pixel largest channel (robust to a few noisy pixels).
pub fn peak_specular(spec: &Image) -> f32 {
    let c = spec.channels.max(1);
    let mut v: Vec<f32> = spec
        .data
        .chunks_exact(c)
        .map(|p| p.iter().copied().fold(0.0f32, f32::max))
        .collect();
    if v.is_empty() {
        return 0.0;
    }
    let k = ((v.len() as f64 * 0.999) as usize).min(v.len() - 1);
    v.select_nth_unstable_by(k, f32::total_cmp);
    v[k]
}

/// Which scenes are "strong": the `max(MIN_STRONG, ceil(5%))` highest peaks.
pub fn strong_scenes(peaks: &[f32]) -> Vec<bool> {
    let n = ((peaks.len() as f64 * STRONG_FRACTION).ceil() as usize)
        .max(MIN_STRONG)
        .min(peaks.len());
    let mut order: Vec<usize> = (0..peaks.len()).collect();
    order.sort_by(|&a, &b| peaks[b].total_cmp(&peaks[a]));
    let mut strong = vec![false; peaks.len()];
    for &k in &order[..n] {
        strong[k] = true;
    }
    strong
}

/// One row of the diffuse table.
#[derive(Clone, Debug, Serialize)]
pub struct DiffuseRow {
    pub name: String,
    pub psnr_all: f64,
    pub psnr_strong: f64,
    pub ssim: f64,
}

fn mean(v: impl Iterator<Item = f64>) -> f64 {
    let (s, n) = v.fold((0.0, 0usize), |(s, n), x| (s + x, n + 1));
    if n == 0 {
        f64::NAN
    } else {
        s / n as f64
    }
}

/// Scores diffuse predictions against the ground-truth diffuse images.
pub fn diffuse_row(name: &str, preds: &[Image], gts: &[&Image], strong: &[bool]) -> DiffuseRow {
    let p: Vec<f64> = preds
        .iter()
        .zip(gts)
        .map(|(a, b)| psnr(a, b, None).unwrap_or(f64::NAN))
        .collect();
    DiffuseRow {
        name: name.into(),
        psnr_all: mean(p.iter().copied()),
        psnr_strong: mean(p.iter().zip(strong).filter(|(_, &s)| s).map(|(v, _)| *v)),
        ssim: mean(preds.iter().zip(gts).map(|(a, b)| ssim(a, b))),
    }
}

/// One row of the ambient table.
#[derive(Clone, Debug, Serialize)]
pub struct AmbientRow {
    pub name: String,
    /// Mean PSNR inside the ground-truth sunlit region, over the scenes that have one.
    pub psnr_sunlit: f64,
    /// The same on the sunlit pixels that the input saturates (any channel at or above
    /// [`SATURATED`]: the light there is lost and must be inpainted) ...
    pub psnr_sunlit_saturated: f64,
    /// ... and on the others (where the input still holds the texture and the shading).
    pub psnr_sunlit_unsaturated: f64,
    pub psnr_all: f64,
    /// Mean signed error (prediction - truth, sRGB units) inside the sunlit region:
    /// negative where sunlight is over-removed, positive where it is left in.
    pub bias_sunlit: f64,
    pub sunlit_scenes: usize,
}

/// An input value at or above this (any channel) is saturated: the shading ratio's
/// threshold, so that the split matches the pixels it leaves to the network.
pub const SATURATED: f32 = crate::shading_ratio::SATURATED;

/// The saturated pixels of an sRGB image (any channel at or above [`SATURATED`]).
pub fn saturated_pixels(img: &Image) -> Grid<bool> {
    let c = img.channels.max(1);
    Grid::from_vec(
        img.height,
        img.width,
        img.data
            .chunks_exact(c)
            .map(|p| p.iter().any(|&v| v >= SATURATED))
            .collect(),
    )
}

/// Scores ambient predictions against the ground truth; `inputs` are the panoramas the
/// predictions came from (for the saturated / unsaturated split of the sunlit region).
pub fn ambient_row(
    name: &str,
    preds: &[Image],
    gts: &[&Components],
    inputs: &[&Image],
) -> AmbientRow {
    let (mut inside, mut sat, mut unsat, mut bias) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for ((a, g), i) in preds.iter().zip(gts).zip(inputs) {
        let m = component_mask(&g.sunlight, SUN_THRESHOLD, 0);
        let s = saturated_pixels(i);
        let part = |want: bool| {
            Grid::from_vec(
                m.height,
                m.width,
                m.data
                    .iter()
                    .zip(&s.data)
                    .map(|(&m, &s)| m && s == want)
                    .collect(),
            )
        };
        inside.extend(psnr(a, &g.ambient, Some(&m)));
        let (mut e, mut n) = (0.0f64, 0usize);
        for (k, _) in m.data.iter().enumerate().filter(|(_, &v)| v) {
            for c in 0..3 {
                e += (a.data[3 * k + c] - g.ambient.data[3 * k + c]) as f64;
                n += 1;
            }
        }
        if n > 0 {
            bias.push(e / n as f64);
        }
        sat.extend(psnr(a, &g.ambient, Some(&part(true))));
        unsat.extend(psnr(a, &g.ambient, Some(&part(false))));
    }
    AmbientRow {
        name: name.into(),
        psnr_sunlit: mean(inside.iter().copied()),
        psnr_sunlit_saturated: mean(sat.iter().copied()),
        psnr_sunlit_unsaturated: mean(unsat.iter().copied()),
        bias_sunlit: mean(bias.iter().copied()),
        psnr_all: mean(
            preds
                .iter()
                .zip(gts)
                .map(|(a, g)| psnr(a, &g.ambient, None).unwrap_or(f64::NAN)),
        ),
        sunlit_scenes: inside.len(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strong_split_takes_the_highest_peaks_and_at_least_three() {
        let peaks = [0.1, 0.9, 0.5, 0.2, 0.8, 0.3];
        assert_eq!(
            strong_scenes(&peaks),
            vec![false, true, true, false, true, false]
        );
        let mut s = Image::new(100, 100, 3);
        s.data[5] = 1.0; // one pixel: below the 99.9th percentile
        assert_eq!(peak_specular(&s), 0.0);
    }
}
