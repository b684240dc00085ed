//! Network benchmark: forward and training-step times of U-Nets, achieved GFLOP/s and the
//! fraction of the machine's single-precision GEMM peak measured in the same run (a large
//! `gemm`-crate sgemm on the same threads); the same cases at bf16 (`*_bf16` keys, on
//! the path of [`crate::precision::Bf16Path::detect`]) beside the bf16 tile-GEMM peak.
//! Used by `benches/unet.rs` and `panodecomp bench nets`; `benches/torch_unet.py` prints
//! the same keys for PyTorch (`--bf16`: bf16 autocast).

use crate::error::Result;
use crate::kernels::{threads, Isa};
use crate::layers::{UNet, UNetConfig};
use crate::optim::Adam;
use crate::precision::{self, Bf16Path, Precision};
use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use serde::Serialize;
use std::time::Instant;

/// What to run.
#[derive(Clone, Debug)]
pub struct BenchOptions {
    /// Timed repetitions per case (after one warm-up); the median is reported.
    pub reps: usize,
    /// Named networks; the first one's figures are also the report's top-level keys.
    pub nets: Vec<(String, UNetConfig)>,
    /// Also time the 256x512 batch-4 forward pass (the slowest case).
    pub batch4: bool,
    /// Also time every case at bf16 (where the CPU has a bf16 path).
    pub bf16: bool,
}

impl Default for BenchOptions {
    fn default() -> Self {
        BenchOptions {
            reps: 5,
            nets: project_networks(),
            batch4: true,
            bf16: Bf16Path::detect() != Bf16Path::Fp32,
        }
    }
}

/// The networks the project uses, the reference U-Net first, then the
/// segmentation and HDR networks of pano-learn (16-32-64-96 with a 96 bottleneck, group
/// norm with 4 groups, LeakyReLU; `pano_learn::net::NetSpec`) and the lighting-effects
/// networks (16-32-64, bottleneck 64, `pano_learn::effects`, and the ensemble's deeper
/// member, 16-32-64-128, bottleneck 128).
pub fn project_networks() -> Vec<(String, UNetConfig)> {
    let learn = |in_c, out_c| UNetConfig {
        channels: vec![16, 32, 64, 96],
        bottleneck: 96,
        norm: crate::layers::Norm::Group(4),
        ..UNetConfig::reference(in_c, out_c)
    };
    vec![
        (
            "unet-32-64-128-256".to_string(),
            UNetConfig::reference(3, 3),
        ),
        ("learn-segmentation-4to7".to_string(), learn(4, 7)),
        ("learn-hdr-3to3".to_string(), learn(3, 3)),
        (
            // pano_learn::effects, the reflecting network the main pipeline ships (since
            // session 16): RGB + elevation + flipped RGB + the floor's mirror image -> spec
            // RGB + sunlight RGB (sigmoid).
            "learn-effects-10to6".to_string(),
            UNetConfig {
                channels: vec![16, 32, 64],
                bottleneck: 64,
                out_act: crate::ops::Activation::Sigmoid,
                ..learn(10, 6)
            },
        ),
        (
            // The deeper member of the shipped effects ensemble (session 18): the same
            // inputs and outputs, 16-32-64-128 with a 128 bottleneck.
            "learn-effects-deep-10to6".to_string(),
            UNetConfig {
                channels: vec![16, 32, 64, 128],
                bottleneck: 128,
                out_act: crate::ops::Activation::Sigmoid,
                ..learn(10, 6)
            },
        ),
    ]
}

