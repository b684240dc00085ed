//! Group normalisation of NHWC tensors (instance norm = one group per channel) with a
//! per-channel affine and an optional fused ReLU/LeakyReLU, as a custom op with the full
//! backward (input, scale and shift).
//!
//! Per-channel sums are accumulated in f32 over chunks of pixels (vectorised along the
//! channels) and combined in f64; normalisation is then one multiply-add per value with
//! per-(image, channel) coefficients.

use super::access::{check_f32, dims4, overwritten, slice, tensor, with_values};
use super::activation::{grad_before_leaky, Activation};
use crate::error::{NnError, Result};
use candle_core::{CpuStorage, CustomOp3, InplaceOp3, Layout, Shape, Tensor};
use rayon::prelude::*;

/// Pixels per parallel chunk.
const PIX: usize = 1024;

struct GroupNorm {
    groups: usize,
    eps: f64,
    /// Identity, ReLU or LeakyReLU applied to the output.
    act: Activation,
}

/// Per-channel sums over the pixels of one image (`hw x c`): (sum of `f(p, v, o)`) for
/// two functions at once, in f64, with `p` the channel's entry of `params` and `o` the
/// value of `other` at the same place (0 without it).
fn channel_sums<P: Copy + Sync>(
    img: &[f32],
    other: Option<&[f32]>,
    params: &[P],
    f: impl Fn(P, f32, f32) -> (f32, f32) + Sync,
) -> (Vec<f64>, Vec<f64>) {
    let c = params.len();
    let zero = || (vec![0.0f64; c], vec![0.0f64; c]);
    let chunks = img.len().div_ceil(PIX * c);
    (0..chunks)
        .into_par_iter()
        .map(|k| {
            let a = &img[k * PIX * c..((k + 1) * PIX * c).min(img.len())];
            let b = other.map(|o| &o[k * PIX * c..((k + 1) * PIX * c).min(o.len())]);
            let (mut s1, mut s2) = (vec![0.0f32; c], vec![0.0f32; c]);
            // Zipped iterators (no index bounds checks) so the channel loop vectorises;
            // the same additions in the same order as an indexed loop.
            let mut add = |px: &[f32], py: Option<&[f32]>| {
                let sums = s1.iter_mut().zip(s2.iter_mut()).zip(params);
                match py {
                    None => {
                        for (((s1, s2), &p), &x) in sums.zip(px) {
                            let (u, v) = f(p, x, 0.0);
                            *s1 += u;
                            *s2 += v;
                        }
                    }
                    Some(py) => {
                        for (((s1, s2), &p), (&x, &y)) in sums.zip(px.iter().zip(py)) {
                            let (u, v) = f(p, x, y);
                            *s1 += u;
                            *s2 += v;
                        }
                    }
                }
            };
            match b {
                None => a.chunks_exact(c).for_each(|px| add(px, None)),
                Some(b) => a
                    .chunks_exact(c)
                    .zip(b.chunks_exact(c))
                    .for_each(|(px, py)| add(px, Some(py))),
            }
            (
                s1.iter().map(|&v| v as f64).collect::<Vec<_>>(),
                s2.iter().map(|&v| v as f64).collect::<Vec<_>>(),
            )
        })
        .reduce(zero, |mut x, y| {
            x.0.iter_mut().zip(&y.0).for_each(|(a, b)| *a += b);
            x.1.iter_mut().zip(&y.1).for_each(|(a, b)| *a += b);
            x
        })
}

/// Per (image, group): mean and 1/std. Values are shifted by one pixel's group mean
/// before squaring so the variance does not cancel when the mean is large.
fn stats(x: &[f32], n: usize, hw: usize, c: usize, g: usize, eps: f64) -> Vec<(f32, f32)> {
    let cg = c / g;
    let m = (hw * cg) as f64;
    let mut out = Vec::with_capacity(n * g);
    for nn in 0..n {
        let img = &x[nn * hw * c..][..hw * c];
        let shift: Vec<f32> = (0..g)
            .map(|gi| img[gi * cg..(gi + 1) * cg].iter().sum::<f32>() / cg as f32)
            .collect();
        let shift_c: Vec<f32> = (0..c).map(|ch| shift[ch / cg]).collect();
        let (s1, s2) = channel_sums(img, None, &shift_c, |sh, v, _| {
            let d = v - sh;
            (d, d * d)
        });
        for (gi, &sh) in shift.iter().enumerate() {
            let r = gi * cg..(gi + 1) * cg;
            let mean_d = s1[r.clone()].iter().sum::<f64>() / m;
            let var = (s2[r].iter().sum::<f64>() / m - mean_d * mean_d).max(0.0);
            out.push((
                (sh as f64 + mean_d) as f32,
                (1.0 / (var + eps).sqrt()) as f32,
            ));
        }
    }
    out
}

