//! Every op against candle's own reference op (forward and, where candle has one, the
//! backward through candle's autograd): norm-wise relative error below 1e-4.

mod common;

use candle_core::{Device, Tensor, Var};
use common::{nchw, nhwc, rand_vec, rel_err};
use pano_nn::kernels::conv::{PadMode, Padding};
use pano_nn::kernels::Act;
use pano_nn::ops;

const TOL: f64 = 1e-4;

/// Runs `ours` and `reference` on the same variables, compares the outputs and the
/// gradients of `sum(out * R)` with respect to every input.
fn compare(
    ours: &dyn Fn(&[Tensor]) -> Tensor,
    reference: &dyn Fn(&[Tensor]) -> Tensor,
    dims: &[&[usize]],
    backward: bool,
) {
    let vars: Vec<Var> = dims
        .iter()
        .enumerate()
        .map(|(i, d)| common::var(d, 17 + i as u64))
        .collect();
    let ts: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().clone()).collect();
    let a = ours(&ts);
    let b = reference(&ts);
    let e = rel_err(&a, &b);
    assert!(e < TOL, "forward relative error {e}");
    if !backward {
        return;
    }
    let r = Tensor::from_vec(rand_vec(a.elem_count(), 99), a.dims(), &Device::Cpu).unwrap();
    let ga = (a * &r).unwrap().sum_all().unwrap().backward().unwrap();
    let gb = (b * &r).unwrap().sum_all().unwrap().backward().unwrap();
    for (i, v) in vars.iter().enumerate() {
        let (x, y) = (ga.get(v.as_tensor()), gb.get(v.as_tensor()));
        let (x, y) = (x.expect("our gradient"), y.expect("reference gradient"));
        let e = rel_err(x, y);
        assert!(e < TOL, "gradient of input {i}: relative error {e}");
    }
}

/// candle's conv2d (NCHW, zero padding) + bias, on NHWC tensors.
fn candle_conv(x: &Tensor, w: &Tensor, b: &Tensor, pad: usize, stride: usize) -> Tensor {
    let y = nchw(x).conv2d(w, pad, stride, 1, 1).unwrap();
    let y = y
        .broadcast_add(&b.reshape((1, b.dims()[0], 1, 1)).unwrap())
        .unwrap();
    nhwc(&y)
}

/// Panorama padding by `p` built from candle ops: wrapped columns, repeated rows (NHWC).
fn candle_pano_pad(x: &Tensor, p: usize) -> Tensor {
    let (_, h, w, _) = x.dims4().unwrap();
    let left = x.narrow(2, w - p, p).unwrap();
    let right = x.narrow(2, 0, p).unwrap();
    let x = Tensor::cat(&[&left, x, &right], 2).unwrap();
    let top = x.narrow(1, 0, 1).unwrap();
    let bottom = x.narrow(1, h - 1, 1).unwrap();
    let mut parts = vec![top; p];
    parts.push(x);
    parts.extend(std::iter::repeat_n(bottom, p));
    Tensor::cat(&parts, 1).unwrap()
}

#[test]
fn conv2d_zero_padding_matches_candle() {
    // Odd sizes for stride 2: candle's own conv2d backward fails on even ones.
    for &(k, stride, w, cin, cout) in &[
        (3, 1, 12, 5, 7),
        (3, 2, 11, 4, 9),
        (1, 1, 12, 6, 3),
        (3, 1, 12, 40, 33),
    ] {
        let pad = k / 2;
        compare(
            &|t| common::conv(t, stride, Padding::ZERO, Act::Identity),
            &|t| candle_conv(&t[0], &t[1], &t[2], pad, stride),
            &[&[2, 9, w, cin], &[cout, cin, k, k], &[cout]],
            true,
        );
    }
}

#[test]
fn conv2d_panorama_padding_matches_padded_candle_conv() {
    for &(k, stride, w) in &[(3, 1, 10), (3, 2, 9), (5, 1, 10)] {
        compare(
            &|t| common::conv(t, stride, Padding::PANORAMA, Act::Identity),
            &|t| candle_conv(&candle_pano_pad(&t[0], k / 2), &t[1], &t[2], 0, stride),
            &[&[2, 7, w, 6], &[5, 6, k, k], &[5]],
            true,
        );
    }
    // Large enough for the Winograd path (forward, input and weight gradients).
    common::assert_winograd(1, 32, 48, 16, 24);
    compare(
        &|t| common::conv(t, 1, Padding::PANORAMA, Act::Identity),
        &|t| candle_conv(&candle_pano_pad(&t[0], 1), &t[1], &t[2], 0, 1),
        &[&[1, 32, 48, 16], &[24, 16, 3, 3], &[24]],
        true,
    );
}

