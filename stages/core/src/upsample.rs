//! Panorama upsampling: separable bilinear and bicubic (Keys, a = -0.5) resampling that
//! wraps columns and clamps rows (CONVENTIONS: column `W-1` neighbours column 0), and the
//! fast guided filter's joint upsampling (He & Sun 2015): a local linear model
//! `target ~ a * guide + b`, fitted on the low-resolution pair, upsampled and applied to the
//! high-resolution guide, so that the result takes the guide's fine detail.
//!
//! Written here rather than taken from the `image` crate because its resizers clamp at
//! both borders (a visible seam in a panorama) and work on 8/16-bit buffers.

use crate::filters::box_blur;
use crate::image::Image;
use rayon::prelude::*;

/// The interpolation kernel of [`resample`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    Bilinear,
    /// Keys' cubic convolution with a = -0.5 (Catmull-Rom), as "bicubic" in most tools.
    Bicubic,
}

impl Kernel {
    fn radius(self) -> isize {
        match self {
            Kernel::Bilinear => 1,
            Kernel::Bicubic => 2,
        }
    }

    fn weight(self, x: f32) -> f32 {
        let x = x.abs();
        match self {
            Kernel::Bilinear => (1.0 - x).max(0.0),
            Kernel::Bicubic => {
                let a = -0.5f32;
                if x <= 1.0 {
                    ((a + 2.0) * x - (a + 3.0)) * x * x + 1.0
                } else if x < 2.0 {
                    ((a * x - 5.0 * a) * x + 8.0 * a) * x - 4.0 * a
                } else {
                    0.0
                }
            }
        }
    }
}

/// Per output index, the (input index, weight) taps of `kernel` (weights sum to 1);
/// `wrap` wraps indices around `n_in`, otherwise they clamp to the edge.
fn taps(n_in: usize, n_out: usize, kernel: Kernel, wrap: bool) -> Vec<Vec<(usize, f32)>> {
    let scale = n_in as f32 / n_out as f32;
    let r = kernel.radius();
    (0..n_out)
        .map(|o| {
            let x = (o as f32 + 0.5) * scale - 0.5;
            let x0 = x.floor() as isize;
            let mut v: Vec<(usize, f32)> = (x0 - r + 1..=x0 + r)
                .map(|k| {
                    let idx = if wrap {
                        k.rem_euclid(n_in as isize) as usize
                    } else {
                        k.clamp(0, n_in as isize - 1) as usize
                    };
                    (idx, kernel.weight(x - k as f32))
                })
                .filter(|&(_, w)| w != 0.0)
                .collect();
            let s: f32 = v.iter().map(|t| t.1).sum();
            for t in &mut v {
                t.1 /= s;
            }
            v
        })
        .collect()
}

/// The horizontal pass of [`resample`]: every row of `img` to `width` columns (wrapping),
/// as row-major values.
fn resample_rows(img: &Image, width: usize, kernel: Kernel) -> Vec<f32> {
    let c = img.channels;
    let tx = taps(img.width, width, kernel, true);
    let mut tmp = vec![0f32; img.height * width * c];
    tmp.par_chunks_mut(width * c)
        .enumerate()
        .for_each(|(i, row)| {
            for (j, tj) in tx.iter().enumerate() {
                let o = &mut row[j * c..(j + 1) * c];
                for &(k, wt) in tj {
                    let s = img.index(i, k);
                    for (d, v) in o.iter_mut().zip(&img.data[s..s + c]) {
                        *d += wt * v;
                    }
                }
            }
        });
    tmp
}

