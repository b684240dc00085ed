//! 2D convolution on NHWC slices: forward (fused bias + activation), input gradient and
//! weight gradient, all as register-blocked GEMMs on the micro-kernels.
//!
//! - forward: the input is padded once (panorama padding: circular columns, replicate
//!   rows, or zeros); each tile of output pixels of one row is `sum over taps` of
//!   `A_tap (pixels x Cin, read in place) * W_tap (Cin x Cout)`.
//! - input gradient: `dY (pixels x Cout) * W_tap^T (Cout x Cin)` accumulated straight into
//!   the padded input gradient (a GEMM with the transposed weights, col2im without the
//!   column buffer); row chunks run in two phases so no two threads touch the same rows,
//!   then the padding is folded back (the exact adjoint of the padding).
//! - weight gradient: `Xpad_tap^T (Cin x pixels) * dY (pixels x Cout)` with the pixel rows
//!   as reduction segments, per thread over L2-sized row blocks, then summed.
//!
//! Weights are OIHW (`[Cout][Cin][k][k]`, as PyTorch and candle store them).

use super::microkernel::{self, Act, Isa, TileArgs};
use super::scratch::{Scratch, SharedMut};
use super::threads;
use super::winograd::{self, WinoShape};
use crate::error::{NnError, Result};
use rayon::prelude::*;

/// How a border is extended.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum PadMode {
    /// Zeros outside.
    Zero,
    /// The edge value repeated.
    Replicate,
    /// Wrap around (the panorama's columns).
    Circular,
}

impl PadMode {
    /// The source index of (possibly out-of-range) coordinate `i` of an axis of length `n`;
    /// `None` where the padding is zero.
    #[inline]
    pub fn map(self, i: isize, n: usize) -> Option<usize> {
        let ni = n as isize;
        if (0..ni).contains(&i) {
            return Some(i as usize);
        }
        match self {
            PadMode::Zero => None,
            PadMode::Replicate => Some(i.clamp(0, ni - 1) as usize),
            PadMode::Circular => Some(i.rem_euclid(ni) as usize),
        }
    }
}

/// Padding of the rows (height) and the columns (width).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Padding {
    pub rows: PadMode,
    pub cols: PadMode,
}

impl Padding {
    /// The panorama padding of CONVENTIONS.md: columns wrap, rows repeat the edge.
    pub const PANORAMA: Padding = Padding {
        rows: PadMode::Replicate,
        cols: PadMode::Circular,
    };
    /// Zero padding (what candle's and PyTorch's `conv2d` do).
    pub const ZERO: Padding = Padding {
        rows: PadMode::Zero,
        cols: PadMode::Zero,
    };
}

/// Geometry of one convolution: NHWC input `n x h x w x cin`, a square odd kernel `k`
/// padded by `k / 2` on each side, `stride`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConvShape {
    pub n: usize,
    pub h: usize,
    pub w: usize,
    pub cin: usize,
    pub cout: usize,
    pub k: usize,
    pub stride: usize,
}

impl ConvShape {
    /// Padding on each side.
    pub fn pad(&self) -> usize {
        self.k / 2
    }
    /// Padded height.
    pub fn hp(&self) -> usize {
        self.h + 2 * self.pad()
    }
    /// Padded width.
    pub fn wp(&self) -> usize {
        self.w + 2 * self.pad()
    }
    /// Output height.
    pub fn ho(&self) -> usize {
        (self.hp() - self.k) / self.stride + 1
    }
    /// Output width.
    pub fn wo(&self) -> usize {
        (self.wp() - self.k) / self.stride + 1
    }
    /// Values of the input.
    pub fn in_len(&self) -> usize {
        self.n * self.h * self.w * self.cin
    }
    /// Values of the output.
    pub fn out_len(&self) -> usize {
        self.n * self.ho() * self.wo() * self.cout
    }
    /// Values of the OIHW weight.
    pub fn weight_len(&self) -> usize {
        self.cout * self.cin * self.k * self.k
    }
    /// Multiply-adds of the forward pass.
    pub fn macs(&self) -> u64 {
        (self.out_len() * self.cin * self.k * self.k) as u64
    }

    /// Checks that the geometry is one the drivers support.
    pub fn validate(&self) -> Result<()> {
        if self.n == 0 || self.h == 0 || self.w == 0 || self.cin == 0 || self.cout == 0 {
            return Err(NnError::Shape(format!("empty convolution {self:?}")));
        }
        if self.k.is_multiple_of(2) || self.k > 7 {
            return Err(NnError::Unsupported(format!(
                "kernel size {} (odd sizes 1..=7 only)",
                self.k
            )));
        }
        if self.stride == 0 || self.stride > 4 {
            return Err(NnError::Unsupported(format!("stride {}", self.stride)));
        }
        if self.pad() > self.h || self.pad() > self.w {
            return Err(NnError::Shape(format!(
                "image {}x{} smaller than the padding {}",
                self.h,
                self.w,
                self.pad()
            )));
        }
        Ok(())
    }
}

