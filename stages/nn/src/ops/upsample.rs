//! Upsampling of NHWC tensors as custom ops with backward: nearest by an integer factor,
//! and bilinear 2x (`align_corners = false`) whose columns either wrap (panorama) or
//! clamp; rows always clamp.

use super::access::{check_f32, dims4, overwritten, slice, tensor, with_values};
use crate::error::{NnError, Result};
use crate::kernels::conv::PadMode;
use candle_core::{CpuStorage, CustomOp1, Layout, Shape, Tensor};
use rayon::prelude::*;

struct Nearest(usize);

impl CustomOp1 for Nearest {
    fn name(&self) -> &'static str {
        "pano-upsample-nearest"
    }

    fn cpu_fwd(&self, st: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let (n, h, w, c) = dims4(l, "upsample_nearest")?;
        let f = self.0;
        let x = slice(st, l)?;
        let out = overwritten(n * h * f * w * f * c, |out| {
            out.par_chunks_mut(w * f * c)
                .enumerate()
                .for_each(|(row, o)| {
                    let (nn, oy) = (row / (h * f), row % (h * f));
                    let src = &x[(nn * h + oy / f) * w * c..][..w * c];
                    for (ox, o) in o.chunks_exact_mut(c).enumerate() {
                        o.copy_from_slice(&src[(ox / f) * c..][..c]);
                    }
                });
            Ok(())
        })?;
        Ok((
            CpuStorage::F32(out),
            Shape::from_dims(&[n, h * f, w * f, c]),
        ))
    }

    fn bwd(
        &self,
        arg: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        let (n, h, w, c) = dims4(arg.layout(), "upsample_nearest")?;
        let f = self.0;
        let mut dx = vec![0.0f32; n * h * w * c];
        with_values(grad, |g| {
            dx.par_chunks_mut(w * c).enumerate().for_each(|(row, d)| {
                let (nn, y) = (row / h, row % h);
                for a in 0..f {
                    let src = &g[(nn * h * f + y * f + a) * w * f * c..][..w * f * c];
                    for (x, d) in d.chunks_exact_mut(c).enumerate() {
                        for b in 0..f {
                            let s = &src[(x * f + b) * c..][..c];
                            d.iter_mut().zip(s).for_each(|(d, v)| *d += v);
                        }
                    }
                }
            });
            Ok(())
        })?;
        Ok(Some(tensor(dx, arg.dims(), arg)?))
    }
}

/// Nearest-neighbour upsampling by an integer `factor`.
pub fn upsample_nearest(x: &Tensor, factor: usize) -> Result<Tensor> {
    check_f32(x, "upsample_nearest")?;
    if factor == 0 {
        return Err(NnError::Config("upsample factor 0".into()));
    }
    x.dims4()?;
    Ok(x.contiguous()?.apply_op1(Nearest(factor))?)
}

/// The two source taps `(index, weight)` of each output index of a 2x bilinear resample
/// of an axis of length `n` (`align_corners = false`).
fn taps_2x(n: usize, mode: PadMode) -> Vec<[(usize, f32); 2]> {
    let src = |i: isize| mode.map(i, n).unwrap_or(0);
    (0..2 * n)
        .map(|o| {
            let i = (o / 2) as isize;
            let other = if o % 2 == 0 { i - 1 } else { i + 1 };
            [(src(i), 0.75), (src(other), 0.25)]
        })
        .collect()
}

/// For each input index, the outputs that read it and with which weight.
fn transpose(taps: &[[(usize, f32); 2]], n: usize) -> Vec<Vec<(usize, f32)>> {
    let mut t = vec![Vec::new(); n];
    for (o, tp) in taps.iter().enumerate() {
        for &(i, wt) in tp {
            t[i].push((o, wt));
        }
    }
    t
}

struct Bilinear2x(PadMode);

impl CustomOp1 for Bilinear2x {
    fn name(&self) -> &'static str {
        "pano-upsample-bilinear2x"
    }

    fn cpu_fwd(&self, st: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let (n, h, w, c) = dims4(l, "upsample_bilinear2x")?;
        let x = slice(st, l)?;
        let ty = taps_2x(h, PadMode::Replicate);
        let tx = taps_2x(w, self.0);
        let out = overwritten(n * 4 * h * w * c, |out| {
            out.par_chunks_mut(2 * w * c)
                .enumerate()
                .for_each(|(row, o)| {
                    let (nn, oy) = (row / (2 * h), row % (2 * h));
                    for (ox, o) in o.chunks_exact_mut(c).enumerate() {
                        o.fill(0.0);
                        for &(iy, wy) in &ty[oy] {
                            for &(ix, wx) in &tx[ox] {
                                let wt = wy * wx;
                                let s = &x[((nn * h + iy) * w + ix) * c..][..c];
                                o.iter_mut().zip(s).for_each(|(o, &v)| *o += wt * v);
                            }
                        }
                    }
                });
            Ok(())
        })?;
        Ok((
            CpuStorage::F32(out),
            Shape::from_dims(&[n, 2 * h, 2 * w, c]),
        ))
    }

    fn bwd(
        &self,
        arg: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        let (n, h, w, c) = dims4(arg.layout(), "upsample_bilinear2x")?;
        let ty = transpose(&taps_2x(h, PadMode::Replicate), h);
        let tx = transpose(&taps_2x(w, self.0), w);
        let mut dx = vec![0.0f32; n * h * w * c];
        with_values(grad, |g| {
            dx.par_chunks_mut(w * c).enumerate().for_each(|(row, d)| {
                let (nn, iy) = (row / h, row % h);
                for (ix, d) in d.chunks_exact_mut(c).enumerate() {
                    for &(oy, wy) in &ty[iy] {
                        for &(ox, wx) in &tx[ix] {
                            let wt = wy * wx;
                            let s = &g[((nn * 2 * h + oy) * 2 * w + ox) * c..][..c];
                            d.iter_mut().zip(s).for_each(|(d, &v)| *d += wt * v);
                        }
                    }
                }
            });
            Ok(())
        })?;
        Ok(Some(tensor(dx, arg.dims(), arg)?))
    }
}

/// Bilinear 2x upsampling (`align_corners = false`); columns wrap with
/// [`PadMode::Circular`] (panoramas) and clamp otherwise, rows clamp.
pub fn upsample_bilinear2x(x: &Tensor, cols: PadMode) -> Result<Tensor> {
    check_f32(x, "upsample_bilinear2x")?;
    x.dims4()?;
    let mode = match cols {
        PadMode::Circular => PadMode::Circular,
        _ => PadMode::Replicate,
    };
    Ok(x.contiguous()?.apply_op1(Bilinear2x(mode))?)
}
