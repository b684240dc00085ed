//! `panodecomp train diffuse|ambient`: trains the removal networks (pano-learn
//! `train_removal`) on synthetic scene folders written by `panodecomp synth`, from the
//! inputs the stages see at inference (the effects network's specular and sunlight, the
//! student's semantics), seeded and resumable, recorded in `<out>/manifest.json`.

use super::net_args::SmallNetArgs;
use super::provenance::{data_seeds, load_init, record_trained, refuse_held_out, Trained};
use super::removal_data::{real_samples, synthetic_samples, Predictors};
use super::train::printer;
use anyhow::{bail, Context};
use pano_learn::checkpoint::open_loss_log;
use pano_learn::diffuse::INPUTS as DIFFUSE_INPUTS;
use pano_learn::error::LearnError;
use pano_learn::net::{sha256_file, Net, NetSpec};
use pano_learn::train_removal::{
    ambient_loss, has_sunlit_region, AmbientParams, DiffuseObjective, DiffuseParams,
    DiffuseTrainer, Discriminator, PaperWeights, Perceptual, RemovalSample,
};
use pano_learn::trainer::{train as run_training, TrainRun, TrainSummary};
use serde_json::{json, Map, Value};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(clap::Args, Clone)]
pub struct RemovalCommon {
    /// Training scene folders at the working size (from `panodecomp synth`); never the
    /// held-out seed 9001.
    #[arg(long)]
    data: PathBuf,
    #[arg(long, default_value_t = 10_000)]
    limit: usize,
    /// Output folder of weights, checkpoints, loss curves and manifest.json.
    #[arg(long, default_value = "models")]
    out: PathBuf,
    /// File stem of the weights (e.g. diffuse, diffuse_no_adv, ambient).
    #[arg(long)]
    name: Option<String>,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    #[arg(long)]
    resume: bool,
    #[arg(long, default_value_t = 50)]
    checkpoint_every: u64,
    /// The inputs are predicted at the scenes' size, then resized to `--height`.
    #[command(flatten)]
    net: SmallNetArgs,
    /// The effects network (or `.ensemble.json`) whose specular / sunlight the removal
    /// networks learn from; `standin` uses degraded ground truth (training only, until the
    /// network exists).
    #[arg(long, default_value = "models/effects.ensemble.json")]
    effects: PathBuf,
    /// The semantic network whose (post-processed) labels the ambient network reads.
    #[arg(long, default_value = "models/semantic_student.safetensors")]
    semantic: PathBuf,
    /// Start from these weights (same architecture) instead of a fresh network.
    #[arg(long)]
    init: Option<PathBuf>,
}

#[derive(clap::Args)]
pub struct DiffuseArgs {
    #[command(flatten)]
    common: RemovalCommon,
    /// paper, supervised or hybrid.
    #[arg(long, default_value = "paper")]
    objective: String,
    /// Switch off terms of the paper's objective (ablations): adv, recon, perc, excl.
    #[arg(long, value_delimiter = ',')]
    without: Vec<String>,
    /// The frozen feature network of the perceptual term.
    #[arg(long, default_value = "models/semantic_teacher.safetensors")]
    teacher: PathBuf,
    /// Encoder levels of the perceptual term.
    #[arg(long, default_value_t = 3)]
    perc_levels: usize,
    /// Real HDR panoramas for the hybrid's images without ground truth.
    #[arg(long, default_value = "../shared/data/real")]
    real: PathBuf,
    /// Tone-mapped copies (random exposures) of each real panorama.
    #[arg(long, default_value_t = 4)]
    real_copies: usize,
}

#[derive(clap::Args)]
pub struct AmbientArgs {
    #[command(flatten)]
    common: RemovalCommon,
    #[arg(long, default_value_t = 1.0)]
    gradient_weight: f32,
    /// Extra loss weight on the pixels that are truly sunlit (training only): the region
    /// re-painted is mostly shade, and without it the network trades the sunlit pixels for
    /// the rest.
    #[arg(long, default_value_t = 0.0)]
    sunlit_weight: f32,
    /// Train the network as the `ambient` stage runs it by default: it may only darken the
    /// naive estimate `I_diff - I_sunl`.
    #[arg(long)]
    darken_only: bool,
}

