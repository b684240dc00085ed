//! Times the bf16 convolution drivers against the fp32 ones (forward, input gradient,
//! weight gradient) on the layer shapes of the U-Net at 256x512 batch 1:
//! `cargo run --release -p pano-nn --example conv_bf16_layers`. With
//! `PANO_NN_CPU_TIME=1` (and `RAYON_NUM_THREADS=1`) the figures are CPU ms, which a busy
//! machine disturbs less than wall time.

mod common;

use common::median_ms;
use pano_nn::kernels::conv::{self, ConvShape, Padding};
use pano_nn::kernels::conv_bf16;
use pano_nn::kernels::{Act, Isa};
use pano_nn::precision::Bf16Path;

fn main() -> pano_nn::Result<()> {
    let isa = Isa::detect();
    let path = Bf16Path::detect();
    let layers = [
        (256, 512, 3, 32, 3),
        (256, 512, 32, 32, 3),
        (256, 512, 64, 32, 3),
        (128, 256, 64, 64, 3),
        (64, 128, 256, 128, 3),
        (32, 64, 512, 256, 3),
        (16, 32, 256, 256, 3),
        (256, 512, 32, 3, 1),
    ];
    println!(
        "fp32 {isa:?} vs bf16 {path:?}, threads {}",
        rayon::current_num_threads()
    );
    println!(
        "{:>22} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}",
        "layer", "fwd32", "fwd16", "dx32", "dx16", "dw32", "dw16"
    );
    let mut tot = [0.0f64; 6];
    for (h, w, cin, cout, k) in layers {
        let s = ConvShape {
            n: 1,
            h,
            w,
            cin,
            cout,
            k,
            stride: 1,
        };
        let x = vec![0.5f32; s.in_len()];
        let wt = vec![0.01f32; s.weight_len()];
        let b = vec![0.1f32; cout];
        let dy = vec![0.2f32; s.out_len()];
        let (mut y, mut dx, mut dw) = (
            vec![0.0; s.out_len()],
            vec![0.0; s.in_len()],
            vec![0.0; s.weight_len()],
        );
        let p = Padding::PANORAMA;
        let act = Act::LeakyRelu(0.01);
        let r = 5;
        // PANO_NN_BF16_ONLY=1: skip the fp32 passes (for profiling the bf16 ones).
        let r32 = if std::env::var("PANO_NN_BF16_ONLY").is_ok_and(|v| v == "1") {
            0
        } else {
            r
        };
        let t = [
            median_ms(
                || conv::forward(isa, &x, &s, p, &wt, Some(&b), act, &mut y).unwrap(),
                r32,
            ),
            median_ms(
                || conv_bf16::forward(path, &x, &s, p, &wt, Some(&b), act, &mut y).unwrap(),
                r,
            ),
            median_ms(
                || conv::input_grad(isa, &dy, &s, p, &wt, &mut dx).unwrap(),
                r32,
            ),
            median_ms(
                || conv_bf16::input_grad(path, &dy, &s, p, &wt, &mut dx).unwrap(),
                r,
            ),
            median_ms(
                || conv::weight_grad(isa, &x, &s, p, &dy, &mut dw, None).unwrap(),
                r32,
            ),
            median_ms(
                || conv_bf16::weight_grad(path, &x, &s, p, &dy, &mut dw, None).unwrap(),
                r,
            ),
        ];
        for (a, v) in tot.iter_mut().zip(&t) {
            *a += v;
        }
        println!(
            "{:>22} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8.2}",
            format!("{h}x{w} {cin}->{cout} k{k}"),
            t[0],
            t[1],
            t[2],
            t[3],
            t[4],
            t[5]
        );
    }
    println!(
        "{:>22} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>8.2}",
        "total", tot[0], tot[1], tot[2], tot[3], tot[4], tot[5]
    );
    Ok(())
}
