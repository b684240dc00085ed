//! Normalisation layers (group, instance, or none) with a learnt per-channel affine
//! (`weight` = scale, `bias` = shift, as PyTorch names them).

use crate::error::Result;
use crate::ops::{group_norm_act, group_norm_act_in_place, Activation};
use candle_core::Tensor;
use candle_nn::{Init, VarBuilder};
use serde::{Deserialize, Serialize};

/// Which normalisation follows each convolution.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Norm {
    None,
    /// Group norm with this many groups.
    Group(usize),
    /// Instance norm (one group per channel).
    Instance,
}

/// A normalisation layer for `channels` channels.
#[derive(Clone, Debug)]
pub struct NormLayer {
    groups: usize,
    gamma: Tensor,
    beta: Tensor,
    eps: f64,
}

impl NormLayer {
    /// `None` for [`Norm::None`].
    pub fn new(vb: VarBuilder, norm: Norm, channels: usize) -> Result<Option<Self>> {
        let groups = match norm {
            Norm::None => return Ok(None),
            Norm::Group(g) => g,
            Norm::Instance => channels,
        };
        if groups == 0 || !channels.is_multiple_of(groups) {
            return Err(crate::NnError::Config(format!(
                "{groups} norm groups for {channels} channels"
            )));
        }
        let gamma = vb.get_with_hints(channels, "weight", Init::Const(1.0))?;
        let beta = vb.get_with_hints(channels, "bias", Init::Const(0.0))?;
        Ok(Some(NormLayer {
            groups,
            gamma,
            beta,
            eps: 1e-5,
        }))
    }

    /// Applies the layer; `track = false` detaches the affine parameters.
    pub fn forward_t(&self, x: &Tensor, track: bool) -> Result<Tensor> {
        self.forward_act(x, track, Activation::Identity)
    }

    /// Applies the layer followed by `act` (ReLU/LeakyReLU fused into the op).
    pub fn forward_act(&self, x: &Tensor, track: bool, act: Activation) -> Result<Tensor> {
        let (g, b) = if track {
            (self.gamma.clone(), self.beta.clone())
        } else {
            (self.gamma.detach(), self.beta.detach())
        };
        group_norm_act(x, self.groups, &g, &b, self.eps, act)
    }

    /// Inference: the layer and `act` applied in place over `x` (see
    /// [`group_norm_act_in_place`]).
    pub fn infer_act_in_place(&self, x: Tensor, act: Activation) -> Result<Tensor> {
        group_norm_act_in_place(x, self.groups, &self.gamma, &self.beta, self.eps, act)
    }
}
