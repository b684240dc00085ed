//! Training of the lighting-effects network (paper section 5) and its variants.
//!
//! The paper's formulation ([`Variant::Full`]): the generator `G` (the effects U-Net)
//! predicts `I_spec` and `I_sunl`; three local per-pixel discriminators
//! ([`crate::discriminator`]) see `I - I_spec`, `I - I_sunl` and `I - I_spec - I_sunl` and
//! are trained with a per-pixel BCE to find the coarse specular mask, the coarse sunlight
//! mask and their product. `G` is trained so that, INSIDE each mask, the discriminator
//! sees no effect left (BCE toward 0 there), plus the region sparsity losses
//! `λ1 |x| outside the ROI + λ2 |x| in the ROI outside the mask + λ3 |x| in the mask`
//! (per-pixel mean), ROI = floor for specular (λ = 10, 3, 1) and floor + walls (+ doors)
//! for sunlight (λ = 5, 1, 1). The five terms have weight 1. The masks and ROIs come
//! from the predicted semantics of [`crate::effects_data`], never from ground truth.
//!
//! Variants: [`Variant::NoGan`] (the coarse masks as labels: L1 toward `M ⊙ I`),
//! [`Variant::NoOverlap`] (no third discriminator), [`Variant::Supervised`] (L1 on both
//! ground-truth components of synthetic scenes) and [`Variant::Hybrid`] (half of each batch
//! supervised on synthetic scenes, half with the paper's losses on images used without
//! ground truth: the tone-mapped real HDRs and withheld synthetic scenes).
//!
//! The loop is seeded (each step's data from [`step_rng`]) and resumable: the checkpoint
//! holds the generator, the discriminators and every Adam state (moments and step count).
//! Each step logs all loss terms to `<name>.loss.csv`; `<name>.loss.png` plots the
//! generator total, and `<name>.gan.png` the discriminator and adversarial terms.

use crate::augment::{roll_flip_grid, roll_flip_image};
use crate::checkpoint::{load_adams, open_loss_log, save_adams, sorted_vars};
use crate::discriminator::{balanced_weights, weighted_bce_with_logits, LocalDiscriminator};
use crate::effects::{effects_input, EffectsNet, InputMode};
use crate::effects_data::{resize_sample, EffectsSample};
use crate::error::{LearnError, Result};
use crate::plot::{plot_curves_labelled, smooth};
use crate::reflection::{floor_reflection, predicted_layout};
use crate::trainer::{step_rng, TrainRun};
use candle_core::{DType, Device, Tensor};
use pano_core::semantic::{DOOR, FLOOR, WALL};
use pano_core::{Grid, Image};
use pano_nn::optim::Adam;
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::Path;
use std::time::Instant;

/// Which loss the network is trained with.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Variant {
    NoGan,
    NoOverlap,
    Full,
    Supervised,
    Hybrid,
}

impl Variant {
    pub const ALL: [Variant; 5] = [
        Variant::NoGan,
        Variant::NoOverlap,
        Variant::Full,
        Variant::Supervised,
        Variant::Hybrid,
    ];

    /// The command-line / manifest name (`no_gan`, `no_overlap`, `full`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Variant::NoGan => "no_gan",
            Variant::NoOverlap => "no_overlap",
            Variant::Full => "full",
            Variant::Supervised => "supervised",
            Variant::Hybrid => "hybrid",
        }
    }

    pub fn parse(s: &str) -> Option<Variant> {
        Variant::ALL.into_iter().find(|v| v.name() == s)
    }

    /// Number of discriminators the variant trains.
    pub fn discriminators(self) -> usize {
        match self {
            Variant::NoGan | Variant::Supervised => 0,
            Variant::NoOverlap => 2,
            Variant::Full | Variant::Hybrid => 3,
        }
    }

    /// Whether the variant needs ground-truth components.
    pub fn supervised(self) -> bool {
        matches!(self, Variant::Supervised | Variant::Hybrid)
    }
}

