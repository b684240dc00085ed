//! Winograd F(4x4, 3x3) convolution for stride-1 3x3 layers: 36 multiplies per 16 outputs
//! instead of 144, so about 4x fewer GEMM FLOPs than the direct convolution.
//!
//! Fused and cache-blocked: each task takes a strip of up to `T` 6x6 input tiles of one
//! tile row, transforms them (`B^T d B`; read in place from the unpadded input, only the
//! tiles on the border gathered with the padding first) into an L2-resident buffer laid out as 36
//! matrices `T x cin`, runs the 36 GEMMs against the pre-transformed weights
//! (`G g G^T`, packed per panel) on the micro-kernels, and transforms back
//! (`A^T m A`) with the bias and activation fused into the store. The transforms work on
//! channel vectors (16 or 8 lanes, NHWC) and are vectorised by the compiler inside
//! `target_feature` functions.
//!
//! Used for the forward pass and, on the zero-padded output gradient with the flipped,
//! transposed kernel, for the input gradient (see `conv::input_grad`).

// The transforms index several arrays by the same point/lane counters; iterator chains
// would hide the matrix structure.
#![allow(clippy::needless_range_loop)]

use super::conv::{self, Padding};
use super::microkernel::{self, Act, Isa, TileArgs};
use super::scratch::{Scratch, SharedMut};
use rayon::prelude::*;

/// Input tile size (4 outputs + 2).
const A: usize = 6;
/// Transform points.
const P: usize = 36;

/// A stride-1 3x3 convolution of `n x h x w x cin` padded by `pad` on each side, giving
/// `(h + 2 pad - 2) x (w + 2 pad - 2)` outputs.
#[derive(Clone, Copy, Debug)]
pub struct WinoShape {
    pub n: usize,
    pub h: usize,
    pub w: usize,
    pub cin: usize,
    pub cout: usize,
    pub pad: usize,
}

impl WinoShape {
    pub fn ho(&self) -> usize {
        self.h + 2 * self.pad - 2
    }
    pub fn wo(&self) -> usize {
        self.w + 2 * self.pad - 2
    }
    /// Rows and columns of 4x4 output tiles.
    fn tiles(&self) -> (usize, usize) {
        (self.ho().div_ceil(4), self.wo().div_ceil(4))
    }
}

/// The L2 share (bytes) a task's working set (or a layer's transformed weights) may take.
const L2_BYTES: usize = 3 << 19;

/// Whether `36 x cin x cpad` transformed weights fit in L2: then fused strips per task,
/// otherwise phased chunks (see [`conv3x3`]).
fn fused_fits(cin: usize, cpad: usize) -> bool {
    P * cin * cpad * 4 <= L2_BYTES
}

/// Whether the Winograd path is enabled (`PANO_NN_WINOGRAD=0` turns it off).
pub fn enabled() -> bool {
    static ON: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *ON.get_or_init(|| {
        std::env::var("PANO_NN_WINOGRAD")
            .map(|v| v != "0")
            .unwrap_or(true)
    })
}

/// Whether a layer is worth the Winograd path: enough channels for the transforms and
/// enough output pixels for the transformed weights (4x the weights, rebuilt per call) to
/// amortise. Below that the direct path is faster (measured on the U-Net's levels).
pub fn suits(cin: usize, cout: usize, out_pixels: usize) -> bool {
    enabled() && cin >= 16 && cout >= 16 && out_pixels >= 1024
}

/// `G` applied to a column of a 3x3 kernel, for `nr` kernels at once (`g[r][j]`).
#[inline(always)]
fn g_col(g0: &[f32], g1: &[f32], g2: &[f32], out: &mut [[f32; 32]; A], nr: usize) {
    for j in 0..nr {
        let (a, b, c) = (g0[j], g1[j], g2[j]);
        out[0][j] = a * 0.25;
        out[1][j] = -(a + b + c) * (1.0 / 6.0);
        out[2][j] = -(a - b + c) * (1.0 / 6.0);
        out[3][j] = a * (1.0 / 24.0) + b * (1.0 / 12.0) + c * (1.0 / 6.0);
        out[4][j] = a * (1.0 / 24.0) - b * (1.0 / 12.0) + c * (1.0 / 6.0);
        out[5][j] = c;
    }
}

/// Transformed weights `G g G^T` packed as `[point][panel][ki][nr]` for a Winograd
/// convolution with `ki` input and `ko` output channels, from the OIHW 3x3 weight `w`
/// (`cout x cin`). `transposed = false`: the convolution itself (`ko = cout`,
/// `ki = cin`); `true`: the input-gradient convolution (`ko = cin`, `ki = cout`, kernel
/// flipped). Parallel over (panel, input-channel block); `nr` kernels transformed at once.
pub fn pack_weights(isa: Isa, w: &[f32], cin: usize, cout: usize, transposed: bool) -> Scratch {
    let nr = isa.nr();
    let (ko, ki) = if transposed { (cin, cout) } else { (cout, cin) };
    let npanel = ko.div_ceil(nr);
    let mut u = Scratch::take(P * npanel * ki * nr);
    let up = SharedMut(u.as_mut_ptr());
    let cib = 16.min(ki);
    let nblk = ki.div_ceil(cib);
    (0..npanel * nblk).into_par_iter().for_each(|job| {
        let (panel, b) = (job / nblk, job % nblk);
        let mut g = [[0.0f32; 32]; 9];
        let mut t = [[[0.0f32; 32]; A]; 3];
        let mut out = [[[0.0f32; 32]; A]; A];
        for i in b * cib..((b + 1) * cib).min(ki) {
            for j in 0..nr {
                let o = panel * nr + j;
                for (tap, gt) in g.iter_mut().enumerate() {
                    gt[j] = if o >= ko {
                        0.0
                    } else if transposed {
                        w[(i * cin + o) * 9 + 8 - tap]
                    } else {
                        w[(o * cin + i) * 9 + tap]
                    };
                }
            }
            // t[c] = G applied to kernel column c (6 rows), then rows of t through G again.
            for (c, tc) in t.iter_mut().enumerate() {
                g_col(&g[c], &g[3 + c], &g[6 + c], tc, nr);
            }
            for (r, orow) in out.iter_mut().enumerate() {
                g_col(&t[0][r], &t[1][r], &t[2][r], orow, nr);
            }
            for r in 0..A {
                for c in 0..A {
                    let pt = r * A + c;
                    // SAFETY: the run (pt, panel, i) is written by this task only.
                    unsafe {
                        std::ptr::copy_nonoverlapping(
                            out[r][c].as_ptr(),
                            up.ptr().add(((pt * npanel + panel) * ki + i) * nr),
                            nr,
                        );
                    }
                }
            }
        }
    });
    u
}

