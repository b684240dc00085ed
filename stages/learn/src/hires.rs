//! High-resolution outputs (the paper's super-resolution post-processing, section 7.3):
//! the components computed at the working size are brought to the original image's
//! resolution (at most 1024x2048) guided by the original image, so that the floor texture
//! stays that of the photo. The paper's Deep Guided Decoder takes about 30 minutes per
//! image; this is the fast guided filter's joint upsampling ([`guided_upsample`]):
//! - specular: its own bicubic upsampling plus the photo's fine detail where the
//!   specular follows the photo: the local linear model `spec ~ a I + b`, fitted at the
//!   working size against the working-size photo, gives `a`, and the detail is
//!   `a (I - I_smooth)`, the full-resolution photo minus the working-size photo
//!   upsampled. Floor texture varies too little against the regularisation `eps` to move
//!   into the specular; the edges of a highlight do;
//! - diffuse: the full-resolution photo minus that specular, so it keeps every fine
//!   detail of the photo that is not a highlight's;
//! - ambient: the same model, `ambient ~ a diffuse + b`, guided by the high-resolution
//!   diffuse image, pasted onto it inside the (upsampled) region the ambient stage
//!   re-painted; the high-resolution diffuse everywhere else;
//! - sunlight = diffuse - ambient, and spec again as I - diffuse, on 8-bit codes
//!   ([`additive_8bit`]), so the files add up exactly.
//!
//! [`bicubic`] is the baseline it is measured against: every component upsampled alone.

use crate::components::{additive_8bit, mask_image, subtract, Components};
use pano_core::resize::resize_area;
use pano_core::upsample::{guided_upsample, guided_upsample_map, resample, GuidedParams, Kernel};
use pano_core::{Grid, Image};
use serde::{Deserialize, Serialize};

pub use pano_core::upsample::{hires_height, HIRES_MAX_HEIGHT as MAX_HEIGHT};

/// Parameters of [`upsample_components`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct HiresParams {
    /// Box radius of the local linear models, in working-size pixels.
    pub radius: usize,
    /// Regularisation of the models' slope.
    pub eps: f32,
}

impl Default for HiresParams {
    fn default() -> Self {
        HiresParams {
            radius: 2,
            eps: 1e-4,
        }
    }
}

/// The working-size pixels where `ambient` differs from `diffuse` (the re-painted region).
fn repainted(diffuse: &Image, ambient: &Image) -> Grid<bool> {
    let c = diffuse.channels;
    Grid::from_vec(
        diffuse.height,
        diffuse.width,
        diffuse
            .data
            .chunks_exact(c)
            .zip(ambient.data.chunks_exact(c))
            .map(|(d, a)| d.iter().zip(a).any(|(d, a)| d - a > 0.5 / 255.0))
            .collect(),
    )
}

