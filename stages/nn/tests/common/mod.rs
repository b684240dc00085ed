//! Helpers shared by the integration tests: deterministic random tensors, layout
//! permutations, error measures and a finite-difference gradient checker.
#![allow(dead_code)]

use candle_core::{Device, Tensor, Var};
use pano_nn::kernels::conv::Padding;
use pano_nn::kernels::Act;

/// Asserts that a stride-1 3x3 convolution of `n x h x w x cin` to `cout` channels takes
/// the Winograd path forward and backward (so a test meant for it does not silently run
/// the direct path only).
pub fn assert_winograd(n: usize, h: usize, w: usize, cin: usize, cout: usize) {
    use pano_nn::kernels::winograd::suits;
    assert!(suits(cin, cout, n * h * w) && suits(cout, cin, n * h * w));
}

/// `ops::conv2d` of input `t[0]`, weight `t[1]` and bias `t[2]` (none if absent).
pub fn conv(t: &[Tensor], stride: usize, pad: Padding, act: Act) -> Tensor {
    pano_nn::ops::conv2d(&t[0], &t[1], t.get(2), stride, pad, act).unwrap()
}

/// Deterministic values in [-1, 1).
pub fn rand_vec(len: usize, seed: u64) -> Vec<f32> {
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

pub fn rand_t(dims: &[usize], seed: u64) -> Tensor {
    let n = dims.iter().product();
    Tensor::from_vec(rand_vec(n, seed), dims, &Device::Cpu).unwrap()
}

pub fn var(dims: &[usize], seed: u64) -> Var {
    Var::from_tensor(&rand_t(dims, seed)).unwrap()
}

/// NHWC -> NCHW.
pub fn nchw(x: &Tensor) -> Tensor {
    x.permute((0, 3, 1, 2)).unwrap().contiguous().unwrap()
}

/// NCHW -> NHWC.
pub fn nhwc(x: &Tensor) -> Tensor {
    x.permute((0, 2, 3, 1)).unwrap().contiguous().unwrap()
}

pub fn values(t: &Tensor) -> Vec<f32> {
    t.flatten_all().unwrap().to_vec1::<f32>().unwrap()
}

/// Norm-wise relative error `max|a - b| / max|b|`.
pub fn rel_err(a: &Tensor, b: &Tensor) -> f64 {
    assert_eq!(a.dims(), b.dims(), "shapes differ");
    let (a, b) = (values(a), values(b));
    let scale = b
        .iter()
        .fold(0.0f64, |m, &v| m.max(v.abs() as f64))
        .max(1e-12);
    let diff = a
        .iter()
        .zip(&b)
        .fold(0.0f64, |m, (&x, &y)| m.max((x as f64 - y as f64).abs()));
    diff / scale
}

/// `sum(out * r)` in f64.
pub fn dot(out: &Tensor, r: &[f32]) -> f64 {
    values(out)
        .iter()
        .zip(r)
        .map(|(&a, &b)| a as f64 * b as f64)
        .sum()
}

/// Checks the autograd gradients of `L = sum(f(inputs) * R)` against central finite
/// differences on every `stride`-th entry of each input: `|g - fd| <= tol * max(1, |fd|)`.
pub fn grad_check(
    f: &dyn Fn(&[Tensor]) -> Tensor,
    inputs: &[(Vec<usize>, Vec<f32>)],
    eps: f32,
    tol: f64,
    stride: usize,
) {
    let vars: Vec<Var> = inputs
        .iter()
        .map(|(d, v)| {
            Var::from_tensor(&Tensor::from_vec(v.clone(), d.as_slice(), &Device::Cpu).unwrap())
                .unwrap()
        })
        .collect();
    let tensors: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().clone()).collect();
    let out = f(&tensors);
    let r = rand_vec(out.elem_count(), 4242);
    let rt = Tensor::from_vec(r.clone(), out.dims(), &Device::Cpu).unwrap();
    let loss = (out * rt).unwrap().sum_all().unwrap();
    let grads = loss.backward().unwrap();
    let eval = |i: usize, j: usize, delta: f32| -> f64 {
        let ts: Vec<Tensor> = inputs
            .iter()
            .enumerate()
            .map(|(k, (d, v))| {
                let mut v = v.clone();
                if k == i {
                    v[j] += delta;
                }
                Tensor::from_vec(v, d.as_slice(), &Device::Cpu).unwrap()
            })
            .collect();
        dot(&f(&ts), &r)
    };
    for (i, v) in vars.iter().enumerate() {
        let g = values(
            grads
                .get(v.as_tensor())
                .expect("gradient reached every input"),
        );
        let mut checked = 0;
        for j in (0..g.len()).step_by(stride.max(1)) {
            let fd = (eval(i, j, eps) - eval(i, j, -eps)) / (2.0 * eps as f64);
            let err = (g[j] as f64 - fd).abs();
            assert!(
                err <= tol * fd.abs().max(1.0),
                "input {i} entry {j}: autograd {} vs finite difference {fd} (err {err})",
                g[j]
            );
            checked += 1;
        }
        assert!(checked > 0);
    }
}