/// `B^T d B` of one 6x6 tile of `L`-channel vectors: `src` at (row i, col j) is
/// `src + i*rs + j*ps`; point `p` goes to `dst + p*ds`.
#[inline(always)]
unsafe fn input_tile<const L: usize>(
    src: *const f32,
    rs: usize,
    ps: usize,
    dst: *mut f32,
    ds: usize,
) {
    let mut t = [[[0.0f32; L]; A]; A];
    for j in 0..A {
        let s = src.add(j * ps);
        for l in 0..L {
            let d = |i: usize| *s.add(i * rs + l);
            let (d0, d1, d2, d3, d4, d5) = (d(0), d(1), d(2), d(3), d(4), d(5));
            t[0][j][l] = 4.0 * d0 - 5.0 * d2 + d4;
            t[1][j][l] = -4.0 * (d1 + d2) + d3 + d4;
            t[2][j][l] = 4.0 * (d1 - d2) - d3 + d4;
            t[3][j][l] = 2.0 * (d3 - d1) - d2 + d4;
            t[4][j][l] = 2.0 * (d1 - d3) - d2 + d4;
            t[5][j][l] = 4.0 * d1 - 5.0 * d3 + d5;
        }
    }
    for (i, ti) in t.iter().enumerate() {
        for l in 0..L {
            let (d0, d1, d2, d3, d4, d5) =
                (ti[0][l], ti[1][l], ti[2][l], ti[3][l], ti[4][l], ti[5][l]);
            let o = dst.add(i * A * ds + l);
            *o = 4.0 * d0 - 5.0 * d2 + d4;
            *o.add(ds) = -4.0 * (d1 + d2) + d3 + d4;
            *o.add(2 * ds) = 4.0 * (d1 - d2) - d3 + d4;
            *o.add(3 * ds) = 2.0 * (d3 - d1) - d2 + d4;
            *o.add(4 * ds) = 2.0 * (d1 - d3) - d2 + d4;
            *o.add(5 * ds) = 4.0 * d1 - 5.0 * d3 + d5;
        }
    }
}

/// `A^T m A` of one tile of `L`-channel vectors (`m` point `p` at `src + p*ss`), plus
/// bias, activation, stored to the `rows x cols` valid outputs at `dst + y*rs + x*ps`.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn output_tile<const L: usize>(
    src: *const f32,
    ss: usize,
    bias: *const f32,
    act: Act,
    dst: *mut f32,
    rs: usize,
    ps: usize,
    rows: usize,
    cols: usize,
) {
    let mut t = [[[0.0f32; L]; A]; 4];
    for j in 0..A {
        for l in 0..L {
            let m = |i: usize| *src.add((i * A + j) * ss + l);
            let (m0, m1, m2, m3, m4, m5) = (m(0), m(1), m(2), m(3), m(4), m(5));
            let (a, b) = (m1 + m2, m1 - m2);
            let (c, d) = (m3 + m4, m3 - m4);
            t[0][j][l] = m0 + a + c;
            t[1][j][l] = b + 2.0 * d;
            t[2][j][l] = a + 4.0 * c;
            t[3][j][l] = b + 8.0 * d + m5;
        }
    }
    for (y, ty) in t.iter().enumerate().take(rows) {
        let mut o = [[0.0f32; L]; 4];
        for l in 0..L {
            let (m0, m1, m2, m3, m4, m5) =
                (ty[0][l], ty[1][l], ty[2][l], ty[3][l], ty[4][l], ty[5][l]);
            let (a, b) = (m1 + m2, m1 - m2);
            let (c, d) = (m3 + m4, m3 - m4);
            let bv = if bias.is_null() { 0.0 } else { *bias.add(l) };
            o[0][l] = act.apply(m0 + a + c + bv);
            o[1][l] = act.apply(b + 2.0 * d + bv);
            o[2][l] = act.apply(a + 4.0 * c + bv);
            o[3][l] = act.apply(b + 8.0 * d + m5 + bv);
        }
        for (x, ox) in o.iter().enumerate().take(cols) {
            std::ptr::copy_nonoverlapping(ox.as_ptr(), dst.add(y * rs + x * ps), L);
        }
    }
}

