//! Sunlight removal by shading ratio, for the sunlit pixels that are not saturated.
//!
//! Inside a sunlit patch of one surface, `diffuse = albedo · (E_amb + E_sun)` and
//! `ambient = albedo · E_amb`, so `ambient = diffuse · k` with `k = E_amb / (E_amb +
//! E_sun)` nearly constant over the patch (the sun's irradiance on a flat surface is
//! uniform), per colour channel. The sRGB encoding is a power law, so the relation stays
//! multiplicative in the encoded space the components live in. `k` is measured where the
//! patch meets the same surface in shade: the median diffuse of a ring of same-class
//! pixels just outside the patch over the median diffuse of the patch's fully lit interior
//! (its pixels with the larger share of sunlight in their diffuse light). Multiplying keeps the floor's texture and the class boundaries exactly, which an
//! inpainting network at this size cannot. Penumbra pixels get a share of the correction
//! proportional to their predicted sunlight's share of their light. Saturated pixels (any
//! channel at the top of the range, where the ratio is lost) keep the inpainting network's
//! output, or are filled smoothly from the corrected pixels and the shade around them
//! ([`RatioParams::fill_saturated`]); patches without a usable ring keep the inpainting
//! network's output.

use crate::ambient::SUN_THRESHOLD;
use pano_core::filters::{connected_components, dilate, Connectivity, Structure};
use pano_core::semantic::{FLOOR, WALL};
use pano_core::{Grid, Image};

/// The default saturation level: a diffuse value at or above this (any channel) has lost
/// its ratio.
pub const SATURATED: f32 = 0.97;

/// How the ratio is measured and applied.
#[derive(Clone, Copy, Debug)]
pub struct RatioParams {
    /// A diffuse value at or above this (any channel) counts as saturated.
    pub saturated: f32,
    /// Width of the shaded ring around a patch, pixels.
    pub ring_px: usize,
    /// Fewest ring pixels (and fully lit pixels) a patch needs for its ratio.
    pub min_pixels: usize,
    /// Jacobi iterations of the smooth fill of a patch's saturated pixels.
    pub fill_iterations: usize,
    /// Fill the saturated pixels smoothly (`true`), or leave them to the inpainting
    /// network's output (`false`, the default: on the development split the network
    /// trained with extra weight on the sunlit pixels fills them better, 17.32 against
    /// 17.07 dB there).
    pub fill_saturated: bool,
}

impl Default for RatioParams {
    fn default() -> Self {
        RatioParams {
            saturated: SATURATED,
            ring_px: 3,
            min_pixels: 12,
            fill_iterations: 60,
            fill_saturated: false,
        }
    }
}

/// Replaces `ambient` by the shading-ratio estimate on the unsaturated sunlit pixels of
/// `region` whose patch has a ratio; returns how many pixels it replaced. `sunlight` is the
/// predicted direct-sunlight component, `semantic` the class map (patches never cross a
/// class boundary).
pub fn apply_shading_ratio(
    ambient: &mut Image,
    diffuse: &Image,
    sunlight: &Image,
    semantic: &Grid<u8>,
    region: &Grid<bool>,
    p: &RatioParams,
) -> usize {
    let (h, w) = (diffuse.height, diffuse.width);
    let sun = sunlight.luminance();
    let lit = Grid::from_vec(
        h,
        w,
        (0..h * w)
            .map(|k| region.data[k] && sun.data[k] > SUN_THRESHOLD)
            .collect(),
    );
    let mut replaced = 0;
    for class in classes_of(semantic, &lit) {
        let mask = Grid::from_vec(
            h,
            w,
            (0..h * w)
                .map(|k| lit.data[k] && semantic.data[k] == class)
                .collect(),
        );
        let (labels, sizes) = connected_components(&mask, Connectivity::Eight);
        for (id, &size) in sizes.iter().enumerate().skip(1) {
            if size < p.min_pixels {
                continue;
            }
            let patch = labels.map(|&l| l as usize == id);
            replaced += correct_patch(ambient, diffuse, &sun, semantic, &lit, &patch, class, p);
        }
    }
    replaced
}

/// The surface classes that have sunlit pixels: floor and walls, where direct sunlight
/// lands on a flat, mostly matte surface (a bright window or lamp is not a sunlit patch).
fn classes_of(semantic: &Grid<u8>, lit: &Grid<bool>) -> Vec<u8> {
    let mut v: Vec<u8> = semantic
        .data
        .iter()
        .zip(&lit.data)
        .filter(|(&c, &l)| l && (c == FLOOR || c == WALL))
        .map(|(&c, _)| c)
        .collect();
    v.sort_unstable();
    v.dedup();
    v
}

