//! `panodecomp train effects` and `panodecomp eval effects`: the lighting-effects network
//! (pano-learn `effects`, `train_effects`) trained the paper's way or one of its
//! variants, and the paper's Table 1 (specular / sunlight mIoU on the floor) on a
//! held-out split, with the contact sheet `docs/effects_sheet.png`.
//!
//! Training samples carry the predicted semantics and coarse masks of the committed HDR
//! and semantic models (cached beside the data folder, `<data>.masks/`), never the
//! renderer's ground truth; the supervised and hybrid variants also read the synthetic
//! ground-truth components.

use super::net_args::SmallNetArgs;
use super::provenance::{
    command_line, data_seeds, load_init_among, manifest_entry, refuse_held_out, Trained,
};
use anyhow::{bail, Context};
use pano_core::{Grid, Image};
use pano_learn::effects::{Effects, EffectsNet, InputMode};
use pano_learn::effects_data::{
    default_cache, real_sample, synthetic_samples, EffectsSample, MaskPredictor,
};
use pano_learn::effects_model::{is_ensemble, shipped_in, EffectsModel};
use pano_learn::eval_effects::{
    floor_stats, iou_curve, per_scene, FloorCase, FloorStats, IouCurve, THRESHOLDS,
};
use pano_learn::manifest;
use pano_learn::reflection::floor_reflection;
use pano_learn::sunlight_filter::SunlightFilter;
use pano_learn::train_effects::{
    train_effects, EffectsTrainParams, EffectsTrainer, StepLosses, Variant,
};
use pano_learn::trainer::TrainRun;
use serde_json::{json, Map, Value};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct TrainEffectsArgs {
    /// Training scene folders (from `panodecomp synth`); never the held-out seed 9001.
    #[arg(long)]
    data: PathBuf,
    /// Use at most this many scenes.
    #[arg(long, default_value_t = 10_000)]
    limit: usize,
    /// Convolution precision (default: bf16 where the CPU has a bf16 path, else fp32).
    #[arg(long)]
    pub precision: Option<pano_nn::precision::Precision>,
    /// Folder of the HDR and semantic models whose predictions make the coarse masks.
    #[arg(long, default_value = "models")]
    models: PathBuf,
    /// Output folder of weights, checkpoints, loss curves and manifest.json.
    #[arg(long, default_value = "models")]
    out: PathBuf,
    /// no_gan, no_overlap, full, supervised or hybrid.
    #[arg(long, default_value = "full")]
    variant: String,
    /// File stem of the weights (default effects_<variant>).
    #[arg(long)]
    name: Option<String>,
    /// Cache of the predicted masks (default <data>.masks).
    #[arg(long)]
    cache: Option<PathBuf>,
    /// Real HDR panoramas used without ground truth by the hybrid variant.
    #[arg(long, default_value = "../shared/data/real")]
    real: PathBuf,
    /// Share of the synthetic scenes whose ground truth the hybrid variant withholds.
    #[arg(long, default_value_t = 0.25)]
    withhold: f64,
    #[command(flatten)]
    net: SmallNetArgs,
    /// Discriminator learning rate (constant).
    #[arg(long, default_value_t = 2e-4)]
    d_lr: f64,
    /// Base channels of the discriminators.
    #[arg(long, default_value_t = 16)]
    d_channels: usize,
    /// Supervised L1: extra weight where a ground-truth component is visible (0 = plain).
    #[arg(long, default_value_t = 0.0)]
    effect_weight: f32,
    /// Supervised variants: weight of the ground-truth mask cross-entropy (0 = none).
    #[arg(long, default_value_t = 0.0)]
    mask_weight: f32,
    /// The cross-entropy's weight on the sunlight alone (default: --mask-weight).
    #[arg(long)]
    sun_mask_weight: Option<f32>,
    /// Supervised variants with --effect-weight: an image whose component covers less
    /// than this share of it has its visible pixels weighted up by share-ref / share (at
    /// most 10x, `train_effects::AREA_BOOST_MAX`; 0 = off).
    #[arg(long, default_value_t = 0.0)]
    area_balance: f32,
    /// Supervised variants: weight of the term that pushes the specular under a small
    /// margin everywhere in the images that have none (carpet, matte concrete; 0 = off).
    #[arg(long, default_value_t = 0.0)]
    spec_absent_weight: f32,
    /// Supervised variants: the same term for the sunlight, in the images without
    /// sunlight (0 = off).
    #[arg(long, default_value_t = 0.0)]
    sun_absent_weight: f32,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Continue from the checkpoint in --out.
    #[arg(long)]
    resume: bool,
    #[arg(long, default_value_t = 50)]
    checkpoint_every: u64,
    /// Start the generator from these weights (fine-tuning; same --channels / --bottleneck)
    /// instead of a fresh network.
    #[arg(long)]
    init: Option<PathBuf>,
    /// The mirrored network: it also reads the panorama flipped upside down (a plain
    /// --init is widened, its new input weights zero).
    #[arg(long)]
    mirror: bool,
    /// The reflecting network: the mirrored one that also reads the floor's mirror image
    /// of the room through the layout of its predicted semantics (implies --mirror; a
    /// narrower --init is widened, its new input weights zero).
    #[arg(long)]
    reflect: bool,
}

