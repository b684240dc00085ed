//! 2D convolution in mixed precision: bf16 copies of the input (or output gradient) and
//! of the weights, fp32 accumulation on the [`tilegemm`] blocks (AMX or AVX512-BF16),
//! fp32 results. Same contract as [`super::conv`] (NHWC data, OIHW weights, every
//! padding, odd `k`, any stride); on [`Bf16Path::Fp32`] it calls the fp32 drivers.
//!
//! All three passes are one implicit GEMM over a bf16 image whose channels are padded to
//! a multiple of 32 ([`BfImage`]): output pixel `(r, c)` reads the image at
//! `(r * stride, c * stride) + tap` for each tap, 32 pixels of a row per block.
//! - forward: the padded input times the VNNI-packed weights (layers with fewer than
//!   [`MIN_BF16_CHANNELS`] input channels run in fp32, as does their weight gradient).
//! - input gradient: for each of the `stride²` output phases `(a, b)`, the padded input
//!   gradient at `(st·i + a, st·j + b)` is a stride-1 correlation of the zero-padded
//!   output gradient with the taps `ky ≡ a`, `kx ≡ b` (transposed weights); written
//!   strided, then the padding is folded back ([`super::conv`]'s fold).
//! - weight gradient: `dW_tap (cin x cout) = Xᵀ (cin x pixels) · dY (pixels x cout)`, with
//!   the padded input transposed per row and column phase and `dY` in VNNI pixel pairs.

use super::conv::{self, ConvShape, Padding};
use super::microkernel::{Act, Isa};
use super::scratch::{Scratch, SharedMut};
use super::threads;
use super::tilegemm::{self, convert, pack_vnni, Bf16Buf, Block, Packed, BLOCK_B};
use crate::error::Result;
use crate::precision::Bf16Path;
use rayon::prelude::*;

/// A bf16 NHWC image `n x h x w x c` (`c` a multiple of 32) with slack after it.
struct BfImage {
    buf: Bf16Buf,
    h: usize,
    w: usize,
    c: usize,
}

impl BfImage {
    /// Offset of pixel (`nn`, `r`, `col`).
    fn px(&self, nn: usize, r: usize, col: usize) -> usize {
        ((nn * self.h + r) * self.w + col) * self.c
    }
}

/// Channels rounded up to whole 32-wide reduction chunks.
fn chunked(c: usize) -> usize {
    c.div_ceil(32) * 32
}

/// Builds the bf16 image `n x hz x wz x cz` of `src` (`n x h x w x c`): row `r` is source
/// row `row_src(r)`, column `col` source column `col_src[col]`, zero where `None` and in
/// channels `c..cz`; `slack` zeros follow.
#[allow(clippy::too_many_arguments)]
fn bf_image(
    src: &[f32],
    (n, h, w, c): (usize, usize, usize, usize),
    (hz, wz): (usize, usize),
    row_src: impl Fn(usize) -> Option<usize> + Sync,
    col_src: &[Option<usize>],
    cz: usize,
    slack: usize,
) -> BfImage {
    let mut buf = Bf16Buf::take(n * hz * wz * cz + slack);
    let (body, tail) = buf.as_mut_slice().split_at_mut(n * hz * wz * cz);
    tail.fill(0);
    body.par_chunks_mut(wz * cz)
        .enumerate()
        .for_each(|(row, dst)| {
            let (nn, r) = (row / hz, row % hz);
            let Some(sr) = row_src(r) else {
                dst.fill(0);
                return;
            };
            let srow = &src[(nn * h + sr) * w * c..][..w * c];
            let mut col = 0;
            while col < wz {
                let d = &mut dst[col * cz..];
                match col_src[col] {
                    // Unpadded channels: convert the whole run of consecutive columns.
                    Some(sc) if c == cz => {
                        let mut len = 1;
                        while col + len < wz && col_src[col + len] == Some(sc + len) {
                            len += 1;
                        }
                        convert(&srow[sc * c..(sc + len) * c], &mut d[..len * c]);
                        col += len;
                    }
                    Some(sc) => {
                        convert(&srow[sc * c..(sc + 1) * c], &mut d[..c]);
                        d[c..cz].fill(0);
                        col += 1;
                    }
                    None => {
                        d[..cz].fill(0);
                        col += 1;
                    }
                }
            }
        });
    BfImage {
        buf,
        h: hz,
        w: wz,
        c: cz,
    }
}