fn median(v: &mut [f32]) -> Option<f32> {
    if v.is_empty() {
        return None;
    }
    let m = v.len() / 2;
    v.select_nth_unstable_by(m, f32::total_cmp);
    Some(v[m])
}

/// Corrects one patch; returns the pixels replaced (0 when it has no usable ratio).
#[allow(clippy::too_many_arguments)]
fn correct_patch(
    ambient: &mut Image,
    diffuse: &Image,
    sun: &Grid<f32>,
    semantic: &Grid<u8>,
    lit: &Grid<bool>,
    patch: &Grid<bool>,
    class: u8,
    p: &RatioParams,
) -> usize {
    let n = patch.data.len();
    let grown = dilate(patch, p.ring_px, Structure::Square);
    let ring: Vec<usize> = (0..n)
        .filter(|&k| grown.data[k] && !lit.data[k] && semantic.data[k] == class)
        .collect();
    let inside: Vec<usize> = (0..n).filter(|&k| patch.data[k]).collect();
    // The share of a pixel's light that comes from the sun (independent of its albedo);
    // the fully lit interior is the patch's upper half of it, not saturated.
    let dlum = |k: usize| {
        0.2126 * diffuse.data[3 * k]
            + 0.7152 * diffuse.data[3 * k + 1]
            + 0.0722 * diffuse.data[3 * k + 2]
    };
    let share_of = |k: usize| sun.data[k] / dlum(k).max(1e-3);
    let mut q: Vec<f32> = inside.iter().map(|&k| share_of(k)).collect();
    let Some(q_ref) = median(&mut q) else {
        return 0;
    };
    let saturated = |k: usize| (0..3).any(|c| diffuse.data[3 * k + c] >= p.saturated);
    let interior: Vec<usize> = inside
        .iter()
        .copied()
        .filter(|&k| share_of(k) >= q_ref && !saturated(k))
        .collect();
    if ring.len() < p.min_pixels || interior.len() < p.min_pixels || q_ref <= 0.0 {
        return 0;
    }
    let mut ratio = [1.0f32; 3];
    for (c, r) in ratio.iter_mut().enumerate() {
        let mut out: Vec<f32> = ring.iter().map(|&k| diffuse.data[3 * k + c]).collect();
        let mut lit_v: Vec<f32> = interior.iter().map(|&k| diffuse.data[3 * k + c]).collect();
        match (median(&mut out), median(&mut lit_v)) {
            (Some(o), Some(l)) if l > 1e-3 => *r = (o / l).clamp(0.0, 1.0),
            _ => return 0,
        }
    }
    let mut replaced = 0;
    let mut clipped = Vec::new();
    for &k in &inside {
        if saturated(k) {
            clipped.push(k);
            continue;
        }
        let share = (share_of(k) / q_ref).clamp(0.0, 1.0);
        for (c, r) in ratio.iter().enumerate() {
            let d = diffuse.data[3 * k + c];
            ambient.data[3 * k + c] = d * (1.0 - (1.0 - r) * share);
        }
        replaced += 1;
    }
    let mut ring_median = [0.0f32; 3];
    for (c, m) in ring_median.iter_mut().enumerate() {
        let mut v: Vec<f32> = ring.iter().map(|&k| diffuse.data[3 * k + c]).collect();
        *m = median(&mut v).unwrap_or(0.0);
    }
    if !p.fill_saturated {
        return replaced;
    }
    replaced + fill_clipped(ambient, diffuse, semantic, class, &clipped, ring_median, p)
}

