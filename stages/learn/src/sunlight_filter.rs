//! Faint sunlight regions removed from a predicted sunlight image.
//!
//! Direct sunlight is the strongest light in a room: where it falls, the patch is several
//! times brighter than the same surface in the shade. The effects network's floor sunlight
//! passes 0.3 (luminance) in 63 of the 77 dev rooms with sunlight on the floor, while its
//! false sunlight is mostly faint: in 24 of the 34 dev rooms with false floor sunlight it
//! stays below 0.3 (the reflection of a window on a glossy floor, the glow of the floor
//! beside a window; models/README.md, "Lighting effects", sessions 20 and 21). So each
//! connected region of the sunlight above a low level is kept only if its brightest pixel
//! reaches a peak level, as a hysteresis threshold does; the others are set to zero (their
//! light stays in the ambient image, `I - spec - sunlight`). A faint true patch goes too:
//! that is the price.
//!
//! Regions are 8-connected and wrap around the panorama's left and right edges (the same
//! direction of the room): [`pano_core::filters::connected_components`].

use pano_core::filters::{connected_components, Connectivity};
use pano_core::{Grid, Image};
use serde::{Deserialize, Serialize};

/// The hysteresis levels, in sunlight luminance (Rec. 709 weights of the sunlight image).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SunlightFilter {
    /// Pixels above this level form the regions.
    pub low: f32,
    /// A region is kept when its brightest pixel reaches this level.
    pub peak: f32,
}

impl SunlightFilter {
    /// Whether the levels are usable: finite, `0 <= low <= peak`.
    pub fn check(&self) -> Result<(), String> {
        if !(self.low.is_finite() && self.peak.is_finite() && 0.0 <= self.low) {
            return Err(format!(
                "sunlight_filter levels must be finite and >= 0 (low {}, peak {})",
                self.low, self.peak
            ));
        }
        if self.low > self.peak {
            return Err(format!(
                "sunlight_filter: low {} is above peak {}",
                self.low, self.peak
            ));
        }
        Ok(())
    }

    /// The pixels of a sunlight luminance map that the filter zeroes: those of every region
    /// above [`SunlightFilter::low`] whose brightest pixel is below [`SunlightFilter::peak`].
    pub fn faint(&self, lum: &Grid<f32>) -> Grid<bool> {
        let (labels, sizes) =
            connected_components(&lum.map(|&v| v > self.low), Connectivity::Eight);
        let mut peak = vec![f32::MIN; sizes.len()];
        for (&l, &v) in labels.data.iter().zip(&lum.data) {
            let p = &mut peak[l as usize];
            *p = p.max(v);
        }
        labels.map(|&l| l > 0 && peak[l as usize] < self.peak)
    }

    /// Zeroes the faint regions ([`SunlightFilter::faint`]) of `sunlight`, whose luminance
    /// is [`Image::luminance`] (Rec. 709 weights for RGB, the channels' mean otherwise).
    /// Returns the number of pixels zeroed.
    pub fn apply(&self, sunlight: &mut Image) -> usize {
        let c = sunlight.channels;
        if c == 0 {
            return 0;
        }
        let faint = self.faint(&sunlight.luminance());
        let mut zeroed = 0;
        for (px, _) in sunlight
            .data
            .chunks_exact_mut(c)
            .zip(&faint.data)
            .filter(|(_, &f)| f)
        {
            px.fill(0.0);
            zeroed += 1;
        }
        zeroed
    }