/// Figures of one network.
#[derive(Clone, Debug, Serialize)]
pub struct NetFigures {
    pub name: String,
    pub params: usize,
    pub gflop_forward_256x512: f64,
    pub forward_ms_256x512_b1: f64,
    pub forward_ms_256x512_b4: Option<f64>,
    pub train_step_ms_128x256_b4: f64,
    pub train_step_ms_256x512_b1: f64,
    pub forward_gflops_256x512_b1: f64,
    pub forward_gflops_256x512_b4: Option<f64>,
    pub train_gflops_128x256_b4: f64,
    pub train_gflops_256x512_b1: f64,
    /// Forward GFLOP/s at 256x512 batch 1 over the measured sgemm peak.
    pub forward_peak_fraction_256x512_b1: f64,
    pub train_peak_fraction_256x512_b1: f64,
    /// The same cases at bf16 (absent without `bf16`).
    pub forward_ms_256x512_b1_bf16: Option<f64>,
    pub forward_ms_256x512_b4_bf16: Option<f64>,
    pub train_step_ms_128x256_b4_bf16: Option<f64>,
    pub train_step_ms_256x512_b1_bf16: Option<f64>,
    pub forward_gflops_256x512_b1_bf16: Option<f64>,
    /// Forward bf16 GFLOP/s over the measured bf16 tile-GEMM peak.
    pub forward_bf16_peak_fraction_256x512_b1: Option<f64>,
}

/// The whole report.
#[derive(Clone, Debug, Serialize)]
pub struct BenchReport {
    pub framework: String,
    pub threads: usize,
    pub isa: String,
    pub gemm_peak_gflops: f64,
    /// The bf16 path of the `*_bf16` figures: `amx`, `avx512bf16` or `fp32`.
    pub bf16_path: String,
    /// Peak of the bf16 GEMM block on that path, all threads, L1-resident (0 on `fp32`).
    pub bf16_tile_peak_gflops: f64,
    pub load_avg_start: String,
    pub load_avg_end: String,
    pub reps: usize,
    /// The first network's figures, flattened to the top level for comparison scripts.
    #[serde(flatten)]
    pub primary: NetFigures,
    pub networks: Vec<NetFigures>,
    /// How training FLOPs are counted.
    pub flop_note: String,
}

/// Median of `reps` timings (ms) of `f` after one warm-up run.
pub fn median_ms(reps: usize, mut f: impl FnMut() -> Result<()>) -> Result<f64> {
    f()?;
    let mut t = Vec::with_capacity(reps.max(1));
    for _ in 0..reps.max(1) {
        let s = Instant::now();
        f()?;
        t.push(s.elapsed().as_secs_f64() * 1e3);
    }
    t.sort_by(|a, b| a.total_cmp(b));
    Ok(t[t.len() / 2])
}

/// Best GFLOP/s of a square `n`-sized sgemm with the `gemm` crate on `threads()` threads.
pub fn gemm_peak_gflops(n: usize, reps: usize) -> f64 {
    let a = vec![1.0f32; n * n];
    let b = vec![0.5f32; n * n];
    let mut c = vec![0.0f32; n * n];
    let par = if threads() > 1 {
        gemm::Parallelism::Rayon(threads())
    } else {
        gemm::Parallelism::None
    };
    let mut best = f64::INFINITY;
    for _ in 0..reps.max(1) + 1 {
        let s = Instant::now();
        // SAFETY: all three matrices are n x n row-major buffers of the right length.
        unsafe {
            gemm::gemm(
                n,
                n,
                n,
                c.as_mut_ptr(),
                1,
                n as isize,
                false,
                a.as_ptr(),
                1,
                n as isize,
                b.as_ptr(),
                1,
                n as isize,
                0.0f32,
                1.0f32,
                false,
                false,
                false,
                par,
            );
        }
        best = best.min(s.elapsed().as_secs_f64());
    }
    std::hint::black_box(&c);
    2.0 * (n as f64).powi(3) / best / 1e9
}

fn load_avg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "unknown".into())
}

fn random_input(n: usize, h: usize, w: usize, c: usize, dev: &Device) -> Result<Tensor> {
    Ok(Tensor::rand(0f32, 1f32, (n, h, w, c), dev)?)
}

/// Median forward time (ms, no autograd graph) of `net` on an `n x h x w` batch.
pub fn time_forward(net: &UNet, n: usize, h: usize, w: usize, reps: usize) -> Result<f64> {
    time_forward_at(precision::current(), net, n, h, w, reps)
}

/// [`time_forward`] at precision `p`.
pub fn time_forward_at(
    p: Precision,
    net: &UNet,
    n: usize,
    h: usize,
    w: usize,
    reps: usize,
) -> Result<f64> {
    let dev = Device::Cpu;
    let x = random_input(n, h, w, net.config().in_channels, &dev)?;
    median_ms(reps, || {
        let y = precision::scoped(p, || net.infer(&x))?;
        std::hint::black_box(&y);
        Ok(())
    })
}