/// `A dY A^T` of one 4x4 output-gradient tile of `L`-channel vectors (zeros outside the
/// valid `rows x cols`): `src` at (row y, col x) is `src + y*rs + x*ps`; point `p` goes
/// to `dst + p*ds`. The adjoint of [`output_tile`]'s transform.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn grad_tile<const L: usize>(
    src: *const f32,
    rs: usize,
    ps: usize,
    rows: usize,
    cols: usize,
    dst: *mut f32,
    ds: usize,
) {
    // A (6x4) applied to a 4-vector.
    let a = |y: [f32; 4]| -> [f32; A] {
        [
            y[0],
            y[0] + y[1] + y[2] + y[3],
            y[0] - y[1] + y[2] - y[3],
            y[0] + 2.0 * y[1] + 4.0 * y[2] + 8.0 * y[3],
            y[0] - 2.0 * y[1] + 4.0 * y[2] - 8.0 * y[3],
            y[3],
        ]
    };
    for l in 0..L {
        let mut g = [[0.0f32; 4]; 4];
        for (y, gr) in g.iter_mut().enumerate().take(rows) {
            for (x, gv) in gr.iter_mut().enumerate().take(cols) {
                *gv = *src.add(y * rs + x * ps + l);
            }
        }
        // t = A g (6 x 4), then each row of t through A (6 x 6).
        let cols4: [[f32; A]; 4] = std::array::from_fn(|x| a([g[0][x], g[1][x], g[2][x], g[3][x]]));
        for i in 0..A {
            let r = a([cols4[0][i], cols4[1][i], cols4[2][i], cols4[3][i]]);
            for (j, v) in r.iter().enumerate() {
                *dst.add((i * A + j) * ds + l) = *v;
            }
        }
    }
}

/// Channel-vector width of the transforms on `isa`.
fn lanes(isa: Isa) -> usize {
    match isa {
        Isa::Avx512 => 16,
        _ => 8,
    }
}

/// The channel blocks `(c0, width)` the transforms take `c` channels in on `isa`: full
/// vectors of [`lanes`], then the rest one channel at a time.
fn lane_blocks(isa: Isa, c: usize) -> impl Iterator<Item = (usize, usize)> {
    let lane = lanes(isa);
    let full = c / lane * lane;
    (0..full)
        .step_by(lane)
        .map(move |c0| (c0, lane))
        .chain((full..c).map(|c0| (c0, 1)))
}

