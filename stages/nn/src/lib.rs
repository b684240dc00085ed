//! `pano-nn`: the network layer the project's networks (semantics, HDR, lighting effects,
//! diffuse) are written against: fast CPU kernels behind candle custom ops, so the
//! networks keep candle's tensors, autograd, `VarMap` and safetensors.
//!
//! - [`ops`]: NHWC `f32` ops with forward and backward: [`ops::conv2d`] (3x3/1x1/any odd
//!   `k`, stride 1 or 2, panorama padding = circular columns + replicated rows, fused bias
//!   and ReLU/LeakyReLU), [`ops::max_pool2d`], [`ops::upsample_nearest`],
//!   [`ops::upsample_bilinear2x`], [`ops::cat_channels`], [`ops::group_norm`] /
//!   [`ops::instance_norm`], [`ops::activation`] (ReLU, LeakyReLU, sigmoid, tanh).
//! - [`layers`]: [`layers::Conv2d`], [`layers::NormLayer`], [`layers::ConvBlock`] and the
//!   configurable [`layers::UNet`], with parameters from a `VarBuilder`.
//! - [`optim::Adam`] (fused, in place) and [`loss`] (L1, MSE).
//! - [`kernels`]: the slice-level kernels (AVX-512 / AVX2 / portable GEMM micro-kernels
//!   picked at run time, convolution drivers, the bf16 AMX / AVX512-BF16 GEMM block and
//!   mixed-precision convolution drivers, scratch buffers).
//! - [`precision`]: fp32 or mixed bf16 convolutions. Every network built on these layers
//!   gets it without code of its own: `precision::scoped(Precision::Bf16, || net.forward(&x))`
//!   (or `precision::set_default` for the whole process) runs every convolution of that
//!   forward pass, and later its backward, with bf16 inputs and weights and fp32
//!   accumulation, on AMX tiles where the CPU has them, else AVX512-BF16, else fp32.
//!   Tensors, master weights, the other ops and [`optim::Adam`] stay fp32.
//! - [`bench`]: the forward / training-step benchmark (`panodecomp bench nets`).
//!
//! Tensors are `(batch, height, width, channels)` (NHWC, like `pano_core::Image`'s
//! interleaved data); convolution weights are OIHW like PyTorch's, so weights can be
//! exchanged with PyTorch by name (`enc0.0.conv.weight`, ...).
//!
//! ```
//! use candle_core::{DType, Device, Tensor};
//! use candle_nn::{VarBuilder, VarMap};
//! use pano_nn::layers::{Norm, UNet, UNetConfig};
//! use pano_nn::ops::Activation;
//! use pano_nn::optim::Adam;
//!
//! # fn main() -> pano_nn::Result<()> {
//! // A small sigmoid-output U-Net with group norm; `UNetConfig::reference(3, 3)` is the
//! // 5.68 M-parameter 32-64-128-256 network.
//! let cfg = UNetConfig {
//!     channels: vec![8, 16],
//!     bottleneck: 16,
//!     norm: Norm::Group(4),
//!     out_act: Activation::Sigmoid,
//!     ..UNetConfig::reference(3, 1)
//! };
//! let vm = VarMap::new();
//! let net = UNet::new(VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu), cfg)?;
//! let x = Tensor::rand(0f32, 1f32, (2, 16, 32, 3), &Device::Cpu)?; // NHWC panoramas
//! let target = Tensor::rand(0f32, 1f32, (2, 16, 32, 1), &Device::Cpu)?;
//!
//! let mut opt = Adam::new(vm.all_vars(), 1e-3)?;
//! let loss = pano_nn::loss::l1(&net.forward(&x)?, &target)?;
//! opt.step(&loss.backward()?)?;
//!
//! let y = net.infer(&x)?; // no autograd graph
//! assert_eq!(y.dims(), &[2, 16, 32, 1]);
//! // vm.save("unet.safetensors")? / vm.load(...)? store and restore the weights.
//! # Ok(())
//! # }
//! ```

pub mod bench;
pub mod error;
pub mod kernels;
pub mod layers;
pub mod loss;
pub mod ops;
pub mod optim;
pub mod precision;

pub use error::{NnError, Result};
