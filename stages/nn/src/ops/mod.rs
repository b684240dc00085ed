//! The network operations as candle custom ops on NHWC `f32` CPU tensors, each with its
//! backward pass: convolution (fused bias + activation), activations, max-pooling,
//! nearest and bilinear upsampling, channel concatenation and group/instance norm.
//!
//! Tensors are `(batch, height, width, channels)`; convolution weights are OIHW
//! `(out, in, k, k)` like candle's and PyTorch's.

pub(crate) mod access;
pub mod activation;
pub mod concat;
pub mod conv;
pub mod norm;
pub mod pool;
pub mod upsample;

pub use activation::{activation, leaky_relu, relu, sigmoid, tanh, Activation};
pub use concat::cat_channels;
pub use conv::{conv2d, Conv2dOp};
pub use norm::{group_norm, group_norm_act, group_norm_act_in_place, instance_norm};
pub use pool::max_pool2d;
pub use upsample::{upsample_bilinear2x, upsample_nearest};
