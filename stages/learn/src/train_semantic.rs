//! Training of the panoramic segmentation by perspective-to-panorama transfer:
//! the teacher learns on perspective crops (FoV 80-120 deg, elevation -60..60 deg, any
//! azimuth) of the training panoramas with their ground-truth labels; the student starts
//! from the teacher's weights and learns on whole panoramas, without labels, from
//! `L = w_trans * CE(f_tea(Phi(I)), Phi(f_stu(I))) + w_reg * CE(f_tea(I), f_stu(I))`,
//! each pixel's cross-entropy weighted by the teacher's confidence. `Phi` is the
//! perspective warp, a gather of panorama pixels, so the gradient flows through it.
//!
//! On synthetic panoramas, whose labels are exact, the student may add a supervised term
//! `w_sup * CE(y, f_stu(I))` against the ground-truth panorama labels `y`, with the
//! teacher's class weights (`StudentParams::w_sup`; 0, the paper's unlabelled student, by
//! default). Ground truth is used for training only, as everywhere.

use crate::augment::{gain, roll_flip_grid, roll_flip_image};
use crate::data::{batch, input_tensor, pano_elevation, Scene};
use crate::error::{LearnError, Result};
use crate::loss::{argmax_confidence, weighted_cross_entropy};
use crate::net::Net;
use crate::retexture::{retexture, RetextureParams};
use crate::views::{crop, random_view, view_elevation, view_pano_index};
use candle_core::{Device, Tensor};
use pano_core::semantic::NUM_CLASSES;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Teacher training data parameters.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TeacherParams {
    /// Crops per step.
    pub batch: usize,
    /// Crop side, pixels.
    pub crop: usize,
    /// Per-class loss weights (rare classes weigh more).
    pub class_weights: [f32; NUM_CLASSES],
    /// Re-texture the labelled surfaces of the panorama before cropping
    /// ([`crate::retexture`]).
    pub retexture: Option<RetextureParams>,
}

/// Student training parameters.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StudentParams {
    /// Panoramas per step.
    pub batch: usize,
    /// Perspective views per panorama for the transfer term.
    pub views: usize,
    pub crop: usize,
    pub w_trans: f32,
    pub w_reg: f32,
    /// Weight of the supervised term on the ground-truth panorama labels (0: none).
    #[serde(default)]
    pub w_sup: f32,
    /// Per-class weights of the supervised term (the teacher's, [`class_weights`]).
    #[serde(default = "unit_weights")]
    pub class_weights: [f32; NUM_CLASSES],
    /// Re-texture the labelled surfaces of the student's input ([`crate::retexture`]); the
    /// teacher's pseudo-labels come from the untouched panorama, so the two unlabelled
    /// terms also teach invariance to it. Synthetic scenes only (it needs the labels).
    #[serde(default)]
    pub retexture: Option<RetextureParams>,
}

fn unit_weights() -> [f32; NUM_CLASSES] {
    [1.0; NUM_CLASSES]
}

/// Per-class weights `clamp(sqrt(median_freq / freq), 0.5, 4)` from ground-truth maps.
pub fn class_weights(scenes: &[Scene]) -> [f32; NUM_CLASSES] {
    let mut n = [0u64; NUM_CLASSES];
    for s in scenes {
        for &c in &s.semantic.data {
            if (c as usize) < NUM_CLASSES {
                n[c as usize] += 1;
            }
        }
    }
    let mut present: Vec<u64> = n.iter().copied().filter(|&x| x > 0).collect();
    present.sort_unstable();
    let med = present.get(present.len() / 2).copied().unwrap_or(1) as f32;
    let mut w = [1.0f32; NUM_CLASSES];
    for c in 0..NUM_CLASSES {
        if n[c] > 0 {
            w[c] = (med / n[c] as f32).sqrt().clamp(0.5, 4.0);
        }
    }
    w
}

/// Each pixel's loss weight: its class's (1 for ids past the table).
fn label_weights(labels: &[u8], class_weights: &[f32; NUM_CLASSES]) -> Vec<f32> {
    labels
        .iter()
        .map(|&c| class_weights.get(c as usize).copied().unwrap_or(1.0))
        .collect()
}

fn pick<'a>(scenes: &'a [Scene], rng: &mut impl Rng) -> Result<&'a Scene> {
    if scenes.is_empty() {
        return Err(LearnError::Data("no training scenes".into()));
    }
    Ok(&scenes[rng.random_range(0..scenes.len())])
}

