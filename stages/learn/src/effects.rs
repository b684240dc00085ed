//! Lighting-effects detection (paper section 5): a U-Net that predicts, from one sRGB
//! panorama, its specular component and its direct-sunlight component, both in the
//! 8-bit sRGB-encoded, additive space of CONVENTIONS (`I = diffuse + spec`,
//! `diffuse = ambient + sunlight`).
//!
//! The network reads RGB (minus 0.5) and the elevation channel of [`crate::data`], and
//! writes six sigmoid channels: specular RGB, then sunlight RGB. At inference the outputs
//! are made physically consistent: `0 <= spec <= I` and `0 <= sunlight <= I - spec`, so
//! `I - spec` and `I - spec - sunlight` are valid images for the removal stages.
//!
//! The network is fully convolutional: it runs at the size it is given, or (see
//! [`EffectsNet::predict_at`]) at a working height, the input area-resized to it and the
//! components area-resized back (area resizing is linear, so the components stay additive).

use crate::data::{input_tensor, pano_elevation};
use crate::error::{LearnError, Result};
use crate::net::{Net, NetSpec};
use candle_core::{Device, Tensor};
use pano_core::{resize, Image};

/// Output channels of the effects network: specular RGB, then sunlight RGB.
pub const OUTPUTS: usize = 6;

/// Initial bias of the output logits: sigmoid(-4) = 0.018, so a fresh network starts
/// from (almost) no lighting effect instead of half the image.
const OUT_BIAS_INIT: f32 = -4.0;

/// The two lighting-effect components of a panorama (sRGB-encoded, additive).
#[derive(Clone, Debug)]
pub struct Effects {
    pub spec: Image,
    pub sunlight: Image,
}

/// The lighting-effects network.
pub struct EffectsNet {
    pub net: Net,
}

impl NetSpec {
    /// The effects network: RGB + elevation in, specular and sunlight (sigmoid) out.
    pub fn effects(channels: Vec<usize>, bottleneck: usize) -> NetSpec {
        let mut s = NetSpec::segmentation(channels, bottleneck);
        s.unet.out_channels = OUTPUTS;
        s.unet.out_act = pano_nn::ops::Activation::Sigmoid;
        s
    }
}

/// Network input of an sRGB panorama: RGB - 0.5 and the elevation channel, `(1, h, w, 4)`.
pub fn effects_input(rgb: &Image) -> Result<Tensor> {
    input_tensor(rgb, Some(&pano_elevation(rgb.height, rgb.width)))
}

impl EffectsNet {
    /// Wraps a loaded network, refusing one that is not an effects network.
    pub fn new(net: Net) -> Result<EffectsNet> {
        let u = &net.spec.unet;
        if u.in_channels != 4 || u.out_channels != OUTPUTS || !net.spec.elevation_input {
            return Err(LearnError::Model(
                "not a lighting-effects network (RGB + elevation -> 6 channels)".into(),
            ));
        }
        Ok(EffectsNet { net })
    }

    /// A freshly initialised network (seeded), its output biased toward no effect.
    pub fn fresh(channels: Vec<usize>, bottleneck: usize, seed: u64) -> Result<EffectsNet> {
        let net = Net::new(NetSpec::effects(channels, bottleneck), seed)?;
        {
            let data = net
                .vm
                .data()
                .lock()
                .map_err(|_| LearnError::Model("poisoned VarMap".into()))?;
            let bias = data
                .get("out.bias")
                .ok_or_else(|| LearnError::Model("U-Net without out.bias".into()))?;
            bias.set(&Tensor::full(OUT_BIAS_INIT, OUTPUTS, &Device::Cpu)?)?;
        }
        EffectsNet::new(net)
    }

    /// Training forward pass on a `(n, h, w, 4)` input: `(spec, sunlight)`, each
    /// `(n, h, w, 3)` in (0, 1), with autograd.
    pub fn forward(&self, x: &Tensor) -> Result<(Tensor, Tensor)> {
        let y = self.net.forward(x)?;
        Ok((y.narrow(3, 0, 3)?, y.narrow(3, 3, 3)?))
    }

    /// The components of an sRGB panorama at its own size.
    pub fn predict(&self, rgb: &Image) -> Result<Effects> {
        self.net.check_size(rgb.height, rgb.width)?;
        let y = self.net.infer(&effects_input(rgb)?)?;
        let y = y.flatten_all()?.to_vec1::<f32>()?;
        let n = rgb.height * rgb.width;
        let (mut spec, mut sun) = (Vec::with_capacity(3 * n), Vec::with_capacity(3 * n));
        for o in y.chunks_exact(OUTPUTS) {
            spec.extend_from_slice(&o[..3]);
            sun.extend_from_slice(&o[3..]);
        }
        let spec = Image::from_vec(rgb.height, rgb.width, 3, spec);
        let sunlight = Image::from_vec(rgb.height, rgb.width, 3, sun);
        Ok(consistent(rgb, spec, sunlight))
    }

    /// The components of an sRGB panorama, computed at working height `height` (the input
    /// area-resized to `height x 2 height`, the components area-resized back to the input's
    /// size); `None` or the input's own height runs at full size.
    pub fn predict_at(&self, rgb: &Image, height: Option<usize>) -> Result<Effects> {
        match height {
            Some(h) if h != rgb.height => {
                let small = resize::resize_area(rgb, h, 2 * h);
                let e = self.predict(&small)?;
                let up = |c: &Image| resize::resize_area(c, rgb.height, rgb.width);
                Ok(consistent(rgb, up(&e.spec), up(&e.sunlight)))
            }
            _ => self.predict(rgb),
        }
    }
}

/// Clamps the components so that `0 <= spec <= I` and `0 <= sunlight <= I - spec`.
pub fn consistent(rgb: &Image, mut spec: Image, mut sunlight: Image) -> Effects {
    for ((i, s), l) in rgb
        .data
        .iter()
        .zip(spec.data.iter_mut())
        .zip(sunlight.data.iter_mut())
    {
        *s = s.clamp(0.0, i.max(0.0));
        *l = l.clamp(0.0, (i - *s).max(0.0));
    }
    Effects { spec, sunlight }
}
