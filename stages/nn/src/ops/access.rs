//! Borrowing the `f32` data of CPU tensors and storages for the kernels.

use candle_core::{CpuStorage, Layout, Storage, Tensor};

/// The contiguous `f32` values of a storage seen through `layout`.
pub(crate) fn slice<'a>(s: &'a CpuStorage, l: &Layout) -> candle_core::Result<&'a [f32]> {
    let data = s.as_slice::<f32>()?;
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => candle_core::bail!("pano-nn ops need contiguous tensors"),
    }
}

/// Runs `f` on the contiguous `f32` values of a CPU tensor (made contiguous if needed).
pub(crate) fn with_values<R>(
    t: &Tensor,
    f: impl FnOnce(&[f32]) -> candle_core::Result<R>,
) -> candle_core::Result<R> {
    let t = t.contiguous()?;
    let (st, l) = t.storage_and_layout();
    match &*st {
        Storage::Cpu(cpu) => f(slice(cpu, l)?),
        _ => candle_core::bail!("pano-nn ops run on the CPU only"),
    }
}

/// A new tensor on `like`'s device from `values`.
pub(crate) fn tensor(
    values: Vec<f32>,
    dims: &[usize],
    like: &Tensor,
) -> candle_core::Result<Tensor> {
    Tensor::from_vec(values, dims, like.device())
}

/// The four dimensions of an NHWC layout.
pub(crate) fn dims4(l: &Layout, what: &str) -> candle_core::Result<(usize, usize, usize, usize)> {
    match l.shape().dims() {
        &[n, h, w, c] => Ok((n, h, w, c)),
        d => candle_core::bail!("{what}: expected an NHWC tensor, got shape {d:?}"),
    }
}

/// Rejects anything but `f32` on the CPU, with the op's name.
pub(crate) fn check_f32(t: &Tensor, what: &str) -> crate::Result<()> {
    if t.dtype() != candle_core::DType::F32 || !t.device().is_cpu() {
        return Err(crate::NnError::Unsupported(format!(
            "{what}: f32 CPU tensors only (got {:?} on {:?})",
            t.dtype(),
            t.device()
        )));
    }
    Ok(())
}

/// A new vector of `len` values, all written by `fill`, without zero-filling it first:
/// the forward ops' outputs are overwritten entirely by their kernels, and the zero-fill
/// of a fresh buffer (one serial `memset` per op, about 9% of a project network's forward
/// time) is wasted work. `fill` must write every one of the `len` values and read none
/// before writing it; in debug builds the buffer starts as NaN so that a value left out
/// shows in the tests.
pub(crate) fn overwritten(
    len: usize,
    fill: impl FnOnce(&mut [f32]) -> candle_core::Result<()>,
) -> candle_core::Result<Vec<f32>> {
    let mut v: Vec<f32> = Vec::with_capacity(len);
    if cfg!(debug_assertions) {
        v.resize(len, f32::NAN);
    }
    // SAFETY: the capacity holds `len` values; `f32` has no invalid bit patterns and the
    // contract above has `fill` write each value before anything reads it, so the
    // vector's `len` values are initialised when `set_len` declares them.
    let out = unsafe { std::slice::from_raw_parts_mut(v.as_mut_ptr(), len) };
    fill(out)?;
    unsafe { v.set_len(len) };
    Ok(v)
}