fn act_slope(a: Activation) -> Option<f32> {
    match a {
        Activation::Identity => None,
        Activation::Relu => Some(0.0),
        Activation::LeakyRelu(s) => Some(s),
        // Not fusable; group_norm() applies these separately.
        _ => None,
    }
}

impl GroupNorm {
    /// The forward kernel on an `n x hw x c` input: statistics of `src`, then
    /// `act((x - mean) * istd * gamma + beta)` written to `dst` (`src = None`: `dst` holds
    /// the input and is normalised in place).
    #[allow(clippy::too_many_arguments)]
    fn normalise(
        &self,
        (n, hw, c): (usize, usize, usize),
        gamma: &[f32],
        beta: &[f32],
        src: Option<&[f32]>,
        dst: &mut [f32],
    ) {
        let g = self.groups;
        let cg = c / g;
        if dst.is_empty() {
            return;
        }
        let st = stats(src.unwrap_or(&*dst), n, hw, c, g, self.eps);
        // y = (x - mean[n][c]) * a[n][c] + beta[c] (subtracting first keeps precision when
        // the mean is large), per image from three per-channel coefficient rows.
        let mut coef = vec![0.0f32; 3 * n * c];
        for nn in 0..n {
            let row = &mut coef[3 * nn * c..3 * (nn + 1) * c];
            let (mean, rest) = row.split_at_mut(c);
            let (scale, shift) = rest.split_at_mut(c);
            for ch in 0..c {
                let (m, istd) = st[nn * g + ch / cg];
                mean[ch] = m;
                scale[ch] = istd * gamma[ch];
                shift[ch] = beta[ch];
            }
        }
        // Identity as a slope of 1 (`y * 1.0 == y` exactly): one branch-free loop body.
        let slope = act_slope(self.act).unwrap_or(1.0);
        let coef = &coef;
        // Chunks of whole pixels within one image, so each has one coefficient row; `o`
        // from `x`, or from itself in place. Zipped iterators so the channel loop
        // vectorises.
        let run = |nn: usize, o: &mut [f32], x: Option<&[f32]>| {
            let row = &coef[3 * nn * c..3 * (nn + 1) * c];
            let (mean, rest) = row.split_at(c);
            let (scale, shift) = rest.split_at(c);
            // `max(y, slope * y)` equals `y <= 0 ? slope * y : y` bit for bit for slopes
            // in [0, 1] (zeros and NaN included) and, unlike the branch, vectorises.
            let f = |v: f32, m: f32, a: f32, b: f32| {
                let y = (v - m) * a + b;
                y.max(y * slope)
            };
            match x {
                Some(x) => {
                    for (o, xp) in o.chunks_exact_mut(c).zip(x.chunks_exact(c)) {
                        let it = o.iter_mut().zip(xp).zip(mean.iter().zip(scale).zip(shift));
                        for ((o, &v), ((&m, &a), &b)) in it {
                            *o = f(v, m, a, b);
                        }
                    }
                }
                None => {
                    for o in o.chunks_exact_mut(c) {
                        let it = o.iter_mut().zip(mean.iter().zip(scale).zip(shift));
                        for (o, ((&m, &a), &b)) in it {
                            *o = f(*o, m, a, b);
                        }
                    }
                }
            }
        };
        let tasks = dst.par_chunks_mut(hw * c).enumerate().flat_map(|(nn, o)| {
            o.par_chunks_mut(PIX * c)
                .enumerate()
                .map(move |(k, o)| (nn, k, o))
        });
        tasks.for_each(|(nn, k, o)| {
            let x = src.map(|x| &x[nn * hw * c + k * PIX * c..][..o.len()]);
            run(nn, o, x)
        });
    }
}