fn load_split(
    data: &Path,
    limit: usize,
    pred: &MaskPredictor,
    cache: Option<&PathBuf>,
) -> anyhow::Result<Vec<EffectsSample>> {
    let cache = cache.cloned().unwrap_or_else(|| default_cache(data));
    eprintln!(
        "loading {} (predicted masks cached in {})",
        data.display(),
        cache.display()
    );
    synthetic_samples(data, limit, pred, &cache)
        .with_context(|| format!("loading scenes from {}", data.display()))
}

pub fn train(a: TrainEffectsArgs) -> anyhow::Result<ExitCode> {
    let Some(variant) = Variant::parse(&a.variant) else {
        bail!(
            "unknown variant {:?} (no_gan, no_overlap, full, supervised, hybrid)",
            a.variant
        );
    };
    if a.net.batch == 0 || a.net.height == 0 || !a.net.height.is_multiple_of(8) {
        bail!("--batch must be at least 1 and --height a multiple of 8");
    }
    let pred = MaskPredictor::load(&a.models).with_context(|| {
        format!(
            "loading the HDR and semantic models of {}",
            a.models.display()
        )
    })?;
    let all = load_split(&a.data, a.limit, &pred, a.cache.as_ref())?;
    refuse_held_out(all.iter().map(|s| s.id.as_str()), &a.data)?;
    let seeds = data_seeds(all.iter().map(|s| s.id.as_str()));
    let (mut sup, mut unsup) = (all, Vec::new());
    if variant == Variant::Hybrid {
        let keep = ((sup.len() as f64) * (1.0 - a.withhold)).round().max(1.0) as usize;
        unsup = sup.split_off(keep.min(sup.len()));
        for s in &mut unsup {
            s.gt = None;
        }
        let cache = a.cache.clone().unwrap_or_else(|| default_cache(&a.data));
        if a.real.is_dir() {
            for p in pano_learn::data::real_hdr_paths(&a.real)? {
                unsup.push(
                    real_sample(&p, &pred, &cache)
                        .with_context(|| format!("reading {}", p.display()))?,
                );
            }
        } else {
            eprintln!("{} not found: hybrid without real images", a.real.display());
        }
        eprintln!(
            "hybrid: {} supervised scenes, {} images without ground truth",
            sup.len(),
            unsup.len()
        );
    }
    let name = a
        .name
        .clone()
        .unwrap_or_else(|| format!("effects_{}", variant.name()));
    let params = EffectsTrainParams {
        batch: a.net.batch,
        height: a.net.height,
        d_channels: a.d_channels,
        d_lr: a.d_lr,
        effect_weight: a.effect_weight,
        mask_weight: a.mask_weight,
        sun_mask_weight: a.sun_mask_weight,
        area_balance: a.area_balance,
        spec_absent_weight: a.spec_absent_weight,
        sun_absent_weight: a.sun_absent_weight,
        ..EffectsTrainParams::paper(variant)
    };
    let mode = if a.reflect {
        InputMode::Reflected
    } else if a.mirror {
        InputMode::Mirrored
    } else {
        InputMode::Plain
    };
    let (g, init_sha) = match &a.init {
        None => (
            EffectsNet::fresh(a.net.channels.clone(), a.net.bottleneck, mode, a.seed)?,
            None,
        ),
        Some(p) => {
            let (c, b) = (&a.net.channels, a.net.bottleneck);
            let spec = |m| pano_learn::net::NetSpec::effects(c.clone(), b, m);
            let specs = [InputMode::Plain, InputMode::Mirrored, InputMode::Reflected].map(spec);
            let (net, sha) = load_init_among(p, &specs)?;
            let g = EffectsNet::new(net)?;
            match g.mode().cmp(&mode) {
                std::cmp::Ordering::Less => (g.widened_to(mode)?, Some(sha)),
                std::cmp::Ordering::Greater => bail!(
                    "--init {} reads {:?} inputs: pass --mirror or --reflect to match",
                    p.display(),
                    g.mode()
                ),
                std::cmp::Ordering::Equal => (g, Some(sha)),
            }
        }
    };
    let mut trainer = EffectsTrainer::new(g, params.clone(), a.net.lr, a.seed)?;
    let run = TrainRun {
        out_dir: a.out.clone(),
        name: name.clone(),
        steps: a.net.steps,
        lr: a.net.lr,
        lr_final_frac: 0.05,
        seed: a.seed,
        checkpoint_every: a.checkpoint_every,
        resume: a.resume,
    };
    let s = train_effects(
        &run,
        &mut trainer,
        &sup,
        &unsup,
        |step, l: &StepLosses, t| {
            if step.is_multiple_of(10) || step == a.net.steps {
                eprintln!("{name} step {step:>5}/{} {l} {t:.0} s", a.net.steps);
            }
        },
    )?;
    let weights = run.weights_path();
    let mut f = manifest_entry(&Trained {
        weights: &weights,
        seeds,
        scenes: sup.len(),
        height: a.net.height,
        steps: s.steps,
        wall_time_s: s.wall_time_s,
    })?;
    let sha = f["sha256"].as_str().unwrap_or("?").to_string();
    f.insert("variant".into(), json!(variant.name()));
    f.insert("initialised_from".into(), json!(init_sha));
    f.insert("unlabelled_images".into(), json!(unsup.len()));
    f.insert("first_loss".into(), json!(s.first.generator));
    f.insert("final_loss".into(), json!(s.last.generator));
    f.insert("first_losses".into(), serde_json::to_value(s.first)?);
    f.insert("final_losses".into(), serde_json::to_value(s.last)?);
    f.insert("resumed_from".into(), json!(s.resumed_from));
    f.insert("params".into(), json!(trainer.g.net.num_params()));
    f.insert(
        "discriminator_params".into(),
        json!(trainer.ds.iter().map(|d| d.num_params()).sum::<usize>()),
    );
    f.insert("train_params".into(), serde_json::to_value(&params)?);
    f.insert("spec".into(), serde_json::to_value(&trainer.g.net.spec)?);
    f.insert(
        "masks_from".into(),
        json!(format!(
            "predicted: {}/hdr.safetensors + semantic_student.safetensors",
            a.models.display()
        )),
    );
    manifest::update(&a.out.join("manifest.json"), &name, f)?;
    eprintln!(
        "{name}: {} steps in {:.0} s, G loss {:.4} -> {:.4}, weights {} (sha256 {sha})",
        s.steps,
        s.wall_time_s,
        s.first.generator,
        s.last.generator,
        weights.display()
    );
    Ok(ExitCode::SUCCESS)
}

