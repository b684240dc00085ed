//! The lighting-effects network and its GAN training, on synthetic rooms rendered here
//! with masks from the committed HDR and semantic models (as in training, never ground
//! truth):
//! - the shipped model (the ensemble `models/effects.ensemble.json`) beats the coarse
//!   specular and sunlight masks on held-out rooms (seed 9001) by the margins stated below,
//!   on the floor, each at its best threshold (the paper's Table 1 protocol), its
//!   specular beats its first member's (`models/effects.safetensors`) alone, and so does
//!   its sunlight, which is that member's through the ensemble's sunlight filter;
//! - on a short run of the paper's formulation, each discriminator learns to find its
//!   mask in the residual (its BCE falls below chance, ln 2) and the generator's
//!   adversarial loss inside the masks rises above chance as it does;
//! - a supervised run resumed from its checkpoint (Adam state included) ends with the same
//!   weights as an uninterrupted one.

use pano_learn::effects::{Effects, EffectsNet, InputMode};
use pano_learn::effects_data::{with_predictions, EffectsSample, MaskPredictor};
use pano_learn::effects_model::{shipped_in, EffectsModel};
use pano_learn::eval_effects::{iou_curve, FloorCase, THRESHOLDS};
use pano_learn::train_effects::{
    train_effects, EffectsTrainParams, EffectsTrainer, StepLosses, Variant,
};
use pano_learn::trainer::TrainRun;
use std::path::{Path, PathBuf};

mod common;

fn models() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models")
}

/// Rooms of `seed` at 256x512 as effects samples with predicted masks.
fn samples(seed: u64, n: u64) -> Vec<EffectsSample> {
    let pred = MaskPredictor::load(&models()).expect("committed HDR and semantic models");
    common::render(seed, n, 256, 2)
        .into_iter()
        .map(|s| {
            let full = EffectsSample {
                id: s.id.clone(),
                rgb: s.rgb,
                semantic: s.semantic.clone(),
                coarse_spec: s.spec_mask.map(|_| false),
                coarse_sun: s.sun_mask.map(|_| false),
                gt: Some(Effects {
                    spec: s.spec,
                    sunlight: s.sunlight,
                }),
                gt_semantic: Some(s.semantic),
                gt_masks: Some((
                    s.spec_mask.map(|&v| v >= 128),
                    s.sun_mask.map(|&v| v >= 128),
                )),
            };
            with_predictions(&full, &pred, None).expect("predictions")
        })
        .collect()
}

/// Best-threshold floor mIoU (spec, sunlight) of the coarse masks and of a network.
fn table1(s: &[EffectsSample], net: Option<&EffectsModel>) -> (f64, f64) {
    let maps: Vec<_> = s
        .iter()
        .map(|x| match net {
            None => (
                x.coarse_spec.map(|&v| f32::from(u8::from(v))),
                x.coarse_sun.map(|&v| f32::from(u8::from(v))),
            ),
            Some(n) => {
                let layout = n.layout_for(&x.semantic);
                let e = n
                    .predict_at(&x.rgb, layout.as_ref(), Some(128))
                    .expect("predict");
                (e.spec.luminance(), e.sunlight.luminance())
            }
        })
        .collect();
    let case = |k: usize| -> Vec<FloorCase<'_>> {
        s.iter()
            .zip(&maps)
            .map(|(x, m)| {
                let (gs, gl) = x.gt_masks.as_ref().expect("gt masks");
                FloorCase {
                    score: if k == 0 { &m.0 } else { &m.1 },
                    truth: if k == 0 { gs } else { gl },
                    gt_semantic: x.gt_semantic.as_ref().expect("gt semantics"),
                }
            })
            .collect()
    };
    (
        iou_curve(&case(0), &THRESHOLDS).best().1,
        iou_curve(&case(1), &THRESHOLDS).best().1,
    )
}

#[test]
fn shipped_effects_model_beats_the_coarse_masks_on_held_out_rooms() {
    let s = samples(9001, 6);
    let load =
        |p: &Path| EffectsModel::load(p, Default::default()).expect("committed effects model");
    let shipped = load(&shipped_in(&models()));
    assert!(
        shipped.members().len() > 1,
        "the shipped model is an ensemble"
    );
    let first = load(&models().join("effects.safetensors"));
    let (cs, cl) = table1(&s, None);
    let (ns, nl) = table1(&s, Some(&shipped));
    let (fs, fl) = table1(&s, Some(&first));
    eprintln!(
        "floor mIoU: coarse {cs:.1} / {cl:.1}, shipped {ns:.1} / {nl:.1}, its first member {fs:.1} / {fl:.1}"
    );
    // Margins set from the measured numbers. Session 16 (the reflecting network alone):
    // held-out Table 1 (24 rooms at 256x512) spec 46.9 against 32.7 and sunlight 61.4
    // against 21.9; here (6 rooms) 60.1 against 31.4 and 69.9 against 24.9. Session 18
    // (the ensemble of three): here 61.5 / 69.9 (its sunlight is the first member's),
    // against its first member's 60.1 / 69.9; held out (24 rooms) 50.7 against 46.9.
    // Session 19 (the new semantic student): here coarse 31.1 / 26.3, the ensemble 61.4 /
    // 70.3, its first member 60.0 / 70.3; held out 50.4 against 46.8. Session 21 (the
    // sunlight filter): here the ensemble's sunlight 84.4 against its first member's 70.3.
    assert!(ns > cs + 24.0, "spec: shipped {ns:.1} vs coarse {cs:.1}");
    assert!(
        nl > cl + 40.0,
        "sunlight: shipped {nl:.1} vs coarse {cl:.1}"
    );
    assert!(
        ns > fs + 0.5,
        "spec: the ensemble {ns:.1} vs its first member {fs:.1}"
    );
    assert!(
        nl > fl + 7.0,
        "sunlight: the filtered ensemble {nl:.1} vs its first member {fl:.1} unfiltered"
    );
}

