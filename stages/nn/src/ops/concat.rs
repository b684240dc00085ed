//! Concatenation of NHWC tensors along the channel axis (the U-Net skip connections), as
//! a custom op whose backward splits the gradient, parallel over pixel rows.

use super::access::{check_f32, dims4, overwritten, slice, tensor, with_values};
use crate::error::{NnError, Result};
use candle_core::{CpuStorage, CustomOp2, Layout, Shape, Tensor};
use rayon::prelude::*;

struct Cat2;

impl CustomOp2 for Cat2 {
    fn name(&self) -> &'static str {
        "pano-cat-channels"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> candle_core::Result<(CpuStorage, Shape)> {
        let (n, h, w, ca) = dims4(l1, "cat")?;
        let (_, _, _, cb) = dims4(l2, "cat")?;
        let (a, b) = (slice(s1, l1)?, slice(s2, l2)?);
        let c = ca + cb;
        let out = overwritten(n * h * w * c, |out| {
            out.par_chunks_mut(w * c)
                .zip(a.par_chunks(w * ca).zip(b.par_chunks(w * cb)))
                .for_each(|(o, (a, b))| {
                    for ((o, a), b) in o
                        .chunks_exact_mut(c)
                        .zip(a.chunks_exact(ca))
                        .zip(b.chunks_exact(cb))
                    {
                        o[..ca].copy_from_slice(a);
                        o[ca..].copy_from_slice(b);
                    }
                });
            Ok(())
        })?;
        Ok((CpuStorage::F32(out), Shape::from_dims(&[n, h, w, c])))
    }

    fn bwd(
        &self,
        a: &Tensor,
        b: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>)> {
        let (n, h, w, ca) = dims4(a.layout(), "cat")?;
        let cb = b.dim(3)?;
        let c = ca + cb;
        let (ga, gb) = with_values(grad, |g| {
            let mut ga = vec![0.0f32; n * h * w * ca];
            let mut gb = vec![0.0f32; n * h * w * cb];
            ga.par_chunks_mut(w * ca)
                .zip(gb.par_chunks_mut(w * cb).zip(g.par_chunks(w * c)))
                .for_each(|(ga, (gb, g))| {
                    for ((g, ga), gb) in g
                        .chunks_exact(c)
                        .zip(ga.chunks_exact_mut(ca))
                        .zip(gb.chunks_exact_mut(cb))
                    {
                        ga.copy_from_slice(&g[..ca]);
                        gb.copy_from_slice(&g[ca..]);
                    }
                });
            Ok((ga, gb))
        })?;
        Ok((
            a.track_op().then(|| tensor(ga, a.dims(), a)).transpose()?,
            b.track_op().then(|| tensor(gb, b.dims(), b)).transpose()?,
        ))
    }
}

/// Concatenates NHWC tensors of equal batch and size along the channels.
pub fn cat_channels(xs: &[&Tensor]) -> Result<Tensor> {
    let (first, rest) = xs
        .split_first()
        .ok_or_else(|| NnError::Shape("cat_channels of no tensors".into()))?;
    let mut acc = (*first).clone();
    for x in rest {
        check_f32(x, "cat")?;
        let (da, db) = (acc.dims(), x.dims());
        if da.len() != 4 || db.len() != 4 || da[..3] != db[..3] {
            return Err(NnError::Shape(format!("cat_channels of {da:?} and {db:?}")));
        }
        acc = acc.contiguous()?.apply_op2(&x.contiguous()?, Cat2)?;
    }
    Ok(acc)
}