#[derive(clap::Args)]
pub struct EvalEffectsArgs {
    /// Held-out scene folders (`panodecomp synth --seed 9001 --size 256x512`).
    #[arg(long)]
    data: PathBuf,
    /// Development scene folders (another seed): each method's threshold is also chosen
    /// there and reported on --data.
    #[arg(long)]
    dev: Option<PathBuf>,
    #[arg(long, default_value_t = 10_000)]
    limit: usize,
    /// Folder of the models (effects_*.safetensors, effects.safetensors, the shipped
    /// ensemble effects.ensemble.json, and the HDR and semantic models for the coarse masks).
    #[arg(long, default_value = "models")]
    models: PathBuf,
    /// Working height of the effects network (default: the input's height).
    #[arg(long)]
    height: Option<usize>,
    /// Store each model's figures in <models>/manifest.json.
    #[arg(long)]
    update_manifest: bool,
    /// Also write the report as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Write the contact sheet (held-out scenes + real panoramas) here.
    #[arg(long)]
    sheet: Option<PathBuf>,
    /// Real HDR panoramas for the sheet.
    #[arg(long, default_value = "../shared/data/real")]
    real: PathBuf,
}

/// One row of Table 1.
struct Row {
    label: &'static str,
    /// Model file stem, or `None` for the coarse masks.
    stem: Option<&'static str>,
    /// The paper's figures on real ZInD (spec, sunlight), where it has the row.
    paper: Option<(f64, f64)>,
}