/// Resamples a panorama to `height x width` with `kernel` (columns wrap, rows clamp).
/// Meant for upsampling; downsampling should use [`crate::resize::resize_area`].
pub fn resample(img: &Image, height: usize, width: usize, kernel: Kernel) -> Image {
    if (img.height, img.width) == (height, width) {
        return img.clone();
    }
    let c = img.channels;
    let tmp = resample_rows(img, width, kernel);
    let ty = taps(img.height, height, kernel, false);
    // Vertical pass.
    let row_len = width * c;
    let mut out = Image::new(height, width, c);
    out.data
        .par_chunks_mut(row_len)
        .zip(ty.par_iter())
        .for_each(|(dst, ti)| {
            for &(k, wt) in ti {
                let src = &tmp[k * row_len..(k + 1) * row_len];
                for (d, s) in dst.iter_mut().zip(src) {
                    *d += wt * s;
                }
            }
        });
    out
}

/// Parameters of [`guided_upsample`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GuidedParams {
    /// Box radius of the local linear fit, in low-resolution pixels.
    pub radius: usize,
    /// Regularisation of the slope (in squared guide units): larger is smoother.
    pub eps: f32,
}

impl Default for GuidedParams {
    fn default() -> Self {
        GuidedParams {
            radius: 2,
            eps: 1e-4,
        }
    }
}

fn zip_map(a: &Image, b: &Image, f: impl Fn(f32, f32) -> f32) -> Image {
    Image::from_vec(
        a.height,
        a.width,
        a.channels,
        a.data.iter().zip(&b.data).map(|(&x, &y)| f(x, y)).collect(),
    )
}

/// Joint upsampling of `target_lo` guided by `guide_hi` (the fast guided filter):
/// per channel, `target ~ a * guide + b` is fitted in every `(2r+1)^2` window of the
/// low-resolution pair (`guide_lo` should be `guide_hi` area-downsampled), the window
/// averages of `a` and `b` are bilinearly upsampled, and the output is
/// `a_hi * guide_hi + b_hi`. Guide and target have the same channel count.
///
/// Panics when the low-resolution sizes differ or the channel counts do (a programming
/// error: callers build both from the same panorama).
pub fn guided_upsample(
    guide_lo: &Image,
    target_lo: &Image,
    guide_hi: &Image,
    p: &GuidedParams,
) -> Image {
    guided_upsample_map(guide_lo, target_lo, guide_hi, p, |_, _| {})
}