/// Median training-step time (ms): forward, L1 loss, backward, Adam step.
pub fn time_train_step(cfg: &UNetConfig, n: usize, h: usize, w: usize, reps: usize) -> Result<f64> {
    time_train_step_at(precision::current(), cfg, n, h, w, reps)
}

/// [`time_train_step`] at precision `p` (fp32 master weights and Adam either way).
pub fn time_train_step_at(
    p: Precision,
    cfg: &UNetConfig,
    n: usize,
    h: usize,
    w: usize,
    reps: usize,
) -> Result<f64> {
    let dev = Device::Cpu;
    let vm = VarMap::new();
    let net = UNet::new(VarBuilder::from_varmap(&vm, DType::F32, &dev), cfg.clone())?;
    let mut opt = Adam::new(vm.all_vars(), 1e-4)?;
    let x = random_input(n, h, w, cfg.in_channels, &dev)?;
    let t = random_input(n, h, w, cfg.out_channels, &dev)?;
    median_ms(reps, || {
        let y = precision::scoped(p, || net.forward(&x))?;
        let loss = crate::loss::l1(&y, &t)?;
        let grads = loss.backward()?;
        opt.step(&grads)?;
        Ok(())
    })
}

/// Runs the benchmark.
pub fn run(opts: &BenchOptions) -> Result<BenchReport> {
    let load_avg_start = load_avg();
    let peak = gemm_peak_gflops(2048, 4);
    let path = if opts.bf16 {
        Bf16Path::detect()
    } else {
        Bf16Path::Fp32
    };
    let bf16_peak = crate::kernels::tilegemm::peak_gflops(path, 4);
    let fp32 = Precision::Fp32;
    let dev = Device::Cpu;
    let mut nets = Vec::new();
    for (name, cfg) in &opts.nets {
        let vm = VarMap::new();
        let net = UNet::new(VarBuilder::from_varmap(&vm, DType::F32, &dev), cfg.clone())?;
        let g = |h, w| cfg.forward_flops(h, w) as f64 / 1e9;
        let f1 = time_forward_at(fp32, &net, 1, 256, 512, opts.reps)?;
        let f4 = if opts.batch4 {
            Some(time_forward_at(fp32, &net, 4, 256, 512, opts.reps)?)
        } else {
            None
        };
        let bf = Precision::Bf16;
        let (bf1, bf4) = if opts.bf16 {
            let b1 = time_forward_at(bf, &net, 1, 256, 512, opts.reps)?;
            let b4 = if opts.batch4 {
                Some(time_forward_at(bf, &net, 4, 256, 512, opts.reps)?)
            } else {
                None
            };
            (Some(b1), b4)
        } else {
            (None, None)
        };
        drop(net);
        let t4 = time_train_step_at(fp32, cfg, 4, 128, 256, opts.reps)?;
        let t1 = time_train_step_at(fp32, cfg, 1, 256, 512, opts.reps)?;
        let (bt4, bt1) = if opts.bf16 {
            (
                Some(time_train_step_at(bf, cfg, 4, 128, 256, opts.reps)?),
                Some(time_train_step_at(bf, cfg, 1, 256, 512, opts.reps)?),
            )
        } else {
            (None, None)
        };
        let bfwd1 = bf1.map(|f| g(256, 512) / (f / 1e3));
        let fwd1 = g(256, 512) / (f1 / 1e3);
        let tr1 = 3.0 * g(256, 512) / (t1 / 1e3);
        nets.push(NetFigures {
            name: name.clone(),
            params: cfg.num_params(),
            gflop_forward_256x512: g(256, 512),
            forward_ms_256x512_b1: f1,
            forward_ms_256x512_b4: f4,
            train_step_ms_128x256_b4: t4,
            train_step_ms_256x512_b1: t1,
            forward_gflops_256x512_b1: fwd1,
            forward_gflops_256x512_b4: f4.map(|f| 4.0 * g(256, 512) / (f / 1e3)),
            train_gflops_128x256_b4: 3.0 * 4.0 * g(128, 256) / (t4 / 1e3),
            train_gflops_256x512_b1: tr1,
            forward_peak_fraction_256x512_b1: fwd1 / peak,
            train_peak_fraction_256x512_b1: tr1 / peak,
            forward_ms_256x512_b1_bf16: bf1,
            forward_ms_256x512_b4_bf16: bf4,
            train_step_ms_128x256_b4_bf16: bt4,
            train_step_ms_256x512_b1_bf16: bt1,
            forward_gflops_256x512_b1_bf16: bfwd1,
            forward_bf16_peak_fraction_256x512_b1: bfwd1
                .filter(|_| bf16_peak > 0.0)
                .map(|v| v / bf16_peak),
        });
    }
    let primary = nets
        .first()
        .cloned()
        .ok_or_else(|| crate::NnError::Config("no network to benchmark".into()))?;
    Ok(BenchReport {
        framework: "pano-nn (candle 0.11 + custom ops)".into(),
        threads: threads(),
        isa: format!("{:?}", Isa::detect()),
        gemm_peak_gflops: peak,
        bf16_path: path.name().into(),
        bf16_tile_peak_gflops: bf16_peak,
        load_avg_start,
        load_avg_end: load_avg(),
        reps: opts.reps,
        primary,
        networks: nets,
        flop_note: "forward FLOPs = 2 x conv multiply-adds from the architecture; a training \
                    step counts 3 x forward (forward, input gradient, weight gradient)"
            .into(),
    })
}

