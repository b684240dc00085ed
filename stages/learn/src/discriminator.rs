//! The local per-pixel discriminator of the lighting-effects GAN (paper section 5): a
//! small fully convolutional network whose output is one logit per input pixel ("does
//! this pixel still carry the lighting effect?"), trained with a per-pixel binary
//! cross-entropy against a coarse mask.
//!
//! Layers: 3x3 convolutions 3 -> c (stride 1), c -> 2c (stride 2), 2c -> 2c (stride 2),
//! 2c -> 2c, 2c -> 1, LeakyReLU(0.2) between them, panorama padding, and a nearest 4x
//! upsampling of the logits back to the input size. Its receptive field (about 40 pixels)
//! is local on purpose: it must judge a pixel by its appearance (a highlight, a sunlit
//! patch), not by where the room puts it.
//!
//! Every convolution weight is spectrally normalised, as in the authors' code (Miyato et
//! al. 2018): `W / sigma(W)` with `sigma` the largest singular value of `W` reshaped to
//! `(cout, cin k k)`, estimated by one power iteration per training step from a kept
//! vector `u` (`sigma = u^T W v`, differentiable in `W`; `u`, `v` are constants). The
//! `u` vectors are not stored with the weights: they are re-estimated by
//! [`SN_WARMUP_ITERS`] iterations when a discriminator is built or loaded.

use crate::error::{LearnError, Result};
use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use pano_nn::kernels::conv::Padding;
use pano_nn::kernels::Act;
use pano_nn::layers::{Conv2d, Conv2dConfig};
use pano_nn::ops::{conv2d, upsample_nearest};
use std::path::Path;
use std::sync::Mutex;

/// Power iterations run on a freshly built or loaded discriminator.
pub const SN_WARMUP_ITERS: usize = 20;

/// Slope of the discriminator's LeakyReLU.
const SLOPE: f32 = 0.2;

/// One spectrally normalised convolution.
struct SnConv {
    conv: Conv2d,
    /// Left singular vector estimate, `(cout, 1)`.
    u: Mutex<Tensor>,
}

fn unit(x: &Tensor) -> Result<Tensor> {
    let n = x.sqr()?.sum_all()?.sqrt()?;
    Ok(x.broadcast_div(&(n + 1e-12)?)?)
}

impl SnConv {
    fn new(vb: VarBuilder, cin: usize, cout: usize, stride: usize, act: Act) -> Result<SnConv> {
        let conv = Conv2d::new(
            vb,
            cin,
            cout,
            Conv2dConfig {
                k: 3,
                stride,
                padding: Padding::PANORAMA,
                bias: true,
                act,
            },
        )?;
        let u = Tensor::ones((cout, 1), DType::F32, &Device::Cpu)?;
        Ok(SnConv {
            conv,
            u: Mutex::new(unit(&u)?),
        })
    }

    fn lock_u(&self) -> std::sync::MutexGuard<'_, Tensor> {
        self.u.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// One power iteration on the detached weight: updates `u`, returns `(u, v)`.
    fn power_iteration(&self) -> Result<(Tensor, Tensor)> {
        let w = self.conv.weight().detach();
        let cout = w.dim(0)?;
        let wm = w.reshape((cout, ()))?;
        let mut u = self.lock_u();
        let v = unit(&wm.t()?.matmul(&u)?)?;
        let u2 = unit(&wm.matmul(&v)?)?;
        *u = u2.clone();
        Ok((u2, v))
    }

    /// The normalised weight; `update` runs one power iteration first (training steps of
    /// the discriminator), otherwise the kept `u` is used.
    fn weight(&self, track: bool, update: bool) -> Result<Tensor> {
        let (u, v) = if update {
            self.power_iteration()?
        } else {
            let w = self.conv.weight().detach();
            let wm = w.reshape((w.dim(0)?, ()))?;
            let u = self.lock_u().clone();
            let v = unit(&wm.t()?.matmul(&u)?)?;
            (u, v)
        };
        let w = if track {
            self.conv.weight().clone()
        } else {
            self.conv.weight().detach()
        };
        let wm = w.reshape((w.dim(0)?, ()))?;
        let sigma = u.t()?.matmul(&wm.matmul(&v)?)?.reshape(())?;
        Ok(w.broadcast_div(&sigma)?)
    }

    fn forward(&self, x: &Tensor, track: bool, update: bool) -> Result<Tensor> {
        let w = self.weight(track, update)?;
        let b = if track {
            self.conv.bias().cloned()
        } else {
            self.conv.bias().map(|b| b.detach())
        };
        let c = self.conv.config();
        Ok(conv2d(x, &w, b.as_ref(), c.stride, c.padding, c.act)?)
    }
}

