//! sRGB transfer functions, quantisation and tone-mapping of linear HDR to LDR.

use crate::image::Image;

/// Linear -> sRGB-encoded (IEC 61966-2-1), input clamped to [0, 1].
#[inline]
pub fn linear_to_srgb(x: f32) -> f32 {
    linear_to_srgb_with(x, f32::powf)
}

/// sRGB-encoded -> linear.
#[inline]
pub fn srgb_to_linear(x: f32) -> f32 {
    srgb_to_linear_with(x, f32::powf)
}

/// [`linear_to_srgb`] with the power function given: pano-synth passes a portable one
/// (`libm`) for bit-identical images on every machine; the platform `powf` used here is
/// about 4x faster and differs from it by an ulp on some inputs.
#[inline]
pub fn linear_to_srgb_with(x: f32, powf: impl Fn(f32, f32) -> f32) -> f32 {
    let x = x.clamp(0.0, 1.0);
    if x <= 0.003_130_8 {
        12.92 * x
    } else {
        1.055 * powf(x, 1.0 / 2.4) - 0.055
    }
}

/// [`srgb_to_linear`] with the power function given (see [`linear_to_srgb_with`]).
#[inline]
pub fn srgb_to_linear_with(x: f32, powf: impl Fn(f32, f32) -> f32) -> f32 {
    let x = x.clamp(0.0, 1.0);
    if x <= 0.040_45 {
        x / 12.92
    } else {
        powf((x + 0.055) / 1.055, 2.4)
    }
}

/// `v.round()` (halves away from zero) for `v` in `[0, 2^24]` or NaN, without the libm
/// call `f32::round` compiles to on the baseline x86-64 target (it was 13% of the
/// `hires` stage, and a loop of it does not vectorise): the truncation is one
/// instruction and `v - trunc(v)` is exact, so the result is `v.round()` to the bit.
#[inline]
pub fn round_unsigned(v: f32) -> f32 {
    let t = v as u32 as f32;
    if v - t >= 0.5 {
        t + 1.0
    } else if v.is_nan() {
        v
    } else {
        t
    }
}

/// Rounds a [0,1] value to the nearest of 256 levels and returns it as a float.
#[inline]
pub fn quantize8(x: f32) -> f32 {
    round_unsigned(x.clamp(0.0, 1.0) * 255.0) / 255.0
}

/// Tone-maps a linear HDR image like a camera: multiply by `exposure`, clip, sRGB-encode.
pub fn tonemap_srgb(hdr: &Image, exposure: f32) -> Image {
    hdr.map(|v| linear_to_srgb(v * exposure))
}

/// An exposure that maps the given percentile of luminance to `target` (linear),
/// the usual automatic exposure of a camera; robust to a few very bright pixels.
pub fn auto_exposure(hdr: &Image, percentile: f32, target: f32) -> f32 {
    let mut lum = hdr.luminance().data;
    lum.retain(|v| v.is_finite());
    if lum.is_empty() {
        return 1.0;
    }
    let k = ((lum.len() - 1) as f32 * percentile.clamp(0.0, 1.0)) as usize;
    let (_, v, _) = lum.select_nth_unstable_by(k, |a, b| a.total_cmp(b));
    if *v > 1e-8 {
        target / *v
    } else {
        1.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn srgb_round_trip() {
        for k in 0..=100 {
            let x = k as f32 / 100.0;
            assert!((srgb_to_linear(linear_to_srgb(x)) - x).abs() < 1e-5);
        }
    }
}
