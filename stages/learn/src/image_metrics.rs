//! Image-quality measures of the removal stages (the paper's Table 2): PSNR over a whole
//! image or inside a mask (peak 1, sRGB floats), and SSIM (Wang et al. 2004: Gaussian
//! window sigma 1.5, K1 = 0.01, K2 = 0.03, per channel and averaged; the window wraps
//! across the panorama seam like every filter of the project).

use pano_core::filters::gaussian_blur;
use pano_core::{Grid, Image};

/// PSNR in dB of a squared error per value (peak 1); capped at 100 dB for identical images.
pub fn psnr_of_mse(mse: f64) -> f64 {
    if mse <= 1e-10 {
        100.0
    } else {
        -10.0 * mse.log10()
    }
}

/// Sum of squared differences and the number of values compared, over the pixels whose
/// flag in `mask` is set (all pixels when `None`).
pub fn squared_error(a: &Image, b: &Image, mask: Option<&Grid<bool>>) -> (f64, u64) {
    let c = a.channels.max(1);
    let (mut s, mut n) = (0.0f64, 0u64);
    for (k, (pa, pb)) in a
        .data
        .chunks_exact(c)
        .zip(b.data.chunks_exact(c))
        .enumerate()
    {
        if mask.is_some_and(|m| !m.data[k]) {
            continue;
        }
        s += pa
            .iter()
            .zip(pb)
            .map(|(&x, &y)| ((x - y) as f64).powi(2))
            .sum::<f64>();
        n += c as u64;
    }
    (s, n)
}

/// PSNR of `a` against `b` over the pixels of `mask` (all when `None`); `None` when the
/// mask is empty.
pub fn psnr(a: &Image, b: &Image, mask: Option<&Grid<bool>>) -> Option<f64> {
    let (s, n) = squared_error(a, b, mask);
    (n > 0).then(|| psnr_of_mse(s / n as f64))
}

fn mul(a: &Image, b: &Image) -> Image {
    Image::from_vec(
        a.height,
        a.width,
        a.channels,
        a.data.iter().zip(&b.data).map(|(x, y)| x * y).collect(),
    )
}

/// Mean SSIM of `a` against `b` (values in [0, 1]).
pub fn ssim(a: &Image, b: &Image) -> f64 {
    let (c1, c2) = (0.01f32 * 0.01, 0.03f32 * 0.03);
    let sigma = 1.5;
    let (ma, mb) = (gaussian_blur(a, sigma), gaussian_blur(b, sigma));
    let saa = gaussian_blur(&mul(a, a), sigma);
    let sbb = gaussian_blur(&mul(b, b), sigma);
    let sab = gaussian_blur(&mul(a, b), sigma);
    let mut total = 0.0f64;
    for k in 0..a.data.len() {
        let (x, y) = (ma.data[k], mb.data[k]);
        let vx = saa.data[k] - x * x;
        let vy = sbb.data[k] - y * y;
        let cxy = sab.data[k] - x * y;
        let s = ((2.0 * x * y + c1) * (2.0 * cxy + c2)) / ((x * x + y * y + c1) * (vx + vy + c2));
        total += s as f64;
    }
    total / a.data.len().max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn psnr_and_ssim_of_known_differences() {
        let a = Image::filled(8, 16, 3, 0.5);
        let b = Image::filled(8, 16, 3, 0.6);
        // MSE 0.01 -> 20 dB.
        assert!((psnr(&a, &b, None).unwrap() - 20.0).abs() < 1e-4);
        let mut m = Grid::new(8, 16, false);
        assert_eq!(psnr(&a, &b, Some(&m)), None);
        m.set(0, 0, true);
        assert!((psnr(&a, &a, Some(&m)).unwrap() - 100.0).abs() < 1e-9);
        assert!((ssim(&a, &a) - 1.0).abs() < 1e-6);
        let mut noisy = a.clone();
        for (k, v) in noisy.data.iter_mut().enumerate() {
            *v += if k % 2 == 0 { 0.1 } else { -0.1 };
        }
        let s = ssim(&a, &noisy);
        assert!(s < 0.9 && s > 0.0, "{s}");
    }
}