impl CustomOp3 for GroupNorm {
    fn name(&self) -> &'static str {
        "pano-group-norm"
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
        let (n, h, w, c) = dims4(l1, "group_norm")?;
        let (x, gamma, beta) = (slice(s1, l1)?, slice(s2, l2)?, slice(s3, l3)?);
        let out = overwritten(x.len(), |out| {
            self.normalise((n, h * w, c), gamma, beta, Some(x), out);
            Ok(())
        })?;
        Ok((CpuStorage::F32(out), l1.shape().clone()))
    }

    fn bwd(
        &self,
        x: &Tensor,
        gamma: &Tensor,
        beta: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> candle_core::Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let (n, h, w, c) = dims4(x.layout(), "group_norm")?;
        let (g, hw) = (self.groups, h * w);
        let cg = c / g;
        let m = (hw * cg) as f64;
        let slope = act_slope(self.act);
        let (dx, dgamma, dbeta) = with_values(x, |xv| {
            with_values(gamma, |gm| {
                with_values(grad, |dy_in| {
                    with_values(res, |yv| {
                        // Gradient before the fused activation.
                        let dy_own: Vec<f32>;
                        let dy: &[f32] = match slope {
                            None => dy_in,
                            Some(s) => {
                                let mut v = vec![0.0f32; dy_in.len()];
                                grad_before_leaky(dy_in, yv, s, &mut v);
                                dy_own = v;
                                &dy_own
                            }
                        };
                        let st = stats(xv, n, hw, c, g, self.eps);
                        let mut dgamma = vec![0.0f64; c];
                        let mut dbeta = vec![0.0f64; c];
                        // Per (image, channel): sum dy*xhat and sum dy.
                        let mut s_dyx = vec![0.0f64; n * c];
                        let mut s_dy = vec![0.0f64; n * c];
                        for nn in 0..n {
                            let xs = &xv[nn * hw * c..][..hw * c];
                            let ds = &dy[nn * hw * c..][..hw * c];
                            let stc: Vec<(f32, f32)> =
                                (0..c).map(|ch| st[nn * g + ch / cg]).collect();
                            let (a, b) = channel_sums(xs, Some(ds), &stc, |(mean, istd), xv, d| {
                                (d * (xv - mean) * istd, d)
                            });
                            s_dyx[nn * c..(nn + 1) * c].copy_from_slice(&a);
                            s_dy[nn * c..(nn + 1) * c].copy_from_slice(&b);
                            dgamma.iter_mut().zip(&a).for_each(|(x, y)| *x += y);
                            dbeta.iter_mut().zip(&b).for_each(|(x, y)| *x += y);
                        }
                        // dx = istd * (dxh - mean_g(dxh) - xh * mean_g(dxh * xh)), dxh = dy * gamma.
                        let mut k1 = vec![0.0f32; n * g];
                        let mut k2 = vec![0.0f32; n * g];
                        for nn in 0..n {
                            for gi in 0..g {
                                let r = gi * cg..(gi + 1) * cg;
                                let a: f64 =
                                    r.clone().map(|ch| s_dy[nn * c + ch] * gm[ch] as f64).sum();
                                let b: f64 = r.map(|ch| s_dyx[nn * c + ch] * gm[ch] as f64).sum();
                                k1[nn * g + gi] = (a / m) as f32;
                                k2[nn * g + gi] = (b / m) as f32;
                            }
                        }
                        // Per (image, channel): dx = (x - mean) * p + dy * q + r, i.e.
                        // istd * (dy*gm - k1 - (x - mean)*istd*k2).
                        let mut pqr = vec![(0.0f32, 0.0f32, 0.0f32, 0.0f32); n * c];
                        for nn in 0..n {
                            for ch in 0..c {
                                let gi = nn * g + ch / cg;
                                let (mean, istd) = st[gi];
                                pqr[nn * c + ch] =
                                    (mean, -istd * istd * k2[gi], istd * gm[ch], -istd * k1[gi]);
                            }
                        }
                        let mut dx = vec![0.0f32; xv.len()];
                        dx.par_chunks_mut(PIX * c)
                            .zip(xv.par_chunks(PIX * c).zip(dy.par_chunks(PIX * c)))
                            .enumerate()
                            .for_each(|(k, (o, (xc, dc)))| {
                                for (px, (o, (xp, dp))) in o
                                    .chunks_exact_mut(c)
                                    .zip(xc.chunks_exact(c).zip(dc.chunks_exact(c)))
                                    .enumerate()
                                {
                                    let nn = (k * PIX + px) / hw;
                                    let cf = &pqr[nn * c..(nn + 1) * c];
                                    for (((o, &xv), &dv), &(mean, p, q, r)) in
                                        o.iter_mut().zip(xp).zip(dp).zip(cf)
                                    {
                                        *o = (xv - mean) * p + dv * q + r;
                                    }
                                }
                            });
                        Ok((dx, dgamma, dbeta))
                    })
                })
            })
        })?;
        let to32 = |v: Vec<f64>| v.into_iter().map(|x| x as f32).collect::<Vec<f32>>();
        Ok((
            x.track_op().then(|| tensor(dx, x.dims(), x)).transpose()?,
            gamma
                .track_op()
                .then(|| tensor(to32(dgamma), gamma.dims(), gamma))
                .transpose()?,
            beta.track_op()
                .then(|| tensor(to32(dbeta), beta.dims(), beta))
                .transpose()?,
        ))
    }
}

