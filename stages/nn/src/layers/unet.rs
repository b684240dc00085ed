//! The configurable panorama U-Net every network of the project is built on.
//!
//! Encoder level `i`: two 3x3 conv blocks to `channels[i]`, then 2x2 max-pool. Bottleneck:
//! two 3x3 conv blocks to `bottleneck`. Decoder level `i` (deepest first): 2x upsample,
//! a 3x3 conv block to `channels[i]`, concatenation `[skip_i, up]`, two 3x3 conv blocks to
//! `channels[i]`. Output: 1x1 convolution to `out_channels` and the output activation.
//! Every 3x3 convolution uses panorama padding unless configured otherwise.

use super::block::ConvBlock;
use super::conv::{Conv2d, Conv2dConfig};
use super::norm::Norm;
use crate::error::{NnError, Result};
use crate::kernels::conv::{PadMode, Padding};
use crate::kernels::Act;
use crate::ops::{
    activation, cat_channels, max_pool2d, upsample_bilinear2x, upsample_nearest, Activation,
};
use candle_core::Tensor;
use candle_nn::VarBuilder;
use serde::{Deserialize, Serialize};

/// How the decoder upsamples.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Upsample {
    Nearest,
    /// Bilinear, wrapping columns under panorama padding.
    Bilinear,
}

/// Architecture of a [`UNet`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct UNetConfig {
    pub in_channels: usize,
    pub out_channels: usize,
    /// Channels of each encoder (and matching decoder) level, shallowest first.
    pub channels: Vec<usize>,
    pub bottleneck: usize,
    pub norm: Norm,
    /// Activation after every hidden convolution (and norm).
    pub act: Activation,
    /// Activation of the output.
    pub out_act: Activation,
    pub padding: Padding,
    pub upsample: Upsample,
}

impl UNetConfig {
    /// The U-Net of the performance issue: 32-64-128-256 with a 256 bottleneck, LeakyReLU
    /// (slope 0.01), no norm, nearest upsampling, linear output; 5.68 M parameters for
    /// 3 -> 3 channels, 60.7 GFLOP per 256x512 image.
    pub fn reference(in_channels: usize, out_channels: usize) -> Self {
        UNetConfig {
            in_channels,
            out_channels,
            channels: vec![32, 64, 128, 256],
            bottleneck: 256,
            norm: Norm::None,
            act: Activation::LeakyRelu(0.01),
            out_act: Activation::Identity,
            padding: Padding::PANORAMA,
            upsample: Upsample::Nearest,
        }
    }

    /// Input sizes must be multiples of this.
    pub fn size_multiple(&self) -> usize {
        1 << self.channels.len()
    }

    /// Every convolution as (cin, cout, k, output pixels) for an `h x w` input.
    pub fn convs(&self, h: usize, w: usize) -> Vec<(usize, usize, usize, usize)> {
        let mut v = Vec::new();
        let mut cin = self.in_channels;
        for (i, &c) in self.channels.iter().enumerate() {
            let px = (h >> i) * (w >> i);
            v.push((cin, c, 3, px));
            v.push((c, c, 3, px));
            cin = c;
        }
        let l = self.channels.len();
        let px = (h >> l) * (w >> l);
        v.push((cin, self.bottleneck, 3, px));
        v.push((self.bottleneck, self.bottleneck, 3, px));
        let mut prev = self.bottleneck;
        for (i, &c) in self.channels.iter().enumerate().rev() {
            let px = (h >> i) * (w >> i);
            v.push((prev, c, 3, px));
            v.push((2 * c, c, 3, px));
            v.push((c, c, 3, px));
            prev = c;
        }
        v.push((prev, self.out_channels, 1, h * w));
        v
    }

    /// Forward FLOPs (2 per multiply-add of the convolutions) of one `h x w` image.
    pub fn forward_flops(&self, h: usize, w: usize) -> u64 {
        self.convs(h, w)
            .iter()
            .map(|&(ci, co, k, px)| 2 * (ci * co * k * k * px) as u64)
            .sum()
    }

    /// Parameter count.
    pub fn num_params(&self) -> usize {
        let norm_params = |c: usize| if self.norm == Norm::None { 0 } else { 2 * c };
        self.convs(64, 64)
            .iter()
            .enumerate()
            .map(|(i, &(ci, co, k, _))| {
                let last = i + 1 == self.convs(64, 64).len();
                ci * co * k * k + co + if last { 0 } else { norm_params(co) }
            })
            .sum()
    }

    fn validate(&self) -> Result<()> {
        if self.in_channels == 0 || self.out_channels == 0 || self.bottleneck == 0 {
            return Err(NnError::Config(format!("zero channels in {self:?}")));
        }
        if self.channels.is_empty() || self.channels.contains(&0) || self.channels.len() > 8 {
            return Err(NnError::Config(format!("U-Net levels {:?}", self.channels)));
        }
        Ok(())
    }
}

struct DecoderLevel {
    up: ConvBlock,
    convs: [ConvBlock; 2],
}

/// The U-Net. Input and output are NHWC `(n, h, w, c)` with `h`, `w` multiples of
/// [`UNetConfig::size_multiple`].
pub struct UNet {
    cfg: UNetConfig,
    enc: Vec<[ConvBlock; 2]>,
    mid: [ConvBlock; 2],
    dec: Vec<DecoderLevel>,
    out: Conv2d,
}