/// Hyper-parameters of the effects training.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EffectsTrainParams {
    pub variant: Variant,
    /// Panoramas per step (the hybrid splits it between supervised and paper losses).
    pub batch: usize,
    /// Training height (width = 2 x height).
    pub height: usize,
    /// Region sparsity weights (outside ROI, ROI outside mask, mask) for specular.
    pub lambda_spec: [f32; 3],
    /// The same for sunlight.
    pub lambda_sun: [f32; 3],
    /// Base channels of the discriminators.
    pub d_channels: usize,
    /// Learning rate of the discriminators (Adam, constant).
    pub d_lr: f64,
    /// Supervised L1: extra weight of the pixels where a ground-truth component is
    /// visible (largest channel above 4/255). The components are sparse, and an
    /// unweighted L1 is ruled by the empty background, which pulls faint effects to 0.
    #[serde(default)]
    pub effect_weight: f32,
    /// Supervised variants: weight of a per-pixel binary cross-entropy between each
    /// predicted component and its ground-truth mask (largest channel at or above
    /// [`SPEC_LABEL`] / [`SUN_LABEL`]), with the component's largest channel `x` read as
    /// the probability `1 - exp(-x / t)`. The L1 terms hardly move a sigmoid output that
    /// sits near 0 (its slope there is its value), so a faint specular is learnt as 0; the
    /// cross-entropy's gradient on the pre-activation stays of order 1 there.
    #[serde(default)]
    pub mask_weight: f32,
    /// The cross-entropy's weight on the sunlight alone, when it differs from
    /// [`EffectsTrainParams::mask_weight`] (`None`: the same weight on both). The specular,
    /// fainter, gains from a heavier weight that costs the sunlight's end-to-end sun search
    /// (models/README.md, session 16).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sun_mask_weight: Option<f32>,
    /// Supervised variants with an effect weight: the visible pixels of an image whose
    /// component covers less than this share of it are weighted up by `share_ref / share`
    /// (at most [`AREA_BOOST_MAX`] times), so that a sliver of sunlight through a small
    /// window counts as much as a large patch (0 = off). Without it the weighted L1 is
    /// ruled by the batch's large patches, and the network learns the small ones as 0,
    /// which is where the end-to-end sun search fails (models/README.md, session 14).
    #[serde(default)]
    pub area_balance: f32,
    /// Supervised variants: weight of a term that pushes the predicted specular under
    /// [`ABSENT_MARGIN`] everywhere in the images whose ground truth has no specular at all
    /// (carpet, matte concrete): per such image, the mean excess `max(x - margin, 0)` of the
    /// component's largest channel `x` over the pixels that exceed the margin, so that a
    /// few stray pixels weigh as much as a large false reflection (0 = off). Table 1 scores
    /// such a room 0 as soon as one floor pixel passes the threshold, and the averaged L1
    /// and cross-entropy terms weigh those pixels as little as any background pixel
    /// (models/README.md, session 17).
    #[serde(default)]
    pub spec_absent_weight: f32,
    /// Supervised variants: the same absence term for the sunlight, over the images whose
    /// ground truth has no sunlight at all, with margin [`SUN_ABSENT_MARGIN`] (0 = off).
    /// Table 1 scores a sunless room 0 as soon as one floor pixel passes the threshold,
    /// and the networks put faint sunlight on floor reflections of windows and lamps and
    /// on the bright floor beside a window. Tried at weight 3 it removes that false
    /// sunlight by lowering the sunlight everywhere, and Table 1 and the end-to-end sun
    /// search lose (models/README.md, "Lighting effects", session 20); off by default.
    #[serde(default)]
    pub sun_absent_weight: f32,
}

/// The level under which [`EffectsTrainParams::spec_absent_weight`] pushes the specular of
/// an image without ground-truth specular (largest channel; Table 1's lowest useful
/// thresholds are 0.005-0.01 in luminance).
pub const ABSENT_MARGIN: f64 = 0.004;

/// The level under which [`EffectsTrainParams::sun_absent_weight`] pushes the sunlight of
/// an image without ground-truth sunlight (largest channel; the sun search counts a pixel
/// sunlit above 0.03 in luminance, Table 1's sunlight thresholds are 0.03-0.15).
pub const SUN_ABSENT_MARGIN: f64 = 0.01;

/// The largest up-weighting [`EffectsTrainParams::area_balance`] gives a small component.
pub const AREA_BOOST_MAX: f64 = 10.0;

/// Ground-truth specular label: largest channel at or above 8/255 (`gt_spec_mask.png`'s
/// code, without its 3x3 mean).
pub const SPEC_LABEL: f64 = 8.0 / 255.0;
/// Ground-truth sunlight label: largest channel above 4/255.
pub const SUN_LABEL: f64 = 4.0 / 255.0;

/// Per-pixel weights of the effect-weighted L1 ([`EffectsTrainParams::effect_weight`]) for
/// a ground-truth component `gt` (NHWC): `1` on the background, `1 + ew` where the component
/// is visible (largest channel above 4/255), the visible part of an image whose component
/// covers less than `share_ref` of it weighted up by `share_ref / share` (at most
/// [`AREA_BOOST_MAX`]; `share_ref = 0`: off). Shape `[B, H, W, 1]`.
pub fn effect_pixel_weights(gt: &Tensor, ew: f32, share_ref: f64) -> Result<Tensor> {
    let visible = gt.max_keepdim(3)?.gt(4.0 / 255.0)?.to_dtype(DType::F32)?;
    if share_ref <= 0.0 {
        return Ok(((visible * ew as f64)? + 1.0)?);
    }
    let share = visible.mean_keepdim(1)?.mean_keepdim(2)?;
    let boost = share
        .affine(1.0, 1e-6)?
        .recip()?
        .affine(share_ref, 0.0)?
        .clamp(1.0f32, AREA_BOOST_MAX as f32)?;
    Ok((visible.broadcast_mul(&boost)? * ew as f64)?.affine(1.0, 1.0)?)
}

/// The absence term of [`EffectsTrainParams::spec_absent_weight`] and
/// [`EffectsTrainParams::sun_absent_weight`] (NHWC tensors): over the images whose `gt`
/// has no pixel at or above `label` ([`SPEC_LABEL`], [`SUN_LABEL`]), the mean of each
/// image's mean excess of `pred`'s largest channel over `margin`, taken over its pixels
/// above `margin` (0 when no image of the batch is without the component).
pub fn absent_excess(pred: &Tensor, gt: &Tensor, label: f64, margin: f64) -> Result<Tensor> {
    let absent = gt
        .max_keepdim(3)?
        .max_keepdim(2)?
        .max_keepdim(1)?
        .lt(label)?
        .to_dtype(DType::F32)?;
    let excess = pred.max_keepdim(3)?.affine(1.0, -margin)?.relu()?;
    let over = excess.gt(0.0)?.to_dtype(DType::F32)?;
    let count = over
        .sum_keepdim(1)?
        .sum_keepdim(2)?
        .clamp(1.0f32, f32::MAX)?;
    let per_image = (excess.sum_keepdim(1)?.sum_keepdim(2)? / count)?;
    let n = absent.sum_all()?.to_scalar::<f32>()?.max(1.0) as f64;
    Ok(((per_image * absent)?.sum_all()? / n)?)
}