/// The report as an aligned text table.
pub fn table(r: &BenchReport) -> String {
    let mut s = format!(
        "pano-nn network benchmark: {} threads, {} kernels, sgemm peak {:.0} GFLOP/s, load {} -> {}\n",
        r.threads, r.isa, r.gemm_peak_gflops, r.load_avg_start, r.load_avg_end
    );
    s += &format!(
        "{:<26} {:>7} {:>7} {:>10} {:>10} {:>12} {:>12} {:>9} {:>7}\n",
        "network",
        "Mparam",
        "GFLOP",
        "fwd b1 ms",
        "fwd b4 ms",
        "train b4 ms",
        "train b1 ms",
        "fwd GF/s",
        "% peak"
    );
    s += &format!(
        "{:<26} {:>7} {:>7} {:>10} {:>10} {:>12} {:>12} {:>9} {:>7}\n",
        "", "", "256x512", "256x512", "256x512", "128x256", "256x512", "b1", "fwd b1"
    );
    for n in &r.networks {
        s += &format!(
            "{:<26} {:>7.2} {:>7.1} {:>10.1} {:>10} {:>12.1} {:>12.1} {:>9.1} {:>6.0}%\n",
            n.name,
            n.params as f64 / 1e6,
            n.gflop_forward_256x512,
            n.forward_ms_256x512_b1,
            n.forward_ms_256x512_b4
                .map(|v| format!("{v:.1}"))
                .unwrap_or_else(|| "-".into()),
            n.train_step_ms_128x256_b4,
            n.train_step_ms_256x512_b1,
            n.forward_gflops_256x512_b1,
            100.0 * n.forward_peak_fraction_256x512_b1
        );
    }
    if r.networks
        .iter()
        .any(|n| n.forward_ms_256x512_b1_bf16.is_some())
    {
        s += &format!(
            "bf16 ({} path, tile-GEMM peak {:.0} GFLOP/s):\n",
            r.bf16_path, r.bf16_tile_peak_gflops
        );
        let f = |v: Option<f64>| v.map(|v| format!("{v:.1}")).unwrap_or_else(|| "-".into());
        for n in &r.networks {
            s += &format!(
                "{:<26} {:>7} {:>7} {:>10} {:>10} {:>12} {:>12} {:>9} {:>6}\n",
                n.name,
                "",
                "",
                f(n.forward_ms_256x512_b1_bf16),
                f(n.forward_ms_256x512_b4_bf16),
                f(n.train_step_ms_128x256_b4_bf16),
                f(n.train_step_ms_256x512_b1_bf16),
                f(n.forward_gflops_256x512_b1_bf16),
                n.forward_bf16_peak_fraction_256x512_b1
                    .map(|v| format!("{:.0}%", 100.0 * v))
                    .unwrap_or_else(|| "-".into()),
            );
        }
    }
    s
}
