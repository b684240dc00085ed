//! `panodecomp train semantic|hdr`: trains the learned stages (pano-learn) on synthetic
//! scene folders written by `panodecomp synth` (and, for HDR, the real HDR panoramas),
//! seeded and resumable (`--resume`), with the loss per step in `<out>/<name>.loss.csv`
//! and its plot `<name>.loss.png`; records the weights' sha256, the exact command, data
//! seed, steps and wall time in `<out>/manifest.json`.
//! `panodecomp eval`: IoU / mIoU of student, teacher-on-panorama and 14-view voting, HDR
//! log-RMSE and lamp-mask IoU on the held-out split; `--update-manifest` stores them.

use super::provenance::{data_seeds, load_init, record_trained, refuse_held_out, Trained};
use anyhow::{bail, Context};
use pano_core::semantic::NAMES;
use pano_learn::data::{load_scenes, read_real_hdr, real_hdr_paths};
use pano_learn::eval::{evaluate_with, format_confusion, format_iou, EvalModels, EvalReport};
use pano_learn::hdr::{hdr_loss, synthetic_pairs, HdrEstimator, HdrParams};
use pano_learn::net::{sha256_file, Net, NetSpec};
use pano_learn::postprocess::PostParams;
use pano_learn::real_labels::load_real_set;
use pano_learn::segment::Segmenter;
use pano_learn::train_semantic::{
    class_weights, student_loss, teacher_loss, StudentParams, TeacherParams,
};
use pano_learn::trainer::{train as run_training, Progress, TrainRun, TrainSummary};
use pano_learn::{data::Scene, manifest};
use pano_nn::precision::{self, Precision};
use serde_json::{json, Map, Value};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct TrainArgs {
    #[command(subcommand)]
    what: TrainWhat,
}

#[derive(clap::Subcommand)]
enum TrainWhat {
    /// Semantic segmentation: teacher on perspective crops, then the student on panoramas.
    Semantic(SemanticArgs),
    /// HDR estimation (log-space residue U-Net).
    Hdr(HdrArgs),
    /// Specular removal (diffuse U-Net): the paper's objective, supervised or hybrid.
    Diffuse(super::train_removal::DiffuseArgs),
    /// Sunlight removal (semantic-aware inpainting U-Net).
    Ambient(super::train_removal::AmbientArgs),
    /// Lighting effects (specular + direct sunlight), the paper's GAN or a variant.
    Effects(super::effects::TrainEffectsArgs),
}

#[derive(clap::Args, Clone)]
struct CommonArgs {
    /// Training scene folders (from `panodecomp synth`); never the held-out seed 9001.
    #[arg(long)]
    data: PathBuf,
    /// Use at most this many scenes.
    #[arg(long, default_value_t = 10_000)]
    limit: usize,
    /// Output folder of weights, checkpoints, loss curves and manifest.json.
    #[arg(long, default_value = "models")]
    out: PathBuf,
    /// Seed of initialisation and data sampling.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Continue from the checkpoints in --out.
    #[arg(long)]
    resume: bool,
    /// Checkpoint every N steps.
    #[arg(long, default_value_t = 50)]
    checkpoint_every: u64,
    /// Learning rate (cosine decay to 5%).
    #[arg(long, default_value_t = 2e-3)]
    lr: f64,
    /// U-Net channels per level, e.g. 16,32,64,96.
    #[arg(long, value_delimiter = ',', default_value = "16,32,64,96")]
    channels: Vec<usize>,
    #[arg(long, default_value_t = 96)]
    bottleneck: usize,
    /// Convolution precision: bf16 (bf16 inputs and weights, fp32 accumulation, fp32
    /// master weights and Adam) or fp32. Default: bf16 where the CPU has a bf16 path.
    #[arg(long)]
    precision: Option<Precision>,
    /// Start from these weights instead of a random initialisation (fine-tuning; the
    /// architecture must match --channels / --bottleneck): the teacher (phases teacher and
    /// both), the HDR network, or, with `--phase student`, the student (which otherwise
    /// starts from the teacher).
    #[arg(long)]
    init: Option<PathBuf>,
}

/// A new network of `spec`, or the `--init` weights (which must have that architecture),
/// with the sha256 of the weights started from.
fn initial_net(c: &CommonArgs, spec: NetSpec) -> anyhow::Result<(Net, Option<String>)> {
    match &c.init {
        None => Ok((Net::new(spec, c.seed)?, None)),
        Some(p) => load_init(p, &spec).map(|(n, sha)| (n, Some(sha))),
    }
}