/// Mean binary cross-entropy of `pred`'s largest channel, read as the probability
/// `1 - exp(-x / t)`, against the mask `gt >= t` (NHWC tensors): `-m log p + (1 - m) x / t`.
fn mask_bce(pred: &Tensor, gt: &Tensor, t: f64) -> Result<Tensor> {
    let m = gt.max_keepdim(3)?.ge(t)?.to_dtype(DType::F32)?;
    let x = (pred.max_keepdim(3)? / t)?;
    let p = x.neg()?.exp()?.affine(-1.0, 1.0)?.clamp(1e-6f32, 1.0f32)?;
    let pos = (&m * p.log()?)?.neg()?;
    let neg = (m.affine(-1.0, 1.0)? * x)?;
    Ok((pos + neg)?.mean_all()?)
}

impl EffectsTrainParams {
    /// The paper's weights for a variant.
    pub fn paper(variant: Variant) -> EffectsTrainParams {
        EffectsTrainParams {
            variant,
            batch: 4,
            height: 128,
            lambda_spec: [10.0, 3.0, 1.0],
            lambda_sun: [5.0, 1.0, 1.0],
            d_channels: 16,
            d_lr: 2e-4,
            effect_weight: 0.0,
            mask_weight: 0.0,
            sun_mask_weight: None,
            area_balance: 0.0,
            spec_absent_weight: 0.0,
            sun_absent_weight: 0.0,
        }
    }
}

/// The loss terms of one step (0 where a variant has no such term).
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct StepLosses {
    pub generator: f64,
    pub adv_spec: f64,
    pub adv_sun: f64,
    pub adv_overlap: f64,
    pub sparse_spec: f64,
    pub sparse_sun: f64,
    pub supervised: f64,
    pub mask_label: f64,
    pub spec_absent: f64,
    pub sun_absent: f64,
    pub d_spec: f64,
    pub d_sun: f64,
    pub d_overlap: f64,
}

impl StepLosses {
    /// Every term in the loss CSV's column order (after `step`).
    pub fn terms(&self) -> [f64; 13] {
        [
            self.generator,
            self.adv_spec,
            self.adv_sun,
            self.adv_overlap,
            self.sparse_spec,
            self.sparse_sun,
            self.supervised,
            self.mask_label,
            self.spec_absent,
            self.sun_absent,
            self.d_spec,
            self.d_sun,
            self.d_overlap,
        ]
    }
}

impl std::fmt::Display for StepLosses {
    /// One progress line: the generator total, its terms, then the discriminators.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let [g, a1, a2, a3, s1, s2, sup, mask, abs, sabs, d1, d2, d3] = self.terms();
        write!(
            f,
            "G {g:.4} (adv {a1:.3}/{a2:.3}/{a3:.3} sparse {s1:.4}/{s2:.4} sup {sup:.4} mask {mask:.4} absent {abs:.4}/{sabs:.4}) D {d1:.3}/{d2:.3}/{d3:.3}"
        )
    }
}

const CSV_HEADER: &str = "step,loss,adv_spec,adv_sun,adv_overlap,sparse_spec,sparse_sun,supervised,mask_label,spec_absent,sun_absent,d_spec,d_sun,d_overlap,lr,elapsed_s";

/// One batch as tensors.
struct Batch {
    /// Network input `(n, h, w, 4)`.
    x: Tensor,
    /// sRGB image `(n, h, w, 3)`.
    img: Tensor,
    /// Coarse masks `(n, h, w, 1)` (0/1) and their flat values.
    m_spec: Tensor,
    m_sun: Tensor,
    m_both: Tensor,
    flat: [Vec<f32>; 3],
    /// Sparsity weight maps `(n, h, w, 1)`.
    w_spec: Tensor,
    w_sun: Tensor,
    /// Ground-truth components `(n, h, w, 3)`, when every sample has them.
    gt: Option<(Tensor, Tensor)>,
}

fn t4(v: Vec<f32>, n: usize, h: usize, w: usize, c: usize) -> Result<Tensor> {
    Ok(Tensor::from_vec(v, (n, h, w, c), &Device::Cpu)?)
}

fn augment(s: &EffectsSample, rng: &mut impl Rng) -> EffectsSample {
    let shift = rng.random_range(0..s.rgb.width);
    let flip = rng.random_bool(0.5);
    let im = |i: &Image| roll_flip_image(i, shift, flip);
    let gr = |g: &Grid<u8>| roll_flip_grid(g, shift, flip);
    let gb = |g: &Grid<bool>| gr(&g.map(|&v| u8::from(v))).map(|&v| v > 0);
    EffectsSample {
        id: s.id.clone(),
        rgb: im(&s.rgb),
        semantic: gr(&s.semantic),
        coarse_spec: gb(&s.coarse_spec),
        coarse_sun: gb(&s.coarse_sun),
        gt: s.gt.as_ref().map(|e| crate::effects::Effects {
            spec: im(&e.spec),
            sunlight: im(&e.sunlight),
        }),
        gt_semantic: None,
        gt_masks: None,
    }
}