/// A local per-pixel discriminator with its own parameters.
pub struct LocalDiscriminator {
    pub vm: VarMap,
    layers: Vec<SnConv>,
    in_channels: usize,
}

impl LocalDiscriminator {
    /// A seeded discriminator on `in_channels`-channel images, `c` base channels.
    pub fn new(in_channels: usize, c: usize, seed: u64) -> Result<LocalDiscriminator> {
        let vm = VarMap::new();
        let vb = VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu);
        let l = Act::LeakyRelu(SLOPE);
        let layers = vec![
            SnConv::new(vb.pp("d0"), in_channels, c, 1, l)?,
            SnConv::new(vb.pp("d1"), c, 2 * c, 2, l)?,
            SnConv::new(vb.pp("d2"), 2 * c, 2 * c, 2, l)?,
            SnConv::new(vb.pp("d3"), 2 * c, 2 * c, 1, l)?,
            SnConv::new(vb.pp("d4"), 2 * c, 1, 1, Act::Identity)?,
        ];
        pano_nn::layers::init::reseed(&vm, seed)?;
        let d = LocalDiscriminator {
            vm,
            layers,
            in_channels,
        };
        d.warm_up()?;
        Ok(d)
    }

    /// Re-estimates every `u` (after building or loading weights).
    pub fn warm_up(&self) -> Result<()> {
        for l in &self.layers {
            let cout = l.conv.out_channels();
            *l.lock_u() = unit(&Tensor::ones((cout, 1), DType::F32, &Device::Cpu)?)?;
            for _ in 0..SN_WARMUP_ITERS {
                l.power_iteration()?;
            }
        }
        Ok(())
    }

    /// Replaces the weights by those in `path` (same architecture) and re-estimates `u`.
    pub fn load_weights(&mut self, path: &Path) -> Result<()> {
        self.vm.load(path).map_err(|e| LearnError::BadFile {
            path: path.into(),
            reason: e.to_string(),
        })?;
        self.warm_up()
    }

    pub fn save_weights(&self, path: &Path) -> Result<()> {
        self.vm.save(path).map_err(|e| LearnError::BadFile {
            path: path.into(),
            reason: e.to_string(),
        })
    }

    /// Per-pixel logits `(n, h, w, 1)` of an `(n, h, w, in_channels)` image (`h`, `w`
    /// multiples of 4). `track`: gradients flow to the discriminator's parameters (its own
    /// training step, which also advances the power iteration); the input's gradient
    /// always flows (the generator's adversarial loss).
    pub fn forward(&self, x: &Tensor, track: bool) -> Result<Tensor> {
        let (_, h, w, c) = x.dims4()?;
        if c != self.in_channels || h % 4 != 0 || w % 4 != 0 || h == 0 {
            return Err(LearnError::Data(format!(
                "discriminator input {:?}: expected (n, 4k, 4m, {})",
                x.dims(),
                self.in_channels
            )));
        }
        let mut cur = x.clone();
        for l in &self.layers {
            cur = l.forward(&cur, track, track)?;
        }
        Ok(upsample_nearest(&cur, 4)?)
    }

    pub fn num_params(&self) -> usize {
        self.vm.all_vars().iter().map(|v| v.elem_count()).sum()
    }
}

/// Per-pixel binary cross-entropy with logits, `max(z, 0) - z y + ln(1 + e^-|z|)`,
/// weighted per pixel and divided by the weights' sum (`w` of the logits' shape).
pub fn weighted_bce_with_logits(z: &Tensor, y: &Tensor, w: &Tensor) -> Result<Tensor> {
    let per = ((z.relu()? - (z * y)?)? + ((z.abs()?.neg()?.exp()? + 1.0)?.log()?))?;
    let ws = w.sum_all()?.to_scalar::<f32>()?;
    if ws <= 0.0 {
        return Ok(Tensor::zeros((), DType::F32, &Device::Cpu)?);
    }
    Ok(((per * w)?.sum_all()? / ws as f64)?)
}

/// Class-balanced weights for a per-pixel BCE against a 0/1 label map: each class gets
/// half the total weight (a coarse mask covers a few percent of the pixels; unbalanced,
/// the discriminator's easiest answer is "never"). An empty class gets weight 0.
pub fn balanced_weights(labels: &[f32]) -> Vec<f32> {
    let pos = labels.iter().filter(|&&v| v > 0.5).count();
    let neg = labels.len() - pos;
    let wp = if pos > 0 { 0.5 / pos as f32 } else { 0.0 };
    let wn = if neg > 0 { 0.5 / neg as f32 } else { 0.0 };
    labels
        .iter()
        .map(|&v| if v > 0.5 { wp } else { wn })
        .collect()
}