#[derive(clap::Args)]
struct SemanticArgs {
    #[command(flatten)]
    common: CommonArgs,
    /// teacher, student or both.
    #[arg(long, default_value = "both")]
    phase: String,
    #[arg(long, default_value_t = 600)]
    teacher_steps: u64,
    #[arg(long, default_value_t = 300)]
    student_steps: u64,
    /// Teacher crops per step and crop side.
    #[arg(long, default_value_t = 8)]
    crop_batch: usize,
    #[arg(long, default_value_t = 64)]
    crop: usize,
    /// Student panoramas per step and perspective views per panorama.
    #[arg(long, default_value_t = 2)]
    pano_batch: usize,
    #[arg(long, default_value_t = 2)]
    views: usize,
    #[arg(long, default_value_t = 1.0)]
    w_trans: f32,
    #[arg(long, default_value_t = 1.0)]
    w_reg: f32,
    /// Student: weight of a supervised cross-entropy on the ground-truth panorama labels
    /// (synthetic scenes only; 0 is the paper's unlabelled student).
    #[arg(long, default_value_t = 0.0)]
    w_sup: f32,
    /// Re-texture the floor, walls and ceiling of the training panoramas at random
    /// (`pano_learn::retexture`; synthetic scenes only): the teacher's crops, and the
    /// student's input (the teacher's pseudo-labels for the student come from the
    /// untouched panorama).
    #[arg(long)]
    retexture: bool,
}

#[derive(clap::Args)]
struct HdrArgs {
    #[command(flatten)]
    common: CommonArgs,
    /// Folder of real HDR panoramas (crops, rotations and re-exposures are trained on).
    #[arg(long, default_value = "../shared/data/real")]
    real: PathBuf,
    #[arg(long, default_value_t = 400)]
    steps: u64,
    #[arg(long, default_value_t = 4)]
    batch: usize,
    /// Training height (width = 2 x height).
    #[arg(long, default_value_t = 128)]
    height: usize,
    #[arg(long, default_value_t = 0.3)]
    real_fraction: f64,
    #[arg(long, default_value_t = 4.0)]
    saturated_weight: f32,
}

fn load_training(c: &CommonArgs, with_hdr: bool) -> anyhow::Result<Vec<Scene>> {
    let scenes = load_scenes(&c.data, c.limit, with_hdr)
        .with_context(|| format!("loading training scenes from {}", c.data.display()))?;
    refuse_held_out(scenes.iter().map(|s| s.id.as_str()), &c.data)?;
    Ok(scenes)
}

pub(crate) fn printer(name: &'static str) -> impl FnMut(&Progress) {
    move |p: &Progress| {
        if p.step.is_multiple_of(10) || p.step == p.steps {
            eprintln!(
                "{name} step {:>5}/{} loss {:.4} lr {:.2e} {:.0} s",
                p.step, p.steps, p.loss, p.lr, p.elapsed_s
            );
        }
    }
}

fn record(
    out: &Path,
    name: &str,
    s: &TrainSummary,
    scenes: &[Scene],
    net: &Net,
    extra: Map<String, Value>,
) -> anyhow::Result<()> {
    let data = Trained {
        weights: &s.weights,
        seeds: data_seeds(scenes.iter().map(|s| s.id.as_str())),
        scenes: scenes.len(),
        height: scenes.first().map(|s| s.rgb.height).unwrap_or(0),
        steps: s.steps,
        wall_time_s: s.wall_time_s,
    };
    record_trained(out, name, s, data, net, extra)
}

fn run_for(c: &CommonArgs, name: &str, steps: u64, lr: f64) -> TrainRun {
    TrainRun {
        out_dir: c.out.clone(),
        name: name.into(),
        steps,
        lr,
        lr_final_frac: 0.05,
        seed: c.seed,
        checkpoint_every: c.checkpoint_every,
        resume: c.resume,
    }
}

/// `panodecomp train ...`.
pub fn train(args: TrainArgs) -> anyhow::Result<ExitCode> {
    let chosen = match &args.what {
        TrainWhat::Semantic(a) => a.common.precision,
        TrainWhat::Hdr(a) => a.common.precision,
        TrainWhat::Effects(a) => a.precision,
        TrainWhat::Diffuse(_) | TrainWhat::Ambient(_) => None,
    };
    // Every network created from here on (Net::new / Net::load) trains at this precision.
    precision::set_default(chosen.unwrap_or_else(Precision::best));
    match args.what {
        TrainWhat::Semantic(a) => train_semantic(a),
        TrainWhat::Hdr(a) => train_hdr(a),
        TrainWhat::Diffuse(a) => super::train_removal::train_diffuse(a),
        TrainWhat::Ambient(a) => super::train_removal::train_ambient(a),
        TrainWhat::Effects(a) => super::effects::train(a),
    }
}

