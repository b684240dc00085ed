//! The training loop shared by every network: seeded per-step randomness (a resumed run
//! draws the same data as an uninterrupted one), Adam with cosine learning-rate decay,
//! checkpoints (`<name>.ckpt.safetensors` + `<name>.ckpt.json` with the step and elapsed
//! time) to resume from, the loss log `<name>.loss.csv` and its plot `<name>.loss.png`.
//!
//! Resuming restores the weights, the step, the elapsed time and Adam's state (moments and
//! step count, `<name>.ckpt.optim.safetensors`), so a resumed run continues the
//! uninterrupted one.

use crate::checkpoint::{load_adams, open_loss_log, save_adams, sorted_vars};
use crate::error::{LearnError, Result};
use crate::net::Net;
use crate::plot::{plot_curves, smooth};
use candle_core::Tensor;
use pano_nn::optim::Adam;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// How to run one training.
#[derive(Clone, Debug)]
pub struct TrainRun {
    /// Folder of checkpoints, logs and the final weights.
    pub out_dir: PathBuf,
    /// File stem (`semantic_teacher`, ...).
    pub name: String,
    pub steps: u64,
    pub lr: f64,
    /// Final learning rate as a fraction of `lr` (cosine decay).
    pub lr_final_frac: f64,
    pub seed: u64,
    pub checkpoint_every: u64,
    /// Continue from `<name>.ckpt.*` when present.
    pub resume: bool,
}

/// What a finished training reports.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainSummary {
    pub steps: u64,
    pub wall_time_s: f64,
    pub first_loss: f64,
    pub final_loss: f64,
    pub weights: PathBuf,
    pub resumed_from: Option<u64>,
}

#[derive(Serialize, Deserialize)]
struct CheckpointState {
    step: u64,
    elapsed_s: f64,
    /// Adam's step count (absent in checkpoints written before Adam's state was saved).
    #[serde(default)]
    adam_step: Option<u64>,
}

/// One progress line.
pub struct Progress {
    pub step: u64,
    pub steps: u64,
    pub loss: f64,
    pub lr: f64,
    pub elapsed_s: f64,
}

impl TrainRun {
    fn path(&self, suffix: &str) -> PathBuf {
        self.out_dir.join(format!("{}{suffix}", self.name))
    }
    /// The final weights file.
    pub fn weights_path(&self) -> PathBuf {
        self.path(".safetensors")
    }
    pub fn csv_path(&self) -> PathBuf {
        self.path(".loss.csv")
    }
    pub fn plot_path(&self) -> PathBuf {
        self.path(".loss.png")
    }
    /// The learning rate of `step` (cosine decay from `lr` to `lr * lr_final_frac`).
    pub fn lr_at(&self, step: u64) -> f64 {
        let t = step as f64 / self.steps.max(1) as f64;
        let f = self.lr_final_frac
            + (1.0 - self.lr_final_frac) * 0.5 * (1.0 + (std::f64::consts::PI * t).cos());
        self.lr * f
    }
}

/// The random stream of one step: a function of the seed and the step only.
pub fn step_rng(seed: u64, step: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed ^ step.wrapping_mul(0x9E37_79B9_7F4A_7C15))
}