/// [`guided_upsample`] with `finish(i, row)` applied to each output row `i` (its
/// interleaved values) as soon as it is computed: clamping or blending at full
/// resolution costs no extra pass over the image.
///
/// Only the low-resolution rows are resampled horizontally (`a` and `b` at the output
/// width); each output row then takes its two vertical taps of both and the guide in
/// one pass, in the order [`resample`] sums them, so the result is exactly that of
/// resampling `a` and `b` to full size first.
pub fn guided_upsample_map(
    guide_lo: &Image,
    target_lo: &Image,
    guide_hi: &Image,
    p: &GuidedParams,
    finish: impl Fn(usize, &mut [f32]) + Sync,
) -> Image {
    assert_eq!(
        (guide_lo.height, guide_lo.width, guide_lo.channels),
        (target_lo.height, target_lo.width, target_lo.channels),
        "guided upsampling of mismatched images"
    );
    assert_eq!(guide_lo.channels, guide_hi.channels, "guide channels");
    let r = p.radius;
    let mean_g = box_blur(guide_lo, r);
    let mean_t = box_blur(target_lo, r);
    let corr_gt = box_blur(&zip_map(guide_lo, target_lo, |g, t| g * t), r);
    let corr_gg = box_blur(&guide_lo.map(|g| g * g), r);
    let n = guide_lo.data.len();
    let mut a = Image::new(guide_lo.height, guide_lo.width, guide_lo.channels);
    let mut b = a.clone();
    for k in 0..n {
        let (mg, mt) = (mean_g.data[k], mean_t.data[k]);
        let var = (corr_gg.data[k] - mg * mg).max(0.0);
        let cov = corr_gt.data[k] - mg * mt;
        a.data[k] = cov / (var + p.eps);
        b.data[k] = mt - a.data[k] * mg;
    }
    let (h, w, c) = (guide_hi.height, guide_hi.width, guide_hi.channels);
    let mut out = Image::new(h, w, c);
    if (a.height, a.width) == (h, w) {
        // Same size: resample would be the identity.
        let (a, b) = (box_blur(&a, r), box_blur(&b, r));
        let row_len = (w * c).max(1);
        out.data
            .par_chunks_mut(row_len)
            .enumerate()
            .for_each(|(i, dst)| {
                let at = i * row_len;
                for (k, d) in dst.iter_mut().enumerate() {
                    *d = b.data[at + k] + a.data[at + k] * guide_hi.data[at + k];
                }
                finish(i, dst);
            });
        return out;
    }
    let a_rows = resample_rows(&box_blur(&a, r), w, Kernel::Bilinear);
    let b_rows = resample_rows(&box_blur(&b, r), w, Kernel::Bilinear);
    let ty = taps(a.height, h, Kernel::Bilinear, false);
    let row_len = (w * c).max(1);
    out.data
        .par_chunks_mut(row_len)
        .zip(ty.par_iter())
        .enumerate()
        .for_each(|(i, (dst, ti))| {
            let g = &guide_hi.data[i * row_len..(i + 1) * row_len];
            match ti[..] {
                // Bilinear upsampling: two taps (zipped rows, vectorised).
                [(k0, w0), (k1, w1)] => {
                    let ab = row_of(&a_rows, k0, row_len)
                        .iter()
                        .zip(row_of(&a_rows, k1, row_len))
                        .zip(
                            row_of(&b_rows, k0, row_len)
                                .iter()
                                .zip(row_of(&b_rows, k1, row_len)),
                        );
                    for ((d, &gv), ((&a0, &a1), (&b0, &b1))) in dst.iter_mut().zip(g).zip(ab) {
                        let av = 0.0 + w0 * a0 + w1 * a1;
                        let bv = 0.0 + w0 * b0 + w1 * b1;
                        *d = bv + av * gv;
                    }
                }
                _ => {
                    for (j, (d, &gv)) in dst.iter_mut().zip(g).enumerate() {
                        let (mut av, mut bv) = (0.0f32, 0.0f32);
                        for &(k, wt) in ti {
                            av += wt * a_rows[k * row_len + j];
                            bv += wt * b_rows[k * row_len + j];
                        }
                        *d = bv + av * gv;
                    }
                }
            }
            finish(i, dst);
        });
    out
}

/// Row `k` of `len` values of a row-major buffer.
fn row_of(v: &[f32], k: usize, len: usize) -> &[f32] {
    &v[k * len..(k + 1) * len]
}

/// The largest high-resolution size (rows; columns = 2 x rows) of the `hires/` outputs.
pub const HIRES_MAX_HEIGHT: usize = 1024;