macro_rules! with_lanes {
    ($isa:expr, $l:expr, $f:ident, $($arg:expr),*) => {
        match ($isa, $l) {
            #[cfg(target_arch = "x86_64")]
            (Isa::Avx512, 16) => x86::$f::<16>($($arg),*),
            #[cfg(target_arch = "x86_64")]
            (Isa::Avx2, 8) => x86::$f::<8>($($arg),*),
            (_, 8) => $f::<8>($($arg),*),
            _ => $f::<1>($($arg),*),
        }
    };
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    //! The transforms written with AVX-512 / AVX2 intrinsics (one macro body, two vector
    //! types), so every step is a full-width vector operation.
    use super::{Act, A};
    use std::arch::x86_64::*;

    macro_rules! transforms {
        ($feat:literal, $v:ty, $load:ident, $store:ident, $set1:ident,
         $add:ident, $sub:ident, $mul:ident, $fmadd:ident, $max:ident, $zero:ident,
         $input:ident, $output:ident, $grad:ident) => {
            /// `B^T d B` of one tile (see the generic version).
            #[target_feature(enable = $feat)]
            pub unsafe fn $input(src: *const f32, rs: usize, ps: usize, dst: *mut f32, ds: usize) {
                let c = |x: f32| $set1(x);
                let mut t = [[$zero(); A]; A];
                for j in 0..A {
                    let s = src.add(j * ps);
                    let d: [$v; A] = std::array::from_fn(|i| $load(s.add(i * rs)));
                    t[0][j] = $fmadd(c(4.0), d[0], $fmadd(c(-5.0), d[2], d[4]));
                    t[1][j] = $fmadd(c(-4.0), $add(d[1], d[2]), $add(d[3], d[4]));
                    t[2][j] = $fmadd(c(4.0), $sub(d[1], d[2]), $sub(d[4], d[3]));
                    t[3][j] = $fmadd(c(2.0), $sub(d[3], d[1]), $sub(d[4], d[2]));
                    t[4][j] = $fmadd(c(2.0), $sub(d[1], d[3]), $sub(d[4], d[2]));
                    t[5][j] = $fmadd(c(4.0), d[1], $fmadd(c(-5.0), d[3], d[5]));
                }
                for (i, d) in t.iter().enumerate() {
                    let o = dst.add(i * A * ds);
                    $store(o, $fmadd(c(4.0), d[0], $fmadd(c(-5.0), d[2], d[4])));
                    $store(
                        o.add(ds),
                        $fmadd(c(-4.0), $add(d[1], d[2]), $add(d[3], d[4])),
                    );
                    $store(
                        o.add(2 * ds),
                        $fmadd(c(4.0), $sub(d[1], d[2]), $sub(d[4], d[3])),
                    );
                    $store(
                        o.add(3 * ds),
                        $fmadd(c(2.0), $sub(d[3], d[1]), $sub(d[4], d[2])),
                    );
                    $store(
                        o.add(4 * ds),
                        $fmadd(c(2.0), $sub(d[1], d[3]), $sub(d[4], d[2])),
                    );
                    $store(
                        o.add(5 * ds),
                        $fmadd(c(4.0), d[1], $fmadd(c(-5.0), d[3], d[5])),
                    );
                }
            }

            /// `A dY A^T` of one output-gradient tile (see the generic version).
            #[allow(clippy::too_many_arguments)]
            #[target_feature(enable = $feat)]
            pub unsafe fn $grad(
                src: *const f32,
                rs: usize,
                ps: usize,
                rows: usize,
                cols: usize,
                dst: *mut f32,
                ds: usize,
            ) {
                let c = |x: f32| $set1(x);
                let a = |y: [$v; 4]| -> [$v; A] {
                    [
                        y[0],
                        $add($add(y[0], y[1]), $add(y[2], y[3])),
                        $sub($add(y[0], y[2]), $add(y[1], y[3])),
                        $fmadd(
                            c(2.0),
                            y[1],
                            $fmadd(c(4.0), y[2], $fmadd(c(8.0), y[3], y[0])),
                        ),
                        $fmadd(
                            c(-2.0),
                            y[1],
                            $fmadd(c(4.0), y[2], $fmadd(c(-8.0), y[3], y[0])),
                        ),
                        y[3],
                    ]
                };
                let mut g = [[$zero(); 4]; 4];
                for (y, gr) in g.iter_mut().enumerate().take(rows) {
                    for (x, gv) in gr.iter_mut().enumerate().take(cols) {
                        *gv = $load(src.add(y * rs + x * ps));
                    }
                }
                let t: [[$v; A]; 4] =
                    std::array::from_fn(|x| a([g[0][x], g[1][x], g[2][x], g[3][x]]));
                for i in 0..A {
                    let r = a([t[0][i], t[1][i], t[2][i], t[3][i]]);
                    for (j, v) in r.iter().enumerate() {
                        $store(dst.add((i * A + j) * ds), *v);
                    }
                }
            }

            /// `A^T m A` of one tile plus bias and activation (see the generic version).
            #[allow(clippy::too_many_arguments)]
            #[target_feature(enable = $feat)]
            pub unsafe fn $output(
                src: *const f32,
                ss: usize,
                bias: *const f32,
                act: Act,
                dst: *mut f32,
                rs: usize,
                ps: usize,
                rows: usize,
                cols: usize,
            ) {
                let c = |x: f32| $set1(x);
                let mut t = [[$zero(); A]; 4];
                for j in 0..A {
                    let m: [$v; A] = std::array::from_fn(|i| $load(src.add((i * A + j) * ss)));
                    let (a, b) = ($add(m[1], m[2]), $sub(m[1], m[2]));
                    let (cc, d) = ($add(m[3], m[4]), $sub(m[3], m[4]));
                    t[0][j] = $add($add(m[0], a), cc);
                    t[1][j] = $fmadd(c(2.0), d, b);
                    t[2][j] = $fmadd(c(4.0), cc, a);
                    t[3][j] = $fmadd(c(8.0), d, $add(b, m[5]));
                }
                let bv = if bias.is_null() { $zero() } else { $load(bias) };
                let fin = |v: $v| -> $v {
                    let v = $add(v, bv);
                    match act {
                        Act::Identity => v,
                        Act::Relu => $max(v, $zero()),
                        Act::LeakyRelu(s) => $max(v, $mul(v, c(s))),
                    }
                };
                for (y, m) in t.iter().enumerate().take(rows) {
                    let (a, b) = ($add(m[1], m[2]), $sub(m[1], m[2]));
                    let (cc, d) = ($add(m[3], m[4]), $sub(m[3], m[4]));
                    let o = [
                        $add($add(m[0], a), cc),
                        $fmadd(c(2.0), d, b),
                        $fmadd(c(4.0), cc, a),
                        $fmadd(c(8.0), d, $add(b, m[5])),
                    ];
                    for (x, &ov) in o.iter().enumerate().take(cols) {
                        $store(dst.add(y * rs + x * ps), fin(ov));
                    }
                }
            }
        };
    }

    transforms!(
        "avx512f",
        __m512,
        _mm512_loadu_ps,
        _mm512_storeu_ps,
        _mm512_set1_ps,
        _mm512_add_ps,
        _mm512_sub_ps,
        _mm512_mul_ps,
        _mm512_fmadd_ps,
        _mm512_max_ps,
        _mm512_setzero_ps,
        input_tile_512,
        output_tile_512,
        grad_tile_512
    );
    transforms!(
        "avx2,fma",
        __m256,
        _mm256_loadu_ps,
        _mm256_storeu_ps,
        _mm256_set1_ps,
        _mm256_add_ps,
        _mm256_sub_ps,
        _mm256_mul_ps,
        _mm256_fmadd_ps,
        _mm256_max_ps,
        _mm256_setzero_ps,
        input_tile_256,
        output_tile_256,
        grad_tile_256
    );

    pub unsafe fn input_tile<const L: usize>(
        s: *const f32,
        rs: usize,
        ps: usize,
        d: *mut f32,
        ds: usize,
    ) {
        if L == 16 {
            input_tile_512(s, rs, ps, d, ds)
        } else {
            input_tile_256(s, rs, ps, d, ds)
        }
    }

    #[allow(clippy::too_many_arguments)]
    pub unsafe fn grad_tile<const L: usize>(
        s: *const f32,
        rs: usize,
        ps: usize,
        rows: usize,
        cols: usize,
        d: *mut f32,
        ds: usize,
    ) {
        if L == 16 {
            grad_tile_512(s, rs, ps, rows, cols, d, ds)
        } else {
            grad_tile_256(s, rs, ps, rows, cols, d, ds)
        }
    }

    #[allow(clippy::too_many_arguments)]
    pub unsafe fn output_tile<const L: usize>(
        s: *const f32,
        ss: usize,
        b: *const f32,
        act: Act,
        d: *mut f32,
        rs: usize,
        ps: usize,
        rows: usize,
        cols: usize,
    ) {
        if L == 16 {
            output_tile_512(s, ss, b, act, d, rs, ps, rows, cols)
        } else {
            output_tile_256(s, ss, b, act, d, rs, ps, rows, cols)
        }
    }
}

