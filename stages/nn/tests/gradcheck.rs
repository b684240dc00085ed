//! Every op's backward against central finite differences of `sum(op(inputs) * R)`:
//! `|autograd - fd| <= 1e-3 * max(1, |fd|)`.

mod common;

use common::{grad_check, rand_vec};
use pano_nn::kernels::conv::{PadMode, Padding};
use pano_nn::kernels::Act;
use pano_nn::ops;

const TOL: f64 = 1e-3;

fn inputs(dims: &[&[usize]]) -> Vec<(Vec<usize>, Vec<f32>)> {
    dims.iter()
        .enumerate()
        .map(|(i, d)| (d.to_vec(), rand_vec(d.iter().product(), 31 + i as u64)))
        .collect()
}

#[test]
fn conv2d_gradients() {
    // Linear in each input, so a large step is exact up to rounding.
    for &(k, stride, pad) in &[
        (3, 1, Padding::PANORAMA),
        (3, 2, Padding::PANORAMA),
        (1, 1, Padding::PANORAMA),
        (3, 1, Padding::ZERO),
    ] {
        grad_check(
            &|t| common::conv(t, stride, pad, Act::Identity),
            &inputs(&[&[2, 6, 8, 5], &[7, 5, k, k], &[7]]),
            0.25,
            TOL,
            3,
        );
    }
    // Large enough for the Winograd path.
    common::assert_winograd(1, 32, 40, 16, 20);
    grad_check(
        &|t| common::conv(t, 1, Padding::PANORAMA, Act::Identity),
        &inputs(&[&[1, 32, 40, 16], &[20, 16, 3, 3], &[20]]),
        0.25,
        TOL,
        37,
    );
}

#[test]
fn conv2d_fused_activation_gradients() {
    // A bias of about 3 keeps most pre-activations far from the kink at 0 compared with
    // the step; the inputs are fixed, so no entry ever straddles it.
    let mut inp = inputs(&[&[1, 5, 6, 4], &[6, 4, 3, 3], &[6]]);
    inp[2].1.iter_mut().for_each(|b| *b += 3.0);
    grad_check(
        &|t| common::conv(t, 1, Padding::PANORAMA, Act::LeakyRelu(0.1)),
        &inp,
        1e-2,
        TOL,
        2,
    );
}

#[test]
fn activation_gradients() {
    // Keep |x| >= 0.1 so the step never crosses the kink of ReLU / LeakyReLU.
    let mut inp = inputs(&[&[2, 3, 4, 5]]);
    inp[0]
        .1
        .iter_mut()
        .for_each(|v| *v = v.signum() * (0.1 + v.abs()));
    for a in [
        ops::Activation::Relu,
        ops::Activation::LeakyRelu(0.2),
        ops::Activation::Sigmoid,
        ops::Activation::Tanh,
    ] {
        grad_check(&|t| ops::activation(&t[0], a).unwrap(), &inp, 1e-2, TOL, 1);
    }
}

#[test]
fn max_pool_gradients() {
    // Values on a grid 0.1 apart (a shuffled ramp) so no window has near-ties.
    let n = 2 * 9 * 11 * 3;
    let mut v: Vec<f32> = (0..n).map(|i| (i as f32) * 0.1).collect();
    let r = rand_vec(n, 5);
    let mut idx: Vec<usize> = (0..n).collect();
    idx.sort_by(|&a, &b| r[a].total_cmp(&r[b]));
    let shuffled: Vec<f32> = idx.iter().map(|&i| v[i]).collect();
    v.copy_from_slice(&shuffled);
    for (k, s) in [(2, 2), (3, 2), (3, 1)] {
        grad_check(
            &|t| ops::max_pool2d(&t[0], k, s).unwrap(),
            &[(vec![2, 9, 11, 3], v.clone())],
            1e-2,
            TOL,
            1,
        );
    }
}

#[test]
fn upsample_gradients() {
    let inp = inputs(&[&[2, 4, 5, 3]]);
    grad_check(
        &|t| ops::upsample_nearest(&t[0], 2).unwrap(),
        &inp,
        0.25,
        TOL,
        1,
    );
    for mode in [PadMode::Replicate, PadMode::Circular] {
        grad_check(
            &|t| ops::upsample_bilinear2x(&t[0], mode).unwrap(),
            &inp,
            0.25,
            TOL,
            1,
        );
    }
}

#[test]
fn concat_gradients() {
    grad_check(
        &|t| ops::cat_channels(&[&t[0], &t[1]]).unwrap(),
        &inputs(&[&[1, 3, 4, 2], &[1, 3, 4, 5]]),
        0.25,
        TOL,
        1,
    );
}

#[test]
fn norm_gradients() {
    grad_check(
        &|t| ops::group_norm(&t[0], 2, &t[1], &t[2], 1e-5).unwrap(),
        &inputs(&[&[2, 4, 5, 6], &[6], &[6]]),
        1e-2,
        TOL,
        1,
    );
    grad_check(
        &|t| ops::instance_norm(&t[0], &t[1], &t[2], 1e-5).unwrap(),
        &inputs(&[&[1, 3, 5, 4], &[4], &[4]]),
        1e-2,
        TOL,
        1,
    );
}

#[test]
fn gradients_accumulate_over_several_uses() {
    // sum(up(x)) + sum(x): candle's own nearest upsample overwrites here (gives 4, not 5).
    let x = common::var(&[1, 2, 2, 1], 3);
    let y = ops::upsample_nearest(x.as_tensor(), 2).unwrap();
    let loss = (y.sum_all().unwrap() + x.as_tensor().sum_all().unwrap()).unwrap();
    let g = loss.backward().unwrap();
    let gv = common::values(g.get(x.as_tensor()).unwrap());
    assert!(gv.iter().all(|&v| (v - 5.0).abs() < 1e-6), "{gv:?}");
}