fn run_for(c: &RemovalCommon, name: &str) -> TrainRun {
    TrainRun {
        out_dir: c.out.clone(),
        name: name.into(),
        steps: c.net.steps,
        lr: c.net.lr,
        lr_final_frac: 0.05,
        seed: c.seed,
        checkpoint_every: c.checkpoint_every,
        resume: c.resume,
    }
}

fn load(c: &RemovalCommon) -> anyhow::Result<(Predictors, Vec<RemovalSample>)> {
    let pred = Predictors::load(effects_path(&c.effects), &c.semantic)?;
    let samples = synthetic_samples(&c.data, c.limit, Some(c.net.height), &pred)?;
    refuse_held_out(samples.iter().map(|s| s.id.as_str()), &c.data)?;
    eprintln!(
        "{} training scenes at {}x{} (inputs: {}; semantics {})",
        samples.len(),
        c.net.height,
        2 * c.net.height,
        pred.describe(),
        c.semantic.display()
    );
    Ok((pred, samples))
}

fn record(
    c: &RemovalCommon,
    name: &str,
    s: &TrainSummary,
    samples: &[RemovalSample],
    net: &Net,
    mut extra: Map<String, Value>,
) -> anyhow::Result<()> {
    extra.insert(
        "initialised_from".into(),
        match &c.init {
            Some(p) => json!(sha256_file(p)?),
            None => json!("fresh, output layer zeroed (starts at the naive subtraction)"),
        },
    );
    let effects = match effects_path(&c.effects) {
        Some(p) => json!(pano_learn::effects_model::EffectsModel::sha256(p)
            .with_context(|| format!("hashing {}", p.display()))?),
        None => json!("stand-in: degraded ground truth"),
    };
    extra.insert(
        "inputs_from".into(),
        json!({"effects": effects, "semantic": sha256_file(&c.semantic)?}),
    );
    let data = Trained {
        weights: &s.weights,
        seeds: data_seeds(samples.iter().map(|s| s.id.as_str())),
        scenes: samples.iter().filter(|s| s.gt.is_some()).count(),
        height: c.net.height,
        steps: s.steps,
        wall_time_s: s.wall_time_s,
    };
    record_trained(&c.out, name, s, data, net, extra)
}

/// A network to train: `--init`'s weights, or fresh with its output layer zeroed (the
/// removal networks predict a correction of the naive subtraction, so they start from it).
fn fresh(c: &RemovalCommon, spec: NetSpec) -> anyhow::Result<Net> {
    match &c.init {
        Some(p) => Ok(load_init(p, &spec)?.0),
        None => {
            let net = Net::new(spec, c.seed)?;
            zero_output(&net)?;
            Ok(net)
        }
    }
}

fn zero_output(net: &Net) -> anyhow::Result<()> {
    let data = net
        .vm
        .data()
        .lock()
        .map_err(|_| anyhow::anyhow!("poisoned VarMap"))?;
    for name in ["out.weight", "out.bias"] {
        let v = data
            .get(name)
            .ok_or_else(|| anyhow::anyhow!("U-Net without {name}"))?;
        v.set(&v.zeros_like()?)?;
    }
    Ok(())
}

/// `None` for the stand-in (`--effects standin`).
pub fn effects_path(p: &Path) -> Option<&Path> {
    (p != Path::new("standin")).then_some(p)
}

fn objective(a: &DiffuseArgs) -> anyhow::Result<DiffuseObjective> {
    let mut w = PaperWeights::default();
    for t in &a.without {
        match t.as_str() {
            "adv" => w.adv = 0.0,
            "recon" => w.recon = 0.0,
            "perc" => w.perc = 0.0,
            "excl" => w.excl = 0.0,
            other => bail!("--without takes adv, recon, perc, excl (got {other})"),
        }
    }
    Ok(match a.objective.as_str() {
        "paper" => DiffuseObjective::Paper(w),
        "supervised" => DiffuseObjective::Supervised,
        "hybrid" => DiffuseObjective::Hybrid(w),
        o => bail!("--objective must be paper, supervised or hybrid (got {o})"),
    })
}

