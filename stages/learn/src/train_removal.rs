//! Training of the removal networks.
//!
//! **Diffuse** ([`DiffuseTrainer`]), the paper's objective
//! `L = 10 L_adv + L_recon + L_perc + L_excl`:
//! - `L_adv`: a local (per-pixel, fully convolutional) discriminator looks at `I_diff`
//!   and is trained with per-pixel binary cross-entropy to find the fine specular mask
//!   `M` (the predicted specular thresholded at 8/255 and dilated); the generator is
//!   penalised where the discriminator still finds specular inside `M`
//!   (BCE toward 0 there). The discriminator's classes are balanced per batch and it is
//!   updated once per generator step at half the generator's learning rate: the
//!   stabiliser used instead of spectral normalisation.
//! - `L_recon = mean |I_diff + I_spec - I|` (the network's correction of the naive
//!   subtraction, so it stays small unless the other terms ask for it);
//! - `L_perc`: mean L1 between the feature maps of the first three encoder levels of a
//!   frozen network the project trained itself, the semantic teacher
//!   (`models/semantic_teacher.safetensors`; no ImageNet VGG can be downloaded here), of
//!   `I_diff` and of `I`, outside `M` (where there is no specular, the content must stay);
//! - `L_excl = sqrt(mean (tanh|grad I_diff| * tanh|grad I_spec|)^2)`: the gradient
//!   exclusion of Zhang et al. (a per-pixel-normalised Frobenius norm), one scale.
//!
//! Variants: any term switched off (the ablation rows of the paper's Table 2);
//! `supervised` (L1 to the ground-truth diffuse + the perceptual term against the
//! ground-truth diffuse's features); `hybrid` (supervised on synthetic scenes plus the
//! paper's objective on panoramas used without their ground truth: the real HDRs).
//!
//! **Ambient** ([`ambient_loss`]): L1 to the ground-truth ambient inside the re-painted
//! region (in training: the predicted sunlit region widened by the ground-truth one, see
//! [`training_region`]), plus the same L1 on the image gradients (sharp class boundaries,
//! continued floor texture).

use crate::ambient::{ambient_forward, ambient_input_in, sunlit_region, SUN_THRESHOLD};
use crate::augment::{roll_flip_grid, roll_flip_image};
use crate::checkpoint::{load_adams, save_adams, sorted_vars};
use crate::components::{component_mask, mask_dilation, mask_image, stack_tensor, Components};
use crate::data::pano_elevation;
use crate::diffuse::{diffuse_forward, diffuse_input};
use crate::error::{LearnError, Result};
use crate::net::{Net, NetSpec};
use candle_core::{Device, Tensor};
use pano_core::{Grid, Image};
use pano_nn::optim::Adam;
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Fine specular mask threshold (sRGB units: 8 codes, as the synthetic `gt_spec_mask`).
pub const SPEC_THRESHOLD: f32 = 8.0 / 255.0;

/// One training panorama of the removal networks: the photo, the *predicted* specular,
/// sunlight and semantics that the stages see at inference, and the ground truth when the
/// panorama is synthetic.
#[derive(Clone, Debug)]
pub struct RemovalSample {
    pub id: String,
    pub rgb: Image,
    pub spec: Image,
    pub sunlight: Image,
    pub semantic: Grid<u8>,
    pub gt: Option<Components>,
}

impl RemovalSample {
    /// The sample rotated by `shift` columns and optionally mirrored (every image alike).
    pub fn roll_flip(&self, shift: usize, flip: bool) -> RemovalSample {
        let r = |i: &Image| roll_flip_image(i, shift, flip);
        RemovalSample {
            id: self.id.clone(),
            rgb: r(&self.rgb),
            spec: r(&self.spec),
            sunlight: r(&self.sunlight),
            semantic: roll_flip_grid(&self.semantic, shift, flip),
            gt: self.gt.as_ref().map(|g| Components {
                diffuse: r(&g.diffuse),
                ambient: r(&g.ambient),
                spec: r(&g.spec),
                sunlight: r(&g.sunlight),
            }),
        }
    }

    /// The fine specular mask of the predicted specular.
    pub fn spec_mask(&self) -> Grid<bool> {
        component_mask(&self.spec, SPEC_THRESHOLD, mask_dilation(self.spec.height))
    }
}