thread_local! {
    /// One border tile's 6x6 input pixels, gathered with the padding (see `Kernels::input`).
    static BORDER_TILE: std::cell::RefCell<Vec<f32>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// The Winograd convolution: `out = act(conv3x3(pad(x)) + bias)` with weights already
/// transformed by [`pack_weights`]; `out` is `n x ho x wo x cout`.
///
/// Two schedules: layers whose transformed weights fit in L2 run fused strips of tiles per
/// task (transform, 36 GEMMs, inverse transform, all in L2); layers with large weights
/// (the deep, small-image levels) run chunks of many tiles in three parallel phases, so each
/// point's weights are streamed once per chunk rather than once per strip.
#[allow(clippy::too_many_arguments)]
pub fn conv3x3(
    isa: Isa,
    x: &[f32],
    s: &WinoShape,
    padding: Padding,
    u: &[f32],
    bias: Option<&[f32]>,
    act: Act,
    out: &mut [f32],
) {
    let cpad = s.cout.div_ceil(isa.nr()) * isa.nr();
    let mut bpack = Scratch::zeroed(cpad);
    if let Some(b) = bias {
        bpack[..s.cout].copy_from_slice(b);
    }
    let k = Kernels::new(
        isa,
        s,
        x,
        padding,
        u,
        bias.map(|_| &bpack[..]),
        act,
        SharedMut(out.as_mut_ptr()),
    );
    if fused_fits(s.cin, cpad) {
        k.fused();
    } else {
        k.phased();
    }
}

/// One Winograd convolution's operands and the three steps on them.
struct Kernels<'a> {
    isa: Isa,
    s: WinoShape,
    /// The unpadded input `n x h x w x cin`; the padding is applied as tiles are read.
    x: &'a [f32],
    padding: Padding,
    tx: usize,
    ty: usize,
    u: &'a [f32],
    npanel: usize,
    cpad: usize,
    bias: Option<&'a [f32]>,
    act: Act,
    out: SharedMut,
}

impl<'a> Kernels<'a> {
    #[allow(clippy::too_many_arguments)]
    fn new(
        isa: Isa,
        s: &WinoShape,
        x: &'a [f32],
        padding: Padding,
        u: &'a [f32],
        bias: Option<&'a [f32]>,
        act: Act,
        out: SharedMut,
    ) -> Self {
        let (ty, tx) = s.tiles();
        let npanel = s.cout.div_ceil(isa.nr());
        Kernels {
            isa,
            s: *s,
            x,
            padding,
            tx,
            ty,
            u,
            npanel,
            cpad: npanel * isa.nr(),
            bias,
            act,
            out,
        }
    }

    /// The fused schedule's strips: (strips per tile row, tiles per strip), so a strip's
    /// transformed input and GEMM output stay in L2.
    fn strips(&self) -> (usize, usize) {
        let mr = self.isa.mr();
        let per_tile = P * 4 * (self.s.cin + self.cpad);
        let t_max = (L2_BYTES / per_tile / mr).clamp(1, 4) * mr;
        let strips = self.tx.div_ceil(t_max);
        (strips, self.tx.div_ceil(strips))
    }

    /// The phased schedule's tiles per chunk (about 24 MiB of transformed tiles).
    fn chunk_tiles(&self) -> usize {
        let total = self.s.n * self.ty * self.tx;
        ((24 << 20) / (P * 4 * (self.s.cin + self.cpad)))
            .max(self.isa.mr())
            .min(total)
    }

    /// (image, tile row, tile column) of tile number `g`.
    fn tile(&self, g: usize) -> (usize, usize, usize) {
        let per_img = self.ty * self.tx;
        (g / per_img, (g % per_img) / self.tx, g % self.tx)
    }

    /// Transforms tile `g` into `v`: point `p` at `v + p*pstride`. The tile's 6x6 input
    /// window starts `pad` pixels above and left of its outputs: inside the image it is read
    /// in place; a tile on the border gathers its window first with the padding (zeros
    /// beyond the padded image, for tiles that overhang it), so no padded copy of the whole
    /// input is made.
    fn input(&self, g: usize, v: *mut f32, pstride: usize) {
        let (nn, tyi, txi) = self.tile(g);
        let (h, w, cin, pad) = (self.s.h, self.s.w, self.s.cin, self.s.pad);
        let (pr, pc) = (4 * tyi, 4 * txi);
        if pr >= pad && pc >= pad && pr - pad + A <= h && pc - pad + A <= w {
            let base = ((nn * h + pr - pad) * w + pc - pad) * cin;
            // SAFETY: the 6x6 window lies inside image nn of x.
            unsafe { self.transform(self.x.as_ptr().add(base), w * cin, v, pstride) };
            return;
        }
        BORDER_TILE.with(|buf| {
            let mut buf = buf.borrow_mut();
            if buf.len() < P * cin {
                buf.resize(P * cin, 0.0);
            }
            let source = |p: usize, n: usize, mode: conv::PadMode| {
                if p < n + 2 * pad {
                    mode.map(p as isize - pad as isize, n)
                } else {
                    None
                }
            };
            for i in 0..A {
                let sr = source(pr + i, h, self.padding.rows);
                for j in 0..A {
                    let d = &mut buf[(i * A + j) * cin..][..cin];
                    match (sr, source(pc + j, w, self.padding.cols)) {
                        (Some(r), Some(c)) => {
                            d.copy_from_slice(&self.x[((nn * h + r) * w + c) * cin..][..cin])
                        }
                        _ => d.fill(0.0),
                    }
                }
            }
            // SAFETY: buf holds the 6x6 window at row stride 6 pixels.
            unsafe { self.transform(buf.as_ptr(), A * cin, v, pstride) };
        });
    }

