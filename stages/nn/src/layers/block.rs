//! Convolution + optional normalisation + activation, fused into the convolution where
//! the activation allows it (no norm, and ReLU/LeakyReLU/identity).

use super::conv::{Conv2d, Conv2dConfig};
use super::norm::{Norm, NormLayer};
use crate::error::Result;
use crate::kernels::conv::Padding;
use crate::kernels::Act;
use crate::ops::{activation, Activation};
use candle_core::Tensor;
use candle_nn::VarBuilder;

/// `act(norm(conv(x)))`.
#[derive(Clone, Debug)]
pub struct ConvBlock {
    conv: Conv2d,
    norm: Option<NormLayer>,
    /// Activation applied after the norm (fused into it where possible), `Identity` when
    /// fused into the conv.
    post: Activation,
}

/// The kernel activation that equals `a`, if there is one.
fn fusable(a: Activation) -> Option<Act> {
    match a {
        Activation::Identity => Some(Act::Identity),
        Activation::Relu => Some(Act::Relu),
        Activation::LeakyRelu(s) if (0.0..=1.0).contains(&s) => Some(Act::LeakyRelu(s)),
        _ => None,
    }
}

impl ConvBlock {
    /// Convolution `cin -> cout` with a `k x k` kernel under `vb.pp("conv")` and the norm
    /// under `vb.pp("norm")`.
    pub fn new(
        vb: VarBuilder,
        cin: usize,
        cout: usize,
        k: usize,
        padding: Padding,
        norm: Norm,
        act: Activation,
    ) -> Result<Self> {
        let norm_layer = NormLayer::new(vb.pp("norm"), norm, cout)?;
        let fused = if norm_layer.is_none() {
            fusable(act)
        } else {
            None
        };
        let cfg = Conv2dConfig {
            k,
            stride: 1,
            padding,
            bias: true,
            act: fused.unwrap_or(Act::Identity),
        };
        let conv = Conv2d::new(vb.pp("conv"), cin, cout, cfg)?;
        let post = if fused.is_some() {
            Activation::Identity
        } else {
            act
        };
        Ok(ConvBlock {
            conv,
            norm: norm_layer,
            post,
        })
    }

    /// Applies the block; `track = false` for inference without an autograd graph.
    pub fn forward_t(&self, x: &Tensor, track: bool) -> Result<Tensor> {
        let y = self.conv.forward_t(x, track)?;
        match &self.norm {
            // Without a gradient to any input (inference) nothing else reads the conv
            // output: normalise it in place.
            Some(n) if !y.track_op() => n.infer_act_in_place(y, self.post),
            Some(n) => n.forward_act(&y, track, self.post),
            None => activation(&y, self.post),
        }
    }

    pub fn conv(&self) -> &Conv2d {
        &self.conv
    }
}