#[test]
fn conv2d_fused_leaky_relu_matches_candle() {
    compare(
        &|t| common::conv(t, 1, Padding::ZERO, Act::LeakyRelu(0.01)),
        &|t| candle_nn::ops::leaky_relu(&candle_conv(&t[0], &t[1], &t[2], 1, 1), 0.01).unwrap(),
        &[&[1, 7, 9, 8], &[16, 8, 3, 3], &[16]],
        true,
    );
    compare(
        &|t| common::conv(t, 1, Padding::ZERO, Act::Relu),
        &|t| {
            nhwc(&nchw(&t[0]).conv2d(&t[1], 1, 1, 1, 1).unwrap())
                .relu()
                .unwrap()
        },
        &[&[1, 7, 9, 8], &[16, 8, 3, 3]],
        true,
    );
}

#[test]
fn activations_match_candle() {
    let d: &[&[usize]] = &[&[2, 5, 6, 7]];
    compare(
        &|t| ops::relu(&t[0]).unwrap(),
        &|t| t[0].relu().unwrap(),
        d,
        true,
    );
    compare(
        &|t| ops::leaky_relu(&t[0], 0.2).unwrap(),
        &|t| candle_nn::ops::leaky_relu(&t[0], 0.2).unwrap(),
        d,
        true,
    );
    compare(
        &|t| ops::sigmoid(&t[0]).unwrap(),
        &|t| candle_nn::ops::sigmoid(&t[0]).unwrap(),
        d,
        true,
    );
    compare(
        &|t| ops::tanh(&t[0]).unwrap(),
        &|t| t[0].tanh().unwrap(),
        d,
        true,
    );
}

#[test]
fn max_pool_matches_candle() {
    // candle 0.11's max_pool2d backward multiplies the gradient by the share of maxima in
    // the window (1/4 for a unique maximum) where it should divide by the count, so the
    // reference gradient is candle's times 4 here (random inputs: unique maxima); the
    // gradient is also checked against finite differences in gradcheck.rs.
    compare(
        &|t| ops::max_pool2d(&t[0], 2, 2).unwrap(),
        &|t| {
            let y = nhwc(&nchw(&t[0]).max_pool2d(2).unwrap());
            // Same value, 4x the gradient through candle's pooling.
            ((&y * 4.0).unwrap() - (y.detach() * 3.0).unwrap()).unwrap()
        },
        &[&[2, 8, 12, 5]],
        true,
    );
    // Overlapping windows: candle has the forward only.
    compare(
        &|t| ops::max_pool2d(&t[0], 3, 2).unwrap(),
        &|t| nhwc(&nchw(&t[0]).max_pool2d_with_stride(3, 2).unwrap()),
        &[&[1, 9, 11, 4]],
        false,
    );
}

#[test]
fn nearest_upsample_matches_candle() {
    for f in [2, 3] {
        compare(
            &|t| ops::upsample_nearest(&t[0], f).unwrap(),
            // `* 1.0`: candle's upsample backward overwrites instead of accumulating.
            &|t| {
                let (_, h, w, _) = t[0].dims4().unwrap();
                nhwc(
                    &nchw(&(&t[0] * 1.0).unwrap())
                        .upsample_nearest2d(h * f, w * f)
                        .unwrap(),
                )
            },
            &[&[2, 4, 5, 3]],
            true,
        );
    }
}

#[test]
fn bilinear_upsample_matches_candle_forward() {
    // candle's bilinear has no backward: forward here, gradients in gradcheck.rs.
    compare(
        &|t| ops::upsample_bilinear2x(&t[0], PadMode::Replicate).unwrap(),
        &|t| {
            let (_, h, w, _) = t[0].dims4().unwrap();
            nhwc(
                &nchw(&t[0])
                    .upsample_bilinear2d(2 * h, 2 * w, false)
                    .unwrap(),
            )
        },
        &[&[2, 5, 7, 3]],
        false,
    );
    // Wrapping columns = clamped bilinear of the circularly padded input, cropped.
    compare(
        &|t| ops::upsample_bilinear2x(&t[0], PadMode::Circular).unwrap(),
        &|t| {
            let (_, h, w, _) = t[0].dims4().unwrap();
            let x = &t[0];
            let padded = Tensor::cat(
                &[
                    &x.narrow(2, w - 1, 1).unwrap(),
                    x,
                    &x.narrow(2, 0, 1).unwrap(),
                ],
                2,
            )
            .unwrap();
            let up = nhwc(
                &nchw(&padded)
                    .upsample_bilinear2d(2 * h, 2 * (w + 2), false)
                    .unwrap(),
            );
            up.narrow(2, 2, 2 * w).unwrap()
        },
        &[&[1, 4, 6, 2]],
        false,
    );
}

#[test]
fn concat_matches_candle() {
    compare(
        &|t| ops::cat_channels(&[&t[0], &t[1]]).unwrap(),
        &|t| Tensor::cat(&[&t[0], &t[1]], 3).unwrap(),
        &[&[2, 3, 4, 5], &[2, 3, 4, 7]],
        true,
    );
}