/// A random rotated / mirrored sample of `pool`.
fn draw(pool: &[RemovalSample], rng: &mut impl Rng) -> RemovalSample {
    let s = &pool[rng.random_range(0..pool.len())];
    s.roll_flip(rng.random_range(0..s.rgb.width), rng.random_bool(0.5))
}

/// Weights of the paper's four terms (0 switches a term off).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct PaperWeights {
    pub adv: f32,
    pub recon: f32,
    pub perc: f32,
    pub excl: f32,
}

impl Default for PaperWeights {
    /// The paper's `10, 1, 1, 1`.
    fn default() -> Self {
        PaperWeights {
            adv: 10.0,
            recon: 1.0,
            perc: 1.0,
            excl: 1.0,
        }
    }
}

/// What the diffuse network is trained with.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DiffuseObjective {
    /// The paper's losses only (no ground truth).
    Paper(PaperWeights),
    /// L1 + perceptual against the synthetic ground truth.
    Supervised,
    /// Supervised on synthetic scenes + the paper's losses on panoramas without ground truth.
    Hybrid(PaperWeights),
}

/// Diffuse training parameters.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct DiffuseParams {
    pub batch: usize,
    pub objective: DiffuseObjective,
    /// Learning rate of the discriminator.
    pub disc_lr: f64,
}

/// The discriminator's architecture: a small fully convolutional U-Net, 3 -> 1 logit per
/// pixel.
pub fn discriminator_spec() -> NetSpec {
    let mut s = NetSpec::hdr(vec![16, 32], 32);
    s.unet.out_channels = 1;
    s
}

/// Per-element binary cross-entropy of logits against labels in [0, 1]:
/// `max(x, 0) - x y + ln(1 + e^-|x|)`.
pub fn bce_with_logits(logits: &Tensor, labels: &Tensor) -> Result<Tensor> {
    let softplus_neg_abs = (logits.abs()?.neg()?.exp()? + 1.0)?.log()?;
    Ok(((logits.relu()? - (logits * labels)?)? + softplus_neg_abs)?)
}

/// `sum(w * x) / sum(w)` (0 when the weights are all 0).
fn weighted_mean(x: &Tensor, w: &Tensor) -> Result<Tensor> {
    let ws = w.sum_all()?.to_scalar::<f32>()?.max(1e-6);
    let x = if x.dims() == w.dims() {
        (x * w)?
    } else {
        x.broadcast_mul(w)?
    };
    Ok(x.sum_all()?.affine(1.0 / ws as f64, 0.0)?)
}

/// Horizontal and vertical finite differences of an NHWC tensor.
fn gradients(x: &Tensor) -> Result<(Tensor, Tensor)> {
    let (_, h, w, _) = x.dims4()?;
    let gx = (x.narrow(2, 1, w - 1)? - x.narrow(2, 0, w - 1)?)?;
    let gy = (x.narrow(1, 1, h - 1)? - x.narrow(1, 0, h - 1)?)?;
    Ok((gx, gy))
}

/// `L_excl` of a predicted diffuse image and the (fixed) specular image.
pub fn exclusion_loss(diffuse: &Tensor, spec: &Tensor) -> Result<Tensor> {
    let (dx, dy) = gradients(diffuse)?;
    let (sx, sy) = gradients(spec)?;
    let term = |d: Tensor, s: Tensor| -> Result<Tensor> {
        Ok((d.abs()?.tanh()? * s.abs()?.tanh()?)?.sqr()?.mean_all()?)
    };
    let m = (term(dx, sx)? + term(dy, sy)?)?;
    Ok((m.affine(0.5, 1e-10)?).sqrt()?)
}

/// Mean L1 of gradients: `|grad a - grad b|` weighted by `w` (an `(n, h, w, 1)` mask).
fn gradient_l1(a: &Tensor, b: &Tensor, w: &Tensor) -> Result<Tensor> {
    let (ax, ay) = gradients(a)?;
    let (bx, by) = gradients(b)?;
    let (_, h, wd, _) = w.dims4()?;
    let wx = w.narrow(2, 0, wd - 1)?;
    let wy = w.narrow(1, 0, h - 1)?;
    let lx = weighted_mean(&(ax - bx)?.abs()?, &wx)?;
    let ly = weighted_mean(&(ay - by)?.abs()?, &wy)?;
    Ok(((lx + ly)? * 0.5)?)
}

