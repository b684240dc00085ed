//! The bf16 GEMM block behind the bf16 convolutions: `C (32 x 16·nt, fp32) [+]= sum over
//! segments and 32-wide reduction chunks of A (32 x 32 bf16) * B (32 x 16·nt bf16)`, run on
//! AMX tiles or AVX512-BF16 vectors with the same operand layouts; plus the bf16
//! conversions, the VNNI weight packing and the fused bias + activation store.
//!
//! Layouts (bf16 values as `u16` bit patterns):
//! - A: row-major; element (row `i`, reduction `kk`) of chunk `q` of segment `s` is at
//!   `a + seg_a[s] + q * a_chunk + i * lda + kk`, `kk < 32` contiguous.
//! - B: VNNI blocks of 16 columns: pair row `r` (reductions `2r`, `2r + 1`) of column
//!   block `j` of chunk `q` of segment `s` is the 32 values at
//!   `b + seg_b[s] + q * b_chunk + j * 512 + 32 r`, column `c`'s pair at `2c`, `2c + 1`.
//!   [`pack_vnni`] writes this layout for weights.

use super::microkernel::Act;
use super::scratch::Scratch;
use crate::precision::Bf16Path;
use rayon::prelude::*;

/// Values of one VNNI B block (16 pair rows x 16 columns x 2).
pub const BLOCK_B: usize = 512;

/// One block job; raw pointers because the drivers hand disjoint blocks of shared
/// buffers to several threads.
#[derive(Clone, Copy, Debug)]
pub struct Block {
    pub a: *const u16,
    /// Values between A rows.
    pub lda: usize,
    pub b: *const u16,
    pub nseg: usize,
    pub seg_a: *const isize,
    pub seg_b: *const isize,
    /// 32-wide reduction chunks per segment.
    pub kc: usize,
    pub a_chunk: usize,
    pub b_chunk: usize,
    /// Column blocks of 16 (1 or 2).
    pub nt: usize,
    /// C: 32 rows of `16 * nt` floats, row pitch `ldc`.
    pub c: *mut f32,
    pub ldc: usize,
    /// Add to the existing C instead of overwriting it.
    pub accumulate: bool,
}