fn check_len(what: &str, got: usize, want: usize) -> Result<()> {
    if got != want {
        return Err(NnError::Shape(format!(
            "{what}: {got} values, expected {want}"
        )));
    }
    Ok(())
}

/// Pads `x` into `xp` (`n x hp x wp x cin`).
pub fn pad_input(x: &[f32], s: &ConvShape, pad: Padding, xp: &mut [f32]) {
    let (hp, wp) = (s.hp(), s.wp());
    pad_images(
        x,
        (s.n, s.h, s.w, s.cin),
        s.pad(),
        pad,
        hp,
        wp,
        &mut xp[..s.n * hp * wp * s.cin],
    );
}

/// The source column of each of the `wp2` columns of an image of width `w` padded by `p`
/// with `mode` (`None`: zero, also beyond the padded width `w + 2p`).
pub(super) fn col_sources(mode: PadMode, p: usize, w: usize, wp2: usize) -> Vec<Option<usize>> {
    (0..wp2)
        .map(|c| {
            if c < w + 2 * p {
                mode.map(c as isize - p as isize, w)
            } else {
                None
            }
        })
        .collect()
}

/// Pads the NHWC images `x` (`n x h x w x c`) by `p` on each side with `pad` into `xp` of
/// `n x hp2 x wp2 x c` (`hp2 >= h + 2p`, `wp2 >= w + 2p`; zeros beyond the padded image).
pub(super) fn pad_images(
    x: &[f32],
    (n, h, w, c): (usize, usize, usize, usize),
    p: usize,
    pad: Padding,
    hp2: usize,
    wp2: usize,
    xp: &mut [f32],
) {
    let col_src = col_sources(pad.cols, p, w, wp2);
    let inner = p..(p + w).min(wp2);
    xp[..n * hp2 * wp2 * c]
        .par_chunks_mut(wp2 * c)
        .enumerate()
        .for_each(|(row, dst)| {
            let (nn, r) = (row / hp2, row % hp2);
            let sr = if r < h + 2 * p {
                pad.rows.map(r as isize - p as isize, h)
            } else {
                None
            };
            match sr {
                None => dst.fill(0.0),
                Some(sr) => {
                    let src = &x[(nn * h + sr) * w * c..][..w * c];
                    let len = inner.len() * c;
                    dst[inner.start * c..inner.end * c].copy_from_slice(&src[..len]);
                    for (cc, cs) in col_src.iter().enumerate() {
                        if inner.contains(&cc) {
                            continue;
                        }
                        let d = &mut dst[cc * c..(cc + 1) * c];
                        match cs {
                            Some(sc) => d.copy_from_slice(&src[sc * c..(sc + 1) * c]),
                            None => d.fill(0.0),
                        }
                    }
                }
            }
        });
}

/// The padded input, borrowed when there is no padding.
enum Padded<'a> {
    Borrowed(&'a [f32]),
    Owned(Scratch),
}

impl Padded<'_> {
    fn as_slice(&self) -> &[f32] {
        match self {
            Padded::Borrowed(s) => s,
            Padded::Owned(s) => s,
        }
    }
}

fn padded<'a>(x: &'a [f32], s: &ConvShape, pad: Padding) -> Padded<'a> {
    if s.pad() == 0 {
        Padded::Borrowed(x)
    } else {
        let mut xp = Scratch::take(s.n * s.hp() * s.wp() * s.cin);
        pad_input(x, s, pad, &mut xp);
        Padded::Owned(xp)
    }
}

/// Tap offsets (in values) of a `k x k` kernel in an image with rows of `wp` pixels of `c`.
fn tap_offsets(k: usize, wp: usize, c: usize) -> Vec<isize> {
    (0..k * k)
        .map(|t| (((t / k) * wp + t % k) * c) as isize)
        .collect()
}

/// `a + b` element-wise, in `a` (the reduction of per-thread accumulators).
pub(super) fn add_vecs<T: Copy + std::ops::AddAssign>(mut a: Vec<T>, b: Vec<T>) -> Vec<T> {
    a.iter_mut().zip(&b).for_each(|(x, &y)| *x += y);
    a
}

/// Splits `total` items into about `parts` contiguous chunks of at least `min` items.
pub(super) fn chunk_len(total: usize, parts: usize, min: usize) -> usize {
    total.div_ceil(parts.max(1)).max(min).max(1)
}

/// The weight-gradient reduction over output rows: `rows` split into blocks of about
/// 1 MiB of operands (`row_bytes` per row) and enough of them to feed every thread; each
/// thread folds its blocks into its own `acc_len` accumulator with `f(acc, r0, r1)`, and
/// the accumulators are summed.
pub(super) fn fold_row_blocks(
    rows: usize,
    row_bytes: usize,
    acc_len: usize,
    f: impl Fn(&mut [f32], usize, usize) + Sync,
) -> Vec<f32> {
    let brows = ((1 << 20) / row_bytes.max(1)).clamp(1, rows.div_ceil(2 * threads()).max(1));
    (0..rows.div_ceil(brows))
        .into_par_iter()
        .fold(
            || vec![0.0f32; acc_len],
            |mut acc, blk| {
                f(&mut acc, blk * brows, ((blk + 1) * brows).min(rows));
                acc
            },
        )
        .reduce_with(add_vecs)
        .unwrap_or_else(|| vec![0.0; acc_len])
}

