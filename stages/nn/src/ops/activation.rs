//! Element-wise activations (ReLU, LeakyReLU, sigmoid, tanh) as candle custom ops with a
//! backward pass computed from the output, parallel over chunks.

use super::access::{check_f32, overwritten, slice, tensor, with_values};
use crate::error::Result;
use candle_core::{CpuStorage, CustomOp1, Layout, Shape, Tensor};
use rayon::prelude::*;

const CHUNK: usize = 1 << 14;

/// An activation function.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum Activation {
    Identity,
    Relu,
    /// `x` for `x > 0`, `slope * x` otherwise (`slope > 0`).
    LeakyRelu(f32),
    Sigmoid,
    Tanh,
}

impl Activation {
    #[inline]
    fn f(self, x: f32) -> f32 {
        match self {
            Activation::Identity => x,
            Activation::Relu => x.max(0.0),
            Activation::LeakyRelu(s) => {
                if x > 0.0 {
                    x
                } else {
                    s * x
                }
            }
            Activation::Sigmoid => 1.0 / (1.0 + (-x).exp()),
            Activation::Tanh => x.tanh(),
        }
    }

    /// Derivative expressed through the output `y`.
    #[inline]
    fn df(self, y: f32) -> f32 {
        match self {
            Activation::Identity => 1.0,
            Activation::Relu => (y > 0.0) as u8 as f32,
            Activation::LeakyRelu(s) => {
                if y > 0.0 {
                    1.0
                } else {
                    s
                }
            }
            Activation::Sigmoid => y * (1.0 - y),
            Activation::Tanh => 1.0 - y * y,
        }
    }
}

/// The gradient before a ReLU (`slope = 0`) or LeakyReLU with output `y`: `dy` where
/// `y > 0`, `dy * slope` elsewhere, into `out`; parallel over chunks.
pub(crate) fn grad_before_leaky(dy: &[f32], y: &[f32], slope: f32, out: &mut [f32]) {
    out.par_chunks_mut(CHUNK)
        .zip(dy.par_chunks(CHUNK).zip(y.par_chunks(CHUNK)))
        .for_each(|(o, (d, y))| {
            for ((o, &d), &y) in o.iter_mut().zip(d).zip(y) {
                *o = if y > 0.0 { d } else { d * slope };
            }
        });
}

struct ActOp(Activation);

impl CustomOp1 for ActOp {
    fn name(&self) -> &'static str {
        "pano-activation"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let x = slice(s, l)?;
        let a = self.0;
        let out = overwritten(x.len(), |out| {
            out.par_chunks_mut(CHUNK)
                .zip(x.par_chunks(CHUNK))
                .for_each(|(o, x)| o.iter_mut().zip(x).for_each(|(o, &x)| *o = a.f(x)));
            Ok(())
        })?;
        Ok((CpuStorage::F32(out), l.shape().clone()))
    }

    fn bwd(
        &self,
        arg: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        let a = self.0;
        let dx = with_values(grad, |g| {
            with_values(res, |y| {
                let mut out = vec![0.0f32; g.len()];
                out.par_chunks_mut(CHUNK)
                    .zip(g.par_chunks(CHUNK).zip(y.par_chunks(CHUNK)))
                    .for_each(|(o, (g, y))| {
                        for ((o, &g), &y) in o.iter_mut().zip(g).zip(y) {
                            *o = g * a.df(y);
                        }
                    });
                Ok(out)
            })
        })?;
        Ok(Some(tensor(dx, arg.dims(), arg)?))
    }
}

/// Applies `a` element-wise (any shape).
pub fn activation(x: &Tensor, a: Activation) -> Result<Tensor> {
    if a == Activation::Identity {
        return Ok(x.clone());
    }
    check_f32(x, "activation")?;
    Ok(x.contiguous()?.apply_op1(ActOp(a))?)
}

/// `max(x, 0)`.
pub fn relu(x: &Tensor) -> Result<Tensor> {
    activation(x, Activation::Relu)
}

/// `x` where positive, `slope * x` elsewhere.
pub fn leaky_relu(x: &Tensor, slope: f32) -> Result<Tensor> {
    activation(x, Activation::LeakyRelu(slope))
}

/// `1 / (1 + exp(-x))`.
pub fn sigmoid(x: &Tensor) -> Result<Tensor> {
    activation(x, Activation::Sigmoid)
}

/// Hyperbolic tangent.
pub fn tanh(x: &Tensor) -> Result<Tensor> {
    activation(x, Activation::Tanh)
}