/// An `(n, h, w, c)` tensor of images.
fn batch_of(imgs: &[&Image], offset: f32) -> Result<Tensor> {
    let ts = imgs
        .iter()
        .map(|i| stack_tensor(&[(i, offset)]))
        .collect::<Result<Vec<_>>>()?;
    Ok(Tensor::cat(&ts, 0)?)
}

/// The frozen feature network of `L_perc`: the first levels of the semantic teacher's
/// encoder (it reads RGB - 0.5 and the elevation channel).
pub struct Perceptual {
    pub net: Net,
    /// Encoder levels compared (shallowest first).
    pub levels: usize,
}

impl Perceptual {
    pub fn new(net: Net, levels: usize) -> Result<Perceptual> {
        let u = &net.spec.unet;
        if u.in_channels != 4 || !net.spec.elevation_input {
            return Err(LearnError::Model(
                "the perceptual network must be the semantic teacher (RGB + elevation)".into(),
            ));
        }
        Ok(Perceptual {
            levels: levels.clamp(1, u.channels.len()),
            net,
        })
    }

    fn features(&self, rgb: &Tensor) -> Result<Vec<Tensor>> {
        let (n, h, w, _) = rgb.dims4()?;
        let e = Tensor::from_vec(pano_elevation(h, w), (1, h, w, 1), &Device::Cpu)?
            .repeat((n, 1, 1, 1))?;
        let x = Tensor::cat(&[&rgb.affine(1.0, -0.5)?, &e], 3)?;
        let mut f = self.net.unet.encoder_features(&x, false)?;
        f.truncate(self.levels);
        Ok(f)
    }

    /// Mean over levels of the L1 between the features of `a` and `b` (sRGB tensors),
    /// weighted per pixel by `w` (`(n, h, w, 1)`, halved in size per level by 2x2 min-pooling
    /// so that a level's pixel counts only when all the pixels it sees do), or unweighted.
    pub fn loss(&self, a: &Tensor, b: &Tensor, w: Option<&Tensor>) -> Result<Tensor> {
        let fa = self.features(a)?;
        let fb: Vec<Tensor> = self.features(&b.detach())?;
        let mut total: Option<Tensor> = None;
        let mut wl = w.cloned();
        for (k, (x, y)) in fa.iter().zip(&fb).enumerate() {
            if k > 0 {
                if let Some(t) = &wl {
                    // min-pool = -maxpool(-w)
                    wl = Some(pano_nn::ops::max_pool2d(&t.neg()?, 2, 2)?.neg()?);
                }
            }
            let d = (x - y.detach())?.abs()?;
            let l = match &wl {
                Some(wt) => weighted_mean(&d, wt)?.affine(1.0 / d.dim(3)? as f64, 0.0)?,
                None => d.mean_all()?,
            };
            total = Some(match total {
                Some(t) => (t + l)?,
                None => l,
            });
        }
        let t = total.ok_or_else(|| LearnError::Model("no perceptual levels".into()))?;
        Ok(t.affine(1.0 / fa.len() as f64, 0.0)?)
    }
}

/// A batch of diffuse-network inputs: `x` (n, h, w, 6), the photos, the specular images,
/// the fine specular masks `(n, h, w, 1)` and the ground-truth diffuse images if all
/// samples have them.
struct DiffuseBatch {
    x: Tensor,
    rgb: Tensor,
    spec: Tensor,
    mask: Tensor,
    mask_px: Vec<f32>,
    gt: Option<Tensor>,
}

fn diffuse_batch(samples: &[RemovalSample]) -> Result<DiffuseBatch> {
    let xs = samples
        .iter()
        .map(|s| diffuse_input(&s.rgb, &s.spec))
        .collect::<Result<Vec<_>>>()?;
    let masks: Vec<Image> = samples.iter().map(|s| mask_image(&s.spec_mask())).collect();
    let mask_px: Vec<f32> = masks.iter().flat_map(|m| m.data.iter().copied()).collect();
    let gt = samples
        .iter()
        .map(|s| s.gt.as_ref().map(|g| &g.diffuse))
        .collect::<Option<Vec<_>>>();
    Ok(DiffuseBatch {
        x: Tensor::cat(&xs, 0)?,
        rgb: batch_of(&samples.iter().map(|s| &s.rgb).collect::<Vec<_>>(), 0.0)?,
        spec: batch_of(&samples.iter().map(|s| &s.spec).collect::<Vec<_>>(), 0.0)?,
        mask: batch_of(&masks.iter().collect::<Vec<_>>(), 0.0)?,
        mask_px,
        gt: gt.map(|g| batch_of(&g, 0.0)).transpose()?,
    })
}