#[test]
fn group_and_instance_norm_match_candle() {
    for groups in [1, 2, 8] {
        compare(
            &|t| ops::group_norm(&t[0], groups, &t[1], &t[2], 1e-5).unwrap(),
            &|t| {
                let gn =
                    candle_nn::GroupNorm::new(t[1].clone(), t[2].clone(), 8, groups, 1e-5).unwrap();
                nhwc(&candle_core::Module::forward(&gn, &nchw(&t[0])).unwrap())
            },
            &[&[2, 5, 6, 8], &[8], &[8]],
            true,
        );
    }
    compare(
        &|t| ops::instance_norm(&t[0], &t[1], &t[2], 1e-5).unwrap(),
        &|t| {
            let gn = candle_nn::GroupNorm::new(t[1].clone(), t[2].clone(), 4, 4, 1e-5).unwrap();
            nhwc(&candle_core::Module::forward(&gn, &nchw(&t[0])).unwrap())
        },
        &[&[3, 4, 5, 4], &[4], &[4]],
        true,
    );
}

#[test]
fn group_norm_with_fused_activation_matches_candle() {
    for act in [ops::Activation::LeakyRelu(0.2), ops::Activation::Relu] {
        compare(
            &|t| ops::group_norm_act(&t[0], 2, &t[1], &t[2], 1e-5, act).unwrap(),
            &|t| {
                let gn = candle_nn::GroupNorm::new(t[1].clone(), t[2].clone(), 6, 2, 1e-5).unwrap();
                let y = nhwc(&candle_core::Module::forward(&gn, &nchw(&t[0])).unwrap());
                match act {
                    ops::Activation::Relu => y.relu().unwrap(),
                    _ => candle_nn::ops::leaky_relu(&y, 0.2).unwrap(),
                }
            },
            &[&[2, 5, 7, 6], &[6], &[6]],
            true,
        );
    }
}

#[test]
fn group_norm_in_place_equals_the_op_and_refuses_tensors_with_gradients() {
    let (g, b) = (common::rand_t(&[12], 3), common::rand_t(&[12], 4));
    for act in [
        ops::Activation::LeakyRelu(0.01),
        ops::Activation::Identity,
        ops::Activation::Sigmoid,
    ] {
        let x = common::rand_t(&[2, 9, 1100, 12], 5);
        let want = common::values(&ops::group_norm_act(&x, 4, &g, &b, 1e-5, act).unwrap());
        // A copy with its own storage: the in-place op overwrites what it is given.
        let got = ops::group_norm_act_in_place(x.copy().unwrap(), 4, &g, &b, 1e-5, act).unwrap();
        assert_eq!(common::values(&got), want, "{act:?}");
    }
    let v = common::var(&[1, 4, 4, 12], 6);
    assert!(ops::group_norm_act_in_place(
        v.as_tensor().clone(),
        4,
        &g,
        &b,
        1e-5,
        ops::Activation::Relu
    )
    .is_err());
}

#[test]
fn group_norm_is_accurate_for_a_large_mean() {
    // 1000 + noise of std ~0.006: a naive E[x^2] - E[x]^2 in f32 would lose the variance.
    let x = (common::rand_t(&[1, 16, 16, 4], 8) * 0.01).unwrap() + 1000.0;
    let x = x.unwrap();
    let ones = Tensor::ones(4, candle_core::DType::F32, &Device::Cpu).unwrap();
    let zeros = Tensor::zeros(4, candle_core::DType::F32, &Device::Cpu).unwrap();
    let y = ops::group_norm(&x, 1, &ones, &zeros, 0.0).unwrap();
    let v: Vec<f64> = common::values(&x).iter().map(|&v| v as f64).collect();
    let mean = v.iter().sum::<f64>() / v.len() as f64;
    let sd = (v.iter().map(|a| (a - mean).powi(2)).sum::<f64>() / v.len() as f64).sqrt();
    let want: Vec<f32> = v.iter().map(|a| ((a - mean) / sd) as f32).collect();
    let want = Tensor::from_vec(want, x.dims(), &Device::Cpu).unwrap();
    assert!(rel_err(&y, &want) < 1e-3, "{}", rel_err(&y, &want));
}

#[test]
fn ops_reject_bad_input() {
    let x = common::rand_t(&[1, 4, 4, 3], 1);
    let w = common::rand_t(&[2, 5, 3, 3], 2);
    assert!(ops::conv2d(&x, &w, None, 1, Padding::PANORAMA, Act::Identity).is_err());
    assert!(ops::max_pool2d(&x, 2, 3).is_err());
    assert!(ops::group_norm(
        &x,
        2,
        &common::rand_t(&[3], 1),
        &common::rand_t(&[3], 2),
        1e-5
    )
    .is_err());
    let x64 = x.to_dtype(candle_core::DType::F64).unwrap();
    assert!(ops::relu(&x64).is_err());
}
