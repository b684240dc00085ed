//! Specular removal (paper section 6): a U-Net that turns a panorama and its predicted
//! specular image into the diffuse image. It reads `I - 0.5` and `I_spec` (6 channels) and
//! predicts a correction of the naive subtraction: `I_diff = I - I_spec + net(I, I_spec)`,
//! so a network that has learnt nothing reproduces the naive baseline. At inference the
//! result is clamped to `[0, I]` (a diffuse image is never brighter than the photo).
//! Training ([`crate::train_removal`]) is the paper's adversarial / reconstruction /
//! perceptual / exclusion objective, or supervised on synthetic ground truth, or both.

use crate::components::{stack_tensor, tensor_image};
use crate::error::{LearnError, Result};
use crate::net::{Net, NetSpec};
use candle_core::Tensor;
use pano_core::Image;

/// Input channels of the diffuse network: RGB - 0.5, then the specular image.
pub const INPUTS: usize = 6;

impl NetSpec {
    /// The diffuse network: RGB and predicted specular in, a diffuse correction out.
    pub fn diffuse(channels: Vec<usize>, bottleneck: usize) -> NetSpec {
        let mut s = NetSpec::hdr(channels, bottleneck);
        s.unet.in_channels = INPUTS;
        s
    }
}

/// The network input of a panorama and its specular image, `(1, h, w, 6)`.
pub fn diffuse_input(rgb: &Image, spec: &Image) -> Result<Tensor> {
    if rgb.channels != 3 || spec.channels != 3 {
        return Err(LearnError::Data(
            "the diffuse network needs RGB image and specular".into(),
        ));
    }
    stack_tensor(&[(rgb, -0.5), (spec, 0.0)])
}

/// The diffuse image of a `(n, h, w, 6)` input with autograd: `I - I_spec + net(x)`.
pub fn diffuse_forward(net: &Net, x: &Tensor) -> Result<Tensor> {
    let naive = (x.narrow(3, 0, 3)?.affine(1.0, 0.5)? - x.narrow(3, 3, 3)?)?;
    Ok((naive + net.forward(x)?)?)
}

/// The diffuse network ready for inference.
pub struct DiffuseNet {
    pub net: Net,
}

impl DiffuseNet {
    /// Wraps a loaded network, refusing one that is not a diffuse network.
    pub fn new(net: Net) -> Result<DiffuseNet> {
        let u = &net.spec.unet;
        if u.in_channels != INPUTS || u.out_channels != 3 || net.spec.elevation_input {
            return Err(LearnError::Model(
                "not a diffuse network (RGB + specular -> 3 channels)".into(),
            ));
        }
        Ok(DiffuseNet { net })
    }

    /// The diffuse image of an sRGB panorama given its specular image, in `[0, I]`.
    pub fn remove(&self, rgb: &Image, spec: &Image) -> Result<Image> {
        self.net.check_size(rgb.height, rgb.width)?;
        if (spec.height, spec.width) != (rgb.height, rgb.width) {
            return Err(LearnError::Data(format!(
                "specular {}x{} for an image of {}x{}",
                spec.height, spec.width, rgb.height, rgb.width
            )));
        }
        let x = diffuse_input(rgb, spec)?;
        let delta = tensor_image(&self.net.infer(&x)?)?;
        let data = spec
            .data
            .iter()
            .zip(&delta.data)
            .zip(&rgb.data)
            .map(|((s, d), i)| (i - s + d).clamp(0.0, i.max(0.0)))
            .collect();
        Ok(Image::from_vec(rgb.height, rgb.width, 3, data))
    }
}