    /// `B^T d B` of the 6x6 window at `src` (rows `rs` values apart, pixels `cin`) into `v`.
    ///
    /// # Safety
    /// `src` must address 6 rows of 6 pixels of `cin` values; `v` room for 36 points at
    /// `pstride`.
    unsafe fn transform(&self, src: *const f32, rs: usize, v: *mut f32, pstride: usize) {
        let cin = self.s.cin;
        for (c0, l) in lane_blocks(self.isa, cin) {
            with_lanes!(
                self.isa,
                l,
                input_tile,
                src.add(c0),
                rs,
                cin,
                v.add(c0),
                pstride
            );
        }
    }

    /// `m (rows x cpad) = v (rows x cin) * U_p`, rows at strides cin / cpad.
    fn gemm(&self, p: usize, v: *const f32, m: *mut f32, rows: usize) {
        let (mr, nr, cin) = (self.isa.mr(), self.isa.nr(), self.s.cin);
        let zero = [0isize];
        for panel in 0..self.npanel {
            let mut i0 = 0;
            while i0 < rows {
                let r = mr.min(rows - i0);
                let t = TileArgs {
                    k: cin,
                    nseg: 1,
                    seg_a: zero.as_ptr(),
                    // SAFETY (pointer arithmetic): rows i0..i0+r inside the caller's v and m.
                    a: unsafe { v.add(i0 * cin) },
                    rsa: cin,
                    csa: 1,
                    b: self.u[(p * self.npanel + panel) * cin * nr..].as_ptr(),
                    ldb: nr,
                    c: unsafe { m.add(i0 * self.cpad + panel * nr) },
                    ldc: self.cpad,
                    mr: r,
                    ncols: nr,
                    accumulate: false,
                    bias: std::ptr::null(),
                    act: Act::Identity,
                };
                // SAFETY: A rows inside v, B panel inside u, C rows inside m.
                unsafe { microkernel::run(self.isa, &t) };
                i0 += r;
            }
        }
    }

    /// Inverse-transforms tile `g` from `m` (point `p` at `m + p*pstride`) into the output.
    fn output(&self, g: usize, m: *const f32, pstride: usize) {
        let (nn, tyi, txi) = self.tile(g);
        let (ho, wo, cout) = (self.s.ho(), self.s.wo(), self.s.cout);
        let (oy, ox) = (4 * tyi, 4 * txi);
        let (rows, cols) = (4.min(ho - oy), 4.min(wo - ox));
        for (c0, l) in lane_blocks(self.isa, cout) {
            // SAFETY: the valid outputs of tile g are written by its task only.
            unsafe {
                let b = self.bias.map_or(std::ptr::null(), |b| b.as_ptr().add(c0));
                let dst = self.out.ptr().add(((nn * ho + oy) * wo + ox) * cout + c0);
                with_lanes!(
                    self.isa,
                    l,
                    output_tile,
                    m.add(c0),
                    pstride,
                    b,
                    self.act,
                    dst,
                    wo * cout,
                    cout,
                    rows,
                    cols
                );
            }
        }
    }

    /// Strips of up to `T` tiles of one tile row per task, all three steps in L2.
    fn fused(&self) {
        let (cin, cpad) = (self.s.cin, self.cpad);
        let (strips, width) = self.strips();
        let rows = self.s.n * self.ty;
        (0..rows * strips).into_par_iter().for_each(|task| {
            let (row, strip) = (task / strips, task % strips);
            let tx0 = strip * width;
            let nt = width.min(self.tx - tx0);
            let g0 = row * self.tx + tx0;
            let mut v = Scratch::take(P * nt * cin);
            let mut m = Scratch::take(P * nt * cpad);
            for t in 0..nt {
                self.input(g0 + t, v[t * cin..].as_mut_ptr(), nt * cin);
            }
            for p in 0..P {
                self.gemm(
                    p,
                    v[p * nt * cin..].as_ptr(),
                    m[p * nt * cpad..].as_mut_ptr(),
                    nt,
                );
            }
            for t in 0..nt {
                self.output(g0 + t, m[t * cpad..].as_ptr(), nt * cpad);
            }
        });
    }

    /// Chunks of many tiles: transform all (parallel over tiles), 36 GEMMs (parallel over
    /// points and row blocks), inverse-transform all.
    fn phased(&self) {
        let (cin, cpad) = (self.s.cin, self.cpad);
        let total = self.s.n * self.ty * self.tx;
        let chunk = self.chunk_tiles();
        let mut v = Scratch::take(P * chunk * cin);
        let mut m = Scratch::take(P * chunk * cpad);
        let (vp, mp) = (SharedMut(v.as_mut_ptr()), SharedMut(m.as_mut_ptr()));
        let mut g0 = 0;
        while g0 < total {
            let nt = chunk.min(total - g0);
            // SAFETY (all three phases): every task touches its own tile's or its own
            // (point, row block)'s part of v and m.
            (0..nt).into_par_iter().for_each(|t| {
                self.input(g0 + t, unsafe { vp.ptr().add(t * cin) }, nt * cin);
            });
            // One job per point: U_p stays in L2 while all row blocks of V_p stream by.
            (0..P).into_par_iter().for_each(|p| {
                let v = unsafe { vp.ptr().add(p * nt * cin) };
                let m = unsafe { mp.ptr().add(p * nt * cpad) };
                self.gemm(p, v, m, nt);
            });
            (0..nt).into_par_iter().for_each(|t| {
                self.output(g0 + t, unsafe { mp.ptr().add(t * cpad) }, nt * cpad);
            });
            g0 += nt;
        }
    }
}

// SAFETY: the raw output pointer is only written through disjoint tiles (see `output`).
unsafe impl Sync for Kernels<'_> {}