/// The discriminator and its optimiser.
pub struct Discriminator {
    pub net: Net,
    opt: Adam,
    /// Checkpoint file of its weights (saved with the generator's checkpoints).
    pub checkpoint: PathBuf,
}

impl Discriminator {
    /// A fresh discriminator, or the one in `checkpoint` (weights and Adam state) when
    /// `resume` and it exists.
    pub fn new(seed: u64, lr: f64, checkpoint: PathBuf, resume: bool) -> Result<Discriminator> {
        let mut net = Net::new(discriminator_spec(), seed ^ 0xD15C)?;
        let mut opt = Adam::new(sorted_vars(&net.vm)?, lr)?;
        if resume && checkpoint.is_file() {
            net.load_weights(&checkpoint)?;
            let state = Self::optim_path(&checkpoint);
            let step = Self::step_path(&checkpoint);
            if state.is_file() && step.is_file() {
                let k = std::fs::read_to_string(&step)
                    .map_err(|e| LearnError::io(&step, e))?
                    .trim()
                    .parse::<u64>()
                    .map_err(|e| LearnError::BadFile {
                        path: step.clone(),
                        reason: e.to_string(),
                    })?;
                load_adams(&state, &mut [("opt", &mut opt)], &[k])?;
            }
        }
        Ok(Discriminator {
            net,
            opt,
            checkpoint,
        })
    }

    /// Saves the weights and the optimiser state beside them.
    pub fn save(&self) -> Result<()> {
        self.net.save(&self.checkpoint)?;
        let steps = save_adams(&Self::optim_path(&self.checkpoint), &[("opt", &self.opt)])?;
        let step = Self::step_path(&self.checkpoint);
        let k = steps.first().copied().unwrap_or(0);
        std::fs::write(&step, k.to_string()).map_err(|e| LearnError::io(&step, e))
    }

    fn optim_path(checkpoint: &Path) -> PathBuf {
        checkpoint.with_extension("optim.safetensors")
    }

    fn step_path(checkpoint: &Path) -> PathBuf {
        checkpoint.with_extension("optim.step")
    }
}

/// Per-term values of the last diffuse step (for logs).
#[derive(Clone, Copy, Debug, Default, Serialize)]
pub struct DiffuseTerms {
    pub disc: f32,
    pub adv: f32,
    pub recon: f32,
    pub perc: f32,
    pub excl: f32,
    pub supervised: f32,
}

/// One diffuse-training step's loss builder (holds the discriminator between steps).
pub struct DiffuseTrainer {
    pub params: DiffuseParams,
    pub perceptual: Perceptual,
    pub disc: Option<Discriminator>,
    pub last: DiffuseTerms,
}

fn scalar(t: &Tensor) -> f32 {
    t.to_scalar::<f32>().unwrap_or(f32::NAN)
}

impl DiffuseTrainer {
    pub fn new(
        params: DiffuseParams,
        perceptual: Perceptual,
        disc: Option<Discriminator>,
    ) -> Result<DiffuseTrainer> {
        let needs_disc = match params.objective {
            DiffuseObjective::Paper(w) | DiffuseObjective::Hybrid(w) => w.adv > 0.0,
            DiffuseObjective::Supervised => false,
        };
        if needs_disc && disc.is_none() {
            return Err(LearnError::Model(
                "the adversarial term needs a discriminator".into(),
            ));
        }
        Ok(DiffuseTrainer {
            params,
            perceptual,
            disc,
            last: DiffuseTerms::default(),
        })
    }

