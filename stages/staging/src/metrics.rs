//! Image fidelity: PSNR and SSIM (Wang et al. 2004: Gaussian window sigma 1.5, K1 = 0.01,
//! K2 = 0.03, on values in [0, 1], averaged over the RGB channels). Written here on the
//! project's `Image` with pano-core's wrap-aware Gaussian (the panorama's seam is not an
//! edge), rather than converting to another crate's image types.

use pano_core::filters::gaussian_blur;
use pano_core::Image;

/// PSNR (dB) of `a` against `b` (both in [0, 1]); infinite when identical.
pub fn psnr(a: &Image, b: &Image) -> f64 {
    let n = a.data.len().min(b.data.len()).max(1);
    let mse: f64 = a
        .data
        .iter()
        .zip(&b.data)
        .map(|(x, y)| ((x - y) as f64).powi(2))
        .sum::<f64>()
        / n as f64;
    if mse <= 0.0 {
        f64::INFINITY
    } else {
        10.0 * (1.0 / mse).log10()
    }
}

/// PSNR (dB) over the pixels where `keep` is true (all channels).
pub fn psnr_masked(a: &Image, b: &Image, keep: &[bool]) -> f64 {
    let c = a.channels;
    let (mut se, mut n) = (0.0f64, 0usize);
    for (k, &m) in keep.iter().enumerate() {
        if !m {
            continue;
        }
        for ch in 0..c {
            let i = k * c + ch;
            se += ((a.data[i] - b.data[i]) as f64).powi(2);
            n += 1;
        }
    }
    if n == 0 || se <= 0.0 {
        return f64::INFINITY;
    }
    10.0 * ((n as f64) / se).log10()
}

/// Mean SSIM of `a` against `b` over all pixels and channels.
pub fn ssim(a: &Image, b: &Image) -> f64 {
    let (h, w, c) = (a.height, a.width, a.channels);
    let (c1, c2) = (0.01f32 * 0.01, 0.03f32 * 0.03);
    let mul = |x: &Image, y: &Image| {
        Image::from_vec(
            h,
            w,
            c,
            x.data.iter().zip(&y.data).map(|(p, q)| p * q).collect(),
        )
    };
    let s = 1.5;
    let (ma, mb) = (gaussian_blur(a, s), gaussian_blur(b, s));
    let (saa, sbb, sab) = (
        gaussian_blur(&mul(a, a), s),
        gaussian_blur(&mul(b, b), s),
        gaussian_blur(&mul(a, b), s),
    );
    let mut acc = 0.0f64;
    for k in 0..a.data.len() {
        let (mx, my) = (ma.data[k], mb.data[k]);
        let vx = saa.data[k] - mx * mx;
        let vy = sbb.data[k] - my * my;
        let cxy = sab.data[k] - mx * my;
        acc += (((2.0 * mx * my + c1) * (2.0 * cxy + c2))
            / ((mx * mx + my * my + c1) * (vx + vy + c2))) as f64;
    }
    acc / a.data.len().max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identical_images_are_perfect_and_noise_costs() {
        let a = Image::from_vec(8, 16, 3, (0..384).map(|i| (i % 17) as f32 / 17.0).collect());
        assert!(psnr(&a, &a).is_infinite());
        assert!((ssim(&a, &a) - 1.0).abs() < 1e-6);
        let b = a.map(|v| (v + 0.1).min(1.0));
        let p = psnr(&a, &b);
        assert!(p > 15.0 && p < 21.0, "{p}");
        assert!(ssim(&a, &b) < 0.999);
    }
}