/// Zeros of slack after an image read with pixel stride `st` (the A rows of a tail block
/// run up to 31 pixel strides past the last valid pixel).
fn slack(st: usize, cz: usize) -> usize {
    (32 * st + 1) * cz
}

/// An implicit GEMM over a [`BfImage`] into an fp32 output.
struct Gemm<'a> {
    img: &'a BfImage,
    /// Offset of each tap from the pixel `(r * stride, c * stride)`.
    taps: &'a [isize],
    stride: usize,
    n: usize,
    rows: usize,
    cols: usize,
    b: &'a Packed,
    out: SharedMut,
    img_pitch: usize,
    row_pitch: usize,
    px_pitch: usize,
    ncols: usize,
    bias: Option<&'a [f32]>,
    act: Act,
}

fn run_gemm(path: Bf16Path, g: &Gemm) {
    let total = g.n * g.rows;
    if total == 0 || g.cols == 0 {
        return;
    }
    let seg_b: Vec<isize> = (0..g.taps.len()).map(|t| g.b.seg(t)).collect();
    let (nb, bvals) = (g.b.nb, g.b.buf.as_slice());
    let crows = conv::chunk_len(total, threads() * 4, 1);
    let abase = g.img.buf.as_slice();
    let lda = g.stride * g.img.c;
    (0..total.div_ceil(crows))
        .into_par_iter()
        .for_each(|chunk| {
            let mut cbuf = [0f32; 1024];
            let (r0, r1) = (chunk * crows, ((chunk + 1) * crows).min(total));
            for jb in (0..nb).step_by(2) {
                let nt = 2.min(nb - jb);
                let ncols = (16 * nt).min(g.ncols - 16 * jb);
                let bias = g.bias.map_or(std::ptr::null(), |b| b[16 * jb..].as_ptr());
                for row in r0..r1 {
                    let (nn, r) = (row / g.rows, row % g.rows);
                    for c0 in (0..g.cols).step_by(32) {
                        let blk = Block {
                            a: abase[g.img.px(nn, r * g.stride, c0 * g.stride)..].as_ptr(),
                            lda,
                            b: bvals[jb * BLOCK_B..].as_ptr(),
                            nseg: g.taps.len(),
                            seg_a: g.taps.as_ptr(),
                            seg_b: seg_b.as_ptr(),
                            kc: g.b.kc,
                            a_chunk: 32,
                            b_chunk: g.b.chunk(),
                            nt,
                            c: cbuf.as_mut_ptr(),
                            ldc: 32,
                            accumulate: false,
                        };
                        // SAFETY: valid rows' taps stay inside the image and tail rows inside
                        // its slack; B holds kc x taps x nb blocks; cbuf is 32 x 32.
                        unsafe { tilegemm::run(path, &blk) };
                        let dst = g.out.ptr().wrapping_add(
                            nn * g.img_pitch + r * g.row_pitch + c0 * g.px_pitch + 16 * jb,
                        );
                        // SAFETY: rows r0..r1 of the output are this task's; the caller sized
                        // the output for rows x cols pixels at these pitches.
                        unsafe {
                            tilegemm::store(
                                &cbuf,
                                32.min(g.cols - c0),
                                ncols,
                                dst,
                                g.px_pitch,
                                bias,
                                g.act,
                            )
                        };
                    }
                }
            }
        });
}

/// Fewer input channels than this run the forward and weight-gradient passes in fp32:
/// a 32-wide reduction chunk would be mostly zeros, and those layers (the first of a
/// network) are a few percent of its work.
pub const MIN_BF16_CHANNELS: usize = 16;

