//! What a consumer 360° camera adds to the light: two fisheye lenses back to back whose
//! vignetting and slightly different gain and tint meet at a stitching seam, and a tone
//! curve (contrast and a highlight shoulder, on luminance). All of them are per-pixel gains
//! applied to every component of the linear render alike, so the components stay exactly
//! additive and `rgb_clean = sRGB(clip(image_hdr))` still holds: the `*_hdr` ground truth is
//! in the units of this camera.

use crate::math::{acos, pixel_dir, smoothstep, DVec3, PI};
use crate::render::LinearRender;
use crate::scene::Rgb;

/// Parameters of the camera's look. The default changes nothing.
#[derive(Clone, Debug)]
pub struct CameraFx {
    /// Relative fall-off of a lens at 90° from its axis.
    pub vignette: f32,
    /// Azimuth (radians, camera frame) of the first lens's axis; the second looks opposite.
    pub lens_azimuth: f64,
    /// Gain and tint of the second lens relative to the first.
    pub seam_gain: f32,
    pub seam_tint: Rgb,
    /// Exponent of the tone curve around the median (1 = linear).
    pub gamma: f32,
    /// Highlight compression `s` of `f(x) (1 + s) / (1 + s f(x))` (0 = none).
    pub shoulder: f32,
}

impl Default for CameraFx {
    fn default() -> CameraFx {
        CameraFx {
            vignette: 0.0,
            lens_azimuth: 0.0,
            seam_gain: 1.0,
            seam_tint: Rgb::ONE,
            gamma: 1.0,
            shoulder: 0.0,
        }
    }
}

impl CameraFx {
    /// Whether the parameters change nothing.
    pub fn is_identity(&self) -> bool {
        self.vignette == 0.0
            && self.seam_gain == 1.0
            && self.seam_tint == Rgb::ONE
            && self.gamma == 1.0
            && self.shoulder == 0.0
    }

    /// The lens gain (vignetting, seam) of camera-frame direction `d`.
    pub fn lens_gain(&self, d: DVec3) -> Rgb {
        let axis = crate::math::angles_to_dir(self.lens_azimuth, 0.0);
        let c = d.dot(axis).clamp(-1.0, 1.0);
        let theta = acos(c.abs()) / (0.5 * PI);
        let v = 1.0 - self.vignette * (theta * theta * theta * theta) as f32;
        let a = Rgb::splat(v);
        let b = self.seam_tint * (v * self.seam_gain);
        // The seam blends over about 1.5° either side.
        let t = smoothstep(-0.026, 0.026, c) as f32;
        b * (1.0 - t) + a * t
    }

    /// The tone curve's gain at camera-unit luminance `x`.
    fn tone_gain(&self, x: f32, median: f32) -> f32 {
        if x <= 1e-12 || median <= 1e-12 {
            return 1.0;
        }
        let f = median * crate::math::powf(x / median, self.gamma);
        let f = f * (1.0 + self.shoulder) / (1.0 + self.shoulder * f);
        f / x
    }

    /// The scale `e` that takes the median luminance of `lin` to `exposure_target`: the
    /// tone curve pivots there. Edited re-renders of a room keep the original's pivot.
    pub fn pivot(&self, lin: &LinearRender, exposure_target: f32) -> f32 {
        let mut lum: Vec<f32> = (0..lin.ambient.len())
            .map(|p| luminance(lin.ambient[p] + lin.sun[p] + lin.spec[p]))
            .filter(|v| v.is_finite())
            .collect();
        let k = (lum.len().max(1) - 1) / 2;
        let med = if lum.is_empty() {
            0.0
        } else {
            *lum.select_nth_unstable_by(k, |a, b| a.total_cmp(b)).1
        };
        if med > 1e-8 {
            exposure_target / med
        } else {
            1.0
        }
    }

    /// The gain (lens and tone curve) of pixel `(i, j)` of an `h x w` panorama whose linear
    /// radiance is `total`, with the tone curve's pivot `e` ([`CameraFx::pivot`]).
    pub fn pixel_gain(
        &self,
        (i, j, h, w): (usize, usize, usize, usize),
        total: Rgb,
        e: f32,
        exposure_target: f32,
    ) -> Rgb {
        if self.is_identity() {
            return Rgb::ONE;
        }
        let d = pixel_dir(i as f64 + 0.5, j as f64 + 0.5, h, w);
        self.lens_gain(d) * self.tone_gain(e * luminance(total), exposure_target)
    }

    /// Applies the gains to every pixel of `lin` (an `h x w` render); `exposure_target` is
    /// the camera's median exposure (the tone curve pivots there). Returns the pivot.
    pub fn apply(&self, lin: &mut LinearRender, h: usize, w: usize, exposure_target: f32) -> f32 {
        let e = self.pivot(lin, exposure_target);
        if self.is_identity() {
            return e;
        }
        for i in 0..h {
            for j in 0..w {
                let p = i * w + j;
                let t = lin.ambient[p] + lin.sun[p] + lin.spec[p];
                let g = self.pixel_gain((i, j, h, w), t, e, exposure_target);
                lin.ambient[p] *= g;
                lin.sun[p] *= g;
                lin.spec[p] *= g;
            }
        }
        e
    }
}

/// Rec. 709 luminance.
fn luminance(t: Rgb) -> f32 {
    0.2126 * t.x + 0.7152 * t.y + 0.0722 * t.z
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identity_by_default_and_seam_gain_across_the_seam() {
        assert!(CameraFx::default().is_identity());
        let fx = CameraFx {
            seam_gain: 0.9,
            ..Default::default()
        };
        let front = fx.lens_gain(crate::math::angles_to_dir(0.0, 0.0));
        let back = fx.lens_gain(crate::math::angles_to_dir(PI, 0.0));
        assert!((front.x - 1.0).abs() < 1e-6 && (back.x - 0.9).abs() < 1e-6);
        let fx = CameraFx {
            gamma: 0.8,
            shoulder: 0.3,
            ..Default::default()
        };
        // Monotone curve: brighter inputs stay brighter.
        let f = |x: f32| x * fx.tone_gain(x, 0.2);
        assert!(f(0.1) < f(0.2) && f(0.2) < f(1.0) && f(1.0) < f(4.0));
    }
}