/// The high-resolution size of an original of `h` rows: itself, capped at
/// [`HIRES_MAX_HEIGHT`] (CONVENTIONS: 1024x2048, or the input's own size when smaller).
pub fn hires_height(h: usize) -> usize {
    h.min(HIRES_MAX_HEIGHT)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::resize::resize_area;

    fn pattern(h: usize, w: usize) -> Image {
        let mut img = Image::new(h, w, 3);
        for i in 0..h {
            for j in 0..w {
                let t = j as f32 / w as f32 * std::f32::consts::TAU;
                let px = img.pixel_mut(i, j);
                px[0] = 0.5 + 0.4 * t.sin();
                px[1] = i as f32 / h as f32;
                px[2] = 0.5 + 0.3 * (2.0 * t).cos() * (i as f32 / h as f32);
            }
        }
        img
    }

    #[test]
    fn resampling_reproduces_smooth_images_and_wraps() {
        let hi = pattern(64, 128);
        let lo = resize_area(&hi, 16, 32);
        for k in [Kernel::Bilinear, Kernel::Bicubic] {
            let up = resample(&lo, 64, 128, k);
            let err = up
                .data
                .iter()
                .zip(&hi.data)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            assert!(err < 0.05, "{k:?}: max error {err}");
            // Column 0 and column W-1 are neighbours: a sine across the seam stays smooth.
            let d = (up.pixel(30, 0)[0] - up.pixel(30, 127)[0]).abs();
            assert!(d < 0.03, "{k:?}: seam step {d}");
        }
        // Bicubic is closer than bilinear on a smooth signal.
        let e = |k| {
            let up = resample(&lo, 64, 128, k);
            up.data
                .iter()
                .zip(&hi.data)
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f32>()
        };
        assert!(e(Kernel::Bicubic) < e(Kernel::Bilinear));
    }

    #[test]
    fn guided_upsampling_is_the_resampled_linear_model() {
        // The one-pass upsampling against its definition: a and b of the local linear
        // model, each box-averaged and resampled to full size, then a * guide + b.
        let hi = pattern(64, 128);
        let (glo, tlo) = (
            resize_area(&hi, 16, 32),
            resize_area(&hi.map(|v| v * v), 16, 32),
        );
        let p = GuidedParams::default();
        let (mg, mt) = (box_blur(&glo, 2), box_blur(&tlo, 2));
        let cgt = box_blur(&zip_map(&glo, &tlo, |g, t| g * t), 2);
        let cgg = box_blur(&glo.map(|g| g * g), 2);
        let mut a = glo.clone();
        let mut b = glo.clone();
        for k in 0..a.data.len() {
            let var = (cgg.data[k] - mg.data[k] * mg.data[k]).max(0.0);
            a.data[k] = (cgt.data[k] - mg.data[k] * mt.data[k]) / (var + p.eps);
            b.data[k] = mt.data[k] - a.data[k] * mg.data[k];
        }
        let a_hi = resample(&box_blur(&a, 2), 64, 128, Kernel::Bilinear);
        let b_hi = resample(&box_blur(&b, 2), 64, 128, Kernel::Bilinear);
        let got = guided_upsample(&glo, &tlo, &hi, &p);
        for k in 0..got.data.len() {
            assert_eq!(
                got.data[k],
                b_hi.data[k] + a_hi.data[k] * hi.data[k],
                "value {k}"
            );
        }
        // `finish` sees each row with its index.
        let row = 128 * 3;
        let clamped = guided_upsample_map(&glo, &tlo, &hi, &p, |i, r| {
            for (v, g) in r.iter_mut().zip(&hi.data[i * row..]) {
                *v = v.min(*g);
            }
        });
        for k in 0..got.data.len() {
            assert_eq!(clamped.data[k], got.data[k].min(hi.data[k]));
        }
    }

    #[test]
    fn guided_upsampling_restores_the_guides_detail() {
        // A fine texture the low resolution only partly holds, and a target that is the
        // texture scaled by a smooth factor plus an offset: the guided result keeps the
        // texture, plain bicubic upsampling blurs it away.
        let (h, w) = (64, 128);
        let mut guide = Image::new(h, w, 3);
        let mut target = Image::new(h, w, 3);
        for i in 0..h {
            for j in 0..w {
                let tex = 0.55 + 0.25 * (j as f32 * 0.7).sin() * (i as f32 * 0.9).cos();
                let gain = 0.5 + 0.3 * (j as f32 / w as f32 * std::f32::consts::TAU).sin();
                for c in 0..3 {
                    guide.pixel_mut(i, j)[c] = tex;
                    target.pixel_mut(i, j)[c] = gain * tex + 0.05;
                }
            }
        }
        let (glo, tlo) = (resize_area(&guide, 16, 32), resize_area(&target, 16, 32));
        let p = GuidedParams {
            radius: 2,
            eps: 1e-4,
        };
        let g = guided_upsample(&glo, &tlo, &guide, &p);
        let b = resample(&tlo, h, w, Kernel::Bicubic);
        let mse = |x: &Image| {
            x.data
                .iter()
                .zip(&target.data)
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f32>()
                / x.data.len() as f32
        };
        assert!(
            mse(&g) < 0.2 * mse(&b),
            "guided {} bicubic {}",
            mse(&g),
            mse(&b)
        );
    }
}