/// GEMM B panels `[panel][tap][row][nr]` of a weight with `kk` taps, `rows` reduction
/// rows and `cols` columns (`value(tap, row, col)`), zero beyond `cols`.
fn pack_panels(
    kk: usize,
    rows: usize,
    cols: usize,
    nr: usize,
    value: impl Fn(usize, usize, usize) -> f32 + Sync,
) -> Scratch {
    let mut pack = Scratch::take(cols.div_ceil(nr) * kk * rows * nr);
    pack.par_chunks_mut(kk * rows * nr)
        .enumerate()
        .for_each(|(panel, dst)| {
            for tap in 0..kk {
                for r in 0..rows {
                    let row = &mut dst[(tap * rows + r) * nr..][..nr];
                    for (j, v) in row.iter_mut().enumerate() {
                        let col = panel * nr + j;
                        *v = if col < cols { value(tap, r, col) } else { 0.0 };
                    }
                }
            }
        });
    pack
}

pub(super) fn check_forward(
    s: &ConvShape,
    x: &[f32],
    w: &[f32],
    bias: Option<&[f32]>,
    out: &[f32],
) -> Result<()> {
    s.validate()?;
    check_len("conv input", x.len(), s.in_len())?;
    check_len("conv weight", w.len(), s.weight_len())?;
    check_len("conv output", out.len(), s.out_len())?;
    if let Some(b) = bias {
        check_len("conv bias", b.len(), s.cout)?;
    }
    Ok(())
}

pub(super) fn check_input_grad(s: &ConvShape, dy: &[f32], w: &[f32], dx: &[f32]) -> Result<()> {
    s.validate()?;
    check_len("conv output gradient", dy.len(), s.out_len())?;
    check_len("conv weight", w.len(), s.weight_len())?;
    check_len("conv input gradient", dx.len(), s.in_len())
}

pub(super) fn check_weight_grad(s: &ConvShape, x: &[f32], dy: &[f32], dw: &[f32]) -> Result<()> {
    s.validate()?;
    check_len("conv input", x.len(), s.in_len())?;
    check_len("conv output gradient", dy.len(), s.out_len())?;
    check_len("conv weight gradient", dw.len(), s.weight_len())
}

/// The Winograd geometry of `s` where the forward and weight gradient take that path
/// (stride-1 3x3 layers that [`winograd::suits`]).
fn winograd_shape(s: &ConvShape) -> Option<WinoShape> {
    if s.k != 3 || s.stride != 1 || !winograd::suits(s.cin, s.cout, s.n * s.ho() * s.wo()) {
        return None;
    }
    Some(WinoShape {
        n: s.n,
        h: s.h,
        w: s.w,
        cin: s.cin,
        cout: s.cout,
        pad: 1,
    })
}

/// Forward convolution: `out = act(conv(pad(x), w) + bias)`, `out` is `n x ho x wo x cout`.
/// Stride-1 3x3 layers with enough channels take the Winograd path, the rest the direct
/// one.
#[allow(clippy::too_many_arguments)]
pub fn forward(
    isa: Isa,
    x: &[f32],
    s: &ConvShape,
    pad: Padding,
    w: &[f32],
    bias: Option<&[f32]>,
    act: Act,
    out: &mut [f32],
) -> Result<()> {
    check_forward(s, x, w, bias, out)?;
    if let Some(ws) = winograd_shape(s) {
        let u = winograd::pack_weights(isa, w, s.cin, s.cout, false);
        winograd::conv3x3(isa, x, &ws, pad, &u, bias, act, out);
        return Ok(());
    }
    forward_direct(isa, x, s, pad, w, bias, act, out)
}