fn train_semantic(a: SemanticArgs) -> anyhow::Result<ExitCode> {
    let retexture = a
        .retexture
        .then(pano_learn::retexture::RetextureParams::default);
    let c = &a.common;
    if !["teacher", "student", "both"].contains(&a.phase.as_str()) {
        bail!("--phase must be teacher, student or both (got {})", a.phase);
    }
    let scenes = load_training(c, false)?;
    eprintln!(
        "{} training scenes of {}x{}",
        scenes.len(),
        scenes[0].rgb.height,
        scenes[0].rgb.width
    );
    let spec = NetSpec::segmentation(c.channels.clone(), c.bottleneck);
    let teacher_path = c.out.join("semantic_teacher.safetensors");
    if a.phase != "student" {
        let tp = TeacherParams {
            batch: a.crop_batch,
            crop: a.crop,
            class_weights: class_weights(&scenes),
            retexture,
        };
        let (mut net, init) = initial_net(c, spec.clone())?;
        let run = run_for(c, "semantic_teacher", a.teacher_steps, c.lr);
        let s = run_training(
            &run,
            &mut net,
            |n, _, rng| teacher_loss(n, &scenes, &tp, rng),
            printer("teacher"),
        )?;
        let mut extra = Map::new();
        extra.insert("teacher_params".into(), serde_json::to_value(&tp)?);
        extra.insert("initialised_from".into(), json!(init));
        record(&c.out, "semantic_teacher", &s, &scenes, &net, extra)?;
    }
    if a.phase != "teacher" {
        let teacher = Net::load(&teacher_path)
            .with_context(|| format!("loading the teacher {}", teacher_path.display()))?;
        // The student starts from the teacher's weights, or, in the student phase alone,
        // from `--init` (continuing an earlier student).
        let (mut student, start_sha) = match (&c.init, a.phase.as_str()) {
            (Some(p), "student") => load_init(p, &spec)?,
            _ => (Net::load(&teacher_path)?, sha256_file(&teacher_path)?),
        };
        let sp = StudentParams {
            batch: a.pano_batch,
            views: a.views,
            crop: a.crop,
            w_trans: a.w_trans,
            w_reg: a.w_reg,
            w_sup: a.w_sup,
            class_weights: class_weights(&scenes),
            retexture,
        };
        let run = run_for(c, "semantic_student", a.student_steps, c.lr * 0.5);
        let s = run_training(
            &run,
            &mut student,
            |n, _, rng| student_loss(n, &teacher, &scenes, &sp, rng),
            printer("student"),
        )?;
        let mut extra = Map::new();
        extra.insert("student_params".into(), serde_json::to_value(&sp)?);
        extra.insert("initialised_from".into(), json!(start_sha));
        extra.insert("teacher".into(), json!(sha256_file(&teacher_path)?));
        record(&c.out, "semantic_student", &s, &scenes, &student, extra)?;
    }
    Ok(ExitCode::SUCCESS)
}

fn train_hdr(a: HdrArgs) -> anyhow::Result<ExitCode> {
    let c = &a.common;
    let scenes = load_training(c, true)?;
    let pairs = synthetic_pairs(&scenes, a.height)?;
    let real: Vec<_> = match real_hdr_paths(&a.real) {
        Ok(paths) => paths
            .iter()
            .map(|p| read_real_hdr(p).with_context(|| format!("reading {}", p.display())))
            .collect::<anyhow::Result<_>>()?,
        Err(e) => {
            eprintln!("no real HDRs ({e}); training on synthetic pairs only");
            Vec::new()
        }
    };
    eprintln!("{} synthetic pairs, {} real HDRs", pairs.len(), real.len());
    let p = HdrParams {
        batch: a.batch,
        height: a.height,
        real_fraction: a.real_fraction,
        saturated_weight: a.saturated_weight,
    };
    let (mut net, init) = initial_net(c, NetSpec::hdr(c.channels.clone(), c.bottleneck))?;
    let run = run_for(c, "hdr", a.steps, c.lr);
    let s = run_training(
        &run,
        &mut net,
        |n, _, rng| hdr_loss(n, &pairs, &real, &p, rng),
        printer("hdr"),
    )?;
    let mut extra = Map::new();
    extra.insert("hdr_params".into(), serde_json::to_value(&p)?);
    extra.insert("real_hdrs".into(), json!(real.len()));
    extra.insert("initialised_from".into(), json!(init));
    record(&c.out, "hdr", &s, &scenes, &net, extra)?;
    Ok(ExitCode::SUCCESS)
}