    /// The same on a luminance map: `apply` leaves exactly this luminance, so an
    /// evaluation can score a model with and without its filter from one forward pass.
    pub fn apply_to_luminance(&self, lum: &mut Grid<f32>) {
        let faint = self.faint(lum);
        for (v, _) in lum.data.iter_mut().zip(&faint.data).filter(|(_, &f)| f) {
            *v = 0.0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An `h x w` sunlight image with the given grey pixels set.
    fn image(h: usize, w: usize, px: &[(usize, usize, f32)]) -> Image {
        let mut img = Image::new(h, w, 3);
        for &(i, j, v) in px {
            img.data[3 * (i * w + j)..3 * (i * w + j) + 3].fill(v);
        }
        img
    }

    fn lum_at(img: &Image, i: usize, j: usize) -> f32 {
        img.data[3 * (i * img.width + j) + 1]
    }

    const F: SunlightFilter = SunlightFilter {
        low: 0.01,
        peak: 0.3,
    };

    #[test]
    fn a_faint_region_goes_and_a_region_with_a_bright_core_stays_whole() {
        // A faint blob (0.1) on the left; a patch with a faint rim (0.05) and a bright
        // core (0.5) on the right; a faint pixel touching nothing.
        let mut img = image(
            8,
            16,
            &[
                (2, 2, 0.1),
                (2, 3, 0.1),
                (3, 3, 0.12),
                (4, 9, 0.05),
                (4, 10, 0.5),
                (5, 11, 0.05),
                (7, 14, 0.2),
            ],
        );
        let zeroed = F.apply(&mut img);
        assert_eq!(zeroed, 4);
        for (i, j) in [(2, 2), (2, 3), (3, 3), (7, 14)] {
            assert_eq!(lum_at(&img, i, j), 0.0, "faint pixel {i},{j} kept");
        }
        // The rim is kept with its core (8-connected: (5, 11) touches (4, 10) diagonally).
        assert_eq!(lum_at(&img, 4, 9), 0.05);
        assert_eq!(lum_at(&img, 4, 10), 0.5);
        assert_eq!(lum_at(&img, 5, 11), 0.05);
    }

    #[test]
    fn regions_wrap_around_the_panoramas_seam() {
        // A faint pixel in the last column joined to a bright one in the first.
        let mut img = image(4, 8, &[(1, 7, 0.05), (1, 0, 0.6), (3, 4, 0.05)]);
        assert_eq!(F.apply(&mut img), 1);
        assert_eq!(lum_at(&img, 1, 7), 0.05);
        assert_eq!(lum_at(&img, 3, 4), 0.0);
    }

    #[test]
    fn any_channel_count_is_filtered_and_an_empty_image_is_left_alone() {
        // One channel: the luminance is the value itself.
        let mut px = vec![0.0; 12];
        px[0] = 0.05;
        px[3] = 0.5;
        let mut grey = Image::from_vec(2, 6, 1, px.clone());
        assert_eq!(F.apply(&mut grey), 1);
        px[0] = 0.0;
        assert_eq!(grey.data, px);
        let mut empty = Image::new(0, 0, 3);
        assert_eq!(F.apply(&mut empty), 0);
    }

    #[test]
    fn filtering_the_luminance_gives_the_filtered_images_luminance() {
        let mut img = image(
            6,
            12,
            &[
                (1, 1, 0.1),
                (1, 2, 0.12),
                (3, 8, 0.05),
                (3, 9, 0.6),
                (5, 0, 0.02),
            ],
        );
        // A tinted pixel: the luminance, not one channel, decides.
        img.data[3 * (2 * 12 + 5)..3 * (2 * 12 + 5) + 3].copy_from_slice(&[0.9, 0.1, 0.1]);
        let mut lum = img.luminance();
        F.apply_to_luminance(&mut lum);
        F.apply(&mut img);
        assert_eq!(lum.data, img.luminance().data);
        assert_eq!(lum.data.iter().filter(|&&v| v > 0.0).count(), 2);
    }

    #[test]
    fn levels_are_checked() {
        assert!(F.check().is_ok());
        let bad = SunlightFilter {
            low: 0.5,
            peak: 0.3,
        };
        assert!(bad.check().is_err());
        let nan = SunlightFilter {
            low: f32::NAN,
            peak: 0.3,
        };
        assert!(nan.check().is_err());
    }
}