/// Runs one block on `path` (`Amx` or `Avx512Bf16`).
///
/// # Safety
/// All 32 A rows of every chunk readable for 32 values, every B block named readable,
/// all 32 C rows readable and writable for `16 * nt` floats and touched by no other
/// thread meanwhile; `path` one of [`Bf16Path::available`] other than `Fp32`.
pub unsafe fn run(path: Bf16Path, b: &Block) {
    debug_assert!(b.nt == 1 || b.nt == 2);
    match path {
        #[cfg(target_arch = "x86_64")]
        Bf16Path::Amx => super::amx::run(b),
        #[cfg(target_arch = "x86_64")]
        Bf16Path::Avx512Bf16 => x86::run(b),
        _ => unreachable!("no bf16 block kernel on the fp32 path"),
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    //! The AVX512-BF16 block: rows in groups of 8, `8 x nt` accumulators of 16 lanes,
    //! one `vdpbf16ps` per row, column block and reduction pair.
    use super::{Block, BLOCK_B};
    use std::arch::x86_64::*;

    pub unsafe fn run(b: &Block) {
        if b.nt == 2 {
            block::<2>(b)
        } else {
            block::<1>(b)
        }
    }

    #[target_feature(enable = "avx512f,avx512bf16")]
    unsafe fn block<const NT: usize>(b: &Block) {
        for g in 0..4 {
            let mut acc = [[_mm512_setzero_ps(); NT]; 8];
            if b.accumulate {
                for (i, row) in acc.iter_mut().enumerate() {
                    for (j, v) in row.iter_mut().enumerate() {
                        *v = _mm512_loadu_ps(b.c.add((g * 8 + i) * b.ldc + 16 * j));
                    }
                }
            }
            for s in 0..b.nseg {
                let mut pa = b.a.offset(*b.seg_a.add(s)).add(g * 8 * b.lda);
                let mut pb = b.b.offset(*b.seg_b.add(s));
                for _ in 0..b.kc {
                    for p in 0..16 {
                        let mut bv = [_mm512_setzero_si512(); NT];
                        for (j, v) in bv.iter_mut().enumerate() {
                            *v = _mm512_loadu_si512(pb.add(j * BLOCK_B + 32 * p) as *const _);
                        }
                        for (i, row) in acc.iter_mut().enumerate() {
                            let pair = (pa.add(i * b.lda + 2 * p) as *const i32).read_unaligned();
                            let av: __m512bh = std::mem::transmute(_mm512_set1_epi32(pair));
                            for (j, v) in row.iter_mut().enumerate() {
                                *v = _mm512_dpbf16_ps(
                                    *v,
                                    av,
                                    std::mem::transmute::<__m512i, __m512bh>(bv[j]),
                                );
                            }
                        }
                    }
                    pa = pa.add(b.a_chunk);
                    pb = pb.add(b.b_chunk);
                }
            }
            for (i, row) in acc.iter().enumerate() {
                for (j, v) in row.iter().enumerate() {
                    _mm512_storeu_ps(b.c.add((g * 8 + i) * b.ldc + 16 * j), *v);
                }
            }
        }
    }
}

/// `x` rounded to the nearest bf16 (ties to even), as its bit pattern.
#[inline]
pub fn to_bf16(x: f32) -> u16 {
    half::bf16::from_f32(x).to_bits()
}

/// Whether the CPU has AVX512-BF16 (cached: [`convert`] runs once per pixel).
fn has_avx512bf16() -> bool {
    static HAS: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *HAS.get_or_init(|| Bf16Path::available().contains(&Bf16Path::Avx512Bf16))
}

/// `dst[i] = bf16(src[i])`.
pub fn convert(src: &[f32], dst: &mut [u16]) {
    debug_assert_eq!(src.len(), dst.len());
    #[cfg(target_arch = "x86_64")]
    if has_avx512bf16() {
        // SAFETY: the CPU has AVX512-BF16 (checked just above).
        unsafe { convert512(src, dst) };
        return;
    }
    dst.iter_mut().zip(src).for_each(|(d, &s)| *d = to_bf16(s));
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bf16")]
unsafe fn convert512(src: &[f32], dst: &mut [u16]) {
    use std::arch::x86_64::*;
    let n = src.len().min(dst.len());
    let mut i = 0;
    while i + 16 <= n {
        let v = _mm512_cvtneps_pbh(_mm512_loadu_ps(src.as_ptr().add(i)));
        _mm256_storeu_si256(
            dst.as_mut_ptr().add(i) as *mut __m256i,
            std::mem::transmute::<__m256bh, __m256i>(v),
        );
        i += 16;
    }
    if i < n {
        let m: __mmask16 = (1u16 << (n - i)) - 1;
        let v = _mm512_cvtneps_pbh(_mm512_maskz_loadu_ps(m, src.as_ptr().add(i)));
        _mm256_mask_storeu_epi16(
            dst.as_mut_ptr().add(i) as *mut i16,
            m,
            std::mem::transmute::<__m256bh, __m256i>(v),
        );
    }
}

/// A pooled buffer of `len` bf16 values (unspecified initialised contents), borrowed from
/// the f32 scratch pool.
pub struct Bf16Buf {
    buf: Scratch,
    len: usize,
}

impl Bf16Buf {
    pub fn take(len: usize) -> Bf16Buf {
        Bf16Buf {
            buf: Scratch::take(len.div_ceil(2)),
            len,
        }
    }

    pub fn zeroed(len: usize) -> Bf16Buf {
        Bf16Buf {
            buf: Scratch::zeroed(len.div_ceil(2)),
            len,
        }
    }

    pub fn as_slice(&self) -> &[u16] {
        // SAFETY: the f32 buffer holds at least `len` initialised u16 values and f32's
        // alignment is larger than u16's.
        unsafe { std::slice::from_raw_parts(self.buf.as_ptr() as *const u16, self.len) }
    }

    pub fn as_mut_slice(&mut self) -> &mut [u16] {
        // SAFETY: as in `as_slice`, borrowed mutably.
        unsafe { std::slice::from_raw_parts_mut(self.buf.as_mut_ptr() as *mut u16, self.len) }
    }
}

/// B packed for [`Block`]: `ntap` segments of `kc` 32-wide reduction chunks of `nb`
/// VNNI blocks of 16 columns, stored chunk-major (`[chunk][segment][block]`); the value
/// at (segment `t`, reduction `k`, column `n`) is `value(t, k, n)` for `k < kdim`,
/// `n < ndim`, zero beyond. Segment `t` starts at `t * nb * BLOCK_B` ([`Packed::seg`]),
/// chunks are [`Packed::chunk`] apart. Each chunk is written by one task, columns outer,
/// reductions, then segments, innermost (the order of an OIHW weight's memory for the
/// forward pass).
pub struct Packed {
    pub buf: Bf16Buf,
    pub ntap: usize,
    pub kc: usize,
    pub nb: usize,
}

impl Packed {
    /// Offset of segment `t`.
    pub fn seg(&self, t: usize) -> isize {
        (t * self.nb * BLOCK_B) as isize
    }
    /// Values between reduction chunks.
    pub fn chunk(&self) -> usize {
        self.ntap * self.nb * BLOCK_B
    }
}

pub fn pack_vnni(
    ntap: usize,
    kdim: usize,
    ndim: usize,
    value: impl Fn(usize, usize, usize) -> f32 + Sync,
) -> Packed {
    let (kc, nb) = (kdim.div_ceil(32), ndim.div_ceil(16));
    let mut buf = Bf16Buf::take(kc * ntap * nb * BLOCK_B);
    buf.as_mut_slice()
        .par_chunks_mut(ntap * nb * BLOCK_B)
        .enumerate()
        .for_each(|(q, dst)| {
            dst.fill(0);
            let k1 = kdim.min(q * 32 + 32);
            for n in 0..ndim {
                let (j, c) = (n / 16, n % 16);
                for k in q * 32..k1 {
                    let (r, e) = ((k % 32) / 2, k % 2);
                    for t in 0..ntap {
                        dst[(t * nb + j) * BLOCK_B + r * 32 + 2 * c + e] = to_bf16(value(t, k, n));
                    }
                }
            }
        });
    Packed { buf, ntap, kc, nb }
}

/// Writes `rows x ncols` of a 32 x 32 block result `cbuf` to `dst` (row `i` at
/// `dst + i * pitch`): `act(c + bias)`.
///
/// # Safety
/// Every destination row writable for `ncols` floats and touched by no other thread;
/// `bias` (if not null) readable for `ncols`.
pub unsafe fn store(
    cbuf: &[f32; 1024],
    rows: usize,
    ncols: usize,
    dst: *mut f32,
    pitch: usize,
    bias: *const f32,
    act: Act,
) {
    #[cfg(target_arch = "x86_64")]
    if has_avx512bf16() {
        // The same loop compiled for AVX-512 (every bf16 path has it).
        return store512(cbuf, rows, ncols, dst, pitch, bias, act);
    }
    store_rows(cbuf, rows, ncols, dst, pitch, bias, act)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn store512(
    cbuf: &[f32; 1024],
    rows: usize,
    ncols: usize,
    dst: *mut f32,
    pitch: usize,
    bias: *const f32,
    act: Act,
) {
    store_rows(cbuf, rows, ncols, dst, pitch, bias, act)
}

#[inline(always)]
unsafe fn store_rows(
    cbuf: &[f32; 1024],
    rows: usize,
    ncols: usize,
    dst: *mut f32,
    pitch: usize,
    bias: *const f32,
    act: Act,
) {
    for i in 0..rows {
        let d = std::slice::from_raw_parts_mut(dst.add(i * pitch), ncols);
        let src = &cbuf[i * 32..i * 32 + ncols];
        if bias.is_null() {
            for (o, &v) in d.iter_mut().zip(src) {
                *o = act.apply(v);
            }
        } else {
            let bs = std::slice::from_raw_parts(bias, ncols);
            for ((o, &v), &bb) in d.iter_mut().zip(src).zip(bs) {
                *o = act.apply(v + bb);
            }
        }
    }
}

/// Peak bf16 GFLOP/s of the block kernel on `path` with every thread of the pool running
/// L1-resident blocks (64 reduction chunks of 32 x 32 x 32): the ceiling the bf16
/// convolutions are measured against.
pub fn peak_gflops(path: Bf16Path, reps: usize) -> f64 {
    if path == Bf16Path::Fp32 {
        return 0.0;
    }
    let kc = 64;
    let threads = super::threads();
    let iters = 200usize;
    let a = vec![to_bf16(0.5); 32 * 32 * kc];
    let b = vec![to_bf16(0.25); 2 * BLOCK_B * kc];
    let seg = [0isize];
    let mut best = f64::INFINITY;
    for _ in 0..reps.max(1) + 1 {
        let t = std::time::Instant::now();
        (0..threads).into_par_iter().for_each(|_| {
            let mut c = [0f32; 1024];
            let blk = Block {
                a: a.as_ptr(),
                lda: 32 * kc,
                b: b.as_ptr(),
                nseg: 1,
                seg_a: seg.as_ptr(),
                seg_b: seg.as_ptr(),
                kc,
                a_chunk: 32,
                b_chunk: 2 * BLOCK_B,
                nt: 2,
                c: c.as_mut_ptr(),
                ldc: 32,
                accumulate: false,
            };
            for _ in 0..iters {
                // SAFETY: A holds 32 rows of 32*kc values, B kc chunks of 2 blocks, C 32x32.
                unsafe { run(path, &blk) };
                std::hint::black_box(&mut c);
            }
        });
        best = best.min(t.elapsed().as_secs_f64());
    }
    (threads * iters) as f64 * 2.0 * 32.0 * 32.0 * 32.0 * kc as f64 / best / 1e9
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The block on every bf16 path against an f64 GEMM of the same bf16 values.
    #[test]
    fn block_matches_reference_gemm() {
        let paths: Vec<_> = Bf16Path::available()
            .into_iter()
            .filter(|p| *p != Bf16Path::Fp32)
            .collect();
        if paths.is_empty() {
            eprintln!("skipped: this CPU has no bf16 path (AMX or AVX512-BF16)");
            return;
        }
        let (kdim, ndim, nseg) = (64, 32, 2);
        let av = crate::kernels::conv::tests::rand_vec(nseg * 32 * kdim, 5);
        let bv = crate::kernels::conv::tests::rand_vec(nseg * kdim * ndim, 6);
        let mut a = vec![0u16; av.len()];
        convert(&av, &mut a);
        let bp = pack_vnni(nseg, kdim, ndim, |t, k, n| bv[(t * kdim + k) * ndim + n]);
        let bf = |x: f32| half::bf16::from_f32(x).to_f64();
        let seg_a: Vec<isize> = (0..nseg).map(|s| (s * 32 * kdim) as isize).collect();
        let seg_b: Vec<isize> = (0..nseg).map(|s| bp.seg(s)).collect();
        for path in paths {
            for nt in [1, 2] {
                let mut c = vec![1.0f32; 32 * 32];
                let blk = Block {
                    a: a.as_ptr(),
                    lda: kdim,
                    b: bp.buf.as_slice().as_ptr(),
                    nseg,
                    seg_a: seg_a.as_ptr(),
                    seg_b: seg_b.as_ptr(),
                    kc: bp.kc,
                    a_chunk: 32,
                    b_chunk: bp.chunk(),
                    nt,
                    c: c.as_mut_ptr(),
                    ldc: 32,
                    accumulate: true,
                };
                unsafe { run(path, &blk) };
                for i in 0..32 {
                    for n in 0..16 * nt {
                        let mut r = 1.0f64;
                        for s in 0..nseg {
                            for k in 0..kdim {
                                r += bf(av[(s * 32 + i) * kdim + k])
                                    * bf(bv[(s * kdim + k) * ndim + n]);
                            }
                        }
                        let got = c[i * 32 + n] as f64;
                        assert!((got - r).abs() < 1e-4 * (1.0 + r.abs()), "{path:?} {i} {n}");
                    }
                }
            }
        }
    }
}
