//! Convolution as a candle custom op: `act(conv(pad(x), w) + b)` on NHWC input with OIHW
//! weights, and its backward (input, weight and bias gradients) on the fast drivers, in
//! fp32 or in mixed bf16 precision ([`crate::precision`]).

use super::access::{check_f32, dims4, overwritten, slice, tensor, with_values};
use super::activation::grad_before_leaky;
use crate::error::{NnError, Result};
use crate::kernels::conv::{ConvShape, Padding};
use crate::kernels::conv_bf16 as conv;
use crate::kernels::scratch::Scratch;
use crate::kernels::Act;
use crate::precision::{self, Precision};
use candle_core::{CpuStorage, CustomOp2, CustomOp3, Layout, Shape, Tensor};

/// The convolution op; apply it with [`conv2d`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Conv2dOp {
    pub stride: usize,
    pub padding: Padding,
    /// Activation fused into the output (ReLU or LeakyReLU, or none).
    pub act: Act,
    /// Precision of the forward and backward passes.
    pub precision: Precision,
}

/// `act(conv2d(x, w) + b)` with `x` NHWC `(n, h, w, cin)`, `w` OIHW `(cout, cin, k, k)`
/// (odd `k`, padded by `k / 2` with `padding`), `b` `(cout)`; the result is
/// `(n, ho, wo, cout)`. Runs at the calling thread's [`precision::current`] precision
/// (forward and backward).
pub fn conv2d(
    x: &Tensor,
    w: &Tensor,
    b: Option<&Tensor>,
    stride: usize,
    padding: Padding,
    act: Act,
) -> Result<Tensor> {
    check_f32(x, "conv2d input")?;
    check_f32(w, "conv2d weight")?;
    let op = Conv2dOp {
        stride,
        padding,
        act,
        precision: precision::current(),
    };
    let (x, w) = (x.contiguous()?, w.contiguous()?);
    // Validate here so shape errors are typed rather than strings from inside candle.
    op.shape(x.layout(), w.layout())
        .map_err(|e| NnError::Shape(e.to_string()))?;
    match b {
        Some(b) => {
            check_f32(b, "conv2d bias")?;
            if b.dims() != [w.dim(0)?] {
                return Err(NnError::Shape(format!(
                    "conv2d bias {:?} for {} output channels",
                    b.dims(),
                    w.dim(0)?
                )));
            }
            Ok(x.apply_op3_arc(&w, &b.contiguous()?, std::sync::Arc::new(Box::new(op)))?)
        }
        None => Ok(x.apply_op2_arc(&w, std::sync::Arc::new(Box::new(op)))?),
    }
}

impl Conv2dOp {
    fn shape(&self, xl: &Layout, wl: &Layout) -> candle_core::Result<ConvShape> {
        let (n, h, w, cin) = dims4(xl, "conv2d input")?;
        let (cout, wcin, kh, kw) = match wl.shape().dims() {
            &[a, b, c, d] => (a, b, c, d),
            d => candle_core::bail!("conv2d weight: expected (out, in, k, k), got {d:?}"),
        };
        if wcin != cin || kh != kw {
            candle_core::bail!("conv2d weight {:?} for input {:?}", wl.shape(), xl.shape());
        }
        let s = ConvShape {
            n,
            h,
            w,
            cin,
            cout,
            k: kh,
            stride: self.stride,
        };
        s.validate()?;
        Ok(s)
    }

    fn fwd(
        &self,
        x: (&CpuStorage, &Layout),
        w: (&CpuStorage, &Layout),
        b: Option<(&CpuStorage, &Layout)>,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let s = self.shape(x.1, w.1)?;
        let xs = slice(x.0, x.1)?;
        let ws = slice(w.0, w.1)?;
        let bs = match b {
            Some((st, l)) => Some(slice(st, l)?),
            None => None,
        };
        // Every output value is written by the driver.
        let out = overwritten(s.out_len(), |out| {
            Ok(conv::forward(
                self.precision.path(),
                xs,
                &s,
                self.padding,
                ws,
                bs,
                self.act,
                out,
            )?)
        })?;
        Ok((
            CpuStorage::F32(out),
            Shape::from_dims(&[s.n, s.ho(), s.wo(), s.cout]),
        ))
    }

    /// (dx if `x` needs one, dw, db if there is a bias).
    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        has_bias: bool,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Tensor, Option<Tensor>)> {
        let s = self.shape(x.layout(), w.layout())?;
        let isa = self.precision.path();
        with_values(grad, |g| {
            // Gradient of the pre-activation output (the incoming gradient itself without
            // an activation), in a pooled buffer.
            let mut own = None;
            let slope = match self.act {
                Act::Identity => None,
                Act::Relu => Some(0.0),
                Act::LeakyRelu(sl) => Some(sl),
            };
            let gpre: &[f32] = match slope {
                None => g,
                Some(slope) => {
                    let mut out = Scratch::take(g.len());
                    with_values(res, |r| {
                        grad_before_leaky(g, r, slope, &mut out);
                        Ok(())
                    })?;
                    &own.insert(out)[..]
                }
            };
            let dx = if x.track_op() {
                let mut dx = vec![0.0f32; s.in_len()];
                with_values(w, |wv| {
                    Ok(conv::input_grad(isa, gpre, &s, self.padding, wv, &mut dx)?)
                })?;
                Some(tensor(dx, x.dims(), x)?)
            } else {
                None
            };
            let mut dw = vec![0.0f32; s.weight_len()];
            let mut db = has_bias.then(|| vec![0.0f32; s.cout]);
            with_values(x, |xv| {
                Ok(conv::weight_grad(
                    isa,
                    xv,
                    &s,
                    self.padding,
                    gpre,
                    &mut dw,
                    db.as_deref_mut(),
                )?)
            })?;
            let dw = tensor(dw, w.dims(), w)?;
            let db = match db {
                Some(v) => Some(tensor(v, &[s.cout], w)?),
                None => None,
            };
            Ok((dx, dw, db))
        })
    }
}

impl CustomOp2 for Conv2dOp {
    fn name(&self) -> &'static str {
        "pano-conv2d"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        self.fwd((s1, l1), (s2, l2), None)
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let (dx, dw, _) = Conv2dOp::bwd(self, x, w, false, res, grad)?;
        Ok((dx, Some(dw)))
    }
}

impl CustomOp3 for Conv2dOp {
    fn name(&self) -> &'static str {
        "pano-conv2d-bias"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        self.fwd((s1, l1), (s2, l2), Some((s3, l3)))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _b: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (dx, dw, db) = Conv2dOp::bwd(self, x, w, true, res, grad)?;
        Ok((dx, Some(dw), db))
    }
}
