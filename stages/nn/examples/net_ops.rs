//! Where a project network's forward time goes, op by op: walks the U-Net of
//! `pano_nn::bench::project_networks()[net]` at `height x 2 height` batch 1 (no autograd,
//! random weights) and times every convolution (per layer shape, with its GFLOP/s), norm + activation,
//! pooling, upsampling and concatenation, summed per kind of op:
//! `cargo run --release -p pano-nn --example net_ops -- [net] [height] [reps]`
//! (defaults 1 = the segmentation network, 256, 5).

mod common;

use candle_core::{Device, Tensor};
use common::median_ms;
use pano_nn::kernels::conv::PadMode;
use pano_nn::kernels::Act;
use pano_nn::layers::{Norm, UNetConfig, Upsample};
use pano_nn::ops::{
    activation, cat_channels, conv2d, group_norm_act_in_place, max_pool2d, upsample_bilinear2x,
    upsample_nearest, Activation,
};
use std::collections::BTreeMap;

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Times each op as the network runs it, accumulating per kind.
struct Profile {
    reps: usize,
    ms: BTreeMap<String, f64>,
    /// Multiply-adds of each 3x3 convolution kind (its GFLOP/s in the table).
    macs: BTreeMap<String, u64>,
}

impl Profile {
    fn time(
        &mut self,
        kind: &str,
        f: impl Fn() -> pano_nn::Result<Tensor>,
    ) -> pano_nn::Result<Tensor> {
        let t = median_ms(
            || {
                let _ = f();
            },
            self.reps,
        );
        *self.ms.entry(kind.to_string()).or_default() += t;
        f()
    }

    /// `act(norm(conv(x)))` as [`pano_nn::layers::ConvBlock`] runs it.
    fn block(&mut self, cfg: &UNetConfig, x: &Tensor, cout: usize) -> pano_nn::Result<Tensor> {
        let cin = x.dims4()?.3;
        let dev = Device::Cpu;
        let w = Tensor::rand(-0.1f32, 0.1, (cout, cin, 3, 3), &dev)?;
        let b = Tensor::rand(-0.1f32, 0.1, cout, &dev)?;
        let fused = match (cfg.norm, cfg.act) {
            (Norm::None, Activation::LeakyRelu(s)) => Act::LeakyRelu(s),
            (Norm::None, Activation::Relu) => Act::Relu,
            _ => Act::Identity,
        };
        let (_, h, wd, _) = x.dims4()?;
        let kind = format!("conv 3x3 {cin:>3}->{cout:<3} {h}x{wd}");
        *self.macs.entry(kind.clone()).or_default() += (h * wd * cin * cout * 9) as u64;
        let y = self.time(&kind, || conv2d(x, &w, Some(&b), 1, cfg.padding, fused))?;
        let groups = match cfg.norm {
            Norm::None => return Ok(y),
            Norm::Group(g) => g,
            Norm::Instance => cout,
        };
        let (gm, bt) = (Tensor::ones(cout, candle_core::DType::F32, &dev)?, {
            Tensor::zeros(cout, candle_core::DType::F32, &dev)?
        });
        // In place, as inference runs it: normalising the same buffer over and over is the
        // same work each time.
        let y = y.copy()?;
        self.time("group norm + act", || {
            group_norm_act_in_place(y.clone(), groups, &gm, &bt, 1e-5, cfg.act)
        })
    }
}

fn main() -> pano_nn::Result<()> {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let (k, h, reps) = (
        args.first().copied().unwrap_or(1),
        args.get(1).copied().unwrap_or(256),
        args.get(2).copied().unwrap_or(5),
    );
    let nets = pano_nn::bench::project_networks();
    let Some((name, cfg)) = nets.get(k).cloned() else {
        return Err(pano_nn::NnError::Config(format!("no network {k}")));
    };
    let mut p = Profile {
        reps,
        ms: BTreeMap::new(),
        macs: BTreeMap::new(),
    };
    let x = Tensor::rand(0f32, 1f32, (1, h, 2 * h, cfg.in_channels), &Device::Cpu)?;
    let mut skips = Vec::new();
    let mut cur = x;
    for &c in &cfg.channels {
        cur = p.block(&cfg, &cur, c)?;
        cur = p.block(&cfg, &cur, c)?;
        let pooled = p.time("max pool", || max_pool2d(&cur, 2, 2))?;
        skips.push(cur);
        cur = pooled;
    }
    cur = p.block(&cfg, &cur, cfg.bottleneck)?;
    cur = p.block(&cfg, &cur, cfg.bottleneck)?;
    for (&c, skip) in cfg.channels.iter().rev().zip(skips.iter().rev()) {
        let up = p.time("upsample", || match cfg.upsample {
            Upsample::Nearest => upsample_nearest(&cur, 2),
            Upsample::Bilinear => upsample_bilinear2x(&cur, PadMode::Circular),
        })?;
        let up = p.block(&cfg, &up, c)?;
        let joined = p.time("concat", || cat_channels(&[skip, &up]))?;
        cur = p.block(&cfg, &joined, c)?;
        cur = p.block(&cfg, &cur, c)?;
    }
    let dev = Device::Cpu;
    let w = Tensor::rand(-0.1f32, 0.1, (cfg.out_channels, cur.dims4()?.3, 1, 1), &dev)?;
    let y = p.time("conv 1x1 out", || {
        conv2d(&cur, &w, None, 1, cfg.padding, Act::Identity)
    })?;
    p.time("output act", || activation(&y, cfg.out_act))?;
    let total: f64 = p.ms.values().sum();
    let gflop = cfg.forward_flops(h, 2 * h) as f64 / 1e9;
    println!(
        "{name} at {h}x{}: {gflop:.2} GFLOP, {} threads, sum of medians {total:.1} ms ({:.0} GFLOP/s)",
        2 * h,
        rayon::current_num_threads(),
        gflop / total * 1e3
    );
    let conv: f64 = p.macs.keys().map(|k| p.ms[k]).sum();
    println!(
        "{:>28} {conv:8.2} ms {:5.1}%",
        "conv 3x3 (all)",
        100.0 * conv / total
    );
    for (kind, ms) in &p.ms {
        let rate = p
            .macs
            .get(kind)
            .map(|&m| format!(" {:6.1} GFLOP/s", 2.0 * m as f64 / ms / 1e6))
            .unwrap_or_default();
        println!("{kind:>28} {ms:8.2} ms {:5.1}%{rate}", 100.0 * ms / total);
    }
    Ok(())
}
