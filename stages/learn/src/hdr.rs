//! HDR estimation from one LDR panorama: a U-Net predicts the HDR-LDR residue in log
//! space, `I_res = ln(1 + I_hdr - I_ldr)` (linear light, 1 = the camera's clip level), so
//! `I_hdr = I_ldr + exp(I_res) - 1`. Training pairs come from tone-mapping HDR panoramas:
//! the synthetic renders (`rgb.png` with `image_hdr.exr`) and rotated / mirrored / cropped,
//! re-exposed copies of the real HDRs. The loss is an L2 on the residue that weighs
//! saturated pixels (where the residue lives) more.

use crate::augment::{roll_flip_image, src_col};
use crate::data::{batch, input_tensor, resize_srgb, tonemap_ldr, Scene};
use crate::error::{LearnError, Result};
use crate::loss::weighted_l2;
use crate::net::Net;
use candle_core::{Device, Tensor};
use pano_core::{color, resize, Image};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// An LDR / HDR training pair at one size.
#[derive(Clone, Debug)]
pub struct HdrPair {
    /// sRGB floats.
    pub ldr: Image,
    /// Linear HDR.
    pub hdr: Image,
}

/// HDR training parameters.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct HdrParams {
    pub batch: usize,
    /// Training size (rows; columns = 2 x rows).
    pub height: usize,
    /// Probability that a sample comes from the real HDRs (when there are any).
    pub real_fraction: f64,
    /// Extra loss weight of pixels whose LDR is saturated.
    pub saturated_weight: f32,
}

/// An sRGB pixel counts as saturated (clipped by the camera) when a channel reaches this.
pub const SATURATED: f32 = 0.98;

/// Whether an sRGB pixel is saturated (see [`SATURATED`]).
pub fn is_saturated(px: &[f32]) -> bool {
    px.iter().copied().fold(0.0f32, f32::max) >= SATURATED
}

/// The residue target `ln(1 + max(hdr - ldr_linear, 0))`, per channel.
pub fn residue(ldr: &Image, hdr: &Image) -> Image {
    let data = ldr
        .data
        .iter()
        .zip(&hdr.data)
        .map(|(&l, &h)| (1.0 + (h - color::srgb_to_linear(l)).max(0.0)).ln())
        .collect();
    Image::from_vec(ldr.height, ldr.width, ldr.channels, data)
}

/// A network for HDR estimation.
pub struct HdrEstimator {
    pub net: Net,
}

impl HdrEstimator {
    pub fn new(net: Net) -> Result<HdrEstimator> {
        let u = &net.spec.unet;
        if u.in_channels != 3 || u.out_channels != 3 || net.spec.elevation_input {
            return Err(LearnError::Model(
                "not an HDR network (3 -> 3 channels)".into(),
            ));
        }
        Ok(HdrEstimator { net })
    }

    /// The estimated linear HDR panorama of an sRGB panorama.
    pub fn estimate(&self, ldr: &Image) -> Result<Image> {
        self.net.check_size(ldr.height, ldr.width)?;
        // input_tensor refuses anything but RGB.
        let res = self.net.infer(&input_tensor(ldr, None)?)?;
        let res = res.flatten_all()?.to_vec1::<f32>()?;
        let data = ldr
            .data
            .iter()
            .zip(&res)
            .map(|(&l, &r)| color::srgb_to_linear(l) + r.max(0.0).exp() - 1.0)
            .collect();
        Ok(Image::from_vec(ldr.height, ldr.width, 3, data))
    }
}

/// Pairs of the synthetic scenes (which must carry their HDR), resized to `height`.
pub fn synthetic_pairs(scenes: &[Scene], height: usize) -> Result<Vec<HdrPair>> {
    scenes
        .iter()
        .map(|s| {
            let hdr = s
                .hdr
                .as_ref()
                .ok_or_else(|| LearnError::Data(format!("scene {} has no HDR loaded", s.id)))?;
            if s.rgb.height == height {
                Ok(HdrPair {
                    ldr: s.rgb.clone(),
                    hdr: hdr.clone(),
                })
            } else {
                Ok(HdrPair {
                    ldr: resize_srgb(&s.rgb, height, 2 * height),
                    hdr: resize::resize_area(hdr, height, 2 * height),
                })
            }
        })
        .collect()
}

/// A random augmented pair from a real HDR (normalised so that exposure 1 is the decode
/// stage's): random rotation and mirror, a random crop of 50-100% of the height (2:1),
/// a random exposure in [1/2, 2], tone-mapped to 8-bit sRGB.
pub fn real_pair(hdr: &Image, height: usize, rng: &mut impl Rng) -> HdrPair {
    let w = hdr.width;
    let (shift, flip) = (rng.random_range(0..w), rng.random_bool(0.5));
    let frac = rng.random_range(0.5f32..=1.0);
    let ch = ((hdr.height as f32 * frac) as usize).clamp(1, hdr.height);
    let cw = (2 * ch).min(w);
    let top = rng.random_range(0..=hdr.height - ch);
    let left = rng.random_range(0..=w - cw);
    let mut c = Image::new(ch, cw, 3);
    for i in 0..ch {
        for j in 0..cw {
            // The crop of the rotated / mirrored panorama, read in place.
            let a = hdr.index(top + i, src_col(left + j, w, shift, flip));
            let b = c.index(i, j);
            c.data[b..b + 3].copy_from_slice(&hdr.data[a..a + 3]);
        }
    }
    let exposure = 2f32.powf(rng.random_range(-1.0f32..1.0));
    let hdr = resize::resize_area(&c, height, 2 * height).map(|v| v * exposure);
    HdrPair {
        ldr: tonemap_ldr(&hdr),
        hdr,
    }
}

/// One HDR training step's loss.
pub fn hdr_loss(
    net: &Net,
    synthetic: &[HdrPair],
    real: &[Image],
    p: &HdrParams,
    rng: &mut impl Rng,
) -> Result<Tensor> {
    if synthetic.is_empty() && real.is_empty() {
        return Err(LearnError::Data("no HDR training data".into()));
    }
    let mut xs = Vec::with_capacity(p.batch);
    let mut targets = Vec::new();
    let mut weights = Vec::new();
    for _ in 0..p.batch {
        let use_real =
            !real.is_empty() && (synthetic.is_empty() || rng.random_bool(p.real_fraction));
        let drawn;
        let pair = if use_real {
            drawn = real_pair(&real[rng.random_range(0..real.len())], p.height, rng);
            &drawn
        } else {
            &synthetic[rng.random_range(0..synthetic.len())]
        };
        let shift = rng.random_range(0..pair.ldr.width);
        let flip = rng.random_bool(0.5);
        let ldr = roll_flip_image(&pair.ldr, shift, flip);
        let hdr = roll_flip_image(&pair.hdr, shift, flip);
        let res = residue(&ldr, &hdr);
        for px in ldr.data.chunks_exact(3) {
            let wv = 1.0
                + if is_saturated(px) {
                    p.saturated_weight
                } else {
                    0.0
                };
            weights.extend([wv; 3]);
        }
        targets.extend(res.data);
        xs.push(input_tensor(&ldr, None)?);
    }
    let x = batch(&xs)?;
    let pred = net.forward(&x)?;
    let dims = pred.dims().to_vec();
    let t = Tensor::from_vec(targets, dims.clone(), &Device::Cpu)?;
    let w = Tensor::from_vec(weights, dims, &Device::Cpu)?;
    weighted_l2(&pred, &t, &w)
}
