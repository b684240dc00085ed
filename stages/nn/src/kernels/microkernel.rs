//! GEMM micro-kernels: one `mr x nr` tile of `C = act(A * B [+ C] + bias)`, with the
//! reduction split into segments (the taps of a convolution, the rows of an image), so a
//! whole 3x3 convolution of a tile runs with its accumulators in registers.
//!
//! Hand-written because the convolution drivers need what a packed-GEMM library does not
//! offer: A read in place from a padded NHWC image through per-segment offsets and
//! arbitrary row/column strides (no im2col copy), and a fused bias + activation store.
//! Three implementations, chosen at run time: AVX-512F (14x32), AVX2+FMA (6x16) and a
//! portable one (4x16, auto-vectorised).

use std::sync::OnceLock;

/// The instruction set a kernel is compiled for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    /// AVX-512F, 14 x 32 tiles.
    Avx512,
    /// AVX2 with FMA, 6 x 16 tiles.
    Avx2,
    /// Plain Rust, 4 x 16 tiles.
    Portable,
}

impl Isa {
    /// The best instruction set of this CPU. `PANO_NN_ISA=portable|avx2|avx512` forces a
    /// (supported) lower one, for testing the fallbacks.
    pub fn detect() -> Isa {
        static ISA: OnceLock<Isa> = OnceLock::new();
        *ISA.get_or_init(|| {
            let best = Self::available().first().copied().unwrap_or(Isa::Portable);
            match std::env::var("PANO_NN_ISA").ok().as_deref() {
                Some("portable") => Isa::Portable,
                Some("avx2") if Self::available().contains(&Isa::Avx2) => Isa::Avx2,
                _ => best,
            }
        })
    }

    /// Every instruction set this CPU can run, best first.
    pub fn available() -> Vec<Isa> {
        let mut v = Vec::new();
        #[cfg(target_arch = "x86_64")]
        {
            if is_x86_feature_detected!("avx512f") {
                v.push(Isa::Avx512);
            }
            if is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma") {
                v.push(Isa::Avx2);
            }
        }
        v.push(Isa::Portable);
        v
    }

    /// Rows of a tile (the broadcast operand A).
    pub fn mr(self) -> usize {
        match self {
            Isa::Avx512 => 14,
            Isa::Avx2 => 6,
            Isa::Portable => 4,
        }
    }

    /// Columns of a tile (the vector operand B); packed B panels are this wide.
    pub fn nr(self) -> usize {
        match self {
            Isa::Avx512 => 32,
            Isa::Avx2 | Isa::Portable => 16,
        }
    }
}

/// Activation fused into the store of a tile.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Act {
    Identity,
    Relu,
    /// `max(x, slope * x)`, for `0 <= slope <= 1`.
    LeakyRelu(f32),
}

impl Act {
    #[inline(always)]
    pub fn apply(self, v: f32) -> f32 {
        match self {
            Act::Identity => v,
            Act::Relu => v.max(0.0),
            Act::LeakyRelu(s) => v.max(v * s),
        }
    }
}

/// One tile job. All pointers are raw because the drivers hand out disjoint tiles of shared
/// buffers to several threads; see [`run`] for the contract.
#[derive(Clone, Copy, Debug)]
pub struct TileArgs {
    /// Reduction length of one segment.
    pub k: usize,
    /// Number of segments; segment `s` reads A at `a + seg_a[s]` and B rows
    /// `s*k .. (s+1)*k`.
    pub nseg: usize,
    pub seg_a: *const isize,
    pub a: *const f32,
    /// A element (i, kk) of a segment is at `a + seg_a[s] + i*rsa + kk*csa`.
    pub rsa: usize,
    pub csa: usize,
    /// B row `r` (nr contiguous values) is at `b + r*ldb`.
    pub b: *const f32,
    pub ldb: usize,
    /// C row `i` (ncols values) is at `c + i*ldc`.
    pub c: *mut f32,
    pub ldc: usize,
    /// Rows computed, `1..=mr`.
    pub mr: usize,
    /// Columns stored, `1..=nr`.
    pub ncols: usize,
    /// Add the existing C before the bias and the activation.
    pub accumulate: bool,
    /// `nr` bias values, or null.
    pub bias: *const f32,
    pub act: Act,
}