const fn row(label: &'static str, stem: Option<&'static str>, paper: Option<(f64, f64)>) -> Row {
    Row { label, stem, paper }
}

/// The rows of Table 1: label, model file stem, the paper's figures. A model whose ensemble
/// file names a sunlight filter also gets a row without it, just before its own.
#[rustfmt::skip]
const ROWS: [Row; 15] = [
    row("coarse masks", None, Some((6.7, 3.0))),
    row("no GAN (masks as labels)", Some("effects_no_gan"), Some((8.7, 19.9))),
    row("GAN, no overlap D", Some("effects_no_overlap"), Some((34.6, 30.0))),
    row("full GAN (paper)", Some("effects_full"), Some((38.9, 47.2))),
    row("supervised", Some("effects_supervised"), None),
    row("supervised, effect-weighted", Some("effects_supervised_w"), None),
    row("hybrid", Some("effects_hybrid"), None),
    row("supervised, mirror + mask", Some("effects_supervised_mm"), None),
    row("... mask weight 1", Some("effects_supervised_mmk"), None),
    row("... wider, 320 rooms", Some("effects_supervised_mmw"), None),
    row("... 640 rooms, area balance", Some("effects_supervised_c2b"), None),
    row("... + specular mask weight 1", Some("effects_supervised_c2s"), None),
    row("reflecting, specular weight 3", Some("effects_supervised_r2"), None),
    row("shipped network (effects)", Some("effects"), None),
    row("shipped ensemble (effects.ensemble)", Some("effects.ensemble"), None),
];

/// The model file of a row's stem: `STEM.json` where that names an ensemble
/// ([`is_ensemble`]: the stem ends in `.ensemble`), else `STEM.safetensors`.
fn row_model(dir: &Path, stem: &str) -> PathBuf {
    let ensemble = dir.join(format!("{stem}.json"));
    if is_ensemble(&ensemble) {
        ensemble
    } else {
        dir.join(format!("{stem}.safetensors"))
    }
}

/// Score maps (spec, sunlight) of one scene under one method.
fn scores(
    s: &EffectsSample,
    net: Option<&EffectsModel>,
    h: Option<usize>,
) -> anyhow::Result<(Grid<f32>, Grid<f32>)> {
    Ok(match net {
        None => (
            s.coarse_spec.map(|&v| f32::from(u8::from(v))),
            s.coarse_sun.map(|&v| f32::from(u8::from(v))),
        ),
        Some(n) => {
            let e = n.predict_at(&s.rgb, n.layout_for(&s.semantic).as_ref(), h)?;
            (e.spec.luminance(), e.sunlight.luminance())
        }
    })
}

/// A method's floor IoU curves on a split, with each scene's IoU at the best threshold.
struct Curves {
    spec: IouCurve,
    sun: IouCurve,
    /// `(scene id, spec IoU %, sunlight IoU %, spec floor stats)` at each curve's best
    /// threshold.
    scenes: Vec<(String, Option<f64>, Option<f64>, FloorStats)>,
}

/// Score maps `(spec, sunlight)` of each scene.
type Maps = Vec<(Grid<f32>, Grid<f32>)>;

fn score_maps(
    samples: &[EffectsSample],
    net: Option<&EffectsModel>,
    h: Option<usize>,
) -> anyhow::Result<Maps> {
    samples.iter().map(|s| scores(s, net, h)).collect()
}

fn curves(samples: &[EffectsSample], maps: &Maps) -> anyhow::Result<Curves> {
    let mut cs = Vec::new();
    let mut cl = Vec::new();
    for (s, (ms, ml)) in samples.iter().zip(maps) {
        let (Some((gs, gl)), Some(sem)) = (s.gt_masks.as_ref(), s.gt_semantic.as_ref()) else {
            bail!("scene {} has no ground truth", s.id);
        };
        cs.push(FloorCase {
            score: ms,
            truth: gs,
            gt_semantic: sem,
        });
        cl.push(FloorCase {
            score: ml,
            truth: gl,
            gt_semantic: sem,
        });
    }
    let (spec, sun) = (iou_curve(&cs, &THRESHOLDS), iou_curve(&cl, &THRESHOLDS));
    let ps = per_scene(&cs, spec.best().0);
    let pl = per_scene(&cl, sun.best().0);
    let scenes = samples
        .iter()
        .zip(ps.into_iter().zip(pl))
        .zip(&cs)
        .map(|((s, (a, b)), c)| (s.id.clone(), a, b, floor_stats(c, spec.best().0)))
        .collect();
    Ok(Curves { spec, sun, scenes })
}