/// [`forward`] on the direct (implicit-GEMM) path only.
#[allow(clippy::too_many_arguments)]
pub fn forward_direct(
    isa: Isa,
    x: &[f32],
    s: &ConvShape,
    pad: Padding,
    w: &[f32],
    bias: Option<&[f32]>,
    act: Act,
    out: &mut [f32],
) -> Result<()> {
    check_forward(s, x, w, bias, out)?;
    let (hp, wp, ho, wo, kk) = (s.hp(), s.wp(), s.ho(), s.wo(), s.k * s.k);
    let (mr, nr) = (isa.mr(), isa.nr());
    let npanel = s.cout.div_ceil(nr);
    let xp = padded(x, s, pad);
    let xp = xp.as_slice();

    // Weights packed as [panel][tap][cin][nr], zero beyond cout.
    let wpack = pack_panels(kk, s.cin, s.cout, nr, |tap, ci, co| {
        w[(co * s.cin + ci) * kk + tap]
    });
    let mut bpack = Scratch::zeroed(npanel * nr);
    if let Some(b) = bias {
        bpack[..s.cout].copy_from_slice(b);
    }
    let seg = tap_offsets(s.k, wp, s.cin);
    let rows = s.n * ho;
    let crows = chunk_len(rows, threads() * 4, 1);
    let outp = SharedMut(out.as_mut_ptr());
    let (wpack, bpack) = (&wpack[..], &bpack[..]);
    (0..rows.div_ceil(crows)).into_par_iter().for_each(|chunk| {
        let (r0, r1) = (chunk * crows, ((chunk + 1) * crows).min(rows));
        for panel in 0..npanel {
            let ncols = nr.min(s.cout - panel * nr);
            for r in r0..r1 {
                let (nn, oh) = (r / ho, r % ho);
                let mut ow = 0;
                while ow < wo {
                    let m = mr.min(wo - ow);
                    let t = TileArgs {
                        k: s.cin,
                        nseg: kk,
                        seg_a: seg.as_ptr(),
                        a: xp[((nn * hp + oh * s.stride) * wp + ow * s.stride) * s.cin..].as_ptr(),
                        rsa: s.stride * s.cin,
                        csa: 1,
                        b: wpack[panel * kk * s.cin * nr..].as_ptr(),
                        ldb: nr,
                        // SAFETY (all pointer arithmetic below): in bounds of `out`, whose
                        // length was checked; this tile is written by this task only.
                        c: unsafe { outp.ptr().add((r * wo + ow) * s.cout + panel * nr) },
                        ldc: s.cout,
                        mr: m,
                        ncols,
                        accumulate: false,
                        bias: if bias.is_some() {
                            bpack[panel * nr..].as_ptr()
                        } else {
                            std::ptr::null()
                        },
                        act,
                    };
                    // SAFETY: A rows lie inside the padded input (tile within one output
                    // row, taps within the padding), B panels hold kk*cin rows of nr.
                    unsafe { microkernel::run(isa, &t) };
                    ow += m;
                }
            }
        }
    });
    Ok(())
}

/// Input gradient of [`forward`] (before the activation: `dy` is the gradient of the
/// pre-activation output). Writes `dx` (`n x h x w x cin`).
pub fn input_grad(
    isa: Isa,
    dy: &[f32],
    s: &ConvShape,
    pad: Padding,
    w: &[f32],
    dx: &mut [f32],
) -> Result<()> {
    check_input_grad(s, dy, w, dx)?;
    if s.k == 3 && s.stride == 1 && winograd::suits(s.cout, s.cin, s.n * s.h * s.w) {
        // dXpad = full correlation of dY (zero-padded by 2) with the flipped kernel,
        // input and output channels swapped; then fold the padding back.
        let u = winograd::pack_weights(isa, w, s.cin, s.cout, true);
        let ws = WinoShape {
            n: s.n,
            h: s.ho(),
            w: s.wo(),
            cin: s.cout,
            cout: s.cin,
            pad: 2,
        };
        let mut dxp = Scratch::take(s.n * s.hp() * s.wp() * s.cin);
        winograd::conv3x3(
            isa,
            dy,
            &ws,
            Padding::ZERO,
            &u,
            None,
            Act::Identity,
            &mut dxp,
        );
        fold_padding(&dxp, s, pad, dx);
        return Ok(());
    }
    input_grad_direct(isa, dy, s, pad, w, dx)
}