/// Forward convolution at bf16 on `path` ([`conv::forward`]'s contract).
#[allow(clippy::too_many_arguments)]
pub fn forward(
    path: Bf16Path,
    x: &[f32],
    s: &ConvShape,
    pad: Padding,
    w: &[f32],
    bias: Option<&[f32]>,
    act: Act,
    out: &mut [f32],
) -> Result<()> {
    if path == Bf16Path::Fp32 || s.cin < MIN_BF16_CHANNELS {
        return conv::forward(Isa::detect(), x, s, pad, w, bias, act, out);
    }
    conv::check_forward(s, x, w, bias, out)?;
    let (p, hp, wp, kk) = (s.pad(), s.hp(), s.wp(), s.k * s.k);
    let cz = chunked(s.cin);
    let img = bf_image(
        x,
        (s.n, s.h, s.w, s.cin),
        (hp, wp),
        |r| pad.rows.map(r as isize - p as isize, s.h),
        &conv::col_sources(pad.cols, p, s.w, wp),
        cz,
        slack(s.stride, cz),
    );
    let taps: Vec<isize> = (0..kk)
        .map(|t| (((t / s.k) * wp + t % s.k) * cz) as isize)
        .collect();
    let b = pack_vnni(kk, s.cin, s.cout, |t, k, n| w[(n * s.cin + k) * kk + t]);
    let (ho, wo) = (s.ho(), s.wo());
    run_gemm(
        path,
        &Gemm {
            img: &img,
            taps: &taps,
            stride: s.stride,
            n: s.n,
            rows: ho,
            cols: wo,
            b: &b,
            out: SharedMut(out.as_mut_ptr()),
            img_pitch: ho * wo * s.cout,
            row_pitch: wo * s.cout,
            px_pitch: s.cout,
            ncols: s.cout,
            bias,
            act,
        },
    );
    Ok(())
}

/// Input gradient at bf16 on `path` ([`conv::input_grad`]'s contract: `dy` is the
/// gradient of the pre-activation output).
pub fn input_grad(
    path: Bf16Path,
    dy: &[f32],
    s: &ConvShape,
    pad: Padding,
    w: &[f32],
    dx: &mut [f32],
) -> Result<()> {
    if path == Bf16Path::Fp32 {
        return conv::input_grad(Isa::detect(), dy, s, pad, w, dx);
    }
    conv::check_input_grad(s, dy, w, dx)?;
    let (p, hp, wp, ho, wo, k, st) = (s.pad(), s.hp(), s.wp(), s.ho(), s.wo(), s.k, s.stride);
    let big = (k - 1) / st;
    let (hz, wz) = (hp.div_ceil(st) + big, wp.div_ceil(st) + big);
    let cz = chunked(s.cout);
    let cols: Vec<Option<usize>> = (0..wz)
        .map(|c| c.checked_sub(big).filter(|&v| v < wo))
        .collect();
    let img = bf_image(
        dy,
        (s.n, ho, wo, s.cout),
        (hz, wz),
        |r| r.checked_sub(big).filter(|&v| v < ho),
        &cols,
        cz,
        slack(1, cz),
    );
    let mut own = (p > 0).then(|| Scratch::take(s.n * hp * wp * s.cin));
    let dxp: &mut [f32] = match own.as_mut() {
        Some(b) => b,
        None => dx,
    };
    if k < st {
        // Some phases have no taps: their positions get no gradient.
        dxp.fill(0.0);
    }
    let dxpp = SharedMut(dxp.as_mut_ptr());
    for a in 0..st.min(hp) {
        for b in 0..st.min(wp) {
            let tk: Vec<(usize, usize)> = (0..k * k)
                .map(|t| (t / k, t % k))
                .filter(|&(ky, kx)| ky % st == a && kx % st == b)
                .collect();
            if tk.is_empty() {
                continue;
            }
            let taps: Vec<isize> = tk
                .iter()
                .map(|&(ky, kx)| (((big - ky / st) * wz + (big - kx / st)) * cz) as isize)
                .collect();
            let bp = pack_vnni(tk.len(), s.cout, s.cin, |t, co, ci| {
                let (ky, kx) = tk[t];
                w[((co * s.cin + ci) * k + ky) * k + kx]
            });
            run_gemm(
                path,
                &Gemm {
                    img: &img,
                    taps: &taps,
                    stride: 1,
                    n: s.n,
                    rows: (hp - a).div_ceil(st),
                    cols: (wp - b).div_ceil(st),
                    b: &bp,
                    out: SharedMut(dxpp.ptr().wrapping_add((a * wp + b) * s.cin)),
                    img_pitch: hp * wp * s.cin,
                    row_pitch: st * wp * s.cin,
                    px_pitch: st * s.cin,
                    ncols: s.cin,
                    bias: None,
                    act: Act::Identity,
                },
            );
        }
    }
    if let Some(dxp) = own {
        conv::fold_padding(&dxp, s, pad, dx);
    }
    Ok(())
}

