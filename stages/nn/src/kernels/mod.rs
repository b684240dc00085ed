//! Slice-level CPU kernels (NHWC, f32) behind the candle ops: the GEMM micro-kernels, the
//! convolution drivers built on them, the bf16 (AMX / AVX512-BF16) GEMM block and the
//! mixed-precision convolution drivers, and reusable scratch buffers.

pub mod amx;
pub mod conv;
pub mod conv_bf16;
pub mod microkernel;
pub mod scratch;
pub mod tilegemm;
pub mod winograd;

pub use microkernel::{Act, Isa};

/// Threads of the rayon pool the kernels run on.
pub fn threads() -> usize {
    rayon::current_num_threads().max(1)
}
