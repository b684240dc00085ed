//! Sunlight removal by semantic-aware inpainting (paper section 6, where SESAME fills the
//! sunlit region; SESAME is not available here, so this is the project's own stand-in): a
//! U-Net conditioned on the diffuse image, the naive estimate `I_diff - I_sunl`, the
//! sunlit-region mask and the one-hot semantic map (14 channels) re-paints the sunlit
//! region. Outside the region the ambient image is the naive one (there is no direct sun
//! to remove there); inside it is `naive + net(x)`, so the network can both inpaint (where
//! the sunlit pixels are saturated and the naive estimate is useless) and keep the naive
//! shading-ratio-like estimate where it is right. At inference the result is clamped to
//! `[0, I_diff - I_sunl]` (the network only darkens, [`AmbientNet::darken_only`]).

use crate::components::{
    component_mask, mask_dilation, mask_image, one_hot_image, stack_tensor, subtract, tensor_image,
};
use crate::error::{LearnError, Result};
use crate::net::{Net, NetSpec};
use crate::shading_ratio::{apply_shading_ratio, RatioParams};
use candle_core::Tensor;
use pano_core::semantic::NUM_CLASSES;
use pano_core::{Grid, Image};

/// Input channels: diffuse - 0.5, naive ambient - 0.5, mask, one-hot semantics.
pub const INPUTS: usize = 3 + 3 + 1 + NUM_CLASSES;

/// A pixel is sunlit when the predicted sunlight's largest channel reaches this
/// (sRGB units, 4 codes of 255); the region is then dilated by [`mask_dilation`].
pub const SUN_THRESHOLD: f32 = 4.0 / 255.0;

impl NetSpec {
    /// The ambient (inpainting) network.
    pub fn ambient(channels: Vec<usize>, bottleneck: usize) -> NetSpec {
        let mut s = NetSpec::hdr(channels, bottleneck);
        s.unet.in_channels = INPUTS;
        s
    }
}

/// The region the ambient network re-paints: the sunlit pixels of a sunlight image.
pub fn sunlit_region(sunlight: &Image) -> Grid<bool> {
    component_mask(sunlight, SUN_THRESHOLD, mask_dilation(sunlight.height))
}

/// The network input `(1, h, w, 14)` for a given region (training widens the predicted
/// region by the ground-truth one, so that the network also learns to remove sunlight the
/// effects network missed).
pub fn ambient_input_in(
    diffuse: &Image,
    sunlight: &Image,
    semantic: &Grid<u8>,
    region: &Grid<bool>,
) -> Result<Tensor> {
    if (semantic.height, semantic.width) != (diffuse.height, diffuse.width)
        || (region.height, region.width) != (diffuse.height, diffuse.width)
    {
        return Err(LearnError::Data(format!(
            "semantic map {}x{} / region {}x{} for an image of {}x{}",
            semantic.height,
            semantic.width,
            region.height,
            region.width,
            diffuse.height,
            diffuse.width
        )));
    }
    let naive = subtract(diffuse, sunlight);
    stack_tensor(&[
        (diffuse, -0.5),
        (&naive, -0.5),
        (&mask_image(region), 0.0),
        (&one_hot_image(semantic), 0.0),
    ])
}

/// The ambient image of a `(n, h, w, 14)` input with autograd: `naive + mask * net(x)`,
/// or with `darken_only` `naive + mask * min(net(x), 0)`, the training form of
/// [`AmbientNet::darken_only`].
pub fn ambient_forward(net: &Net, x: &Tensor, darken_only: bool) -> Result<Tensor> {
    let naive = x.narrow(3, 3, 3)?.affine(1.0, 0.5)?;
    let mask = x.narrow(3, 6, 1)?;
    let mut delta = net.forward(x)?;
    if darken_only {
        delta = delta.neg()?.relu()?.neg()?;
    }
    Ok((naive + delta.broadcast_mul(&mask)?)?)
}

/// Whether the shipped ambient stage applies the shading ratio ([`AmbientNet`]'s default,
/// and the `ambient` kind's): the one place that choice is made.
pub const SHADING_RATIO_BY_DEFAULT: bool = false;

/// The ambient network ready for inference, optionally with the shading-ratio estimate
/// ([`crate::shading_ratio`]) replacing its output on the unsaturated sunlit pixels.
///
/// Defaults (the shipped stage, [`SHADING_RATIO_BY_DEFAULT`]): darken-only, without the
/// shading ratio. Chosen on the
/// development splits (seeds 7100 and 7200, 20 + 40 rooms, 8 + 29 sunny) by the smaller of
/// the two margins over naive `I_diff - I_sunl` (inside the truly sunlit region, over the
/// image), summed over both splits (`models/README.md`, "Removal"). The choice follows the
/// networks upstream: session 10 chose the network alone, session 11 the ratio (margins
/// 0.43 + 0.46 against 0.05 + 0.30). Under session 12's effects network
/// (`effects_supervised_mm`) and its round-6 diffuse network (`panodecomp eval ambient
/// --data DEV --models models`) the network alone gives 18.49 / 31.84 and 14.99 / 30.01 dB
/// against 17.81 / 31.83 and 14.47 / 29.54 for naive subtraction (margins 0.01 + 0.47),
/// and the shading ratio 18.09 / 31.86 and 14.38 / 29.86 (margins 0.03 - 0.09).
pub struct AmbientNet {
    pub net: Net,
    /// The shading ratio on the unsaturated sunlit pixels; `None` (the default): the
    /// network alone.
    pub ratio: Option<RatioParams>,
    /// Clamp the network's output to `[0, naive]` instead of `[0, I_diff]`: it may remove
    /// more light than the predicted sunlight, never put light back. On by default: the
    /// predicted sunlight under-removes (the naive estimate is too bright on average in the
    /// truly sunlit region), and where a network free to brighten does so it is wrong more
    /// often than right (dev, with the committed network trained darken-only: the free
    /// network with the ratio gives 16.66 / 13.93 dB in the region).
    pub darken_only: bool,
}