    /// The paper's objective on a batch (updates the discriminator first).
    fn paper_loss(&mut self, net: &Net, b: &DiffuseBatch, w: PaperWeights) -> Result<Tensor> {
        let dif = diffuse_forward(net, &b.x)?;
        let mut total = ((&dif + &b.spec)? - &b.rgb)?.abs()?.mean_all()?;
        self.last.recon = scalar(&total);
        total = total.affine(w.recon as f64, 0.0)?;
        if w.adv > 0.0 {
            let d = self
                .disc
                .as_mut()
                .ok_or_else(|| LearnError::Model("no discriminator".into()))?;
            // Discriminator step: find the specular mask in the (detached) diffuse image,
            // classes balanced.
            let n = b.mask_px.len() as f32;
            let pos = b.mask_px.iter().sum::<f32>();
            let (wp, wn) = (0.5 / (pos / n).max(1e-3), 0.5 / (1.0 - pos / n).max(1e-3));
            let cw = b.mask.affine((wp - wn) as f64, wn as f64)?;
            let logits = d.net.forward(&dif.detach().affine(1.0, -0.5)?)?;
            let ld = weighted_mean(&bce_with_logits(&logits, &b.mask)?, &cw)?;
            self.last.disc = scalar(&ld);
            d.opt.step(&ld.backward()?)?;
            // Generator: no specular left for the discriminator to find inside the mask.
            let g_logits = d.net.infer(&dif.affine(1.0, -0.5)?)?;
            let zeros = g_logits.zeros_like()?;
            let la = weighted_mean(&bce_with_logits(&g_logits, &zeros)?, &b.mask)?;
            self.last.adv = scalar(&la);
            total = (total + la.affine(w.adv as f64, 0.0)?)?;
        }
        if w.perc > 0.0 {
            let outside = b.mask.affine(-1.0, 1.0)?;
            let lp = self.perceptual.loss(&dif, &b.rgb, Some(&outside))?;
            self.last.perc = scalar(&lp);
            total = (total + lp.affine(w.perc as f64, 0.0)?)?;
        }
        if w.excl > 0.0 {
            let le = exclusion_loss(&dif, &b.spec)?;
            self.last.excl = scalar(&le);
            total = (total + le.affine(w.excl as f64, 0.0)?)?;
        }
        Ok(total)
    }

    /// L1 + perceptual against the ground-truth diffuse.
    fn supervised_loss(&mut self, net: &Net, b: &DiffuseBatch) -> Result<Tensor> {
        let gt =
            b.gt.as_ref()
                .ok_or_else(|| LearnError::Data("supervised training needs ground truth".into()))?;
        let dif = diffuse_forward(net, &b.x)?;
        let l1 = (&dif - gt)?.abs()?.mean_all()?;
        let lp = self.perceptual.loss(&dif, gt, None)?;
        self.last.supervised = scalar(&l1);
        self.last.perc = scalar(&lp);
        Ok((l1 + lp)?)
    }

    /// One step's loss: `synthetic` holds scenes with ground truth, `unlabelled` panoramas
    /// used without it (the hybrid's second half; synthetic scenes stand in when empty).
    pub fn loss(
        &mut self,
        net: &Net,
        synthetic: &[RemovalSample],
        unlabelled: &[RemovalSample],
        rng: &mut impl Rng,
    ) -> Result<Tensor> {
        if synthetic.is_empty() {
            return Err(LearnError::Data("no diffuse training data".into()));
        }
        let n = self.params.batch.max(1);
        let pick = |pool: &[RemovalSample], rng: &mut _| -> Vec<RemovalSample> {
            (0..n).map(|_| draw(pool, rng)).collect()
        };
        match self.params.objective {
            DiffuseObjective::Paper(w) => {
                let b = diffuse_batch(&pick(synthetic, rng))?;
                self.paper_loss(net, &b, w)
            }
            DiffuseObjective::Supervised => {
                let b = diffuse_batch(&pick(synthetic, rng))?;
                self.supervised_loss(net, &b)
            }
            DiffuseObjective::Hybrid(w) => {
                let b = diffuse_batch(&pick(synthetic, rng))?;
                let ls = self.supervised_loss(net, &b)?;
                let pool = if unlabelled.is_empty() {
                    synthetic
                } else {
                    unlabelled
                };
                let bu = diffuse_batch(&pick(pool, rng))?;
                let lu = self.paper_loss(net, &bu, w)?;
                Ok((ls + lu)?)
            }
        }
    }
}

/// Ambient training parameters.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct AmbientParams {
    pub batch: usize,
    /// Weight of the gradient L1 term.
    pub gradient_weight: f32,
    /// Extra weight of the ground-truth sunlit pixels (weight `1 + sunlit_weight` there,
    /// 1 on the rest of the region).
    pub sunlit_weight: f32,
    /// Train the network in the form it runs in by default: it may only darken the naive
    /// estimate ([`crate::ambient::AmbientNet::darken_only`]).
    pub darken_only: bool,
}

/// The diffuse image the ambient network sees in training: the naive removal of the
/// predicted specular (what the diffuse stage outputs, up to its small correction).
pub fn training_diffuse(s: &RemovalSample) -> Image {
    crate::components::subtract(&s.rgb, &s.spec)
}