/// Weight gradient of the Winograd convolution (stride 1, 3x3, `pad = 1`): with
/// `V = B^T d B` of the input tiles and `D = A dY A^T` of the (zero-extended) output
/// gradient tiles, `dU_p = sum over tiles V_p^T D_p` per point (GEMMs whose reduction
/// runs over tiles) and `dW = G^T dU G`: the exact adjoint of the forward transform, with
/// about 4x fewer GEMM FLOPs than the direct weight gradient. Writes OIHW `dw`.
pub fn weight_grad(
    isa: Isa,
    x: &[f32],
    s: &WinoShape,
    padding: Padding,
    dy: &[f32],
    dw: &mut [f32],
) {
    let g = GradKernels {
        k: Kernels::new(
            isa,
            s,
            x,
            padding,
            &[],
            None,
            Act::Identity,
            SharedMut(std::ptr::null_mut()),
        ),
        dy,
    };
    let cpad = g.k.cpad;
    let ulen = P * s.cin * cpad;
    let du = if fused_fits(s.cin, cpad) {
        g.fused(ulen)
    } else {
        g.phased(ulen)
    };
    // dW[co][ci] = G^T dU[ci][co] G, parallel over ci with contiguous reads along co.
    let gt = |u: [f32; A]| -> [f32; 3] {
        [
            u[0] / 4.0 - (u[1] + u[2]) / 6.0 + (u[3] + u[4]) / 24.0,
            (u[2] - u[1]) / 6.0 + (u[3] - u[4]) / 12.0,
            (u[3] + u[4] - u[1] - u[2]) / 6.0 + u[5],
        ]
    };
    let (cin, cout) = (s.cin, s.cout);
    let dwp = SharedMut(dw.as_mut_ptr());
    (0..cin).into_par_iter().for_each(|ci| {
        for co in 0..cout {
            let at = |p: usize| du[(p * cin + ci) * cpad + co];
            // t = G^T dU (3 x 6), then rows of t through G (3 x 3).
            let cols: [[f32; 3]; A] =
                std::array::from_fn(|c| gt(std::array::from_fn(|r| at(r * A + c))));
            for a in 0..3 {
                let r = gt(std::array::from_fn(|c| cols[c][a]));
                // SAFETY: dw holds cout*cin*9 values; (co, ci) is written by this task only.
                unsafe {
                    std::ptr::copy_nonoverlapping(
                        r.as_ptr(),
                        dwp.ptr().add((co * cin + ci) * 9 + a * 3),
                        3,
                    );
                }
            }
        }
    });
}

/// The weight-gradient steps on top of the forward's tile geometry.
struct GradKernels<'a> {
    k: Kernels<'a>,
    dy: &'a [f32],
}

impl GradKernels<'_> {
    /// `A dY A^T` of tile `g` into `d` (point `p` at `d + p*pstride`).
    fn grad(&self, g: usize, d: *mut f32, pstride: usize) {
        let k = &self.k;
        let (nn, tyi, txi) = k.tile(g);
        let (ho, wo, cout) = (k.s.ho(), k.s.wo(), k.s.cout);
        let (oy, ox) = (4 * tyi, 4 * txi);
        let (rows, cols) = (4.min(ho - oy), 4.min(wo - ox));
        let base = ((nn * ho + oy) * wo + ox) * cout;
        for (c0, l) in lane_blocks(k.isa, cout) {
            // SAFETY: reads the valid rows x cols of the tile inside dy; the caller gives d
            // room for 36 points at pstride.
            unsafe {
                let src = self.dy.as_ptr().add(base + c0);
                with_lanes!(
                    k.isa,
                    l,
                    grad_tile,
                    src,
                    wo * cout,
                    cout,
                    rows,
                    cols,
                    d.add(c0),
                    pstride
                );
            }
        }
    }

    /// `du_p[ci0..ci1] += V_p^T D_p` over `nt` tiles (V rows at stride cin, D at cpad).
    fn gemm(
        &self,
        v: *const f32,
        d: *const f32,
        nt: usize,
        du: *mut f32,
        ci: std::ops::Range<usize>,
    ) {
        let k = &self.k;
        let (mr, nr, cin, cpad) = (k.isa.mr(), k.isa.nr(), k.s.cin, k.cpad);
        let zero = [0isize];
        let mut ci0 = ci.start;
        while ci0 < ci.end {
            let m = mr.min(ci.end - ci0);
            for panel in 0..k.npanel {
                let t = TileArgs {
                    k: nt,
                    nseg: 1,
                    seg_a: zero.as_ptr(),
                    // SAFETY (pointer arithmetic): inside the caller's buffers.
                    a: unsafe { v.add(ci0) },
                    rsa: 1,
                    csa: cin,
                    b: unsafe { d.add(panel * nr) },
                    ldb: cpad,
                    c: unsafe { du.add(ci0 * cpad + panel * nr) },
                    ldc: cpad,
                    mr: m,
                    ncols: nr,
                    accumulate: true,
                    bias: std::ptr::null(),
                    act: Act::Identity,
                };
                // SAFETY: A = channels of nt tile rows of v, B = nt rows of nr in d,
                // C = m rows of this job's part of du.
                unsafe { microkernel::run(k.isa, &t) };
            }
            ci0 += m;
        }
    }

    /// Strips of tiles per task, one `dU` per rayon fold, summed at the end.
    fn fused(&self, ulen: usize) -> Vec<f32> {
        let k = &self.k;
        let (cin, cpad) = (k.s.cin, k.cpad);
        let (strips, width) = k.strips();
        let rows = k.s.n * k.ty;
        (0..rows * strips)
            .into_par_iter()
            .fold(
                || vec![0.0f32; ulen],
                |mut du, task| {
                    let (row, strip) = (task / strips, task % strips);
                    let tx0 = strip * width;
                    let nt = width.min(k.tx - tx0);
                    let g0 = row * k.tx + tx0;
                    let mut v = Scratch::take(P * nt * cin);
                    let mut d = Scratch::take(P * nt * cpad);
                    for t in 0..nt {
                        k.input(g0 + t, v[t * cin..].as_mut_ptr(), nt * cin);
                        self.grad(g0 + t, d[t * cpad..].as_mut_ptr(), nt * cpad);
                    }
                    for p in 0..P {
                        let dup = du[p * cin * cpad..].as_mut_ptr();
                        self.gemm(
                            v[p * nt * cin..].as_ptr(),
                            d[p * nt * cpad..].as_ptr(),
                            nt,
                            dup,
                            0..cin,
                        );
                    }
                    du
                },
            )
            .reduce_with(conv::add_vecs)
            .unwrap_or_else(|| vec![0.0; ulen])
    }

    /// Chunks of many tiles: transform all, then GEMMs parallel over (point, channel
    /// block), each job owning its part of the single `dU`.
    fn phased(&self, ulen: usize) -> Vec<f32> {
        let k = &self.k;
        let (cin, cpad) = (k.s.cin, k.cpad);
        let total = k.s.n * k.ty * k.tx;
        let chunk = k.chunk_tiles();
        let mut v = Scratch::take(P * chunk * cin);
        let mut d = Scratch::take(P * chunk * cpad);
        let mut du = vec![0.0f32; ulen];
        let (vp, dp, dup) = (
            SharedMut(v.as_mut_ptr()),
            SharedMut(d.as_mut_ptr()),
            SharedMut(du.as_mut_ptr()),
        );
        let mut g0 = 0;
        while g0 < total {
            let nt = chunk.min(total - g0);
            // SAFETY (both phases): every task touches its own tile's part of v and d, or
            // its own (point, channel block) of du.
            (0..nt).into_par_iter().for_each(|t| {
                k.input(g0 + t, unsafe { vp.ptr().add(t * cin) }, nt * cin);
                self.grad(g0 + t, unsafe { dp.ptr().add(t * cpad) }, nt * cpad);
            });
            // One job per point: D_p and V_p stay in L2 across the channel blocks.
            (0..P).into_par_iter().for_each(|p| {
                let v = unsafe { vp.ptr().add(p * nt * cin) };
                let d = unsafe { dp.ptr().add(p * nt * cpad) };
                let du = unsafe { dup.ptr().add(p * cin * cpad) };
                self.gemm(v, d, nt, du, 0..cin);
            });
            g0 += nt;
        }
        du
    }
}