impl AmbientNet {
    /// Wraps a loaded network, refusing one that is not an ambient network.
    pub fn new(net: Net) -> Result<AmbientNet> {
        let u = &net.spec.unet;
        if u.in_channels != INPUTS || u.out_channels != 3 || net.spec.elevation_input {
            return Err(LearnError::Model(format!(
                "not an ambient network ({INPUTS} -> 3 channels)"
            )));
        }
        Ok(AmbientNet {
            net,
            ratio: SHADING_RATIO_BY_DEFAULT.then(RatioParams::default),
            darken_only: true,
        })
    }

    /// The ambient image of a diffuse image given the predicted sunlight and semantics,
    /// with the region it re-painted ([`AmbientNet::correction`]): the network's
    /// correction clamped as [`AmbientNet::darken_only`] says, then the shading ratio when
    /// set ([`Correction::ambient`]).
    pub fn remove(
        &self,
        diffuse: &Image,
        sunlight: &Image,
        semantic: &Grid<u8>,
        hint: Option<&Grid<bool>>,
    ) -> Result<(Image, Grid<bool>)> {
        let c = self.correction(diffuse, sunlight, semantic, hint)?;
        let out = c.ambient(
            diffuse,
            sunlight,
            semantic,
            self.darken_only,
            self.ratio.as_ref(),
        );
        Ok((out, c.region))
    }

    /// The network's correction of the naive estimate, before any clamp: the re-painted
    /// region is the predicted sunlit region, widened by `hint` when given (the coarse
    /// sunlight mask of the predicted sun direction: where the effects network misses
    /// sunlight, the network still removes it there, as it learnt to in training on regions
    /// widened by the true sunlit pixels).
    pub fn correction(
        &self,
        diffuse: &Image,
        sunlight: &Image,
        semantic: &Grid<u8>,
        hint: Option<&Grid<bool>>,
    ) -> Result<Correction> {
        self.net.check_size(diffuse.height, diffuse.width)?;
        let mut region = sunlit_region(sunlight);
        if let Some(h) = hint {
            if (h.height, h.width) != (region.height, region.width) {
                return Err(LearnError::Data(format!(
                    "region hint {}x{} for an image of {}x{}",
                    h.height, h.width, region.height, region.width
                )));
            }
            for (a, b) in region.data.iter_mut().zip(&h.data) {
                *a |= *b;
            }
        }
        let naive = subtract(diffuse, sunlight);
        let delta = if region.count() == 0 {
            None
        } else {
            let x = ambient_input_in(diffuse, sunlight, semantic, &region)?;
            Some(tensor_image(&self.net.infer(&x)?)?)
        };
        Ok(Correction {
            naive,
            delta,
            region,
        })
    }
}

/// The naive estimate `I_diff - I_sunl`, the network's correction of it (`None` when the
/// region is empty) and the re-painted region, from one network call.
pub struct Correction {
    pub naive: Image,
    pub delta: Option<Image>,
    pub region: Grid<bool>,
}

impl Correction {
    /// The ambient image: `naive + delta` inside the region, clamped to `[0, naive]` when
    /// `darken_only`, else to `[0, I_diff]`; the naive estimate outside.
    pub fn apply(&self, diffuse: &Image, darken_only: bool) -> Image {
        let mut out = self.naive.clone();
        let Some(delta) = &self.delta else {
            return out;
        };
        for (k, &inside) in self.region.data.iter().enumerate() {
            if inside {
                for c in 0..3 {
                    let i = 3 * k + c;
                    let top = if darken_only {
                        out.data[i]
                    } else {
                        diffuse.data[i]
                    };
                    out.data[i] = (out.data[i] + delta.data[i]).clamp(0.0, top);
                }
            }
        }
        out
    }

    /// The ambient image: [`Correction::apply`], then the shading-ratio estimate on the
    /// unsaturated sunlit pixels when `ratio` is given. Darken-only bounds the network's
    /// correction, not the ratio: where the predicted sunlight is too strong, the ratio of
    /// the patch to its shaded ring gives a brighter ambient than the naive estimate.
    /// (Bounding the ratio by the naive estimate too loses its gain on the development
    /// splits: 17.67 / 29.17 and 14.99 / 28.26 dB against 18.00 / 29.61 and 14.84 / 28.54.)
    pub fn ambient(
        &self,
        diffuse: &Image,
        sunlight: &Image,
        semantic: &Grid<u8>,
        darken_only: bool,
        ratio: Option<&RatioParams>,
    ) -> Image {
        let mut out = self.apply(diffuse, darken_only);
        if let Some(p) = ratio {
            apply_shading_ratio(&mut out, diffuse, sunlight, semantic, &self.region, p);
        }
        out
    }
}
