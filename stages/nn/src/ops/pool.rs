//! Max-pooling of NHWC tensors with any window `k` and stride `s` (`k >= s`, no padding),
//! as a custom op; the backward routes each gradient to the first maximum of its window.

use super::access::{check_f32, dims4, overwritten, slice, tensor, with_values};
use crate::error::{NnError, Result};
use crate::kernels::scratch::SharedMut;
use candle_core::{CpuStorage, CustomOp1, Layout, Shape, Tensor};
use rayon::prelude::*;

struct MaxPool {
    k: usize,
    s: usize,
}

impl MaxPool {
    fn out_hw(&self, h: usize, w: usize) -> (usize, usize) {
        ((h - self.k) / self.s + 1, (w - self.k) / self.s + 1)
    }
}

impl CustomOp1 for MaxPool {
    fn name(&self) -> &'static str {
        "pano-max-pool2d"
    }

    fn cpu_fwd(&self, st: &CpuStorage, l: &Layout) -> candle_core::Result<(CpuStorage, Shape)> {
        let (n, h, w, c) = dims4(l, "max_pool2d")?;
        let x = slice(st, l)?;
        let (ho, wo) = self.out_hw(h, w);
        let len = n * ho * wo * c;
        if len == 0 {
            return Ok((
                CpuStorage::F32(Vec::new()),
                Shape::from_dims(&[n, ho, wo, c]),
            ));
        }
        let out = overwritten(len, |out| {
            out.par_chunks_mut(wo * c).enumerate().for_each(|(row, o)| {
                let (nn, oh) = (row / ho, row % ho);
                if (self.k, self.s) == (2, 2) {
                    // The U-Net's 2x2 pooling: four zipped rows of pixels (vectorised), the
                    // same comparisons in the same order as the general loop below.
                    let r0 = &x[(nn * h + 2 * oh) * w * c..][..w * c];
                    let r1 = &x[(nn * h + 2 * oh + 1) * w * c..][..w * c];
                    for (ow, o) in o.chunks_exact_mut(c).enumerate() {
                        let (a, b) = (&r0[2 * ow * c..][..2 * c], &r1[2 * ow * c..][..2 * c]);
                        let (a0, a1) = a.split_at(c);
                        let (b0, b1) = b.split_at(c);
                        let taps = a0.iter().zip(a1).zip(b0.iter().zip(b1));
                        for (o, ((&p, &q), (&r, &s))) in o.iter_mut().zip(taps) {
                            let mut m = f32::NEG_INFINITY;
                            for v in [p, q, r, s] {
                                if v > m {
                                    m = v;
                                }
                            }
                            *o = m;
                        }
                    }
                    return;
                }
                for (ow, o) in o.chunks_exact_mut(c).enumerate() {
                    o.fill(f32::NEG_INFINITY);
                    for dy in 0..self.k {
                        for dx in 0..self.k {
                            let iy = oh * self.s + dy;
                            let ix = ow * self.s + dx;
                            let src = &x[((nn * h + iy) * w + ix) * c..][..c];
                            o.iter_mut().zip(src).for_each(|(o, &v)| {
                                if v > *o {
                                    *o = v
                                }
                            });
                        }
                    }
                }
            });
            Ok(())
        })?;
        Ok((CpuStorage::F32(out), Shape::from_dims(&[n, ho, wo, c])))
    }

    fn bwd(
        &self,
        arg: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<Option<Tensor>> {
        let (n, h, w, c) = dims4(arg.layout(), "max_pool2d")?;
        let (ho, wo) = self.out_hw(h, w);
        let (k, s) = (self.k, self.s);
        let mut dx = vec![0.0f32; n * h * w * c];
        let dxp = SharedMut(dx.as_mut_ptr());
        with_values(arg, |x| {
            with_values(grad, |g| {
                // Output row `oh` writes input rows oh*s .. oh*s+k: disjoint when k <= s,
                // otherwise one task per image.
                let units = if k <= s { n * ho } else { n };
                (0..units).into_par_iter().for_each(|u| {
                    let rows = if k <= s { u % ho..u % ho + 1 } else { 0..ho };
                    let nn = if k <= s { u / ho } else { u };
                    for oh in rows {
                        for ow in 0..wo {
                            let gi = ((nn * ho + oh) * wo + ow) * c;
                            for ch in 0..c {
                                let mut best = f32::NEG_INFINITY;
                                let mut at = usize::MAX;
                                for dy in 0..k {
                                    for dxx in 0..k {
                                        let i =
                                            ((nn * h + oh * s + dy) * w + ow * s + dxx) * c + ch;
                                        if x[i] > best || at == usize::MAX {
                                            best = x[i];
                                            at = i;
                                        }
                                    }
                                }
                                // SAFETY: `at` lies in this task's rows of dx (see above).
                                unsafe { *dxp.ptr().add(at) += g[gi + ch] };
                            }
                        }
                    }
                });
                Ok(())
            })
        })?;
        Ok(Some(tensor(dx, arg.dims(), arg)?))
    }
}

/// Max-pooling with a `k x k` window and stride `stride` (`1 <= stride <= k`, no padding):
/// output size `(h - k) / stride + 1`.
pub fn max_pool2d(x: &Tensor, k: usize, stride: usize) -> Result<Tensor> {
    check_f32(x, "max_pool2d")?;
    let (_, h, w, _) = x.dims4()?;
    if stride == 0 || stride > k || k > h || k > w {
        return Err(NnError::Config(format!(
            "max_pool2d window {k} stride {stride} on {h}x{w}"
        )));
    }
    Ok(x.contiguous()?.apply_op1(MaxPool { k, s: stride })?)
}
