//! Times the convolution drivers (forward, input gradient, weight gradient; Winograd and
//! direct paths) on the layer shapes of the U-Net at 256x512 batch 1:
//! `cargo run --release -p pano-nn --example conv_layers`. Figures are "direct-equivalent"
//! GFLOP/s (2 x multiply-adds of the direct convolution per second).

mod common;

use common::median_ms;
use pano_nn::kernels::conv::{self, ConvShape, Padding};
use pano_nn::kernels::{Act, Isa};

fn main() -> pano_nn::Result<()> {
    let isa = Isa::detect();
    let layers = [
        (256, 512, 3, 32),
        (256, 512, 32, 32),
        (256, 512, 64, 32),
        (128, 256, 64, 64),
        (128, 256, 128, 64),
        (64, 128, 128, 128),
        (64, 128, 256, 128),
        (32, 64, 256, 256),
        (32, 64, 512, 256),
        (16, 32, 256, 256),
    ];
    println!("isa {isa:?} threads {}", rayon::current_num_threads());
    println!(
        "{:>16} {:>8} {:>8} {:>8} {:>8} {:>8} | GFLOP/s: fwd fwd-dir dx dx-dir dw",
        "layer", "fwd ms", "fwd-dir", "dx ms", "dx-dir", "dw ms"
    );
    let mut tot = [0.0f64; 5];
    for (h, w, cin, cout) in layers {
        let s = ConvShape {
            n: 1,
            h,
            w,
            cin,
            cout,
            k: 3,
            stride: 1,
        };
        let x = vec![0.5f32; s.in_len()];
        let wt = vec![0.01f32; s.weight_len()];
        let b = vec![0.0f32; cout];
        let mut y = vec![0.0f32; s.out_len()];
        let mut dx = vec![0.0f32; s.in_len()];
        let mut dw = vec![0.0f32; s.weight_len()];
        let mut db = vec![0.0f32; cout];
        let p = Padding::PANORAMA;
        let act = Act::LeakyRelu(0.01);
        let t = [
            median_ms(
                || conv::forward(isa, &x, &s, p, &wt, Some(&b), act, &mut y).unwrap(),
                5,
            ),
            median_ms(
                || conv::forward_direct(isa, &x, &s, p, &wt, Some(&b), act, &mut y).unwrap(),
                5,
            ),
            median_ms(
                || conv::input_grad(isa, &y, &s, p, &wt, &mut dx).unwrap(),
                5,
            ),
            median_ms(
                || conv::input_grad_direct(isa, &y, &s, p, &wt, &mut dx).unwrap(),
                5,
            ),
            median_ms(
                || conv::weight_grad(isa, &x, &s, p, &y, &mut dw, Some(&mut db)).unwrap(),
                5,
            ),
        ];
        let gf = 2.0 * s.macs() as f64 / 1e6;
        print!("{:>16}", format!("{h}x{w} {cin}>{cout}"));
        for v in t {
            print!(" {v:8.2}");
        }
        print!(" |");
        for v in t {
            print!(" {:5.0}", gf / v);
        }
        println!();
        tot.iter_mut().zip(t).for_each(|(a, b)| *a += b);
    }
    println!(
        "{:>16} {:8.1} {:8.1} {:8.1} {:8.1} {:8.1}",
        "total", tot[0], tot[1], tot[2], tot[3], tot[4]
    );
    Ok(())
}