/// One row of Table 1: what it is, and its score maps on the test and dev splits.
struct Scored<'a> {
    label: &'a str,
    stem: Option<&'a str>,
    paper: Option<(f64, f64)>,
    filter: Option<SunlightFilter>,
    test: Maps,
    dev: Option<Maps>,
}

/// Prints a row, records it in the manifest if asked (a row with a model stem), and
/// returns it as JSON.
fn report(
    a: &EvalEffectsArgs,
    test: &[EffectsSample],
    dev: Option<&[EffectsSample]>,
    r: &Scored<'_>,
    update_manifest: bool,
) -> anyhow::Result<Value> {
    let Curves {
        spec: cs,
        sun: cl,
        scenes,
    } = curves(test, &r.test)?;
    let ((ts, bs), (tl, bl)) = (cs.best(), cl.best());
    let at_dev = match (dev, &r.dev) {
        (Some(d), Some(m)) => {
            let c = curves(d, m)?;
            Some((cs.at(c.spec.best().0), cl.at(c.sun.best().0)))
        }
        _ => None,
    };
    let fmt = |v: Option<f64>| v.map(|x| format!("{x:.1}")).unwrap_or_else(|| "-".into());
    let threshold = |t: f32| {
        if r.stem.is_some() {
            format!("{t}")
        } else {
            "-".into()
        }
    };
    println!(
        "{:<36} {:>7.1} {:>6} {:>7.1} {:>6} | {:>9} {:>9} | {:>11}",
        r.label,
        bs,
        threshold(ts),
        bl,
        threshold(tl),
        fmt(at_dev.map(|x| x.0)),
        fmt(at_dev.map(|x| x.1)),
        r.paper
            .map(|(s, l)| format!("{s} / {l}"))
            .unwrap_or_else(|| "-".into())
    );
    if let (true, Some(st)) = (update_manifest, r.stem) {
        let mut f = Map::new();
        f.insert(
            "heldout_table1".into(),
            json!({
                "data": a.data.display().to_string(),
                "scenes": test.len(),
                "spec_floor_miou": (bs * 10.0).round() / 10.0,
                "spec_threshold": ts,
                "sun_floor_miou": (bl * 10.0).round() / 10.0,
                "sun_threshold": tl,
                "spec_at_dev_threshold": at_dev.map(|x| (x.0 * 10.0).round() / 10.0),
                "sun_at_dev_threshold": at_dev.map(|x| (x.1 * 10.0).round() / 10.0),
                "command": command_line(),
            }),
        );
        manifest::update(&a.models.join("manifest.json"), st, f)?;
    }
    Ok(json!({
        "method": r.label,
        "model": r.stem,
        "sunlight_filter": r.filter,
        "spec_miou": bs, "spec_threshold": ts,
        "sun_miou": bl, "sun_threshold": tl,
        "spec_miou_at_dev_threshold": at_dev.map(|x| x.0),
        "sun_miou_at_dev_threshold": at_dev.map(|x| x.1),
        "spec_curve": cs, "sun_curve": cl,
        "per_scene": scenes
            .iter()
            .map(|(id, a, b, st)| {
                json!({"scene": id, "spec_iou": a, "sun_iou": b, "spec_floor": st})
            })
            .collect::<Vec<_>>(),
    }))
}