/// `panodecomp train diffuse`.
pub fn train_diffuse(a: DiffuseArgs) -> anyhow::Result<ExitCode> {
    let c = &a.common;
    let obj = objective(&a)?;
    let name = c.name.clone().unwrap_or_else(|| "diffuse".into());
    let (pred, samples) = load(c)?;
    let real = if matches!(obj, DiffuseObjective::Hybrid(_)) && effects_path(&c.effects).is_some() {
        let r = real_samples(&a.real, 256, c.net.height, a.real_copies, c.seed, &pred)?;
        eprintln!("{} real panoramas without ground truth", r.len());
        r
    } else {
        Vec::new()
    };
    let teacher = Net::load(&a.teacher)?;
    let perceptual = Perceptual::new(teacher, a.perc_levels)?;
    let p = DiffuseParams {
        batch: c.net.batch,
        objective: obj,
        disc_lr: c.net.lr * 0.5,
    };
    let disc_ckpt = c.out.join(format!("{name}.disc.ckpt.safetensors"));
    let disc = match obj {
        DiffuseObjective::Paper(w) | DiffuseObjective::Hybrid(w) if w.adv > 0.0 => Some(
            Discriminator::new(c.seed, p.disc_lr, disc_ckpt.clone(), c.resume)?,
        ),
        _ => None,
    };
    let mut trainer = DiffuseTrainer::new(p.clone(), perceptual, disc)?;
    let mut net = fresh(
        c,
        NetSpec::diffuse(c.net.channels.clone(), c.net.bottleneck),
    )?;
    debug_assert_eq!(net.spec.unet.in_channels, DIFFUSE_INPUTS);
    let run = run_for(c, &name);
    let every = c.checkpoint_every.max(1);
    // Written as the run goes, appended to on resume, like the loss log.
    std::fs::create_dir_all(&c.out)?;
    let terms_csv = c.out.join(format!("{name}.terms.csv"));
    let mut terms_log = open_loss_log(
        &terms_csv,
        "step,disc,adv,recon,perc,excl,supervised",
        c.resume && terms_csv.is_file(),
    )?;
    let s = run_training(
        &run,
        &mut net,
        |n, step, rng| {
            let l = trainer.loss(n, &samples, &real, rng)?;
            let t = trainer.last;
            writeln!(
                terms_log,
                "{step},{:.5},{:.5},{:.5},{:.5},{:.5},{:.5}",
                t.disc, t.adv, t.recon, t.perc, t.excl, t.supervised
            )
            .map_err(|source| LearnError::Io {
                path: terms_csv.clone(),
                source,
            })?;
            if (step + 1) % every == 0 || step + 1 == c.net.steps {
                if let Some(d) = &trainer.disc {
                    d.save()?;
                }
            }
            Ok(l)
        },
        printer("diffuse"),
    )?;
    let mut extra = Map::new();
    extra.insert("diffuse_params".into(), serde_json::to_value(&p)?);
    extra.insert(
        "perceptual_network".into(),
        json!({
        "file": a.teacher.display().to_string(), "sha256": sha256_file(&a.teacher)?,
        "levels": a.perc_levels, "what": "encoder of the project's semantic teacher (frozen)"}),
    );
    extra.insert("real_panoramas".into(), json!(real.len()));
    record(c, &name, &s, &samples, &net, extra)?;
    Ok(ExitCode::SUCCESS)
}

/// `panodecomp train ambient`.
pub fn train_ambient(a: AmbientArgs) -> anyhow::Result<ExitCode> {
    let c = &a.common;
    let name = c.name.clone().unwrap_or_else(|| "ambient".into());
    let (_, samples) = load(c)?;
    let sunlit: Vec<RemovalSample> = samples.into_iter().filter(has_sunlit_region).collect();
    eprintln!("{} scenes with a predicted sunlit region", sunlit.len());
    let p = AmbientParams {
        batch: c.net.batch,
        gradient_weight: a.gradient_weight,
        sunlit_weight: a.sunlit_weight,
        darken_only: a.darken_only,
    };
    let mut net = fresh(
        c,
        NetSpec::ambient(c.net.channels.clone(), c.net.bottleneck),
    )?;
    let run = run_for(c, &name);
    let s = run_training(
        &run,
        &mut net,
        |n, _, rng| ambient_loss(n, &sunlit, &p, rng),
        printer("ambient"),
    )?;
    let mut extra = Map::new();
    extra.insert("ambient_params".into(), serde_json::to_value(&p)?);
    record(c, &name, &s, &sunlit, &net, extra)?;
    Ok(ExitCode::SUCCESS)
}

/// The weights file of a model name in a folder.
pub fn weights(dir: &Path, name: &str) -> PathBuf {
    dir.join(format!("{name}.safetensors"))
}