/// [`input_grad`] on the direct (transposed-weight GEMM) path only.
pub fn input_grad_direct(
    isa: Isa,
    dy: &[f32],
    s: &ConvShape,
    pad: Padding,
    w: &[f32],
    dx: &mut [f32],
) -> Result<()> {
    check_input_grad(s, dy, w, dx)?;
    let (hp, wp, ho, wo, kk, st) = (s.hp(), s.wp(), s.ho(), s.wo(), s.k * s.k, s.stride);
    let (mr, nr) = (isa.mr(), isa.nr());
    let npanel = s.cin.div_ceil(nr);

    // Transposed weights packed as [cin panel][tap][cout][nr], zero beyond cin.
    let wt = pack_panels(kk, s.cout, s.cin, nr, |tap, co, ci| {
        w[(co * s.cin + ci) * kk + tap]
    });

    let direct = s.pad() == 0;
    let mut dxp_own = if direct {
        dx.fill(0.0);
        None
    } else {
        Some(Scratch::zeroed(s.n * hp * wp * s.cin))
    };
    let dxp: &mut [f32] = match dxp_own.as_mut() {
        Some(b) => b,
        None => dx,
    };
    // Output rows [r0, r1) write padded rows [r0*st, (r1-1)*st + k): chunks two apart
    // are disjoint when they hold at least k/st - 1 rows.
    let min_rows = s.k.div_ceil(st).saturating_sub(1).max(1);
    let crows = chunk_len(ho, (threads() * 4).div_ceil(s.n), min_rows);
    let per_image = ho.div_ceil(crows);
    let zero = [0isize];
    let dxpp = SharedMut(dxp.as_mut_ptr());
    let wt = &wt[..];
    for phase in 0..2 {
        let jobs: Vec<(usize, usize)> = (0..s.n)
            .flat_map(|nn| (0..per_image).map(move |c| (nn, c)))
            .filter(|&(_, c)| c % 2 == phase)
            .collect();
        jobs.into_par_iter().for_each(|(nn, c)| {
            for oh in (c * crows)..((c + 1) * crows).min(ho) {
                let mut ow = 0;
                while ow < wo {
                    let m = mr.min(wo - ow);
                    let a = dy[((nn * ho + oh) * wo + ow) * s.cout..].as_ptr();
                    for panel in 0..npanel {
                        let ncols = nr.min(s.cin - panel * nr);
                        for tap in 0..kk {
                            let (ky, kx) = (tap / s.k, tap % s.k);
                            let off =
                                ((nn * hp + oh * st + ky) * wp + ow * st + kx) * s.cin + panel * nr;
                            let t = TileArgs {
                                k: s.cout,
                                nseg: 1,
                                seg_a: zero.as_ptr(),
                                a,
                                rsa: s.cout,
                                csa: 1,
                                b: wt[(panel * kk + tap) * s.cout * nr..].as_ptr(),
                                ldb: nr,
                                // SAFETY: inside the padded gradient; rows of this chunk
                                // are written by this task only during this phase.
                                c: unsafe { dxpp.ptr().add(off) },
                                ldc: st * s.cin,
                                mr: m,
                                ncols,
                                accumulate: true,
                                bias: std::ptr::null(),
                                act: Act::Identity,
                            };
                            // SAFETY: A is m rows of cout inside dy, B rows of nr values.
                            unsafe { microkernel::run(isa, &t) };
                        }
                    }
                    ow += m;
                }
            }
        });
    }
    if let Some(dxp) = dxp_own {
        fold_padding(&dxp, s, pad, dx);
    }
    Ok(())
}

/// Adds every padded position's gradient into the input position it was copied from.
pub(super) fn fold_padding(dxp: &[f32], s: &ConvShape, pad: Padding, dx: &mut [f32]) {
    let (p, hp, wp, cin) = (s.pad(), s.hp(), s.wp(), s.cin);
    let col_src = col_sources(pad.cols, p, s.w, wp);
    let mut rows_of: Vec<Vec<usize>> = vec![Vec::new(); s.h];
    for r in 0..hp {
        if let Some(sr) = pad.rows.map(r as isize - p as isize, s.h) {
            rows_of[sr].push(r);
        }
    }
    dx.par_chunks_mut(s.w * cin)
        .enumerate()
        .for_each(|(row, dst)| {
            let (nn, h) = (row / s.h, row % s.h);
            let interior = |r: usize| &dxp[((nn * hp + r) * wp + p) * cin..][..s.w * cin];
            let mut first = true;
            for &r in &rows_of[h] {
                if first {
                    dst.copy_from_slice(interior(r));
                    first = false;
                } else {
                    dst.iter_mut().zip(interior(r)).for_each(|(d, v)| *d += v);
                }
                for (c, cs) in col_src.iter().enumerate() {
                    if c >= p && c < p + s.w {
                        continue;
                    }
                    if let Some(sc) = cs {
                        let src = &dxp[((nn * hp + r) * wp + c) * cin..][..cin];
                        dst[sc * cin..(sc + 1) * cin]
                            .iter_mut()
                            .zip(src)
                            .for_each(|(d, v)| *d += v);
                    }
                }
            }
            if first {
                dst.fill(0.0);
            }
        });
}

/// Weight (OIHW) and bias gradients of [`forward`], `dy` being the gradient of the
/// pre-activation output.
pub fn weight_grad(
    isa: Isa,
    x: &[f32],
    s: &ConvShape,
    pad: Padding,
    dy: &[f32],
    dw: &mut [f32],
    db: Option<&mut [f32]>,
) -> Result<()> {
    check_weight_grad(s, x, dy, dw)?;
    if let Some(ws) = winograd_shape(s) {
        winograd::weight_grad(isa, x, &ws, pad, dy, dw);
        if let Some(db) = db {
            bias_grad(dy, s, db)?;
        }
        return Ok(());
    }
    weight_grad_direct(isa, x, s, pad, dy, dw, db)
}