// SAFETY: as for `Kernels`; `dy` is only read.
unsafe impl Sync for GradKernels<'_> {}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::conv::tests::{rand_vec, rel_err};
    use crate::kernels::conv::{self, ConvShape, PadMode};

    /// [`conv3x3`] and [`weight_grad`] called directly (whatever [`suits`] says) against
    /// the direct drivers, on layers taking both schedules (fused strips and phased chunks).
    #[test]
    fn matches_direct_convolution() {
        for isa in Isa::available() {
            let mut schedules = [false; 2];
            for &(n, h, w, cin, cout, pad) in &[
                (1, 8, 16, 16, 32usize, Padding::PANORAMA),
                (2, 7, 13, 20, 17, Padding::ZERO),
                (
                    1,
                    5,
                    6,
                    33,
                    40,
                    Padding {
                        rows: PadMode::Replicate,
                        cols: PadMode::Circular,
                    },
                ),
                (1, 16, 40, 64, 64, Padding::PANORAMA),
                // Transformed weights beyond L2: the phased schedule.
                (1, 6, 9, 112, 120, Padding::PANORAMA),
            ] {
                schedules[fused_fits(cin, cout.div_ceil(isa.nr()) * isa.nr()) as usize] = true;
                let s = ConvShape {
                    n,
                    h,
                    w,
                    cin,
                    cout,
                    k: 3,
                    stride: 1,
                };
                let x = rand_vec(s.in_len(), 3);
                let wt = rand_vec(s.weight_len(), 4);
                let b = rand_vec(cout, 5);
                let act = Act::LeakyRelu(0.1);
                let mut direct = vec![0.0; s.out_len()];
                conv::forward_direct(isa, &x, &s, pad, &wt, Some(&b), act, &mut direct).unwrap();
                let ws = WinoShape {
                    n,
                    h,
                    w,
                    cin,
                    cout,
                    pad: 1,
                };
                let u = pack_weights(isa, &wt, cin, cout, false);
                let mut wino = vec![0.0; s.out_len()];
                conv3x3(isa, &x, &ws, pad, &u, Some(&b), act, &mut wino);
                let e = rel_err(&wino, &direct);
                assert!(e < 2e-5, "{isa:?} {s:?}: relative error {e}");
                let dyv = rand_vec(s.out_len(), 6);
                let mut dw_direct = vec![0.0; s.weight_len()];
                conv::weight_grad_direct(isa, &x, &s, pad, &dyv, &mut dw_direct, None).unwrap();
                let mut dw = vec![0.0; s.weight_len()];
                weight_grad(isa, &x, &ws, pad, &dyv, &mut dw);
                let e = rel_err(&dw, &dw_direct);
                assert!(
                    e < 2e-5,
                    "{isa:?} {s:?}: weight gradient relative error {e}"
                );
            }
            assert_eq!(schedules, [true, true], "{isa:?}: both schedules tested");
        }
    }
}
