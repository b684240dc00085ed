//! `albedo`: an intrinsic decomposition (paper, section 8) of the ambient image, compared
//! with the same decomposition of the input. The decomposition is a Retinex split in log
//! space: shading is the large-scale part of the log luminance (a wrap-aware Gaussian of
//! `sigma_frac * height` pixels), albedo the image divided by it, normalised to a median
//! of 0.5. On the input, sunlit patches and reflections leak into the albedo; on the
//! ambient image they are gone. [`leakage`] measures that leak.

use crate::components::Scene;
use glam::Vec3A;
use pano_core::color::{linear_to_srgb, quantize8};
use pano_core::filters::gaussian_blur;
use pano_core::Image;

/// Retinex albedo of a linear image (per pixel, linear RGB).
pub fn retinex_albedo(lin: &[Vec3A], h: usize, w: usize, sigma_frac: f32) -> Vec<Vec3A> {
    let loglum: Vec<f32> = lin
        .iter()
        .map(|v| (0.2126 * v.x + 0.7152 * v.y + 0.0722 * v.z).max(1e-4).ln())
        .collect();
    let shading = gaussian_blur(
        &Image::from_vec(h, w, 1, loglum),
        (sigma_frac * h as f32).max(0.5),
    );
    let mut alb: Vec<Vec3A> = lin
        .iter()
        .zip(&shading.data)
        .map(|(v, s)| *v / s.exp())
        .collect();
    let mut lums: Vec<f32> = alb.iter().map(|v| (v.x + v.y + v.z) / 3.0).collect();
    lums.sort_by(f32::total_cmp);
    let med = lums.get(lums.len() / 2).copied().unwrap_or(1.0).max(1e-6);
    for a in &mut alb {
        *a = (*a * (0.5 / med)).clamp(Vec3A::ZERO, Vec3A::ONE);
    }
    alb
}

/// Albedo of the ambient image and of the input.
pub struct AlbedoResult {
    pub ambient_albedo: Image,
    pub input_albedo: Image,
    /// [`leakage`] of each (input, ambient).
    pub leakage_input: f32,
    pub leakage_ambient: f32,
}

fn to_image(v: &[Vec3A], h: usize, w: usize) -> Image {
    let mut d = Vec::with_capacity(h * w * 3);
    for a in v {
        for c in [a.x, a.y, a.z] {
            d.push(quantize8(linear_to_srgb(c)));
        }
    }
    Image::from_vec(h, w, 3, d)
}

/// How much the direct sun shows in an albedo: the absolute difference of the mean log
/// albedo of sunlit floor/wall pixels (input sunlight above 10% of the ambient) and of the
/// other floor/wall pixels. 0 when the albedo does not see the sun.
pub fn leakage(alb: &[Vec3A], sc: &Scene) -> f32 {
    let (mut a, mut na, mut b, mut nb) = (0.0f64, 0usize, 0.0f64, 0usize);
    for (k, a_k) in alb.iter().enumerate().take(sc.h * sc.w) {
        if !crate::sun::receives_sun(sc.class[k]) {
            continue;
        }
        let l = ((a_k.x + a_k.y + a_k.z) / 3.0).max(1e-3).ln() as f64;
        let lit = sc.s[k].max_element() > 0.1 * sc.a[k].max_element().max(1e-4);
        if lit {
            a += l;
            na += 1;
        } else {
            b += l;
            nb += 1;
        }
    }
    if na == 0 || nb == 0 {
        return 0.0;
    }
    (a / na as f64 - b / nb as f64).abs() as f32
}

/// Decomposes the ambient image and the input.
pub fn albedo(sc: &Scene, sigma_frac: f32) -> AlbedoResult {
    let (h, w) = (sc.h, sc.w);
    let input: Vec<Vec3A> = (0..h * w).map(|k| sc.a[k] + sc.s[k] + sc.p[k]).collect();
    let ai = retinex_albedo(&input, h, w, sigma_frac);
    let aa = retinex_albedo(&sc.a, h, w, sigma_frac);
    AlbedoResult {
        leakage_input: leakage(&ai, sc),
        leakage_ambient: leakage(&aa, sc),
        ambient_albedo: to_image(&aa, h, w),
        input_albedo: to_image(&ai, h, w),
    }
}