#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct EvalArgs {
    #[command(subcommand)]
    what: Option<EvalWhat>,
    /// Held-out scene folders (`panodecomp synth --seed 9001 --size 256x512`); required
    /// unless a subcommand is given.
    #[arg(long)]
    data: Option<PathBuf>,
    #[arg(long, default_value_t = 10_000)]
    limit: usize,
    /// Folder of the weights (semantic_student, semantic_teacher, hdr .safetensors).
    #[arg(long, default_value = "models")]
    models: PathBuf,
    /// Skip the 14-view voting baseline (the slowest part).
    #[arg(long)]
    no_voting: bool,
    /// Store the metrics in <models>/manifest.json.
    #[arg(long)]
    update_manifest: bool,
    /// Also write the report as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Hand labels of the real development set (`*.json`, see pano_learn::real_labels);
    /// skipped when absent.
    #[arg(long, default_value = "data/real_labels")]
    real_labels: PathBuf,
    /// Folders searched for the labelled real panoramas.
    #[arg(long, default_value = "../shared/data/real")]
    real_images: Vec<PathBuf>,
    /// Also print the student + post-processing confusion matrix of each split.
    #[arg(long)]
    confusion: bool,
    /// Post-processing: lamp pixels need an estimated HDR luminance above this (default:
    /// the `semantic` stage's).
    #[arg(long)]
    lamp_hdr_threshold: Option<f32>,
}

#[derive(clap::Subcommand)]
enum EvalWhat {
    /// The lighting-effects networks: the paper's Table 1 (floor mIoU of spec / sunlight).
    Effects(super::effects::EvalEffectsArgs),
    /// Staging applications against re-rendered synthetic ground truth (PSNR, SSIM).
    Staging(super::staging::EvalStagingArgs),
    #[command(flatten)]
    Removal(super::removal_eval::RemovalEvalWhat),
}

fn optional_net(p: PathBuf) -> anyhow::Result<Option<Net>> {
    if p.is_file() {
        Ok(Some(
            Net::load(&p).with_context(|| format!("loading {}", p.display()))?,
        ))
    } else {
        eprintln!("{} not found: skipped", p.display());
        Ok(None)
    }
}

/// Prints one evaluation's tables.
fn print_report(title: &str, r: &EvalReport, confusion: bool) {
    println!(
        "{title}: {} panoramas of {}x{} ({:.0} s)",
        r.scenes, r.size.0, r.size.1, r.seconds
    );
    let mut head = format!("{:<22}", "IoU %");
    for n in NAMES {
        head.push_str(&format!(" {n:>6}"));
    }
    println!("{head}");
    for (name, rep) in [
        ("student", &r.student),
        ("student + post", &r.student_post),
        ("teacher on panorama", &r.teacher_pano),
        ("14-view voting", &r.voting),
        ("14-view voting + post", &r.voting_post),
    ] {
        if let Some(rep) = rep {
            println!("{}", format_iou(name, rep));
        }
    }
    if let (true, Some(rep)) = (confusion, &r.student_post) {
        println!("student + post, confusion:\n{}", format_confusion(rep));
    }
    if let Some(h) = &r.hdr {
        println!(
            "HDR log-RMSE {:.4} (LDR as HDR: {:.4}); saturated pixels {:.4} (LDR: {:.4})",
            h.log_rmse, h.log_rmse_ldr, h.log_rmse_saturated, h.log_rmse_ldr_saturated
        );
        let f = |v: Option<f64>| {
            v.map(|v| format!("{:.1}%", 100.0 * v))
                .unwrap_or("-".into())
        };
        println!(
            "lamp IoU: student {}, student refined by the HDR lamp rule {}, the HDR rule alone {}",
            f(h.lamp_iou_student),
            f(h.lamp_iou_refined),
            f(h.lamp_iou_hdr_only)
        );
    }
    if let (Some(e), Some(c)) = (r.layout_wall_distance_error, r.layout_ceiling_error) {
        println!(
            "layout from student semantics: median relative wall-distance error {:.1}%, ceiling height error {:.1}%",
            100.0 * e,
            100.0 * c
        );
    }
}