pub fn eval(a: EvalEffectsArgs) -> anyhow::Result<ExitCode> {
    let pred = MaskPredictor::load(&a.models)?;
    let test = load_split(&a.data, a.limit, &pred, None)?;
    let dev = match &a.dev {
        Some(d) => Some(load_split(d, a.limit, &pred, None)?),
        None => None,
    };
    let mut rows = Vec::new();
    println!(
        "Table 1 on {} ({} scenes): floor mIoU % at each method's best threshold (paper: real ZInD)",
        a.data.display(),
        test.len()
    );
    println!(
        "{:<36} {:>7} {:>6} {:>7} {:>6} | {:>9} {:>9} | {:>11}",
        "method", "spec", "t", "sun", "t", "spec@dev", "sun@dev", "paper s/l"
    );
    for Row { label, stem, paper } in ROWS.iter() {
        let net = match stem {
            None => None,
            Some(st) => {
                let p = row_model(&a.models, st);
                if !p.is_file() {
                    eprintln!("{} not found: row skipped", p.display());
                    continue;
                }
                Some(
                    EffectsModel::load(&p, pano_nn::precision::default_precision())
                        .with_context(|| format!("loading {}", p.display()))?,
                )
            }
        };
        // An ensemble's sunlight filter is applied to the networks' maps here, so that its
        // row and the row without it share one forward pass.
        let filter = net.as_ref().and_then(EffectsModel::sunlight_filter);
        let raw = net.map(|n| n.with_sunlight_filter(None));
        let test_maps = score_maps(&test, raw.as_ref(), a.height)?;
        let dev_maps = match &dev {
            Some(d) => Some(score_maps(d, raw.as_ref(), a.height)?),
            None => None,
        };
        let scored = |label, filter: Option<SunlightFilter>| {
            let apply = |maps: &Maps| -> Maps {
                let mut m = maps.clone();
                if let Some(f) = &filter {
                    m.iter_mut().for_each(|(_, sun)| f.apply_to_luminance(sun));
                }
                m
            };
            Scored {
                label,
                stem: *stem,
                paper: *paper,
                filter,
                test: apply(&test_maps),
                dev: dev_maps.as_ref().map(apply),
            }
        };
        if filter.is_some() {
            let r = scored("... its sunlight unfiltered", None);
            rows.push(report(&a, &test, dev.as_deref(), &r, false)?);
        }
        let r = scored(label, filter);
        rows.push(report(&a, &test, dev.as_deref(), &r, a.update_manifest)?);
    }
    if let Some(j) = &a.json {
        std::fs::write(j, serde_json::to_string_pretty(&Value::Array(rows))?)
            .with_context(|| format!("writing {}", j.display()))?;
    }
    if let Some(sheet) = &a.sheet {
        let p = shipped_in(&a.models);
        let net = EffectsModel::load(&p, pano_nn::precision::default_precision())
            .with_context(|| format!("loading {}", p.display()))?;
        let cache = default_cache(&a.data);
        let mut real = Vec::new();
        if a.real.is_dir() {
            for path in pano_learn::data::real_hdr_paths(&a.real)? {
                real.push(real_sample(&path, &pred, &cache)?);
            }
        }
        let img = effects_sheet(&net, &test[..test.len().min(4)], &real, a.height)?;
        pano_core::io::write_png8(sheet, &img)
            .with_context(|| format!("writing {}", sheet.display()))?;
        eprintln!("wrote {}", sheet.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// Components are dim: the sheet shows them at this gain.
const SHEET_GAIN: f32 = 2.0;

/// input | predicted spec | predicted sunlight | gt spec | gt sunlight (x2), one row per
/// scene, and for a reflecting network the floor's mirror image it read; the real
/// panoramas have no ground truth (black panels).
pub fn effects_sheet(
    net: &EffectsModel,
    synthetic: &[EffectsSample],
    real: &[EffectsSample],
    h: Option<usize>,
) -> anyhow::Result<Image> {
    use pano_synth::sheet::{panel, tile};
    let ph = 128;
    let gain = |i: &Image| i.map(|v| (v * SHEET_GAIN).min(1.0));
    let reflects = net.mode() == InputMode::Reflected;
    let black = Image::new(ph, 2 * ph, 3);
    let mut panels = Vec::new();
    for s in synthetic.iter().chain(real) {
        let layout = net.layout_for(&s.semantic);
        let e: Effects = net.predict_at(&s.rgb, layout.as_ref(), h)?;
        panels.push(panel(&s.rgb, ph, &s.id));
        if reflects {
            match &layout {
                Some(l) => panels.push(panel(
                    &floor_reflection(&s.rgb, l),
                    ph,
                    "floor mirror image",
                )),
                None => panels.push(panel(&black, ph, "no layout")),
            }
        }
        panels.push(panel(&gain(&e.spec), ph, "pred spec x2"));
        panels.push(panel(&gain(&e.sunlight), ph, "pred sunlight x2"));
        match &s.gt {
            Some(g) => {
                panels.push(panel(&gain(&g.spec), ph, "gt spec x2"));
                panels.push(panel(&gain(&g.sunlight), ph, "gt sunlight x2"));
            }
            None => {
                panels.push(panel(&black, ph, "no ground truth"));
                panels.push(panel(&black, ph, "no ground truth"));
            }
        }
    }
    Ok(tile(&panels, if reflects { 6 } else { 5 }))
}
