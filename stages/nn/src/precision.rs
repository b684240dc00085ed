//! Numeric precision of the convolutions: `fp32`, or `bf16` inputs and weights with `fp32`
//! accumulation (mixed precision), and the bf16 compute path this CPU offers.
//!
//! The precision is a property of the calls, not of the layers, so every network built on
//! [`crate::layers`] gets it without code of its own: [`crate::ops::conv2d`] reads
//! [`current`] when it builds its op, and that op's backward uses the same precision.
//! [`current`] is the innermost [`scoped`] setting of the calling thread, else the
//! process default ([`set_default`], `fp32` until set). Tensors, master weights, the
//! other ops and the optimiser stay `f32`; only the convolution GEMMs read bf16 copies.
//!
//! Paths ([`Bf16Path::detect`]): AMX tiles (`tdpbf16ps`) where the CPU has them and Linux
//! grants the tile state (`arch_prctl(ARCH_REQ_XCOMP_PERM)`), else AVX512-BF16
//! (`vdpbf16ps`), else `fp32` (a `bf16` request then runs in `fp32`).
//! `PANO_NN_BF16=amx|avx512bf16|fp32` forces a supported lower path (for tests).

use serde::{Deserialize, Serialize};
use std::cell::Cell;
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::OnceLock;

/// Precision of the convolutions.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// Single precision throughout.
    #[default]
    Fp32,
    /// bf16 inputs and weights, fp32 accumulation and outputs.
    Bf16,
}

impl Precision {
    /// `bf16` where this CPU has a bf16 path, else `fp32`.
    pub fn best() -> Precision {
        if Bf16Path::detect() == Bf16Path::Fp32 {
            Precision::Fp32
        } else {
            Precision::Bf16
        }
    }

    /// The name used on command lines and in parameters (`fp32`, `bf16`).
    pub fn name(self) -> &'static str {
        match self {
            Precision::Fp32 => "fp32",
            Precision::Bf16 => "bf16",
        }
    }

    /// The path a convolution at this precision runs on.
    pub fn path(self) -> Bf16Path {
        match self {
            Precision::Fp32 => Bf16Path::Fp32,
            Precision::Bf16 => Bf16Path::detect(),
        }
    }
}

impl std::str::FromStr for Precision {
    type Err = crate::NnError;
    fn from_str(s: &str) -> crate::Result<Self> {
        match s {
            "fp32" | "f32" => Ok(Precision::Fp32),
            "bf16" => Ok(Precision::Bf16),
            other => Err(crate::NnError::Config(format!(
                "precision `{other}` (expected fp32 or bf16)"
            ))),
        }
    }
}

impl std::fmt::Display for Precision {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// The compute path of bf16 convolutions.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Bf16Path {
    /// AMX tiles, 16 x 16 fp32 accumulators, `tdpbf16ps`.
    Amx,
    /// AVX512-BF16 `vdpbf16ps` on 512-bit vectors.
    Avx512Bf16,
    /// No bf16 instructions: the fp32 kernels.
    Fp32,
}

impl Bf16Path {
    /// The name reported by the benchmarks (`amx`, `avx512bf16`, `fp32`).
    pub fn name(self) -> &'static str {
        match self {
            Bf16Path::Amx => "amx",
            Bf16Path::Avx512Bf16 => "avx512bf16",
            Bf16Path::Fp32 => "fp32",
        }
    }

    /// Every path this CPU (and OS) can run, best first.
    pub fn available() -> Vec<Bf16Path> {
        static AVAIL: OnceLock<Vec<Bf16Path>> = OnceLock::new();
        AVAIL
            .get_or_init(|| {
                let mut v = Vec::new();
                #[cfg(target_arch = "x86_64")]
                {
                    let avx = is_x86_feature_detected!("avx512f")
                        && is_x86_feature_detected!("avx512bf16");
                    if avx && crate::kernels::amx::enable() {
                        v.push(Bf16Path::Amx);
                    }
                    if avx {
                        v.push(Bf16Path::Avx512Bf16);
                    }
                }
                v.push(Bf16Path::Fp32);
                v
            })
            .clone()
    }

    /// The best available path, or the one `PANO_NN_BF16` names if it is available.
    pub fn detect() -> Bf16Path {
        static PATH: OnceLock<Bf16Path> = OnceLock::new();
        *PATH.get_or_init(|| {
            let avail = Self::available();
            let want = match std::env::var("PANO_NN_BF16").ok().as_deref() {
                Some("amx") => Some(Bf16Path::Amx),
                Some("avx512bf16") => Some(Bf16Path::Avx512Bf16),
                Some("fp32") => Some(Bf16Path::Fp32),
                _ => None,
            };
            match want {
                Some(p) if avail.contains(&p) => p,
                _ => avail[0],
            }
        })
    }
}

static DEFAULT: AtomicU8 = AtomicU8::new(0);

thread_local! {
    static SCOPED: Cell<Option<Precision>> = const { Cell::new(None) };
}

/// Sets the process-wide default precision (what [`current`] returns outside [`scoped`]).
pub fn set_default(p: Precision) {
    DEFAULT.store(p as u8, Ordering::Relaxed);
}

/// The process-wide default precision.
pub fn default_precision() -> Precision {
    match DEFAULT.load(Ordering::Relaxed) {
        1 => Precision::Bf16,
        _ => Precision::Fp32,
    }
}

/// The precision convolutions built on this thread now use.
pub fn current() -> Precision {
    SCOPED.with(|s| s.get()).unwrap_or_else(default_precision)
}

/// Runs `f` with convolutions built on this thread at precision `p` (nested calls restore
/// the outer setting, also when `f` panics).
pub fn scoped<R>(p: Precision, f: impl FnOnce() -> R) -> R {
    struct Restore(Option<Precision>);
    impl Drop for Restore {
        fn drop(&mut self) {
            SCOPED.with(|s| s.set(self.0));
        }
    }
    let _restore = Restore(SCOPED.with(|s| s.replace(Some(p))));
    f()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scoped_nests_and_restores() {
        assert_eq!(current(), default_precision());
        scoped(Precision::Bf16, || {
            assert_eq!(current(), Precision::Bf16);
            scoped(Precision::Fp32, || assert_eq!(current(), Precision::Fp32));
            assert_eq!(current(), Precision::Bf16);
        });
        assert_eq!(current(), default_precision());
        assert_eq!("bf16".parse::<Precision>().unwrap(), Precision::Bf16);
        assert!("fp16".parse::<Precision>().is_err());
    }
}