/// Sparsity weight of a pixel: `l[0]` outside the ROI, `l[1]` in the ROI outside the
/// mask, `l[2]` in the mask.
fn sparsity_weight(in_roi: bool, in_mask: bool, l: [f32; 3]) -> f32 {
    if in_mask {
        l[2]
    } else if in_roi {
        l[1]
    } else {
        l[0]
    }
}

/// A batch of augmented samples; a reflecting network's floor mirror image comes from the
/// layout of each sample's own (augmented) predicted semantics, as at inference. Made per
/// draw, it follows the roll and flip exactly; it costs 0.9 ms per 128x256 sample (layout
/// and image, measured in session 16), under 1% of a training step.
fn make_batch(samples: &[EffectsSample], p: &EffectsTrainParams, mode: InputMode) -> Result<Batch> {
    let n = samples.len();
    let (h, w) = (samples[0].rgb.height, samples[0].rgb.width);
    let mut xs = Vec::with_capacity(n);
    let mut img = Vec::with_capacity(n * h * w * 3);
    let mut flat: [Vec<f32>; 3] = Default::default();
    let (mut ws, mut wl) = (Vec::new(), Vec::new());
    let (mut gs, mut gl) = (Vec::new(), Vec::new());
    let all_gt = samples.iter().all(|s| s.gt.is_some());
    for s in samples {
        if (s.rgb.height, s.rgb.width) != (h, w) {
            return Err(LearnError::Data(
                "samples of different sizes in a batch".into(),
            ));
        }
        let reflection = match mode {
            InputMode::Reflected => {
                predicted_layout(&s.semantic).map(|l| floor_reflection(&s.rgb, &l))
            }
            InputMode::Plain | InputMode::Mirrored => None,
        };
        xs.push(effects_input(&s.rgb, mode, reflection.as_ref())?);
        img.extend_from_slice(&s.rgb.data);
        for k in 0..h * w {
            let c = s.semantic.data[k];
            let ms = s.coarse_spec.data[k];
            let ml = s.coarse_sun.data[k];
            flat[0].push(f32::from(u8::from(ms)));
            flat[1].push(f32::from(u8::from(ml)));
            flat[2].push(f32::from(u8::from(ms && ml)));
            ws.push(sparsity_weight(c == FLOOR, ms, p.lambda_spec));
            wl.push(sparsity_weight(
                c == FLOOR || c == WALL || c == DOOR,
                ml,
                p.lambda_sun,
            ));
        }
        if all_gt {
            if let Some(e) = &s.gt {
                gs.extend_from_slice(&e.spec.data);
                gl.extend_from_slice(&e.sunlight.data);
            }
        }
    }
    let gt = if all_gt {
        Some((t4(gs, n, h, w, 3)?, t4(gl, n, h, w, 3)?))
    } else {
        None
    };
    Ok(Batch {
        x: Tensor::cat(&xs, 0)?,
        img: t4(img, n, h, w, 3)?,
        m_spec: t4(flat[0].clone(), n, h, w, 1)?,
        m_sun: t4(flat[1].clone(), n, h, w, 1)?,
        m_both: t4(flat[2].clone(), n, h, w, 1)?,
        flat,
        w_spec: t4(ws, n, h, w, 1)?,
        w_sun: t4(wl, n, h, w, 1)?,
        gt,
    })
}

/// Draws `n` augmented samples from `pool` at the training height.
fn draw(
    pool: &[EffectsSample],
    n: usize,
    p: &EffectsTrainParams,
    rng: &mut impl Rng,
) -> Vec<EffectsSample> {
    (0..n)
        .map(|_| {
            let s = &pool[rng.random_range(0..pool.len())];
            augment(&resize_sample(s, p.height), rng)
        })
        .collect()
}

fn scalar(t: &Tensor) -> Result<f64> {
    Ok(t.to_scalar::<f32>()? as f64)
}

/// The generator, the discriminators and their optimisers.
pub struct EffectsTrainer {
    pub g: EffectsNet,
    pub ds: Vec<LocalDiscriminator>,
    opt_g: Adam,
    opt_d: Vec<Adam>,
    pub params: EffectsTrainParams,
}

/// What a finished training reports.
#[derive(Clone, Debug, Serialize)]
pub struct EffectsSummary {
    pub steps: u64,
    pub wall_time_s: f64,
    pub first: StepLosses,
    pub last: StepLosses,
    pub resumed_from: Option<u64>,
}

#[derive(Serialize, Deserialize)]
struct CheckpointState {
    step: u64,
    elapsed_s: f64,
    adam_steps: Vec<u64>,
}

