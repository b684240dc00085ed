//! Adam (PyTorch's update rule, no weight decay) with the moments kept as plain buffers
//! and the parameters updated in place, in parallel, in one fused pass per variable.
//! Hand-written because candle-nn's AdamW runs about ten separate tensor ops (each
//! allocating) per variable and step.

use crate::error::{NnError, Result};
use crate::ops::access::slice;
use candle_core::backprop::GradStore;
use candle_core::{CpuStorage, InplaceOp2, Layout, Var};
use rayon::prelude::*;
use std::sync::Mutex;

/// Hyper-parameters of [`Adam`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamParams {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
}

impl Default for AdamParams {
    fn default() -> Self {
        AdamParams {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
        }
    }
}

/// One variable's first and second moment estimates, as [`Adam::state`] lends them.
pub type Moments<'a> = (&'a [f32], &'a [f32]);

/// The Adam optimiser over a set of variables.
pub struct Adam {
    vars: Vec<(Var, Vec<f32>, Vec<f32>)>,
    params: AdamParams,
    step: u64,
}

struct Update<'a> {
    m: Mutex<&'a mut [f32]>,
    v: Mutex<&'a mut [f32]>,
    lr_t: f32,
    beta1: f32,
    beta2: f32,
    eps_t: f32,
}

const CHUNK: usize = 1 << 14;

impl InplaceOp2 for Update<'_> {
    fn name(&self) -> &'static str {
        "pano-adam"
    }

    fn cpu_fwd(
        &self,
        dst: &mut CpuStorage,
        dst_l: &Layout,
        gs: &CpuStorage,
        gl: &Layout,
    ) -> candle_core::Result<()> {
        let g = slice(gs, gl)?;
        let Some((a, b)) = dst_l.contiguous_offsets() else {
            candle_core::bail!("adam: non-contiguous parameter");
        };
        let CpuStorage::F32(dst) = dst else {
            candle_core::bail!("adam: f32 parameters only");
        };
        let p = &mut dst[a..b];
        let mut m = self.m.lock().unwrap_or_else(|e| e.into_inner());
        let mut v = self.v.lock().unwrap_or_else(|e| e.into_inner());
        if g.len() != p.len() || m.len() != p.len() {
            candle_core::bail!("adam: gradient of {} values for {}", g.len(), p.len());
        }
        let (b1, b2, lr, eps) = (self.beta1, self.beta2, self.lr_t, self.eps_t);
        p.par_chunks_mut(CHUNK)
            .zip(g.par_chunks(CHUNK))
            .zip(m.par_chunks_mut(CHUNK).zip(v.par_chunks_mut(CHUNK)))
            .for_each(|((p, g), (m, v))| {
                for ((p, &g), (m, v)) in p.iter_mut().zip(g).zip(m.iter_mut().zip(v.iter_mut())) {
                    *m = b1 * *m + (1.0 - b1) * g;
                    *v = b2 * *v + (1.0 - b2) * g * g;
                    *p -= lr * *m / (v.sqrt() + eps);
                }
            });
        Ok(())
    }
}

impl Adam {
    /// Adam over `vars` with learning rate `lr` and PyTorch's default betas and epsilon.
    pub fn new(vars: Vec<Var>, lr: f64) -> Result<Self> {
        Self::with_params(
            vars,
            AdamParams {
                lr,
                ..AdamParams::default()
            },
        )
    }

    pub fn with_params(vars: Vec<Var>, params: AdamParams) -> Result<Self> {
        let mut out = Vec::with_capacity(vars.len());
        for v in vars {
            if v.dtype() != candle_core::DType::F32 || !v.device().is_cpu() {
                return Err(NnError::Unsupported("adam: f32 CPU variables only".into()));
            }
            let n = v.elem_count();
            out.push((v, vec![0.0; n], vec![0.0; n]));
        }
        Ok(Adam {
            vars: out,
            params,
            step: 0,
        })
    }

    /// One update from the gradients in `grads` (variables without one are left alone).
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.step += 1;
        let p = self.params;
        let t = self.step as i32;
        let bc1 = 1.0 - p.beta1.powi(t);
        let bc2 = 1.0 - p.beta2.powi(t);
        // p -= lr * (m / bc1) / (sqrt(v / bc2) + eps)
        //    = (lr * sqrt(bc2) / bc1) * m / (sqrt(v) + eps * sqrt(bc2))
        let lr_t = (p.lr * bc2.sqrt() / bc1) as f32;
        let eps_t = (p.eps * bc2.sqrt()) as f32;
        for (var, m, v) in &mut self.vars {
            let Some(g) = grads.get(var.as_tensor()) else {
                continue;
            };
            let g = g.contiguous()?;
            let op = Update {
                m: Mutex::new(&mut m[..]),
                v: Mutex::new(&mut v[..]),
                lr_t,
                beta1: p.beta1 as f32,
                beta2: p.beta2 as f32,
                eps_t,
            };
            var.as_tensor().inplace_op2(&g, &op)?;
        }
        Ok(())
    }

    /// The optimiser's state: the step count and each variable's first and second moment
    /// estimates, in the order of the variables given to [`Adam::new`] (for checkpoints).
    pub fn state(&self) -> (u64, Vec<Moments<'_>>) {
        let v = self
            .vars
            .iter()
            .map(|(_, m, v)| (m.as_slice(), v.as_slice()))
            .collect();
        (self.step, v)
    }

    /// Restores a state from [`Adam::state`] of an optimiser over the same variables.
    pub fn set_state(&mut self, step: u64, moments: Vec<(Vec<f32>, Vec<f32>)>) -> Result<()> {
        if moments.len() != self.vars.len() {
            return Err(NnError::Shape(format!(
                "adam state of {} variables for {}",
                moments.len(),
                self.vars.len()
            )));
        }
        for ((var, m, v), (m2, v2)) in self.vars.iter_mut().zip(moments) {
            if m2.len() != var.elem_count() || v2.len() != var.elem_count() {
                return Err(NnError::Shape(format!(
                    "adam state of {} values for a variable of {}",
                    m2.len(),
                    var.elem_count()
                )));
            }
            *m = m2;
            *v = v2;
        }
        self.step = step;
        Ok(())
    }

    pub fn learning_rate(&self) -> f64 {
        self.params.lr
    }

    pub fn set_learning_rate(&mut self, lr: f64) {
        self.params.lr = lr;
    }
}