/// The region the ambient network is trained to re-paint: the predicted sunlit region and
/// the ground-truth one (sunlight the effects network missed is to be removed too).
pub fn training_region(s: &RemovalSample) -> Grid<bool> {
    let mut r = sunlit_region(&s.sunlight);
    if let Some(g) = &s.gt {
        let t = sunlit_region(&g.sunlight);
        for (a, b) in r.data.iter_mut().zip(&t.data) {
            *a |= *b;
        }
    }
    r
}

/// Whether a sample can train the ambient network: ground truth and a sunlit region.
pub fn has_sunlit_region(s: &RemovalSample) -> bool {
    s.gt.is_some() && training_region(s).count() > 0
}

/// One ambient-training step's loss: L1 (+ gradient L1) to the ground-truth ambient inside
/// the re-painted region. `samples` should be those of [`has_sunlit_region`].
pub fn ambient_loss(
    net: &Net,
    samples: &[RemovalSample],
    p: &AmbientParams,
    rng: &mut impl Rng,
) -> Result<Tensor> {
    if samples.is_empty() {
        return Err(LearnError::Data(
            "no ambient training samples (synthetic scenes with a sunlit region)".into(),
        ));
    }
    let mut xs = Vec::new();
    let mut masks = Vec::new();
    let mut gts = Vec::new();
    for _ in 0..p.batch.max(1) {
        let s = draw(samples, rng);
        let gt =
            s.gt.as_ref()
                .ok_or_else(|| LearnError::Data(format!("{} has no ground truth", s.id)))?;
        let region = training_region(&s);
        let x = ambient_input_in(&training_diffuse(&s), &s.sunlight, &s.semantic, &region)?;
        xs.push(x);
        let mut weight = mask_image(&region);
        if p.sunlit_weight > 0.0 {
            let lit = component_mask(&gt.sunlight, SUN_THRESHOLD, 0);
            for (w, &l) in weight.data.iter_mut().zip(&lit.data) {
                if l {
                    *w += p.sunlit_weight;
                }
            }
        }
        masks.push(weight);
        gts.push(gt.ambient.clone());
    }
    let x = Tensor::cat(&xs, 0)?;
    let mask = batch_of(&masks.iter().collect::<Vec<_>>(), 0.0)?;
    let gt = batch_of(&gts.iter().collect::<Vec<_>>(), 0.0)?;
    let pred = ambient_forward(net, &x, p.darken_only)?;
    let l1 = weighted_mean(&(&pred - &gt)?.abs()?, &mask)?.affine(1.0 / 3.0, 0.0)?;
    if p.gradient_weight > 0.0 {
        let lg = gradient_l1(&pred, &gt, &mask)?.affine(1.0 / 3.0, 0.0)?;
        Ok((l1 + lg.affine(p.gradient_weight as f64, 0.0)?)?)
    } else {
        Ok(l1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bce_matches_the_direct_formula() {
        let x = Tensor::new(&[-3.0f32, 0.0, 2.5], &Device::Cpu).unwrap();
        let y = Tensor::new(&[0.0f32, 1.0, 1.0], &Device::Cpu).unwrap();
        let v = bce_with_logits(&x, &y).unwrap().to_vec1::<f32>().unwrap();
        let sig = |z: f32| 1.0 / (1.0 + (-z).exp());
        let want = [-(1.0 - sig(-3.0)).ln(), -sig(0.0).ln(), -sig(2.5).ln()];
        for (a, b) in v.iter().zip(want) {
            assert!((a - b).abs() < 1e-5, "{v:?}");
        }
    }

    #[test]
    fn exclusion_is_zero_for_disjoint_edges_and_positive_for_shared_ones() {
        let mut a = Image::new(8, 16, 3);
        let mut b = Image::new(8, 16, 3);
        for i in 0..8 {
            for c in 0..3 {
                a.pixel_mut(i, 3)[c] = 1.0;
                b.pixel_mut(i, 12)[c] = 1.0;
            }
        }
        let t = |i: &Image| stack_tensor(&[(i, 0.0)]).unwrap();
        let disjoint = scalar(&exclusion_loss(&t(&a), &t(&b)).unwrap());
        let shared = scalar(&exclusion_loss(&t(&a), &t(&a)).unwrap());
        assert!(disjoint < 1e-4 && shared > 0.1, "{disjoint} {shared}");
    }
}
