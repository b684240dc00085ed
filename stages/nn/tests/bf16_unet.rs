//! A whole U-Net (group norm, LeakyReLU, pooling, upsampling, concatenation; 16-32
//! channels, so its convolutions take the bf16 path past the first layer) at bf16 against
//! fp32 on the same weights and input: the output, the loss and every parameter gradient
//! stay within tolerances set from bf16's precision. Skipped where the CPU has no bf16 path.

use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use pano_nn::layers::{Norm, UNet, UNetConfig};
use pano_nn::precision::{self, Bf16Path, Precision};

/// Norm-wise relative error `max|a - b| / max|b|`.
fn rel(a: &Tensor, b: &Tensor) -> f32 {
    let a = a.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let b = b.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let scale = b.iter().fold(0f32, |m, v| m.max(v.abs()));
    a.iter()
        .zip(&b)
        .fold(0f32, |m, (x, y)| m.max((x - y).abs()))
        / scale
}

#[test]
fn unet_forward_and_gradients_at_bf16_match_fp32() {
    if Bf16Path::detect() == Bf16Path::Fp32 {
        eprintln!("skipped: this CPU has no bf16 path (AMX or AVX512-BF16)");
        return;
    }
    let cfg = UNetConfig {
        channels: vec![16, 32],
        bottleneck: 32,
        norm: Norm::Group(4),
        ..UNetConfig::reference(3, 2)
    };
    let vm = VarMap::new();
    let net = UNet::new(VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu), cfg).unwrap();
    pano_nn::layers::init::reseed(&vm, 3).unwrap();
    // Deterministic inputs and targets in [0, 1).
    let values = |n: usize, k: f32| -> Vec<f32> {
        (0..n)
            .map(|i| ((i as f32 * k).sin() * 43758.547).fract().abs())
            .collect()
    };
    let x = Tensor::from_vec(values(2 * 16 * 64 * 3, 0.37), (2, 16, 64, 3), &Device::Cpu).unwrap();
    let t = Tensor::from_vec(values(2 * 16 * 64 * 2, 0.73), (2, 16, 64, 2), &Device::Cpu).unwrap();
    let run = |p: Precision| {
        let y = precision::scoped(p, || net.forward(&x)).unwrap();
        let loss = pano_nn::loss::mse(&y, &t).unwrap();
        let grads = loss.backward().unwrap();
        (y, loss.to_scalar::<f32>().unwrap(), grads)
    };
    let (y32, l32, g32) = run(Precision::Fp32);
    let (y16, l16, g16) = run(Precision::Bf16);
    // bf16 rounds each convolution's operands to 8 significant bits (relative 2^-9);
    // through the ~12 layers of this net the errors add up to a few 2^-8, so the output
    // and the gradients as a whole are held to 8 * 2^-8. A single conv weight's gradient
    // can deviate more where a group norm follows on a small image (its gradient is a
    // near-cancelling sum: 12-15% L2-relative for enc1.0 here, the same on the AMX and the
    // AVX512-BF16 kernels), so each is held to 64 * 2^-8.
    let ey = rel(&y16, &y32);
    eprintln!("output rel error {ey:.5}, loss {l32} vs {l16}");
    assert!(ey > 0.0 && ey < 8.0 / 256.0, "output {ey}");
    assert!(
        ((l16 - l32) / l32).abs() < 8.0 / 256.0,
        "loss {l32} vs {l16}"
    );
    // Gradients as one vector (global L2 norm): single parameters whose gradient is a
    // near-cancelling sum (biases before a norm) carry no usable relative error.
    let (mut d2, mut n2, mut worst) = (0f64, 0f64, (0f32, String::new()));
    for (name, var) in vm.data().lock().unwrap().iter() {
        let (a, b) = (g16.get(var).unwrap(), g32.get(var).unwrap());
        let a = a.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let b = b.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let (mut vd, mut vn) = (0f64, 0f64);
        for (x, y) in a.iter().zip(&b) {
            vd += ((x - y) as f64).powi(2);
            vn += (*y as f64).powi(2);
        }
        let r = (vd / vn.max(1e-30)).sqrt() as f32;
        if name.ends_with("weight") && name.contains("conv") && r > worst.0 {
            worst = (r, name.clone());
        }
        d2 += vd;
        n2 += vn;
    }
    let global = (d2 / n2).sqrt() as f32;
    eprintln!(
        "gradients: global L2 rel error {global:.5}, worst conv weight {} {:.5}",
        worst.1, worst.0
    );
    assert!(global < 8.0 / 256.0, "gradient {global}");
    assert!(
        worst.0 < 64.0 / 256.0,
        "gradient of {}: {}",
        worst.1,
        worst.0
    );
}
