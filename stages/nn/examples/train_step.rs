//! Runs training steps (forward, L1, backward, Adam) of the U-Net for profiling:
//! `cargo run --release -p pano-nn --example train_step -- [steps] [batch] [height] [net]`
//! (defaults 3, 1, 256, 0; width = 2 x height; `net` indexes
//! `pano_nn::bench::project_networks()`), printing wall and CPU ms per step.

mod common;

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use common::cpu_ns;
use pano_nn::layers::UNet;
use pano_nn::optim::Adam;
use std::time::Instant;

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() -> pano_nn::Result<()> {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let (steps, n, h, k) = (
        args.first().copied().unwrap_or(3),
        args.get(1).copied().unwrap_or(1),
        args.get(2).copied().unwrap_or(256),
        args.get(3).copied().unwrap_or(0),
    );
    let nets = pano_nn::bench::project_networks();
    let Some((name, cfg)) = nets.get(k).cloned() else {
        return Err(pano_nn::NnError::Config(format!("no network {k}")));
    };
    println!("{name}");
    let dev = Device::Cpu;
    let vm = VarMap::new();
    let net = UNet::new(VarBuilder::from_varmap(&vm, DType::F32, &dev), cfg.clone())?;
    let mut opt = Adam::new(vm.all_vars(), 1e-4)?;
    let x = Tensor::rand(0f32, 1f32, (n, h, 2 * h, cfg.in_channels), &dev)?;
    let t = Tensor::rand(0f32, 1f32, (n, h, 2 * h, cfg.out_channels), &dev)?;
    for i in 0..steps {
        let (w0, c0) = (Instant::now(), cpu_ns());
        let y = net.forward(&x)?;
        let (w1, c1) = (Instant::now(), cpu_ns());
        let loss = pano_nn::loss::l1(&y, &t)?;
        let grads = loss.backward()?;
        let (w2, c2) = (Instant::now(), cpu_ns());
        opt.step(&grads)?;
        let (w3, c3) = (Instant::now(), cpu_ns());
        println!(
            "step {i}: wall {:.0} ms (fwd {:.0}, bwd {:.0}, adam {:.0}); cpu {:.0} ms (fwd {:.0}, bwd {:.0}, adam {:.0})",
            (w3 - w0).as_secs_f64() * 1e3,
            (w1 - w0).as_secs_f64() * 1e3,
            (w2 - w1).as_secs_f64() * 1e3,
            (w3 - w2).as_secs_f64() * 1e3,
            (c3 - c0) as f64 / 1e6,
            (c1 - c0) as f64 / 1e6,
            (c2 - c1) as f64 / 1e6,
            (c3 - c2) as f64 / 1e6,
        );
    }
    Ok(())
}