fn run(dir: &Path, name: &str, steps: u64, resume: bool) -> TrainRun {
    TrainRun {
        out_dir: dir.to_path_buf(),
        name: name.into(),
        steps,
        lr: 2e-3,
        // Constant: a run cut at step k of n and one of k steps share their schedule.
        lr_final_frac: 1.0,
        seed: 5,
        checkpoint_every: 3,
        resume,
    }
}

fn params(variant: Variant) -> EffectsTrainParams {
    EffectsTrainParams {
        batch: 2,
        height: 64,
        d_channels: 8,
        d_lr: 1e-3,
        ..EffectsTrainParams::paper(variant)
    }
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

#[test]
fn gan_losses_move_as_the_formulation_expects() {
    let s = samples(100, 3);
    let dir = tempfile::tempdir().expect("tempdir");
    let g = EffectsNet::fresh(vec![8, 16], 16, InputMode::Plain, 1).expect("net");
    let mut t = EffectsTrainer::new(g, params(Variant::Full), 2e-3, 1).expect("trainer");
    let mut log: Vec<StepLosses> = Vec::new();
    train_effects(
        &run(dir.path(), "gan", 40, false),
        &mut t,
        &s,
        &[],
        |_, l, _| log.push(*l),
    )
    .expect("train");
    let ln2 = std::f64::consts::LN_2;
    let d: Vec<f64> = log
        .iter()
        .map(|l| l.d_spec + l.d_sun + l.d_overlap)
        .collect();
    let adv: Vec<f64> = log
        .iter()
        .map(|l| l.adv_spec + l.adv_sun + l.adv_overlap)
        .collect();
    let (d0, d1) = (mean(&d[..5]), mean(&d[d.len() - 10..]));
    let (a0, a1) = (mean(&adv[..5]), mean(&adv[adv.len() - 10..]));
    eprintln!(
        "D loss {d0:.3} -> {d1:.3}, adversarial {a0:.3} -> {a1:.3} (3 ln 2 = {:.3})",
        3.0 * ln2
    );
    // Each discriminator starts at chance and learns to find its mask in the residual.
    assert!((d0 - 3.0 * ln2).abs() < 0.15, "initial D loss {d0:.3}");
    assert!(d1 < d0 - 0.1, "D loss {d0:.3} -> {d1:.3}");
    // As it does, the generator's loss inside the masks (toward "no effect") rises.
    assert!(a1 > a0 + 0.1, "adversarial loss {a0:.3} -> {a1:.3}");
    assert!(dir.path().join("gan.gan.png").is_file());
    assert!(dir.path().join("gan.loss.png").is_file());
}

#[test]
fn a_resumed_run_matches_an_uninterrupted_one() {
    let s = samples(100, 2);
    let dir = tempfile::tempdir().expect("tempdir");
    let weights = |t: &EffectsTrainer| -> Vec<f32> {
        let data = t.g.net.vm.data().lock().expect("varmap");
        let mut names: Vec<&String> = data.keys().collect();
        names.sort();
        names
            .iter()
            .flat_map(|n| {
                data[*n]
                    .flatten_all()
                    .expect("flat")
                    .to_vec1::<f32>()
                    .expect("vec")
            })
            .collect()
    };
    let fresh = || {
        EffectsTrainer::new(
            EffectsNet::fresh(vec![8, 16], 16, InputMode::Plain, 3).expect("net"),
            params(Variant::Supervised),
            2e-3,
            3,
        )
        .expect("trainer")
    };
    let mut a = fresh();
    train_effects(
        &run(dir.path(), "a", 6, false),
        &mut a,
        &s,
        &[],
        |_, _, _| {},
    )
    .expect("a");
    let mut b = fresh();
    train_effects(
        &run(dir.path(), "b", 3, false),
        &mut b,
        &s,
        &[],
        |_, _, _| {},
    )
    .expect("b");
    let mut b2 = fresh();
    let sum = train_effects(
        &run(dir.path(), "b", 6, true),
        &mut b2,
        &s,
        &[],
        |_, _, _| {},
    )
    .expect("b resumed");
    assert_eq!(sum.resumed_from, Some(3));
    let (wa, wb) = (weights(&a), weights(&b2));
    let diff = wa
        .iter()
        .zip(&wb)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0f32, f32::max);
    assert!(diff < 1e-5, "largest weight difference {diff}");
}