/// [`weight_grad`] on the direct (GEMM over pixel rows) path only.
pub fn weight_grad_direct(
    isa: Isa,
    x: &[f32],
    s: &ConvShape,
    pad: Padding,
    dy: &[f32],
    dw: &mut [f32],
    db: Option<&mut [f32]>,
) -> Result<()> {
    check_weight_grad(s, x, dy, dw)?;
    let (hp, wp, ho, wo, kk, st) = (s.hp(), s.wp(), s.ho(), s.wo(), s.k * s.k, s.stride);
    let (mr, nr) = (isa.mr(), isa.nr());
    let npanel = s.cout.div_ceil(nr);
    let cpad = npanel * nr;
    let xp = padded(x, s, pad);
    let xp = xp.as_slice();
    // B rows must be readable for nr values: pad dY's channels when cout is ragged.
    let dy_own;
    let (dyb, ldy): (&[f32], usize) = if s.cout.is_multiple_of(nr) {
        (dy, s.cout)
    } else {
        let mut b = Scratch::zeroed(s.n * ho * wo * cpad);
        b.par_chunks_mut(cpad)
            .zip(dy.par_chunks(s.cout))
            .for_each(|(d, src)| d[..s.cout].copy_from_slice(src));
        dy_own = b;
        (&dy_own[..], cpad)
    };
    let rows = s.n * ho;
    let seg: Vec<isize> = (0..rows)
        .map(|r| (((r / ho) * hp + (r % ho) * st) * wp * s.cin) as isize)
        .collect();
    let taps = tap_offsets(s.k, wp, s.cin);
    let acc_len = kk * s.cin * cpad;
    let total = fold_row_blocks(
        rows,
        4 * (wo * ldy + wp * s.cin * st),
        acc_len,
        |acc, r0, r1| {
            for (tap, &toff) in taps.iter().enumerate() {
                let mut ci0 = 0;
                while ci0 < s.cin {
                    let m = mr.min(s.cin - ci0);
                    for panel in 0..npanel {
                        let t = TileArgs {
                            k: wo,
                            nseg: r1 - r0,
                            seg_a: seg[r0..].as_ptr(),
                            a: xp[toff as usize + ci0..].as_ptr(),
                            rsa: 1,
                            csa: st * s.cin,
                            b: dyb[r0 * wo * ldy + panel * nr..].as_ptr(),
                            ldb: ldy,
                            c: acc[(tap * s.cin + ci0) * cpad + panel * nr..].as_mut_ptr(),
                            ldc: cpad,
                            mr: m,
                            ncols: nr,
                            accumulate: true,
                            bias: std::ptr::null(),
                            act: Act::Identity,
                        };
                        // SAFETY: A = channels ci0..ci0+m of padded pixels inside xp,
                        // B = rows of dY (nr readable values each), C inside acc.
                        unsafe { microkernel::run(isa, &t) };
                    }
                    ci0 += m;
                }
            }
        },
    );
    dw.par_chunks_mut(s.cin * kk)
        .enumerate()
        .for_each(|(co, dst)| {
            for ci in 0..s.cin {
                for tap in 0..kk {
                    dst[ci * kk + tap] = total[(tap * s.cin + ci) * cpad + co];
                }
            }
        });
    if let Some(db) = db {
        bias_grad(dy, s, db)?;
    }
    Ok(())
}

