//! A network with its weights: a pano-nn [`UNet`] built from a [`NetSpec`], its candle
//! `VarMap`, seeded initialisation, and save/load as safetensors with the spec in a JSON
//! sidecar (`x.safetensors` + `x.json`). Every learned stage goes through this type, so a
//! faster convolution only has to be dropped into pano-nn. [`Net::precision`] selects the
//! convolutions' precision (fp32, or mixed bf16 via `pano_nn::precision`) for its forward
//! passes and their backward; weights stay fp32 either way.

use crate::error::{LearnError, Result};
use candle_core::{DType, Device, Tensor};
use candle_nn::{VarBuilder, VarMap};
use pano_nn::layers::{Norm, UNet, UNetConfig};
use pano_nn::ops::Activation;
use pano_nn::precision::{self, Precision};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

/// What a network is: its U-Net and whether it reads an elevation channel.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NetSpec {
    pub unet: UNetConfig,
    /// The input carries, after RGB, the elevation of each pixel's ray over pi/2.
    pub elevation_input: bool,
}

impl NetSpec {
    /// The segmentation network: RGB + elevation in, 7 class logits out.
    pub fn segmentation(channels: Vec<usize>, bottleneck: usize) -> NetSpec {
        NetSpec {
            unet: unet(4, pano_core::semantic::NUM_CLASSES, channels, bottleneck),
            elevation_input: true,
        }
    }

    /// The HDR network: sRGB in, the log-space HDR-LDR residue (3 channels) out.
    pub fn hdr(channels: Vec<usize>, bottleneck: usize) -> NetSpec {
        NetSpec {
            unet: unet(3, 3, channels, bottleneck),
            elevation_input: false,
        }
    }
}

/// The U-Net shared by the learned stages: group norm (4 groups), LeakyReLU(0.01),
/// linear output.
fn unet(inputs: usize, outputs: usize, channels: Vec<usize>, bottleneck: usize) -> UNetConfig {
    UNetConfig {
        channels,
        bottleneck,
        norm: Norm::Group(4),
        act: Activation::LeakyRelu(0.01),
        out_act: Activation::Identity,
        ..UNetConfig::reference(inputs, outputs)
    }
}

/// A network and its parameters.
pub struct Net {
    pub spec: NetSpec,
    pub vm: VarMap,
    pub unet: UNet,
    /// Precision of [`Net::forward`] / [`Net::infer`] (the process default of
    /// `pano_nn::precision` when created).
    pub precision: Precision,
}

/// The JSON sidecar of a weights file.
pub fn spec_path(weights: &Path) -> PathBuf {
    weights.with_extension("json")
}

impl Net {
    /// A freshly initialised network (seeded, reproducible).
    pub fn new(spec: NetSpec, seed: u64) -> Result<Net> {
        let vm = VarMap::new();
        let unet = UNet::new(
            VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu),
            spec.unet.clone(),
        )?;
        pano_nn::layers::init::reseed(&vm, seed)?;
        Ok(Net {
            spec,
            vm,
            unet,
            precision: precision::default_precision(),
        })
    }

    /// Loads weights and spec (`weights` + its `.json` sidecar).
    pub fn load(weights: &Path) -> Result<Net> {
        let sp = spec_path(weights);
        let s = std::fs::read_to_string(&sp).map_err(|e| LearnError::io(&sp, e))?;
        let spec: NetSpec = serde_json::from_str(&s).map_err(|e| LearnError::BadFile {
            path: sp.clone(),
            reason: e.to_string(),
        })?;
        let mut net = Net::new(spec, 0)?;
        net.load_weights(weights)?;
        Ok(net)
    }

    /// Replaces the parameters by those stored in `weights` (same architecture).
    pub fn load_weights(&mut self, weights: &Path) -> Result<()> {
        if !weights.is_file() {
            return Err(LearnError::Model(format!(
                "weights file {} does not exist",
                weights.display()
            )));
        }
        self.vm.load(weights).map_err(|e| LearnError::BadFile {
            path: weights.into(),
            reason: e.to_string(),
        })
    }

    /// Saves the weights and the sidecar spec.
    pub fn save(&self, weights: &Path) -> Result<()> {
        if let Some(dir) = weights.parent() {
            std::fs::create_dir_all(dir).map_err(|e| LearnError::io(dir, e))?;
        }
        self.vm.save(weights).map_err(|e| LearnError::BadFile {
            path: weights.into(),
            reason: e.to_string(),
        })?;
        let sp = spec_path(weights);
        let s = serde_json::to_string_pretty(&self.spec)
            .map_err(|e| LearnError::Model(e.to_string()))?;
        std::fs::write(&sp, s).map_err(|e| LearnError::io(&sp, e))
    }

    /// The network at precision `p`.
    pub fn with_precision(mut self, p: Precision) -> Net {
        self.precision = p;
        self
    }

    /// Forward pass with autograd (its backward runs at the same precision).
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        Ok(precision::scoped(self.precision, || self.unet.forward(x))?)
    }

    /// Forward pass without autograd.
    pub fn infer(&self, x: &Tensor) -> Result<Tensor> {
        Ok(precision::scoped(self.precision, || self.unet.infer(x))?)
    }

    /// Input sizes must be multiples of this.
    pub fn size_multiple(&self) -> usize {
        self.spec.unet.size_multiple()
    }

    /// Refuses an `h x w` input the network cannot take (empty, or a side that is not a
    /// multiple of [`Net::size_multiple`]).
    pub fn check_size(&self, h: usize, w: usize) -> Result<()> {
        let m = self.size_multiple();
        if h == 0 || !h.is_multiple_of(m) || !w.is_multiple_of(m) {
            return Err(LearnError::Data(format!(
                "image {h}x{w}: the network needs sizes that are multiples of {m}"
            )));
        }
        Ok(())
    }

    pub fn num_params(&self) -> usize {
        self.vm.all_vars().iter().map(|v| v.elem_count()).sum()
    }
}

/// Hex sha256 of a file (the stages' `model_hash`).
pub fn sha256_file(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).map_err(|e| LearnError::io(path, e))?;
    let d = Sha256::digest(&bytes);
    Ok(d.iter().map(|b| format!("{b:02x}")).collect())
}
