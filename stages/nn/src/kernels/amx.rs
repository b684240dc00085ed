//! AMX tiles: the one-time tile-state request to Linux, the per-thread tile configuration,
//! and the `tdpbf16ps` block kernels behind [`super::tilegemm`].
//!
//! Written with inline `asm!` because the AMX intrinsics are not stable in Rust 1.95.
//! Tile use: `tmm0..tmm3` the fp32 accumulators of a 32 x 32 block (2 x 2 tiles of
//! 16 x 16), `tmm4`/`tmm5` the two A tiles (16 rows x 32 bf16), `tmm6`/`tmm7` the two B
//! tiles (16 VNNI pair rows x 16 columns x 2 bf16). Every tile is configured 16 rows x
//! 64 bytes.

#[cfg(target_arch = "x86_64")]
use super::tilegemm::Block;

/// Whether this CPU has AMX-BF16 and Linux granted this process the tile state.
/// Requested once (`arch_prctl(ARCH_REQ_XCOMP_PERM, XFEATURE_XTILEDATA)`); `false`
/// where the CPU lacks AMX or the kernel refuses.
pub fn enable() -> bool {
    static OK: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    *OK.get_or_init(request)
}

#[cfg(all(target_arch = "x86_64", target_os = "linux"))]
fn request() -> bool {
    use std::arch::x86_64::__cpuid_count;
    // CPUID.(EAX=7, ECX=0):EDX bit 22 = AMX-BF16, bit 24 = AMX-TILE.
    let leaf = __cpuid_count(7, 0);
    if leaf.edx & (1 << 22) == 0 || leaf.edx & (1 << 24) == 0 {
        return false;
    }
    const ARCH_REQ_XCOMP_PERM: libc::c_long = 0x1023;
    const XFEATURE_XTILEDATA: libc::c_long = 18;
    // SAFETY: a plain system call with integer arguments; it only changes this process's
    // permitted extended-state components.
    let rc = unsafe {
        libc::syscall(
            libc::SYS_arch_prctl,
            ARCH_REQ_XCOMP_PERM,
            XFEATURE_XTILEDATA,
        )
    };
    rc == 0
}

#[cfg(not(all(target_arch = "x86_64", target_os = "linux")))]
fn request() -> bool {
    false
}

#[cfg(target_arch = "x86_64")]
mod tiles {
    use super::Block;
    use std::arch::asm;
    use std::cell::Cell;

    /// The 64-byte tile configuration: palette 1, eight tiles of 16 rows x 64 bytes.
    #[repr(C, align(64))]
    struct TileConfig([u8; 64]);

    const CONFIG: TileConfig = {
        let mut c = [0u8; 64];
        c[0] = 1;
        let mut t = 0;
        while t < 8 {
            c[16 + 2 * t] = 64; // colsb, little-endian u16
            c[48 + t] = 16; // rows
            t += 1;
        }
        TileConfig(c)
    };

    thread_local! {
        static CONFIGURED: Cell<bool> = const { Cell::new(false) };
    }

    /// Loads the tile configuration on this thread once (nothing else in the process
    /// uses tiles, so it stays loaded).
    #[inline]
    fn configure() {
        CONFIGURED.with(|c| {
            if !c.get() {
                // SAFETY: AMX was enabled (callers run only on the AMX path) and the
                // configuration is a valid palette-1 layout.
                unsafe { asm!("ldtilecfg [{}]", in(reg) CONFIG.0.as_ptr(), options(nostack)) };
                c.set(true);
            }
        });
    }

    /// Runs a block of two A tiles (32 rows) by `NT` B tiles (16 or 32 columns) into
    /// `c` (row pitch `ldc` floats), starting from `c` when `b.accumulate`, else zero.
    ///
    /// # Safety
    /// The contract of [`Block`]; AMX enabled.
    pub unsafe fn block<const NT: usize>(b: &Block) {
        configure();
        let ldc_b = b.ldc * 4;
        let lda_b = b.lda * 2;
        let c0 = b.c;
        let c2 = b.c.add(16 * b.ldc);
        if b.accumulate {
            asm!(
                "tileloadd tmm0, [{c0} + {s}*1]",
                "tileloadd tmm2, [{c2} + {s}*1]",
                c0 = in(reg) c0, c2 = in(reg) c2, s = in(reg) ldc_b, options(nostack)
            );
            if NT == 2 {
                asm!(
                    "tileloadd tmm1, [{c0} + {s}*1]",
                    "tileloadd tmm3, [{c2} + {s}*1]",
                    c0 = in(reg) c0.add(16), c2 = in(reg) c2.add(16), s = in(reg) ldc_b,
                    options(nostack)
                );
            }
        } else {
            asm!(
                "tilezero tmm0",
                "tilezero tmm1",
                "tilezero tmm2",
                "tilezero tmm3",
                options(nostack)
            );
        }
        for s in 0..b.nseg {
            let mut pa = b.a.offset(*b.seg_a.add(s));
            let mut pb = b.b.offset(*b.seg_b.add(s));
            for _ in 0..b.kc {
                let pa2 = pa.add(16 * b.lda);
                if NT == 2 {
                    asm!(
                        "tileloadd tmm4, [{a} + {sa}*1]",
                        "tileloadd tmm6, [{b} + {sb}*1]",
                        "tileloadd tmm7, [{b2} + {sb}*1]",
                        "tdpbf16ps tmm0, tmm4, tmm6",
                        "tileloadd tmm5, [{a2} + {sa}*1]",
                        "tdpbf16ps tmm1, tmm4, tmm7",
                        "tdpbf16ps tmm2, tmm5, tmm6",
                        "tdpbf16ps tmm3, tmm5, tmm7",
                        a = in(reg) pa, a2 = in(reg) pa2, sa = in(reg) lda_b,
                        b = in(reg) pb, b2 = in(reg) pb.add(512), sb = in(reg) 64usize,
                        options(nostack)
                    );
                } else {
                    asm!(
                        "tileloadd tmm4, [{a} + {sa}*1]",
                        "tileloadd tmm6, [{b} + {sb}*1]",
                        "tdpbf16ps tmm0, tmm4, tmm6",
                        "tileloadd tmm5, [{a2} + {sa}*1]",
                        "tdpbf16ps tmm2, tmm5, tmm6",
                        a = in(reg) pa, a2 = in(reg) pa2, sa = in(reg) lda_b,
                        b = in(reg) pb, sb = in(reg) 64usize,
                        options(nostack)
                    );
                }
                pa = pa.add(b.a_chunk);
                pb = pb.add(b.b_chunk);
            }
        }
        asm!(
            "tilestored [{c0} + {s}*1], tmm0",
            "tilestored [{c2} + {s}*1], tmm2",
            c0 = in(reg) c0, c2 = in(reg) c2, s = in(reg) ldc_b, options(nostack)
        );
        if NT == 2 {
            asm!(
                "tilestored [{c0} + {s}*1], tmm1",
                "tilestored [{c2} + {s}*1], tmm3",
                c0 = in(reg) c0.add(16), c2 = in(reg) c2.add(16), s = in(reg) ldc_b,
                options(nostack)
            );
        }
    }
}

/// Runs `b` on the AMX tiles (32 rows; 16 or 32 columns as `b.nt`).
///
/// # Safety
/// The contract of [`Block`] for 32 rows, and [`enable`] returned `true`.
#[cfg(target_arch = "x86_64")]
pub unsafe fn run(b: &Block) {
    if b.nt == 2 {
        tiles::block::<2>(b)
    } else {
        tiles::block::<1>(b)
    }
}