/// One teacher step's loss: random labelled crops.
pub fn teacher_loss(
    net: &Net,
    scenes: &[Scene],
    p: &TeacherParams,
    rng: &mut impl Rng,
) -> Result<Tensor> {
    let mut xs = Vec::with_capacity(p.batch);
    let mut labels = Vec::with_capacity(p.batch * p.crop * p.crop);
    for _ in 0..p.batch {
        let s = pick(scenes, rng)?;
        let v = random_view(rng, p.crop);
        let re;
        let src = match &p.retexture {
            Some(rp) => {
                re = retexture(&s.rgb, &s.semantic, rp, rng);
                &re
            }
            None => &s.rgb,
        };
        let (img, sem) = crop(src, Some(&s.semantic), &v);
        let img = gain(&img, rng.random_range(0.7f32..1.3));
        let el = view_elevation(&v);
        xs.push(input_tensor(
            &img,
            net.spec.elevation_input.then_some(&el[..]),
        )?);
        labels.extend(sem.map(|g| g.data).unwrap_or_default());
    }
    let logits = net.forward(&batch(&xs)?)?;
    weighted_cross_entropy(&logits, &labels, &label_weights(&labels, &p.class_weights))
}

/// One student step's loss (see the module doc). `teacher` is used without gradients.
pub fn student_loss(
    student: &Net,
    teacher: &Net,
    scenes: &[Scene],
    p: &StudentParams,
    rng: &mut impl Rng,
) -> Result<Tensor> {
    let mut xs = Vec::with_capacity(p.batch);
    let mut reg_labels = Vec::new();
    let mut reg_conf = Vec::new();
    let mut gather = Vec::new();
    let mut tr_labels = Vec::new();
    let mut tr_conf = Vec::new();
    let mut sup_labels = Vec::new();
    // The elevation channel of the first panorama; all of them must have its size.
    let mut pano_el: Option<(usize, usize, Vec<f32>)> = None;
    for b in 0..p.batch {
        let s = pick(scenes, rng)?;
        let (h, w) = (s.rgb.height, s.rgb.width);
        let (h0, w0, el) = pano_el.get_or_insert_with(|| (h, w, pano_elevation(h, w)));
        if (*h0, *w0) != (h, w) {
            return Err(LearnError::Data("training panoramas differ in size".into()));
        }
        let shift = rng.random_range(0..w);
        let flip = rng.random_bool(0.5);
        let img = gain(
            &roll_flip_image(&s.rgb, shift, flip),
            rng.random_range(0.7f32..1.3),
        );
        if p.w_sup > 0.0 {
            sup_labels.extend(roll_flip_grid(&s.semantic, shift, flip).data);
        }
        let x = input_tensor(&img, student.spec.elevation_input.then_some(&el[..]))?;
        let (l, c) = argmax_confidence(&teacher.infer(&x)?)?;
        reg_labels.extend(l);
        reg_conf.extend(c);
        match &p.retexture {
            Some(rp) => {
                let labels = roll_flip_grid(&s.semantic, shift, flip);
                let re = retexture(&img, &labels, rp, rng);
                xs.push(input_tensor(
                    &re,
                    student.spec.elevation_input.then_some(&el[..]),
                )?);
            }
            None => xs.push(x),
        }
        for _ in 0..p.views {
            let v = random_view(rng, p.crop);
            let (vi, _) = crop(&img, None, &v);
            let vel = view_elevation(&v);
            let vx = input_tensor(&vi, teacher.spec.elevation_input.then_some(&vel[..]))?;
            let (l, c) = argmax_confidence(&teacher.infer(&vx)?)?;
            tr_labels.extend(l);
            tr_conf.extend(c);
            let off = (b * h * w) as u32;
            gather.extend(view_pano_index(&v, h, w).into_iter().map(|k| k + off));
        }
    }
    let logits = student.forward(&batch(&xs)?)?;
    let flat = logits.reshape((logits.elem_count() / NUM_CLASSES, NUM_CLASSES))?;
    let reg = weighted_cross_entropy(&flat, &reg_labels, &reg_conf)?;
    let n = gather.len();
    let idx = Tensor::from_vec(gather, n, &Device::Cpu)?;
    let warped = flat.index_select(&idx, 0)?;
    let trans = weighted_cross_entropy(&warped, &tr_labels, &tr_conf)?;
    let unsup = ((trans * p.w_trans as f64)? + (reg * p.w_reg as f64)?)?;
    if p.w_sup <= 0.0 {
        return Ok(unsup);
    }
    let sup = weighted_cross_entropy(
        &flat,
        &sup_labels,
        &label_weights(&sup_labels, &p.class_weights),
    )?;
    Ok((unsup + (sup * p.w_sup as f64)?)?)
}

/// A stable digest of the training set (scene ids), for the manifest.
pub fn data_ids(scenes: &[Scene]) -> Vec<String> {
    scenes.iter().map(|s| s.id.clone()).collect()
}