/// The same op in place, for inference: the conv output it normalises is not kept, so
/// its values are overwritten rather than copied into a new tensor (no graph, no
/// backward).
impl InplaceOp3 for GroupNorm {
    fn name(&self) -> &'static str {
        "pano-group-norm-inplace"
    }

    fn cpu_fwd(
        &self,
        s1: &mut CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> candle_core::Result<()> {
        let (n, h, w, c) = dims4(l1, "group_norm")?;
        let (gamma, beta) = (slice(s2, l2)?, slice(s3, l3)?);
        let Some((a, b)) = l1.contiguous_offsets() else {
            candle_core::bail!("pano-nn ops need contiguous tensors");
        };
        let x = match s1 {
            CpuStorage::F32(v) => &mut v[a..b],
            _ => candle_core::bail!("group_norm: f32 tensors only"),
        };
        self.normalise((n, h * w, c), gamma, beta, None, x);
        Ok(())
    }
}

/// Group normalisation of an NHWC tensor: channels split into `groups` consecutive groups,
/// each normalised over (height, width, its channels) per image, then `* gamma + beta`
/// per channel (`gamma`, `beta` of shape `(c)`).
pub fn group_norm(
    x: &Tensor,
    groups: usize,
    gamma: &Tensor,
    beta: &Tensor,
    eps: f64,
) -> Result<Tensor> {
    group_norm_act(x, groups, gamma, beta, eps, Activation::Identity)
}

/// [`group_norm`] followed by `act`; ReLU and LeakyReLU (slope in [0, 1]) are fused into
/// the op, other activations applied after it.
pub fn group_norm_act(
    x: &Tensor,
    groups: usize,
    gamma: &Tensor,
    beta: &Tensor,
    eps: f64,
    act: Activation,
) -> Result<Tensor> {
    let (op, fused) = group_norm_op(x, groups, gamma, beta, eps, act)?;
    let y = x
        .contiguous()?
        .apply_op3(&gamma.contiguous()?, &beta.contiguous()?, op)?;
    finish_act(y, fused, act)
}

/// [`group_norm_act`] for inference, in place: `x` (a tensor nothing else reads, such as
/// a convolution's fresh output, and that needs no gradient) is overwritten with the
/// result, which is returned. Saves writing the result to a new buffer.
pub fn group_norm_act_in_place(
    x: Tensor,
    groups: usize,
    gamma: &Tensor,
    beta: &Tensor,
    eps: f64,
    act: Activation,
) -> Result<Tensor> {
    let (op, fused) = group_norm_op(&x, groups, gamma, beta, eps, act)?;
    if x.track_op() {
        return Err(NnError::Unsupported(
            "group_norm in place on a tensor that needs a gradient".into(),
        ));
    }
    let x = x.contiguous()?;
    x.inplace_op3(&gamma.contiguous()?, &beta.contiguous()?, &op)?;
    finish_act(x, fused, act)
}

/// The op for `x` after checking the shapes, and whether `act` is fused into it.
fn group_norm_op(
    x: &Tensor,
    groups: usize,
    gamma: &Tensor,
    beta: &Tensor,
    eps: f64,
    act: Activation,
) -> Result<(GroupNorm, bool)> {
    check_f32(x, "group_norm")?;
    let (_, _, _, c) = x.dims4()?;
    if groups == 0 || !c.is_multiple_of(groups) {
        return Err(NnError::Config(format!("{groups} groups for {c} channels")));
    }
    if gamma.dims() != [c] || beta.dims() != [c] {
        return Err(NnError::Shape(format!(
            "group_norm affine {:?} / {:?} for {c} channels",
            gamma.dims(),
            beta.dims()
        )));
    }
    let fused = match act {
        Activation::Relu => true,
        Activation::LeakyRelu(s) => (0.0..=1.0).contains(&s),
        _ => false,
    };
    let op = GroupNorm {
        groups,
        eps,
        act: if fused { act } else { Activation::Identity },
    };
    Ok((op, fused))
}

/// `y`, with `act` applied when it was not fused into the op.
fn finish_act(y: Tensor, fused: bool, act: Activation) -> Result<Tensor> {
    if fused {
        Ok(y)
    } else {
        super::activation::activation(&y, act)
    }
}

/// Instance normalisation: [`group_norm`] with one group per channel.
pub fn instance_norm(x: &Tensor, gamma: &Tensor, beta: &Tensor, eps: f64) -> Result<Tensor> {
    let c = x.dims4()?.3;
    group_norm(x, c, gamma, beta, eps)
}