/// Writes the measures of one split into the manifest entries under `key`.
fn record_eval(mp: &Path, key: &str, split: Value, r: &EvalReport) -> anyhow::Result<()> {
    let eval_of = |rep: &Option<pano_learn::metrics::IouReport>| {
        rep.as_ref().map(serde_json::to_value).transpose()
    };
    if r.student.is_some() {
        let mut f = Map::new();
        f.insert(key.into(), json!({"split": split, "student": eval_of(&r.student)?, "student_post": eval_of(&r.student_post)?,
            "layout_wall_distance_error": r.layout_wall_distance_error, "layout_ceiling_error": r.layout_ceiling_error}));
        manifest::update(mp, "semantic_student", f)?;
    }
    if r.teacher_pano.is_some() {
        let mut f = Map::new();
        f.insert(key.into(), json!({"split": split, "teacher_on_panorama": eval_of(&r.teacher_pano)?, "voting_14_views": eval_of(&r.voting)?,
            "voting_14_views_post": eval_of(&r.voting_post)?}));
        manifest::update(mp, "semantic_teacher", f)?;
    }
    if let Some(h) = &r.hdr {
        let mut f = Map::new();
        f.insert(key.into(), json!({"split": split, "hdr": h}));
        manifest::update(mp, "hdr", f)?;
    }
    Ok(())
}

/// `panodecomp eval`.
pub fn eval(a: EvalArgs) -> anyhow::Result<ExitCode> {
    match a.what {
        Some(EvalWhat::Effects(e)) => return super::effects::eval(e),
        Some(EvalWhat::Removal(w)) => return super::removal_eval::eval(w),
        Some(EvalWhat::Staging(s)) => return super::staging::eval(s),
        None => {}
    }
    let Some(data) = a.data.clone() else {
        bail!("--data is required (held-out scene folders)");
    };
    let scenes = load_scenes(&data, a.limit, true)
        .with_context(|| format!("loading held-out scenes from {}", data.display()))?;
    let m = EvalModels {
        student: optional_net(a.models.join("semantic_student.safetensors"))?
            .map(Segmenter::new)
            .transpose()?,
        teacher: optional_net(a.models.join("semantic_teacher.safetensors"))?
            .map(Segmenter::new)
            .transpose()?,
        hdr: optional_net(a.models.join("hdr.safetensors"))?
            .map(HdrEstimator::new)
            .transpose()?,
    };
    let post = PostParams {
        lamp_hdr_threshold: a
            .lamp_hdr_threshold
            .unwrap_or(PostParams::default().lamp_hdr_threshold),
    };
    let r = evaluate_with(&scenes, &m, !a.no_voting, &post)?;
    print_report(
        &format!("held-out split {}", data.display()),
        &r,
        a.confusion,
    );
    // The hand-labelled real development set, at the size of the held-out split.
    let real = if a.real_labels.is_dir() {
        let (real_scenes, missing) =
            load_real_set(&a.real_labels, &a.real_images, r.size.0, r.size.1)
                .with_context(|| format!("loading {}", a.real_labels.display()))?;
        for m in &missing {
            eprintln!(
                "real dev set: {m} not found in {:?}: skipped",
                a.real_images
            );
        }
        if real_scenes.is_empty() {
            eprintln!("real dev set: no labelled image found: skipped");
            None
        } else {
            let rr = evaluate_with(&real_scenes, &m, !a.no_voting, &post)?;
            print_report(
                &format!(
                    "real development set {} (hand labels)",
                    a.real_labels.display()
                ),
                &rr,
                a.confusion,
            );
            Some(rr)
        }
    } else {
        eprintln!(
            "{} absent: real development set skipped",
            a.real_labels.display()
        );
        None
    };
    if let Some(p) = &a.json {
        std::fs::write(
            p,
            serde_json::to_string_pretty(&json!({"synthetic": r, "real_dev": real}))?,
        )
        .with_context(|| format!("writing {}", p.display()))?;
    }
    if a.update_manifest {
        let mp = a.models.join("manifest.json");
        let split = json!({"data": data.display().to_string(), "scenes": r.scenes, "size": format!("{}x{}", r.size.0, r.size.1)});
        record_eval(&mp, "eval", split, &r)?;
        if let Some(rr) = &real {
            let split = json!({"labels": a.real_labels.display().to_string(), "panoramas": rr.scenes,
                "size": format!("{}x{}", rr.size.0, rr.size.1), "note": "hand-labelled real development set; the HDR network trains on these HDRs, so its real figures are not held out"});
            record_eval(&mp, "eval_real", split, rr)?;
        }
        eprintln!("metrics written to {}", mp.display());
    }
    Ok(ExitCode::SUCCESS)
}