/// Bias gradient: the sum of `dy` over pixels, per output channel.
pub(super) fn bias_grad(dy: &[f32], s: &ConvShape, db: &mut [f32]) -> Result<()> {
    check_len("conv bias gradient", db.len(), s.cout)?;
    let sums = dy
        .par_chunks(s.cout * s.wo().max(1) * 8)
        .fold(
            || vec![0.0f64; s.cout],
            |mut acc, chunk| {
                for px in chunk.chunks_exact(s.cout) {
                    acc.iter_mut().zip(px).for_each(|(a, &v)| *a += v as f64);
                }
                acc
            },
        )
        .reduce_with(add_vecs)
        .unwrap_or_else(|| vec![0.0; s.cout]);
    db.iter_mut().zip(&sums).for_each(|(d, &v)| *d = v as f32);
    Ok(())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Direct f64 convolution with the same padding semantics.
    fn naive_forward(x: &[f32], s: &ConvShape, pad: Padding, w: &[f32], b: &[f32]) -> Vec<f64> {
        let (ho, wo, p) = (s.ho(), s.wo(), s.pad() as isize);
        let mut out = vec![0.0f64; s.out_len()];
        for n in 0..s.n {
            for oh in 0..ho {
                for ow in 0..wo {
                    for co in 0..s.cout {
                        let mut acc = b[co] as f64;
                        for ky in 0..s.k {
                            for kx in 0..s.k {
                                let iy = (oh * s.stride + ky) as isize - p;
                                let ix = (ow * s.stride + kx) as isize - p;
                                let (Some(sy), Some(sx)) =
                                    (pad.rows.map(iy, s.h), pad.cols.map(ix, s.w))
                                else {
                                    continue;
                                };
                                for ci in 0..s.cin {
                                    acc += x[((n * s.h + sy) * s.w + sx) * s.cin + ci] as f64
                                        * w[((co * s.cin + ci) * s.k + ky) * s.k + kx] as f64;
                                }
                            }
                        }
                        out[((n * ho + oh) * wo + ow) * s.cout + co] = acc;
                    }
                }
            }
        }
        out
    }

    /// Deterministic values in [-1, 1) (the same generator as `tests/common`).
    pub(crate) fn rand_vec(len: usize, seed: u64) -> Vec<f32> {
        let mut st = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (0..len)
            .map(|_| {
                st = st
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((st >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
            })
            .collect()
    }

    /// Norm-wise relative error `max|a - b| / max|b|`.
    pub(crate) fn rel_err(a: &[f32], b: &[f32]) -> f32 {
        let scale = b.iter().fold(0.0f32, |m, v| m.max(v.abs()));
        a.iter()
            .zip(b)
            .fold(0.0f32, |m, (x, y)| m.max((x - y).abs()))
            / scale
    }

    /// A geometry of the test tables.
    pub(crate) fn shape(
        (n, h, w, cin, cout, k, stride): (usize, usize, usize, usize, usize, usize, usize),
    ) -> ConvShape {
        ConvShape {
            n,
            h,
            w,
            cin,
            cout,
            k,
            stride,
        }
    }

    /// Random operands of `s`: input, weight, bias and output gradient, from `seed`.
    pub(crate) fn operands(s: &ConvShape, seed: u64) -> [Vec<f32>; 4] {
        [
            rand_vec(s.in_len(), seed),
            rand_vec(s.weight_len(), seed + 1),
            rand_vec(s.cout, seed + 2),
            rand_vec(s.out_len(), seed + 3),
        ]
    }

    /// The test geometries: few and many channels (below and above the bf16 driver's
    /// fp32 fallback), whole and ragged 32-pixel blocks, stride 2, 1x1 and 5x5, every
    /// padding.
    pub(crate) fn shapes() -> Vec<(ConvShape, Padding)> {
        let rep_zero = Padding {
            rows: PadMode::Replicate,
            cols: PadMode::Zero,
        };
        [
            ((2, 5, 9, 3, 5, 3, 1), Padding::PANORAMA),
            ((1, 6, 17, 20, 37, 3, 1), Padding::ZERO),
            ((2, 5, 11, 16, 18, 3, 1), Padding::PANORAMA),
            ((2, 7, 10, 5, 33, 3, 2), Padding::PANORAMA),
            ((1, 4, 6, 17, 3, 1, 1), Padding::PANORAMA),
            ((1, 3, 4, 2, 2, 5, 1), rep_zero),
            ((2, 6, 40, 32, 48, 3, 1), Padding::PANORAMA),
            ((1, 7, 37, 20, 37, 3, 1), Padding::ZERO),
            ((2, 8, 34, 24, 16, 3, 2), Padding::PANORAMA),
            ((1, 7, 11, 5, 33, 3, 2), Padding::ZERO),
            ((1, 4, 35, 48, 7, 1, 1), Padding::PANORAMA),
            ((2, 6, 12, 17, 20, 1, 2), Padding::PANORAMA),
            ((1, 5, 8, 16, 16, 5, 1), rep_zero),
        ]
        .into_iter()
        .map(|(g, p)| (shape(g), p))
        .collect()
    }

    /// Multiply-adds of the entry-by-entry gradient checks below (one direct convolution
    /// per checked entry): they run where this stays small.
    fn exact_check_macs(s: &ConvShape) -> u64 {
        s.macs() * (s.in_len() / 7 + s.weight_len() / 5) as u64
    }

    /// Forward, input and weight gradient against the direct definitions, on every
    /// instruction set this CPU has.
    #[test]
    fn drivers_match_direct_definitions() {
        for isa in Isa::available() {
            let small = shapes()
                .into_iter()
                .filter(|(s, _)| exact_check_macs(s) < 400_000_000);
            for (i, (s, pad)) in small.enumerate() {
                let [x, w, b, dy] = operands(&s, 10 * i as u64);
                let mut out = vec![0.0; s.out_len()];
                forward(isa, &x, &s, pad, &w, Some(&b), Act::Identity, &mut out).unwrap();
                let want = naive_forward(&x, &s, pad, &w, &b);
                for (g, r) in out.iter().zip(&want) {
                    assert!(
                        (*g as f64 - r).abs() < 1e-4 * (1.0 + r.abs()),
                        "{isa:?} {s:?}"
                    );
                }
                // Gradients by linearity: <dy, conv(x)> = <dx, x> = <dw, w> + <db, b>.
                let mut dx = vec![0.0; s.in_len()];
                input_grad(isa, &dy, &s, pad, &w, &mut dx).unwrap();
                let mut dx_direct = vec![0.0; s.in_len()];
                input_grad_direct(isa, &dy, &s, pad, &w, &mut dx_direct).unwrap();
                for (a, b) in dx.iter().zip(&dx_direct) {
                    assert!(
                        (a - b).abs() < 1e-4 * (1.0 + b.abs()),
                        "{isa:?} dx paths {s:?}"
                    );
                }
                let zero_b = vec![0.0; s.cout];
                // dx[j] = <dy, conv(e_j)>: check each entry of small problems exactly.
                for j in (0..s.in_len()).step_by(7) {
                    let mut e = vec![0.0; s.in_len()];
                    e[j] = 1.0;
                    let y = naive_forward(&e, &s, pad, &w, &zero_b);
                    let r: f64 = y.iter().zip(&dy).map(|(a, b)| a * *b as f64).sum();
                    assert!(
                        (dx[j] as f64 - r).abs() < 1e-4 * (1.0 + r.abs()),
                        "{isa:?} dx {s:?}"
                    );
                }
                let mut dw = vec![0.0; s.weight_len()];
                let mut db = vec![0.0; s.cout];
                weight_grad(isa, &x, &s, pad, &dy, &mut dw, Some(&mut db)).unwrap();
                for j in (0..s.weight_len()).step_by(5) {
                    let mut e = vec![0.0; s.weight_len()];
                    e[j] = 1.0;
                    let y = naive_forward(&x, &s, pad, &e, &zero_b);
                    let r: f64 = y.iter().zip(&dy).map(|(a, b)| a * *b as f64).sum();
                    assert!(
                        (dw[j] as f64 - r).abs() < 1e-4 * (1.0 + r.abs()),
                        "{isa:?} dw {s:?}"
                    );
                }
                for (co, &got) in db.iter().enumerate() {
                    let r: f64 = dy.iter().skip(co).step_by(s.cout).map(|&v| v as f64).sum();
                    assert!((got as f64 - r).abs() < 1e-4 * (1.0 + r.abs()));
                }
            }
        }
    }

    /// Layers big enough for the Winograd path against the direct path (itself checked
    /// against the definitions above): norm-wise relative error below 1e-5.
    #[test]
    fn winograd_paths_match_direct_paths() {
        let rel = rel_err;
        for isa in Isa::available() {
            for (s, pad) in [
                (
                    ConvShape {
                        n: 1,
                        h: 32,
                        w: 48,
                        cin: 16,
                        cout: 24,
                        k: 3,
                        stride: 1,
                    },
                    Padding::PANORAMA,
                ),
                (
                    ConvShape {
                        n: 2,
                        h: 18,
                        w: 30,
                        cin: 40,
                        cout: 17,
                        k: 3,
                        stride: 1,
                    },
                    Padding::ZERO,
                ),
            ] {
                assert!(winograd::suits(s.cin, s.cout, s.n * s.h * s.w));
                let [x, w, b, dy] = operands(&s, 1);
                let act = Act::LeakyRelu(0.2);
                let (mut y1, mut y2) = (vec![0.0; s.out_len()], vec![0.0; s.out_len()]);
                forward(isa, &x, &s, pad, &w, Some(&b), act, &mut y1).unwrap();
                forward_direct(isa, &x, &s, pad, &w, Some(&b), act, &mut y2).unwrap();
                assert!(rel(&y1, &y2) < 1e-5, "{isa:?} forward");
                let (mut d1, mut d2) = (vec![0.0; s.in_len()], vec![0.0; s.in_len()]);
                input_grad(isa, &dy, &s, pad, &w, &mut d1).unwrap();
                input_grad_direct(isa, &dy, &s, pad, &w, &mut d2).unwrap();
                assert!(rel(&d1, &d2) < 1e-5, "{isa:?} input gradient");
                let (mut g1, mut g2) = (vec![0.0; s.weight_len()], vec![0.0; s.weight_len()]);
                let (mut b1, mut b2) = (vec![0.0; s.cout], vec![0.0; s.cout]);
                weight_grad(isa, &x, &s, pad, &dy, &mut g1, Some(&mut b1)).unwrap();
                weight_grad_direct(isa, &x, &s, pad, &dy, &mut g2, Some(&mut b2)).unwrap();
                assert!(
                    rel(&g1, &g2) < 1e-5,
                    "{isa:?} weight gradient {}",
                    rel(&g1, &g2)
                );
                assert!(rel(&b1, &b2) < 1e-6, "{isa:?} bias gradient");
            }
        }
    }

    #[test]
    fn fused_activation_matches_unfused() {
        let s = ConvShape {
            n: 1,
            h: 4,
            w: 8,
            cin: 6,
            cout: 40,
            k: 3,
            stride: 1,
        };
        let x = rand_vec(s.in_len(), 7);
        let w = rand_vec(s.weight_len(), 8);
        let b = rand_vec(s.cout, 9);
        for isa in Isa::available() {
            let mut lin = vec![0.0; s.out_len()];
            forward(
                isa,
                &x,
                &s,
                Padding::PANORAMA,
                &w,
                Some(&b),
                Act::Identity,
                &mut lin,
            )
            .unwrap();
            for act in [Act::Relu, Act::LeakyRelu(0.1)] {
                let mut out = vec![0.0; s.out_len()];
                forward(isa, &x, &s, Padding::PANORAMA, &w, Some(&b), act, &mut out).unwrap();
                for (o, l) in out.iter().zip(&lin) {
                    assert_eq!(*o, act.apply(*l));
                }
            }
        }
    }

    #[test]
    fn rejects_bad_geometry() {
        let s = ConvShape {
            n: 1,
            h: 4,
            w: 4,
            cin: 1,
            cout: 1,
            k: 2,
            stride: 1,
        };
        assert!(s.validate().is_err());
        let s = ConvShape { k: 3, w: 0, ..s };
        assert!(s.validate().is_err());
    }
}