impl EffectsTrainer {
    pub fn new(g: EffectsNet, params: EffectsTrainParams, lr: f64, seed: u64) -> Result<Self> {
        let ds = (0..params.variant.discriminators())
            .map(|k| LocalDiscriminator::new(3, params.d_channels, seed ^ (0xD15C + k as u64)))
            .collect::<Result<Vec<_>>>()?;
        let opt_g = Adam::new(sorted_vars(&g.net.vm)?, lr)?;
        let opt_d = ds
            .iter()
            .map(|d| {
                Adam::with_params(
                    sorted_vars(&d.vm)?,
                    pano_nn::optim::AdamParams {
                        lr: params.d_lr,
                        beta1: 0.5,
                        beta2: 0.999,
                        eps: 1e-8,
                    },
                )
                .map_err(LearnError::from)
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(EffectsTrainer {
            g,
            ds,
            opt_g,
            opt_d,
            params,
        })
    }

    /// The paper's generator terms on a batch; returns `(adv total, sparsity total)` and
    /// fills `l`. Also returns the predictions for the discriminator step.
    fn paper_terms(&self, b: &Batch, l: &mut StepLosses) -> Result<(Tensor, Tensor, Tensor)> {
        let (s, u) = self.g.forward(&b.x)?;
        let sparse_s = (s.broadcast_mul(&b.w_spec)?).mean_all()?;
        let sparse_u = (u.broadcast_mul(&b.w_sun)?).mean_all()?;
        l.sparse_spec += scalar(&sparse_s)?;
        l.sparse_sun += scalar(&sparse_u)?;
        let mut total = (sparse_s + sparse_u)?;
        let residuals = [(&b.img - &s)?, (&b.img - &u)?, ((&b.img - &s)? - &u)?];
        let masks = [&b.m_spec, &b.m_sun, &b.m_both];
        for (k, d) in self.ds.iter().enumerate() {
            let z = d.forward(&(&residuals[k] - 0.5)?, false)?;
            let zero = z.zeros_like()?;
            // Inside the mask, the residual should carry no effect: BCE toward 0.
            let adv = weighted_bce_with_logits(&z, &zero, masks[k])?;
            let v = scalar(&adv)?;
            match k {
                0 => l.adv_spec += v,
                1 => l.adv_sun += v,
                _ => l.adv_overlap += v,
            }
            total = (total + adv)?;
        }
        Ok((total, s, u))
    }

    /// The discriminators' step on the detached predictions of a batch.
    fn discriminator_step(
        &mut self,
        b: &Batch,
        s: &Tensor,
        u: &Tensor,
        l: &mut StepLosses,
    ) -> Result<()> {
        if self.ds.is_empty() {
            return Ok(());
        }
        let (s, u) = (s.detach(), u.detach());
        let residuals = [(&b.img - &s)?, (&b.img - &u)?, ((&b.img - &s)? - &u)?];
        let labels = [&b.m_spec, &b.m_sun, &b.m_both];
        let dims = b.m_spec.dims().to_vec();
        let mut total: Option<Tensor> = None;
        for (k, d) in self.ds.iter().enumerate() {
            let z = d.forward(&(&residuals[k] - 0.5)?, true)?;
            let wts = Tensor::from_vec(balanced_weights(&b.flat[k]), dims.clone(), &Device::Cpu)?;
            let loss = weighted_bce_with_logits(&z, labels[k], &wts)?;
            let v = scalar(&loss)?;
            match k {
                0 => l.d_spec += v,
                1 => l.d_sun += v,
                _ => l.d_overlap += v,
            }
            total = Some(match total {
                Some(t) => (t + loss)?,
                None => loss,
            });
        }
        if let Some(t) = total {
            let grads = t.backward()?;
            for o in &mut self.opt_d {
                o.step(&grads)?;
            }
        }
        Ok(())
    }

    /// One training step; `sup` and `unsup` are the pools with and without (used)
    /// ground truth.
    pub fn step(
        &mut self,
        sup: &[EffectsSample],
        unsup: &[EffectsSample],
        rng: &mut impl Rng,
    ) -> Result<StepLosses> {
        let p = self.params.clone();
        let mode = self.g.mode();
        let mut l = StepLosses::default();
        let (total, paper_batch) = match p.variant {
            Variant::Supervised => {
                let b = make_batch(&draw(sup, p.batch, &p, rng), &p, mode)?;
                (self.supervised_term(&b, &mut l)?, None)
            }
            Variant::NoGan => {
                let b = make_batch(&draw(sup, p.batch, &p, rng), &p, mode)?;
                let (s, u) = self.g.forward(&b.x)?;
                let ts = b.img.broadcast_mul(&b.m_spec)?;
                let tu = b.img.broadcast_mul(&b.m_sun)?;
                let loss = (pano_nn::loss::l1(&s, &ts)? + pano_nn::loss::l1(&u, &tu)?)?;
                l.mask_label = scalar(&loss)?;
                (loss, None)
            }
            Variant::NoOverlap | Variant::Full => {
                let b = make_batch(&draw(sup, p.batch, &p, rng), &p, mode)?;
                let (t, s, u) = self.paper_terms(&b, &mut l)?;
                (t, Some((b, s, u)))
            }
            Variant::Hybrid => {
                let ns = p.batch.div_ceil(2);
                let bs = make_batch(&draw(sup, ns, &p, rng), &p, mode)?;
                let sup_t = self.supervised_term(&bs, &mut l)?;
                let pool = if unsup.is_empty() { sup } else { unsup };
                let bu = make_batch(&draw(pool, (p.batch - ns).max(1), &p, rng), &p, mode)?;
                let (t, s, u) = self.paper_terms(&bu, &mut l)?;
                ((sup_t + t)?, Some((bu, s, u)))
            }
        };
        l.generator = scalar(&total)?;
        if !l.generator.is_finite() {
            return Err(LearnError::Model(format!(
                "generator loss is {}",
                l.generator
            )));
        }
        self.opt_g.step(&total.backward()?)?;
        if let Some((b, s, u)) = paper_batch {
            self.discriminator_step(&b, &s, &u, &mut l)?;
        }
        Ok(l)
    }

    fn supervised_term(&self, b: &Batch, l: &mut StepLosses) -> Result<Tensor> {
        let (gs, gl) = b.gt.as_ref().ok_or_else(|| {
            LearnError::Data("supervised loss on a sample without ground truth".into())
        })?;
        let (s, u) = self.g.forward(&b.x)?;
        let loss = if self.params.effect_weight > 0.0 {
            let ew = self.params.effect_weight;
            let share_ref = self.params.area_balance as f64;
            let weighted = |pred: &Tensor, gt: &Tensor| -> Result<Tensor> {
                let w = effect_pixel_weights(gt, ew, share_ref)?;
                let per = (pred - gt)?.abs()?.broadcast_mul(&w)?;
                let ws = 3.0 * w.sum_all()?.to_scalar::<f32>()? as f64;
                Ok((per.sum_all()? / ws)?)
            };
            (weighted(&s, gs)? + weighted(&u, gl)?)?
        } else {
            (pano_nn::loss::l1(&s, gs)? + pano_nn::loss::l1(&u, gl)?)?
        };
        l.supervised += scalar(&loss)?;
        let (ws, wl) = (
            self.params.mask_weight as f64,
            self.params
                .sun_mask_weight
                .unwrap_or(self.params.mask_weight) as f64,
        );
        let mut loss = if ws > 0.0 || wl > 0.0 {
            let (bs, bl) = (mask_bce(&s, gs, SPEC_LABEL)?, mask_bce(&u, gl, SUN_LABEL)?);
            l.mask_label += scalar(&(&bs + &bl)?)?;
            ((loss + (bs * ws)?)? + (bl * wl)?)?
        } else {
            loss
        };
        let wa = self.params.spec_absent_weight as f64;
        if wa > 0.0 {
            let a = absent_excess(&s, gs, SPEC_LABEL, ABSENT_MARGIN)?;
            l.spec_absent += scalar(&a)?;
            loss = (loss + (a * wa)?)?;
        }
        let wu = self.params.sun_absent_weight as f64;
        if wu > 0.0 {
            let a = absent_excess(&u, gl, SUN_LABEL, SUN_ABSENT_MARGIN)?;
            l.sun_absent += scalar(&a)?;
            loss = (loss + (a * wu)?)?;
        }
        Ok(loss)
    }

    fn save_checkpoint(&self, run: &TrainRun, step: u64, elapsed_s: f64) -> Result<()> {
        let base = run.out_dir.join(&run.name);
        self.g.net.save(&base.with_extension("ckpt.safetensors"))?;
        let mut opts: Vec<(String, &Adam)> = vec![("g".into(), &self.opt_g)];
        opts.extend(
            self.opt_d
                .iter()
                .enumerate()
                .map(|(k, o)| (format!("d{k}"), o)),
        );
        let named: Vec<(&str, &Adam)> = opts.iter().map(|(p, o)| (p.as_str(), *o)).collect();
        let adam_steps = save_adams(&base.with_extension("ckpt.optim.safetensors"), &named)?;
        for (k, d) in self.ds.iter().enumerate() {
            d.save_weights(&base.with_extension(format!("ckpt.d{k}.safetensors")))?;
        }
        let st = CheckpointState {
            step,
            elapsed_s,
            adam_steps,
        };
        let sp = base.with_extension("ckpt.state.json");
        let s = serde_json::to_string(&st).map_err(|e| LearnError::Model(e.to_string()))?;
        std::fs::write(&sp, s).map_err(|e| LearnError::io(&sp, e))
    }

    /// Restores a checkpoint; returns `(step, elapsed_s)`, or `None` without one.
    fn load_checkpoint(&mut self, run: &TrainRun) -> Result<Option<(u64, f64)>> {
        let base = run.out_dir.join(&run.name);
        let sp = base.with_extension("ckpt.state.json");
        if !sp.is_file() {
            return Ok(None);
        }
        let s = std::fs::read_to_string(&sp).map_err(|e| LearnError::io(&sp, e))?;
        let st: CheckpointState = serde_json::from_str(&s).map_err(|e| LearnError::BadFile {
            path: sp.clone(),
            reason: e.to_string(),
        })?;
        self.g
            .net
            .load_weights(&base.with_extension("ckpt.safetensors"))?;
        for (k, d) in self.ds.iter_mut().enumerate() {
            d.load_weights(&base.with_extension(format!("ckpt.d{k}.safetensors")))?;
        }
        let prefixes: Vec<String> = (0..self.opt_d.len()).map(|k| format!("d{k}")).collect();
        let mut opts: Vec<(&str, &mut Adam)> = vec![("g", &mut self.opt_g)];
        opts.extend(
            prefixes
                .iter()
                .map(String::as_str)
                .zip(self.opt_d.iter_mut()),
        );
        load_adams(
            &base.with_extension("ckpt.optim.safetensors"),
            &mut opts,
            &st.adam_steps,
        )?;
        Ok(Some((st.step, st.elapsed_s)))
    }
}

/// Trains `trainer` for `run.steps` steps (resuming from its checkpoint with
/// `run.resume`), logging every term, saving the final weights `<name>.safetensors`.
pub fn train_effects(
    run: &TrainRun,
    trainer: &mut EffectsTrainer,
    sup: &[EffectsSample],
    unsup: &[EffectsSample],
    mut progress: impl FnMut(u64, &StepLosses, f64),
) -> Result<EffectsSummary> {
    if sup.is_empty() {
        return Err(LearnError::Data("no training samples".into()));
    }
    if trainer.params.variant.supervised() && sup.iter().any(|s| s.gt.is_none()) {
        return Err(LearnError::Data(
            "the supervised pool has samples without ground truth".into(),
        ));
    }
    std::fs::create_dir_all(&run.out_dir).map_err(|e| LearnError::io(&run.out_dir, e))?;
    let (mut start, mut elapsed0, mut resumed_from) = (0, 0.0, None);
    if run.resume {
        if let Some((s, e)) = trainer.load_checkpoint(run)? {
            start = s.min(run.steps);
            elapsed0 = e;
            resumed_from = Some(start);
        }
    }
    let csv = run.csv_path();
    let mut log = open_loss_log(&csv, CSV_HEADER, resumed_from.is_some())?;
    let t0 = Instant::now();
    let (mut first, mut last) = (None, StepLosses::default());
    for step in start..run.steps {
        let lr = run.lr_at(step);
        trainer.opt_g.set_learning_rate(lr);
        let mut rng = step_rng(run.seed, step);
        let l = trainer.step(sup, unsup, &mut rng)?;
        let elapsed = elapsed0 + t0.elapsed().as_secs_f64();
        let terms: Vec<String> = l.terms().iter().map(|v| format!("{v:.6}")).collect();
        writeln!(log, "{step},{},{lr:.3e},{elapsed:.2}", terms.join(","))
            .map_err(|e| LearnError::io(&csv, e))?;
        first.get_or_insert(l);
        last = l;
        progress(step + 1, &l, elapsed);
        if (step + 1) % run.checkpoint_every.max(1) == 0 || step + 1 == run.steps {
            trainer.save_checkpoint(run, step + 1, elapsed)?;
        }
    }
    drop(log);
    trainer.g.net.save(&run.weights_path())?;
    write_effects_plots(
        &csv,
        &run.plot_path(),
        &run.out_dir.join(format!("{}.gan.png", run.name)),
    )?;
    Ok(EffectsSummary {
        steps: run.steps,
        wall_time_s: elapsed0 + t0.elapsed().as_secs_f64(),
        first: first.unwrap_or_default(),
        last,
        resumed_from,
    })
}

/// Reads every column of an effects loss CSV: `(header, rows)`.
pub fn read_effects_csv(csv: &Path) -> Result<(Vec<String>, Vec<Vec<f64>>)> {
    let s = std::fs::read_to_string(csv).map_err(|e| LearnError::io(csv, e))?;
    let mut lines = s.lines();
    let header = lines
        .next()
        .map(|h| h.split(',').map(str::to_string).collect())
        .unwrap_or_default();
    let rows = lines
        .map(|l| {
            l.split(',')
                .filter_map(|v| v.parse().ok())
                .collect::<Vec<f64>>()
        })
        .filter(|r: &Vec<f64>| !r.is_empty())
        .collect();
    Ok((header, rows))
}

/// The generator-loss plot and, when the CSV has discriminator terms, the GAN plot
/// (25-step moving averages: D spec red, D sun orange, D overlap purple; adversarial
/// spec blue, sun cyan, overlap green).
pub fn write_effects_plots(csv: &Path, loss_png: &Path, gan_png: &Path) -> Result<()> {
    let (header, rows) = read_effects_csv(csv)?;
    let col = |name: &str| -> Vec<(f64, f64)> {
        let Some(k) = header.iter().position(|h| h == name) else {
            return Vec::new();
        };
        rows.iter()
            .filter(|r| r.len() > k)
            .map(|r| (r[0], r[k]))
            .collect()
    };
    let g = col("loss");
    let gs = smooth(&g, 25);
    let img = plot_curves_labelled(
        &[(&g, [0.7, 0.7, 0.7]), (&gs, [0.1, 0.2, 0.8])],
        640,
        360,
        "step",
        "generator loss (log scale; grey raw, blue 25-step mean)",
    );
    pano_core::io::write_png8(loss_png, &img)?;
    /// A smoothed series and its colour.
    type Series = (Vec<(f64, f64)>, [f32; 3]);
    let series: Vec<Series> = [
        ("d_spec", [0.85, 0.1, 0.1]),
        ("d_sun", [0.95, 0.55, 0.0]),
        ("d_overlap", [0.5, 0.1, 0.6]),
        ("adv_spec", [0.1, 0.2, 0.85]),
        ("adv_sun", [0.0, 0.7, 0.8]),
        ("adv_overlap", [0.1, 0.6, 0.1]),
    ]
    .into_iter()
    .map(|(n, c)| (smooth(&col(n), 25), c))
    .filter(|(v, _)| v.iter().any(|p| p.1 > 0.0))
    .collect();
    if !series.is_empty() {
        let curves: Vec<_> = series.iter().map(|(v, c)| (&v[..], *c)).collect();
        let img = plot_curves_labelled(
            &curves,
            640,
            360,
            "step",
            "BCE (log): D spec/sun/overlap red/orange/purple, adv blue/cyan/green",
        );
        pano_core::io::write_png8(gan_png, &img)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A (1, 1, 2, 3) NHWC tensor of two pixels.
    fn px(a: [f32; 3], b: [f32; 3]) -> Tensor {
        let v: Vec<f32> = a.iter().chain(&b).copied().collect();
        Tensor::from_vec(v, (1, 1, 2, 3), &Device::Cpu).expect("tensor")
    }

    #[test]
    fn the_absence_term_counts_only_images_without_specular_and_their_stray_pixels() {
        // Two images of two pixels: the first has a ground-truth specular, the second none.
        let gt = Tensor::from_vec(
            vec![
                0.2f32, 0.2, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
            ],
            (2, 1, 2, 3),
            &Device::Cpu,
        )
        .expect("gt");
        let term = |v: [f32; 4]| {
            let pred: Vec<f32> = v.iter().flat_map(|&x| [x, x * 0.5, 0.0]).collect();
            let p = Tensor::from_vec(pred, (2, 1, 2, 3), &Device::Cpu).expect("pred");
            absent_excess(&p, &gt, SPEC_LABEL, 0.004)
                .and_then(|l| Ok(l.to_scalar::<f32>()? as f64))
                .expect("absent")
        };
        // Whatever the image with a specular predicts, it does not count.
        assert!(term([0.5, 0.5, 0.0, 0.0]).abs() < 1e-9);
        // One stray pixel of the second image: its excess alone, not halved by the clean one.
        let one = term([0.0, 0.0, 0.054, 0.001]);
        assert!((one - 0.05).abs() < 1e-6, "{one}");
        // Two stray pixels: their mean excess.
        let two = term([0.0, 0.0, 0.054, 0.024]);
        assert!((two - 0.035).abs() < 1e-6, "{two}");
    }

    /// The sunlight's label (4/255) is lower than the specular's (8/255): a ground truth
    /// of 6/255 is a component for the sunlight term and none for the specular one.
    #[test]
    fn the_absence_term_reads_each_components_own_label() {
        let faint = 6.0 / 255.0;
        let gt = px([faint; 3], [0.0; 3]);
        let pred = px([0.2; 3], [0.0; 3]);
        let term = |label| {
            absent_excess(&pred, &gt, label, SUN_ABSENT_MARGIN)
                .and_then(|l| Ok(l.to_scalar::<f32>()? as f64))
                .expect("absent")
        };
        assert!((term(SPEC_LABEL) - (0.2 - SUN_ABSENT_MARGIN)).abs() < 1e-6);
        assert!(term(SUN_LABEL).abs() < 1e-9);
    }

    #[test]
    fn mask_cross_entropy_rewards_the_component_inside_its_mask_only() {
        let t = SPEC_LABEL;
        // Pixel 0 is in the mask (a specular of 20/255), pixel 1 is not.
        let gt = px([0.0, 20.0 / 255.0, 0.0], [1.0 / 255.0; 3]);
        let loss = |a: f32, b: f32| {
            mask_bce(&px([a; 3], [b; 3]), &gt, t)
                .and_then(|l| Ok(l.to_scalar::<f32>()?))
                .expect("bce")
        };
        // Brighter inside the mask: lower loss; brighter outside: higher.
        assert!(loss(0.1, 0.0) < loss(0.01, 0.0));
        assert!(loss(0.1, 0.05) > loss(0.1, 0.0));
        // The exact value: -log(1 - exp(-x0 / t)) / 2 + (x1 / t) / 2.
        let (x0, x1) = (0.05f64, 0.02f64);
        let want = (-(1.0 - (-x0 / t).exp()).ln() + x1 / t) / 2.0;
        let got = loss(x0 as f32, x1 as f32) as f64;
        assert!((got - want).abs() < 1e-4, "{got} vs {want}");
    }

    #[test]
    fn area_balance_weights_a_small_component_up_to_a_large_ones_share() {
        // Two 10x10 images: one visible pixel (1%) and 20 visible pixels (20%).
        let mut v = vec![0f32; 2 * 100 * 3];
        v[0] = 0.5;
        for p in 0..20 {
            v[(100 + p) * 3 + 1] = 0.5;
        }
        let gt = Tensor::from_vec(v, (2, 10, 10, 3), &Device::Cpu).expect("tensor");
        let w = |share_ref: f64| -> Vec<f32> {
            effect_pixel_weights(&gt, 10.0, share_ref)
                .and_then(|t| Ok(t.flatten_all()?.to_vec1::<f32>()?))
                .expect("weights")
        };
        let (off, on) = (w(0.0), w(0.05));
        // Off: 1 + ew on every visible pixel, 1 elsewhere.
        assert_eq!((off[0], off[1], off[100], off[199]), (11.0, 1.0, 11.0, 1.0));
        // On: the 1% image's pixel gets 5x the effect weight, the 20% image none.
        assert!((on[0] - 51.0).abs() < 0.01, "{}", on[0]);
        assert_eq!((on[1], on[100], on[199]), (1.0, 11.0, 1.0));
        // A share far below the reference is capped at AREA_BOOST_MAX.
        assert!((w(1.0)[0] - (1.0 + 10.0 * AREA_BOOST_MAX as f32)).abs() < 0.01);
    }
}