/// Guided upsampling of the working-size `diffuse` and `ambient` (of the working-size
/// photo `rgb`) to the size of `full`, the original photo (8-bit values): the four
/// components of `full`.
pub fn upsample_components(
    full: &Image,
    rgb: &Image,
    diffuse: &Image,
    ambient: &Image,
    p: &HiresParams,
) -> Components {
    let gp = GuidedParams {
        radius: p.radius,
        eps: p.eps,
    };
    // The guide at the working size is the photo as the working size sees it.
    let guide_lo = resize_area(full, rgb.height, rgb.width);
    let row = full.width * 3;
    let (h, w) = (full.height, full.width);
    let spec_lo = subtract(rgb, diffuse);
    // a (I - I_smooth) = (a I + b) - (a I_smooth + b): the guided model at the two guides.
    let smooth_guide = resample(&guide_lo, h, w, Kernel::Bilinear);
    let sharp = guided_upsample(&guide_lo, &spec_lo, full, &gp);
    let smooth = guided_upsample(&guide_lo, &spec_lo, &smooth_guide, &gp);
    // The bicubic specular, turned in place into the diffuse: I - (bicubic + detail).
    let mut diffuse_hi = resample(&spec_lo, h, w, Kernel::Bicubic);
    for (((px, &v), &a), &b) in diffuse_hi
        .data
        .iter_mut()
        .zip(&full.data)
        .zip(&sharp.data)
        .zip(&smooth.data)
    {
        let spec = (*px + a - b).clamp(0.0, v);
        *px = v - spec;
    }
    let region = repainted(diffuse, ambient);
    let ambient_hi = if region.count() == 0 {
        diffuse_hi.clone()
    } else {
        let w = resample(
            &mask_image(&region),
            full.height,
            full.width,
            Kernel::Bilinear,
        );
        // Pasted inside the (upsampled) region, blended at its border.
        guided_upsample_map(diffuse, ambient, &diffuse_hi, &gp, |i, r| {
            let wts = &w.data[i * full.width..(i + 1) * full.width];
            let d = &diffuse_hi.data[i * row..(i + 1) * row];
            for ((px, dp), &wt) in r.chunks_exact_mut(3).zip(d.chunks_exact(3)).zip(wts) {
                for (a, &d) in px.iter_mut().zip(dp) {
                    *a = if wt > 0.0 {
                        wt * *a + (1.0 - wt) * d
                    } else {
                        d
                    };
                }
            }
        })
    };
    additive_8bit(full, diffuse_hi, ambient_hi)
}

/// The baseline: every component bicubic-upsampled on its own, to `full`'s size.
pub fn bicubic(full: &Image, c: &Components) -> Components {
    let up = |i: &Image| {
        resample(i, full.height, full.width, Kernel::Bicubic).map(|v| v.clamp(0.0, 1.0))
    };
    Components {
        diffuse: up(&c.diffuse),
        ambient: up(&c.ambient),
        spec: up(&c.spec),
        sunlight: up(&c.sunlight),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn upsampled_components_stay_additive_and_keep_the_photo_texture() {
        // A textured photo = diffuse texture + a smooth specular blob.
        let (h, w) = (64, 128);
        let mut full = Image::new(h, w, 3);
        let mut diffuse_true = Image::new(h, w, 3);
        for i in 0..h {
            for j in 0..w {
                let tex = 0.4 + 0.15 * ((i * 7 + j * 13) % 5) as f32 / 4.0;
                let blob = 0.3
                    * (-(((i as f32 - 40.0) / 8.0).powi(2) + ((j as f32 - 64.0) / 12.0).powi(2)))
                        .exp();
                for c in 0..3 {
                    diffuse_true.pixel_mut(i, j)[c] = tex;
                    full.pixel_mut(i, j)[c] = pano_core::color::quantize8(tex + blob);
                }
            }
        }
        let rgb = resize_area(&full, 16, 32);
        let d_lo = resize_area(&diffuse_true, 16, 32);
        let hi = upsample_components(&full, &rgb, &d_lo, &d_lo, &HiresParams::default());
        for k in 0..full.data.len() {
            let s = ((hi.spec.data[k] + hi.diffuse.data[k]) * 255.0).round();
            assert_eq!(s, (full.data[k] * 255.0).round());
        }
        assert!(hi.sunlight.data.iter().all(|&v| v == 0.0));
        let err = |x: &Image| {
            x.data
                .iter()
                .zip(&diffuse_true.data)
                .map(|(a, b)| (a - b).powi(2))
                .sum::<f32>()
        };
        let lo = Components {
            diffuse: d_lo.clone(),
            ambient: d_lo.clone(),
            spec: d_lo.clone(),
            sunlight: d_lo,
        };
        let b = bicubic(&full, &lo);
        assert!(
            err(&hi.diffuse) < 0.5 * err(&b.diffuse),
            "guided {} bicubic {}",
            err(&hi.diffuse),
            err(&b.diffuse)
        );
    }
}