/// The saturated pixels of a patch carry no ratio: they are filled smoothly from their
/// same-class neighbours (a membrane: Jacobi iterations of the 4-neighbour mean, starting
/// from the shaded ring's median colour), so the fill meets the corrected pixels and the
/// shade around without a seam. Returns the pixels filled.
fn fill_clipped(
    ambient: &mut Image,
    diffuse: &Image,
    semantic: &Grid<u8>,
    class: u8,
    clipped: &[usize],
    start: [f32; 3],
    p: &RatioParams,
) -> usize {
    let (h, w) = (diffuse.height, diffuse.width);
    for &k in clipped {
        for (c, s) in start.iter().enumerate() {
            ambient.data[3 * k + c] = s.min(diffuse.data[3 * k + c]);
        }
    }
    for _ in 0..p.fill_iterations {
        for &k in clipped {
            let (i, j) = (k / w, k % w);
            let mut nb = [(i, (j + 1) % w), (i, (j + w - 1) % w), (i, j), (i, j)];
            let mut n = 2;
            if i > 0 {
                nb[n] = (i - 1, j);
                n += 1;
            }
            if i + 1 < h {
                nb[n] = (i + 1, j);
                n += 1;
            }
            let mut sum = [0.0f32; 3];
            let mut count = 0.0f32;
            for &(a, b) in &nb[..n] {
                let q = a * w + b;
                if semantic.data[q] == class {
                    for (c, v) in sum.iter_mut().enumerate() {
                        *v += ambient.data[3 * q + c];
                    }
                    count += 1.0;
                }
            }
            if count > 0.0 {
                for (c, v) in sum.iter().enumerate() {
                    ambient.data[3 * k + c] = (v / count).min(diffuse.data[3 * k + c]);
                }
            }
        }
    }
    clipped.len()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A textured floor lit by a sun patch: the ratio estimate recovers the shaded texture
    /// where the patch is not saturated, and leaves a saturated pixel to the network or
    /// fills it from its neighbours.
    #[test]
    fn the_ratio_recovers_a_textured_floor_under_a_sun_patch() {
        let (h, w) = (32, 64);
        let mut semantic = Grid::new(h, w, FLOOR);
        for i in 0..8 {
            for j in 0..w {
                semantic.set(i, j, WALL);
            }
        }
        let mut ambient_truth = Image::new(h, w, 3);
        for i in 0..h {
            for j in 0..w {
                let t = 0.3 + 0.1 * (((i * 7 + j * 3) % 5) as f32 / 4.0);
                ambient_truth.data[3 * (i * w + j)..3 * (i * w + j) + 3].copy_from_slice(&[
                    t,
                    0.8 * t,
                    0.6 * t,
                ]);
            }
        }
        let gain = [2.0f32, 2.1, 2.2];
        let mut diffuse = ambient_truth.clone();
        let mut sunlight = Image::new(h, w, 3);
        let mut region = Grid::new(h, w, false);
        for i in 16..26 {
            for j in 20..40 {
                let k = i * w + j;
                region.data[k] = true;
                for (c, g) in gain.iter().enumerate() {
                    diffuse.data[3 * k + c] = ambient_truth.data[3 * k + c] * g;
                    sunlight.data[3 * k + c] =
                        diffuse.data[3 * k + c] - ambient_truth.data[3 * k + c];
                }
            }
        }
        // One saturated pixel.
        let sat = 20 * w + 30;
        diffuse.data[3 * sat] = 1.0;
        // By default the saturated pixel keeps what the network gave (here: the diffuse).
        let mut kept = diffuse.clone();
        let n = apply_shading_ratio(
            &mut kept,
            &diffuse,
            &sunlight,
            &semantic,
            &region,
            &RatioParams::default(),
        );
        assert_eq!(n, 10 * 20 - 1, "every unsaturated sunlit pixel is replaced");
        assert_eq!(
            kept.data[3 * sat..3 * sat + 3],
            diffuse.data[3 * sat..3 * sat + 3]
        );
        let mut ambient = diffuse.clone();
        let fill = RatioParams {
            fill_saturated: true,
            ..RatioParams::default()
        };
        let n = apply_shading_ratio(&mut ambient, &diffuse, &sunlight, &semantic, &region, &fill);
        assert_eq!(n, 10 * 20, "every sunlit pixel is replaced or filled");
        let mut worst = 0.0f32;
        for k in (0..h * w).filter(|&k| region.data[k] && k != sat) {
            for c in 0..3 {
                worst = worst.max((ambient.data[3 * k + c] - ambient_truth.data[3 * k + c]).abs());
            }
        }
        // The ring's median texture value over the lit median: exact up to the texture's
        // spread between ring and patch (the same pattern), here < 0.03.
        assert!(worst < 0.03, "largest error {worst}");
        // The saturated pixel is filled from its neighbours, within the texture's range
        // (0.3..0.4 times the channel's tint), far below its saturated diffuse.
        for (c, tint) in [1.0f32, 0.8, 0.6].iter().enumerate() {
            let v = ambient.data[3 * sat + c];
            assert!(
                (0.3 * tint - 1e-4..=0.4 * tint + 1e-4).contains(&v),
                "saturated pixel channel {c}: {v}"
            );
        }
    }
}