/// Trains `net` for `run.steps` steps; `loss_fn(step, rng)` builds one step's loss.
pub fn train(
    run: &TrainRun,
    net: &mut Net,
    mut loss_fn: impl FnMut(&Net, u64, &mut ChaCha8Rng) -> Result<Tensor>,
    mut progress: impl FnMut(&Progress),
) -> Result<TrainSummary> {
    std::fs::create_dir_all(&run.out_dir).map_err(|e| LearnError::io(&run.out_dir, e))?;
    let ckpt_w = run.path(".ckpt.safetensors");
    let ckpt_s = run.path(".ckpt.json");
    let ckpt_o = run.path(".ckpt.optim.safetensors");
    let mut opt = Adam::new(sorted_vars(&net.vm)?, run.lr)?;
    let mut start = 0u64;
    let mut elapsed0 = 0.0f64;
    let mut resumed_from = None;
    if run.resume && ckpt_w.is_file() && ckpt_s.is_file() {
        let s = std::fs::read_to_string(&ckpt_s).map_err(|e| LearnError::io(&ckpt_s, e))?;
        let st: CheckpointState = serde_json::from_str(&s).map_err(|e| LearnError::BadFile {
            path: ckpt_s.clone(),
            reason: e.to_string(),
        })?;
        net.load_weights(&ckpt_w)?;
        match st.adam_step {
            Some(k) if ckpt_o.is_file() => load_adams(&ckpt_o, &mut [("opt", &mut opt)], &[k])?,
            _ => tracing::warn!(
                "{}: checkpoint without optimiser state; Adam's moments start from zero",
                ckpt_s.display()
            ),
        }
        start = st.step.min(run.steps);
        elapsed0 = st.elapsed_s;
        resumed_from = Some(start);
    }
    let csv = run.csv_path();
    let mut log = open_loss_log(&csv, "step,loss,lr,elapsed_s", resumed_from.is_some())?;
    let t0 = Instant::now();
    let mut first_loss = f64::NAN;
    let mut last_loss = f64::NAN;
    for step in start..run.steps {
        let lr = run.lr_at(step);
        opt.set_learning_rate(lr);
        let mut rng = step_rng(run.seed, step);
        let loss = loss_fn(net, step, &mut rng)?;
        let lv = loss.to_scalar::<f32>()? as f64;
        if !lv.is_finite() {
            return Err(LearnError::Model(format!("loss is {lv} at step {step}")));
        }
        opt.step(&loss.backward()?)?;
        if first_loss.is_nan() {
            first_loss = lv;
        }
        last_loss = lv;
        let elapsed = elapsed0 + t0.elapsed().as_secs_f64();
        writeln!(log, "{step},{lv:.6},{lr:.3e},{elapsed:.2}")
            .map_err(|e| LearnError::io(&csv, e))?;
        progress(&Progress {
            step: step + 1,
            steps: run.steps,
            loss: lv,
            lr,
            elapsed_s: elapsed,
        });
        if (step + 1) % run.checkpoint_every.max(1) == 0 || step + 1 == run.steps {
            net.save(&ckpt_w)?;
            let adam = save_adams(&ckpt_o, &[("opt", &opt)])?;
            let st = CheckpointState {
                step: step + 1,
                elapsed_s: elapsed,
                adam_step: adam.first().copied(),
            };
            let s = serde_json::to_string(&st).map_err(|e| LearnError::Model(e.to_string()))?;
            std::fs::write(&ckpt_s, s).map_err(|e| LearnError::io(&ckpt_s, e))?;
        }
    }
    drop(log);
    let weights = run.weights_path();
    net.save(&weights)?;
    write_plot(&csv, &run.plot_path())?;
    Ok(TrainSummary {
        steps: run.steps,
        wall_time_s: elapsed0 + t0.elapsed().as_secs_f64(),
        first_loss,
        final_loss: last_loss,
        weights,
        resumed_from,
    })
}

/// Reads `step,loss,...` rows of a loss CSV.
pub fn read_loss_csv(csv: &Path) -> Result<Vec<(f64, f64)>> {
    let s = std::fs::read_to_string(csv).map_err(|e| LearnError::io(csv, e))?;
    Ok(s.lines()
        .skip(1)
        .filter_map(|l| {
            let mut it = l.split(',');
            let a = it.next()?.parse().ok()?;
            let b = it.next()?.parse().ok()?;
            Some((a, b))
        })
        .collect())
}

/// Plots a loss CSV (raw in grey, moving average in blue).
pub fn write_plot(csv: &Path, png: &Path) -> Result<()> {
    let pts = read_loss_csv(csv)?;
    let sm = smooth(&pts, 25);
    let img = plot_curves(&[(&pts, [0.7, 0.7, 0.7]), (&sm, [0.1, 0.2, 0.8])], 640, 360);
    pano_core::io::write_png8(png, &img)?;
    Ok(())
}