/// Runs one tile on `isa`.
///
/// # Safety
/// Every A element named by the fields must be readable, every B row readable for `nr`
/// values, `bias` (if not null) for `nr` values, every C row readable and writable for
/// `ncols` values, and no other thread may touch that C tile meanwhile. `isa` must be one of
/// [`Isa::available`], `1 <= mr <= isa.mr()`, `1 <= ncols <= isa.nr()`.
pub unsafe fn run(isa: Isa, t: &TileArgs) {
    debug_assert!(t.mr >= 1 && t.mr <= isa.mr() && t.ncols >= 1 && t.ncols <= isa.nr());
    match isa {
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => x86::run512(t),
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => x86::run256(t),
        _ => portable::run(t),
    }
}

mod portable {
    //! Plain-Rust tile kernel (4 x 16), written so LLVM vectorises the column loop.
    use super::TileArgs;

    const MR: usize = 4;
    const NR: usize = 16;

    pub unsafe fn run(t: &TileArgs) {
        let mut acc = [[0.0f32; NR]; MR];
        let mut b = t.b;
        for s in 0..t.nseg {
            let a = t.a.offset(*t.seg_a.add(s));
            for kk in 0..t.k {
                let bk = std::slice::from_raw_parts(b.add(kk * t.ldb), NR);
                let ak = a.add(kk * t.csa);
                for (i, row) in acc.iter_mut().enumerate().take(t.mr) {
                    let av = *ak.add(i * t.rsa);
                    for (r, &bv) in row.iter_mut().zip(bk) {
                        *r += av * bv;
                    }
                }
            }
            b = b.add(t.k * t.ldb);
        }
        for (i, row) in acc.iter().enumerate().take(t.mr) {
            let c = std::slice::from_raw_parts_mut(t.c.add(i * t.ldc), t.ncols);
            for (j, cv) in c.iter_mut().enumerate() {
                let mut v = row[j];
                if t.accumulate {
                    v += *cv;
                }
                if !t.bias.is_null() {
                    v += *t.bias.add(j);
                }
                *cv = t.act.apply(v);
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    //! AVX-512F (14 x 32) and AVX2+FMA (6 x 16) tile kernels. The row count is a const
    //! generic so the accumulators stay in registers; `run*` dispatch on `mr`.
    use super::{Act, TileArgs};
    use std::arch::x86_64::*;

    macro_rules! dispatch {
        ($f:ident, $t:expr, $($m:literal)+) => {
            match $t.mr {
                $($m => $f::<$m>($t),)+
                _ => unreachable!("tile rows out of range"),
            }
        };
    }

    /// The reduction of a tile into `acc` (`MR` rows of two vectors of `half` lanes), the
    /// same loop for both vector widths (a macro, so it compiles inside each kernel's
    /// `target_feature` function).
    macro_rules! reduce {
        ($t:expr, $acc:ident, $half:literal, $load:ident, $set1:ident, $fmadd:ident) => {{
            let (k, rsa, csa, ldb) = ($t.k, $t.rsa, $t.csa, $t.ldb);
            let mut b = $t.b;
            for s in 0..$t.nseg {
                let a = $t.a.offset(*$t.seg_a.add(s));
                for kk in 0..k {
                    let bk = b.add(kk * ldb);
                    let b0 = $load(bk);
                    let b1 = $load(bk.add($half));
                    let ak = a.add(kk * csa);
                    for (i, row) in $acc.iter_mut().enumerate() {
                        let av = $set1(*ak.add(i * rsa));
                        row[0] = $fmadd(av, b0, row[0]);
                        row[1] = $fmadd(av, b1, row[1]);
                    }
                }
                b = b.add(k * ldb);
            }
        }};
    }

    pub unsafe fn run512(t: &TileArgs) {
        dispatch!(k512, t, 1 2 3 4 5 6 7 8 9 10 11 12 13 14)
    }

    pub unsafe fn run256(t: &TileArgs) {
        dispatch!(k256, t, 1 2 3 4 5 6)
    }

    #[inline(always)]
    unsafe fn act512(v: __m512, act: Act) -> __m512 {
        match act {
            Act::Identity => v,
            Act::Relu => _mm512_max_ps(v, _mm512_setzero_ps()),
            Act::LeakyRelu(s) => _mm512_max_ps(v, _mm512_mul_ps(v, _mm512_set1_ps(s))),
        }
    }

    #[target_feature(enable = "avx512f")]
    unsafe fn k512<const MR: usize>(t: &TileArgs) {
        let mut acc = [[_mm512_setzero_ps(); 2]; MR];
        reduce!(t, acc, 16, _mm512_loadu_ps, _mm512_set1_ps, _mm512_fmadd_ps);
        let n0 = t.ncols.min(16);
        let n1 = t.ncols.saturating_sub(16);
        let m0: __mmask16 = if n0 >= 16 { 0xffff } else { (1u16 << n0) - 1 };
        let m1: __mmask16 = if n1 >= 16 { 0xffff } else { (1u16 << n1) - 1 };
        let (bias0, bias1) = if t.bias.is_null() {
            (_mm512_setzero_ps(), _mm512_setzero_ps())
        } else {
            (_mm512_loadu_ps(t.bias), _mm512_loadu_ps(t.bias.add(16)))
        };
        for (i, row) in acc.iter().enumerate() {
            let c = t.c.add(i * t.ldc);
            let mut v0 = _mm512_add_ps(row[0], bias0);
            let mut v1 = _mm512_add_ps(row[1], bias1);
            if t.accumulate {
                v0 = _mm512_add_ps(v0, _mm512_maskz_loadu_ps(m0, c));
                if m1 != 0 {
                    v1 = _mm512_add_ps(v1, _mm512_maskz_loadu_ps(m1, c.add(16)));
                }
            }
            _mm512_mask_storeu_ps(c, m0, act512(v0, t.act));
            if m1 != 0 {
                _mm512_mask_storeu_ps(c.add(16), m1, act512(v1, t.act));
            }
        }
    }

    #[inline(always)]
    unsafe fn act256(v: __m256, act: Act) -> __m256 {
        match act {
            Act::Identity => v,
            Act::Relu => _mm256_max_ps(v, _mm256_setzero_ps()),
            Act::LeakyRelu(s) => _mm256_max_ps(v, _mm256_mul_ps(v, _mm256_set1_ps(s))),
        }
    }

    #[target_feature(enable = "avx2,fma")]
    unsafe fn k256<const MR: usize>(t: &TileArgs) {
        let mut acc = [[_mm256_setzero_ps(); 2]; MR];
        reduce!(t, acc, 8, _mm256_loadu_ps, _mm256_set1_ps, _mm256_fmadd_ps);
        let (bias0, bias1) = if t.bias.is_null() {
            (_mm256_setzero_ps(), _mm256_setzero_ps())
        } else {
            (_mm256_loadu_ps(t.bias), _mm256_loadu_ps(t.bias.add(8)))
        };
        let full = t.ncols == 16;
        for (i, row) in acc.iter().enumerate() {
            let c = t.c.add(i * t.ldc);
            let mut tmp = [0.0f32; 16];
            if t.accumulate {
                if full {
                    tmp.copy_from_slice(std::slice::from_raw_parts(c, 16));
                } else {
                    tmp[..t.ncols].copy_from_slice(std::slice::from_raw_parts(c, t.ncols));
                }
            }
            let v0 = act256(
                _mm256_add_ps(_mm256_add_ps(row[0], bias0), _mm256_loadu_ps(tmp.as_ptr())),
                t.act,
            );
            let v1 = act256(
                _mm256_add_ps(
                    _mm256_add_ps(row[1], bias1),
                    _mm256_loadu_ps(tmp.as_ptr().add(8)),
                ),
                t.act,
            );
            if full {
                _mm256_storeu_ps(c, v0);
                _mm256_storeu_ps(c.add(8), v1);
            } else {
                _mm256_storeu_ps(tmp.as_mut_ptr(), v0);
                _mm256_storeu_ps(tmp.as_mut_ptr().add(8), v1);
                std::slice::from_raw_parts_mut(c, t.ncols).copy_from_slice(&tmp[..t.ncols]);
            }
        }
    }
}