/// Weight (OIHW) and bias gradients at bf16 on `path` ([`conv::weight_grad`]'s contract).
/// The bias gradient is summed from the fp32 `dy`.
pub fn weight_grad(
    path: Bf16Path,
    x: &[f32],
    s: &ConvShape,
    pad: Padding,
    dy: &[f32],
    dw: &mut [f32],
    db: Option<&mut [f32]>,
) -> Result<()> {
    if path == Bf16Path::Fp32 || s.cin < MIN_BF16_CHANNELS {
        return conv::weight_grad(Isa::detect(), x, s, pad, dy, dw, db);
    }
    conv::check_weight_grad(s, x, dy, dw)?;
    let (p, hp, wp, ho, wo, k, st) = (s.pad(), s.hp(), s.wp(), s.ho(), s.wo(), s.k, s.stride);
    let kk = k * k;
    let cz = chunked(s.cin);
    let coutp = s.cout.div_ceil(16) * 16;
    let nbco = coutp / 16;
    let nq = wo.div_ceil(32);
    // Transposed columns per phase; reads reach column nq*32 + (k-1)/st.
    let wq = nq * 32 + (k - 1) / st + 1;

    // XT[n][r][phase][ci][jc] = xpad[n][r][jc*st + phase][ci].
    let col_src = conv::col_sources(pad.cols, p, s.w, wp);
    let plane = cz * wq;
    let mut xt = Bf16Buf::take(s.n * hp * st * plane);
    xt.as_mut_slice()
        .par_chunks_mut(st * plane)
        .enumerate()
        .for_each(|(row, dst)| {
            let (nn, r) = (row / hp, row % hp);
            dst.fill(0);
            let Some(sr) = pad.rows.map(r as isize - p as isize, s.h) else {
                return;
            };
            let srow = &x[(nn * s.h + sr) * s.w * s.cin..][..s.w * s.cin];
            // The padded row in bf16, then transposed with sequential writes.
            let mut prow = vec![0u16; wp * s.cin];
            for (c, src) in col_src.iter().enumerate() {
                if let Some(sc) = src {
                    convert(
                        &srow[sc * s.cin..(sc + 1) * s.cin],
                        &mut prow[c * s.cin..(c + 1) * s.cin],
                    );
                }
            }
            for ph in 0..st {
                let ncol = (wp.saturating_sub(ph)).div_ceil(st);
                for ci in 0..s.cin {
                    let d = &mut dst[ph * plane + ci * wq..][..ncol];
                    for (jc, v) in d.iter_mut().enumerate() {
                        *v = prow[(jc * st + ph) * s.cin + ci];
                    }
                }
            }
        });
    // dYp[row][q][j]: VNNI pairs of pixels (q*32 + 2r + e), 16 output channels per block.
    let row_len = nq * nbco * BLOCK_B;
    let mut dyp = Bf16Buf::take(s.n * ho * row_len);
    dyp.as_mut_slice()
        .par_chunks_mut(row_len)
        .enumerate()
        .for_each(|(row, dst)| {
            let mut drow = vec![0u16; nq * 32 * s.cout];
            convert(
                &dy[row * wo * s.cout..(row + 1) * wo * s.cout],
                &mut drow[..wo * s.cout],
            );
            // Sequential writes: block (q, j), pair row r, column c, pixel of the pair e.
            for (blk, d) in dst.chunks_exact_mut(BLOCK_B).enumerate() {
                let (q, j) = (blk / nbco, blk % nbco);
                for (i, v) in d.iter_mut().enumerate() {
                    let (r, c, e) = (i / 32, (i % 32) / 2, i % 2);
                    let co = j * 16 + c;
                    *v = if co < s.cout {
                        drow[(q * 32 + 2 * r + e) * s.cout + co]
                    } else {
                        0
                    };
                }
            }
        });
    let rows = s.n * ho;
    let acc_len = kk * cz * coutp;
    let (xt, dyp) = (xt.as_slice(), dyp.as_slice());
    let row_bytes = 2 * (row_len + k * plane * st);
    let total = conv::fold_row_blocks(rows, row_bytes, acc_len, |acc, r0, r1| {
        let seg_b: Vec<isize> = (r0..r1).map(|r| (r * row_len) as isize).collect();
        for tap in 0..kk {
            let (ky, kx) = (tap / k, tap % k);
            let seg_a: Vec<isize> = (r0..r1)
                .map(|row| {
                    let (nn, oh) = (row / ho, row % ho);
                    let r = oh * st + ky;
                    ((((nn * hp + r) * st + kx % st) * plane) + kx / st) as isize
                })
                .collect();
            for ci0 in (0..cz).step_by(32) {
                for jb in (0..nbco).step_by(2) {
                    let blk = Block {
                        a: xt[ci0 * wq..].as_ptr(),
                        lda: wq,
                        b: dyp[jb * BLOCK_B..].as_ptr(),
                        nseg: r1 - r0,
                        seg_a: seg_a.as_ptr(),
                        seg_b: seg_b.as_ptr(),
                        kc: nq,
                        a_chunk: 32,
                        b_chunk: nbco * BLOCK_B,
                        nt: 2.min(nbco - jb),
                        c: acc[(tap * cz + ci0) * coutp + 16 * jb..].as_mut_ptr(),
                        ldc: coutp,
                        accumulate: true,
                    };
                    // SAFETY: A = 32 channel rows of a transposed padded row, read
                    // to column nq*32 + (k-1)/st < wq; B = nq chunks of dYp rows;
                    // C = 32 rows of this fold's accumulator.
                    unsafe { tilegemm::run(path, &blk) };
                }
            }
        }
    });
    // OIHW from [tap][ci][co]: for each input channel the kk accumulator rows stay in L1
    // while every output channel's kk taps are written together.
    for ci in 0..s.cin {
        for co in 0..s.cout {
            let d = &mut dw[(co * s.cin + ci) * kk..][..kk];
            for (tap, v) in d.iter_mut().enumerate() {
                *v = total[(tap * cz + ci) * coutp + co];
            }
        }
    }
    if let Some(db) = db {
        conv::bias_grad(dy, s, db)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::conv::tests::{operands, rel_err};

    fn paths() -> Vec<Bf16Path> {
        let v: Vec<_> = Bf16Path::available()
            .into_iter()
            .filter(|p| *p != Bf16Path::Fp32)
            .collect();
        if v.is_empty() {
            eprintln!("skipped: this CPU has no bf16 path (AMX or AVX512-BF16)");
        }
        v
    }

    /// bf16 keeps 8 significant bits: each product carries a relative error of at most
    /// 2 * 2^-9 (both operands rounded), and with random signs the sum's error relative
    /// to its scale grows like sqrt(K) / K. A norm-wise bound of 8 * 2^-8 (3%) holds with
    /// a wide margin for every reduction length here and fails on any indexing error
    /// (those give errors of order 1).
    const TOL: f32 = 8.0 / 256.0;

    /// Every pass on every bf16 path against the fp32 drivers (themselves checked against
    /// the definitions in `conv`'s tests): 3x3 and 1x1, stride 1 and 2, few and many
    /// channels, ragged widths.
    #[test]
    fn bf16_passes_match_fp32() {
        let isa = Isa::detect();
        for path in paths() {
            for (i, (s, pad)) in conv::tests::shapes().into_iter().enumerate() {
                let [x, w, b, dy] = operands(&s, 10 * i as u64);
                let act = Act::LeakyRelu(0.1);
                let (mut y16, mut y32) = (vec![0.0; s.out_len()], vec![0.0; s.out_len()]);
                forward(path, &x, &s, pad, &w, Some(&b), act, &mut y16).unwrap();
                conv::forward(isa, &x, &s, pad, &w, Some(&b), act, &mut y32).unwrap();
                let e = rel_err(&y16, &y32);
                assert!(e < TOL, "{path:?} forward {s:?}: {e}");
                if s.cin >= MIN_BF16_CHANNELS {
                    assert!(
                        e > 0.0,
                        "{path:?} forward {s:?} identical to fp32: not bf16"
                    );
                }
                let (mut d16, mut d32) = (vec![0.0; s.in_len()], vec![0.0; s.in_len()]);
                input_grad(path, &dy, &s, pad, &w, &mut d16).unwrap();
                conv::input_grad(isa, &dy, &s, pad, &w, &mut d32).unwrap();
                let e = rel_err(&d16, &d32);
                assert!(e < TOL, "{path:?} input gradient {s:?}: {e}");
                let (mut g16, mut g32) = (vec![0.0; s.weight_len()], vec![0.0; s.weight_len()]);
                let (mut b16, mut b32) = (vec![0.0; s.cout], vec![0.0; s.cout]);
                weight_grad(path, &x, &s, pad, &dy, &mut g16, Some(&mut b16)).unwrap();
                conv::weight_grad(isa, &x, &s, pad, &dy, &mut g32, Some(&mut b32)).unwrap();
                let e = rel_err(&g16, &g32);
                assert!(e < TOL, "{path:?} weight gradient {s:?}: {e}");
                assert!(rel_err(&b16, &b32) < 1e-5, "{path:?} bias gradient {s:?}");
            }
        }
    }
}