impl UNet {
    /// Creates the parameters under `vb`: `enc{i}.{0,1}`, `mid.{0,1}`, `dec{i}.up`,
    /// `dec{i}.{0,1}` (each with `conv.weight`, `conv.bias`, and `norm.*` with a norm),
    /// and `out.weight`, `out.bias`.
    pub fn new(vb: VarBuilder, cfg: UNetConfig) -> Result<Self> {
        cfg.validate()?;
        let block =
            |vb: VarBuilder, ci, co| ConvBlock::new(vb, ci, co, 3, cfg.padding, cfg.norm, cfg.act);
        let mut enc = Vec::new();
        let mut cin = cfg.in_channels;
        for (i, &c) in cfg.channels.iter().enumerate() {
            let v = vb.pp(format!("enc{i}"));
            enc.push([block(v.pp("0"), cin, c)?, block(v.pp("1"), c, c)?]);
            cin = c;
        }
        let v = vb.pp("mid");
        let mid = [
            block(v.pp("0"), cin, cfg.bottleneck)?,
            block(v.pp("1"), cfg.bottleneck, cfg.bottleneck)?,
        ];
        let mut dec = Vec::new();
        let mut prev = cfg.bottleneck;
        for (i, &c) in cfg.channels.iter().enumerate().rev() {
            let v = vb.pp(format!("dec{i}"));
            dec.push(DecoderLevel {
                up: block(v.pp("up"), prev, c)?,
                convs: [block(v.pp("0"), 2 * c, c)?, block(v.pp("1"), c, c)?],
            });
            prev = c;
        }
        let out = Conv2d::new(
            vb.pp("out"),
            prev,
            cfg.out_channels,
            Conv2dConfig {
                k: 1,
                stride: 1,
                padding: cfg.padding,
                bias: true,
                act: Act::Identity,
            },
        )?;
        Ok(UNet {
            cfg,
            enc,
            mid,
            dec,
            out,
        })
    }

    pub fn config(&self) -> &UNetConfig {
        &self.cfg
    }

    /// Forward pass with autograd (training).
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_t(x, true)
    }

    /// Forward pass without an autograd graph (inference: intermediate tensors are freed
    /// as soon as they are used).
    pub fn infer(&self, x: &Tensor) -> Result<Tensor> {
        self.forward_t(x, false)
    }

    /// Forward pass; `track` selects whether gradients can flow to the parameters.
    pub fn forward_t(&self, x: &Tensor, track: bool) -> Result<Tensor> {
        let (_, h, w, c) = x.dims4()?;
        let m = self.cfg.size_multiple();
        if c != self.cfg.in_channels
            || !h.is_multiple_of(m)
            || !w.is_multiple_of(m)
            || h == 0
            || w == 0
        {
            return Err(NnError::Shape(format!(
                "U-Net input {:?}: expected (n, h, w, {}) with h, w multiples of {m}",
                x.dims(),
                self.cfg.in_channels
            )));
        }
        let mut skips = Vec::with_capacity(self.enc.len());
        let mut cur = x.clone();
        for [a, b] in &self.enc {
            cur = b.forward_t(&a.forward_t(&cur, track)?, track)?;
            let pooled = max_pool2d(&cur, 2, 2)?;
            skips.push(cur);
            cur = pooled;
        }
        cur = self.mid[1].forward_t(&self.mid[0].forward_t(&cur, track)?, track)?;
        for (lvl, skip) in self.dec.iter().zip(skips.iter().rev()) {
            let up = match self.cfg.upsample {
                Upsample::Nearest => upsample_nearest(&cur, 2)?,
                Upsample::Bilinear => {
                    let cols = if self.cfg.padding.cols == PadMode::Circular {
                        PadMode::Circular
                    } else {
                        PadMode::Replicate
                    };
                    upsample_bilinear2x(&cur, cols)?
                }
            };
            let up = lvl.up.forward_t(&up, track)?;
            let joined = cat_channels(&[skip, &up])?;
            cur = lvl.convs[1].forward_t(&lvl.convs[0].forward_t(&joined, track)?, track)?;
        }
        let y = self.out.forward_t(&cur, track)?;
        activation(&y, self.cfg.out_act)
    }
}

impl UNet {
    /// The encoder's feature maps: each level's output before pooling, shallowest first
    /// (for perceptual losses computed with a frozen network: `track = false` detaches the
    /// parameters, the gradient still flows to `x`).
    pub fn encoder_features(&self, x: &Tensor, track: bool) -> Result<Vec<Tensor>> {
        let (_, h, w, c) = x.dims4()?;
        let m = self.cfg.size_multiple();
        if c != self.cfg.in_channels || h == 0 || !h.is_multiple_of(m) || !w.is_multiple_of(m) {
            return Err(NnError::Shape(format!(
                "U-Net input {:?}: expected (n, h, w, {}) with h, w multiples of {m}",
                x.dims(),
                self.cfg.in_channels
            )));
        }
        let mut feats = Vec::with_capacity(self.enc.len());
        let mut cur = x.clone();
        for (k, [a, b]) in self.enc.iter().enumerate() {
            let f = b.forward_t(&a.forward_t(&cur, track)?, track)?;
            if k + 1 < self.enc.len() {
                cur = max_pool2d(&f, 2, 2)?;
            }
            feats.push(f);
        }
        Ok(feats)
    }
}

impl candle_core::Module for UNet {
    fn forward(&self, xs: &Tensor) -> candle_core::Result<Tensor> {
        Ok(UNet::forward(self, xs)?)
    }
}
