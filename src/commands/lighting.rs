//! `panodecomp eval-lighting`: coarse masks and sun direction (`pano-lighting`) on the
//! held-out synthetic split (seed 9001, indices 0..N), with ground-truth semantics and, when
//! given, predicted ones. Prints sun elevation-error histograms, the shares within 5 and
//! 10 deg for the coarse search (top-1 and best of top-K) and the fine search, azimuth
//! errors, mask recall / precision / IoU, and (`--bench`, `--bench-only`) the search timings.

use anyhow::{bail, Context};
use pano_core::geometry;
use pano_core::io::{self, ReadOptions};
use pano_core::{Grid, Image};
use pano_lighting::bench::{time_searches, SearchTimings};
use pano_lighting::metrics::{
    angle_errors, AngleErrors, ErrorSummary, MaskCounts, HISTOGRAM_BINS, HISTOGRAM_BIN_DEG,
};
use pano_lighting::{
    coarse_spec_mask, encode_mask_png, CoarseParams, FineParams, SpecMaskParams, SunMaskParams,
    SunSearch,
};
use pano_synth::{scene_id, Synth, SynthConfig};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// The held-out synthetic split: never used for training.
use super::provenance::HELD_OUT_SEED;
use pano_lighting::kinds::{find_sun_on, SunDirectionParams};
use pano_lighting::sunlit_windows::unlabel_sunlit_windows;
const DEFAULT_TEXTURES: &str = "../shared/data/textures";

#[derive(clap::Args)]
#[command(
    after_help = "Scenes are rendered with pano-synth (seed 9001 unless --seed) or read from \
--scenes DIR/<scene_id>/ as written by `panodecomp synth` (rgb.png, semantic.png, sunlight.png, \
spec.png, gt_sun_mask.png, gt_spec_mask.png, sun.json). The fine search is scored on the \
ground-truth sunlight image (with --end-to-end also on predictions only). Predicted semantics: --pred-semantics DIR/<scene_id>/semantic.png."
)]
pub struct EvalArgs {
    /// Number of held-out scenes (indices 0..N).
    #[arg(long, default_value_t = 50)]
    count: u64,
    /// Seed of the split (the held-out split is 9001).
    #[arg(long, default_value_t = HELD_OUT_SEED)]
    seed: u64,
    /// Panorama size HxW when rendering.
    #[arg(long, default_value = "256x512", value_parser = panodecomp::pipeline::parse_size)]
    size: (usize, usize),
    /// Read the scenes from this folder instead of rendering them.
    #[arg(long)]
    scenes: Option<PathBuf>,
    /// Floor textures for rendering (`none` for procedural only; default ../shared/data/textures
    /// when it exists, as `panodecomp synth` does).
    #[arg(long)]
    textures: Option<String>,
    /// Folder of predicted semantic maps, DIR/<scene_id>/semantic.png.
    #[arg(long)]
    pred_semantics: Option<PathBuf>,
    /// Specular luminance (8-bit sRGB scale 0..1) from which a pixel counts as a strong
    /// (light-source) reflection for the second specular recall figure.
    #[arg(long, default_value_t = 0.1)]
    strong_spec: f32,
    /// Write coarse_spec.png, coarse_sun.png, sun.json, the semantic map searched
    /// (semantic.png) and the sunlight luminance searched (sunlight_luminance.png, 8-bit)
    /// per scene to
    /// OUT/gt_semantics/<scene_id>/ (and OUT/pred_semantics/<scene_id>/).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Also run end to end on predictions only, as the main pipeline does: semantics from
    /// the HDR + semantic models of --models, sunlight from its effects model.
    #[arg(long)]
    end_to_end: bool,
    /// Models for --end-to-end (hdr, semantic_student, effects .safetensors).
    #[arg(long, default_value = "models")]
    models: PathBuf,
    /// Working height of the effects network for --end-to-end (default: the scene's).
    #[arg(long)]
    effects_height: Option<usize>,
    /// Presence decision of the end-to-end fine search: sunlit-pixel threshold, minimum
    /// sunlit share of floor + walls, minimum score (defaults: the `sun_direction` kind's).
    #[arg(long)]
    sunlit_threshold: Option<f32>,
    #[arg(long)]
    min_sunlit_fraction: Option<f32>,
    #[arg(long)]
    min_score: Option<f32>,
    /// End to end: window pixels whose predicted sunlight luminance exceeds this are
    /// relabelled before the fine search (default: the `sun_direction` kind's; 0 turns it off).
    #[arg(long)]
    window_sunlit_threshold: Option<f32>,
    /// With --end-to-end: also print presence accuracy and direction errors over a grid of
    /// presence parameters (for choosing them on a development split, never the test split).
    #[arg(long)]
    presence_sweep: bool,
    /// With --end-to-end: two more diagnostic rows that swap the window class between the
    /// predicted and the ground-truth semantics (predicted room with ground-truth windows,
    /// ground-truth room with predicted windows), to tell window errors from room errors.
    #[arg(long)]
    window_swap: bool,
    /// Print JSON instead of the table.
    #[arg(long)]
    json: bool,
    /// Also time the searches (one core and all cores) on up to 5 scenes.
    #[arg(long)]
    bench: bool,
    /// Only time the searches.
    #[arg(long)]
    bench_only: bool,
}

/// One evaluation scene: input, semantics and ground truth.
#[derive(Clone)]
struct EvalScene {
    id: String,
    rgb: Image,
    semantic: Grid<u8>,
    /// Luminance of the ground-truth direct-sunlight component.
    sunlight: Grid<f32>,
    /// Luminance of the ground-truth specular component.
    spec: Grid<f32>,
    gt_sun: Grid<bool>,
    gt_spec: Grid<bool>,
    /// Ground-truth sun (elevation, azimuth) when direct sunlight is present.
    sun: Option<(f32, f32)>,
}

fn scene_from_synth(s: pano_synth::Scene) -> EvalScene {
    EvalScene {
        id: s.id,
        rgb: s.rgb,
        sunlight: s.sunlight.luminance(),
        spec: s.spec.luminance(),
        gt_sun: s.sun_mask.map(|&v| v >= 128),
        gt_spec: s.spec_mask.map(|&v| v >= 128),
        sun: s
            .sun
            .present
            .then_some((s.sun.elevation_deg, s.sun.azimuth_deg)),
        semantic: s.semantic,
    }
}

fn read_png(dir: &Path, name: &str) -> anyhow::Result<Image> {
    let p = dir.join(name);
    Ok(io::read_image(&p, &ReadOptions::default())
        .with_context(|| format!("reading {}", p.display()))?
        .image)
}

fn read_gray(dir: &Path, name: &str) -> anyhow::Result<Grid<u8>> {
    let p = dir.join(name);
    io::read_gray8(&p).with_context(|| format!("reading {}", p.display()))
}

fn scene_from_dir(dir: &Path, id: &str) -> anyhow::Result<EvalScene> {
    let sun_path = dir.join("sun.json");
    let bytes =
        std::fs::read(&sun_path).with_context(|| format!("reading {}", sun_path.display()))?;
    let v: serde_json::Value = serde_json::from_slice(&bytes)
        .with_context(|| format!("parsing {}", sun_path.display()))?;
    let present = v.get("present").and_then(|x| x.as_bool()).unwrap_or(false);
    let angle = |k: &str| v.get(k).and_then(|x| x.as_f64()).map(|x| x as f32);
    let sun = match (present, angle("elevation_deg"), angle("azimuth_deg")) {
        (true, Some(e), Some(a)) => Some((e, a)),
        (true, _, _) => bail!(
            "{}: present sun without elevation_deg/azimuth_deg",
            sun_path.display()
        ),
        _ => None,
    };
    Ok(EvalScene {
        id: id.to_string(),
        rgb: read_png(dir, "rgb.png")?,
        semantic: read_gray(dir, "semantic.png")?,
        sunlight: read_png(dir, "sunlight.png")?.luminance(),
        spec: read_png(dir, "spec.png")?.luminance(),
        gt_sun: read_gray(dir, "gt_sun_mask.png")?.map(|&v| v >= 128),
        gt_spec: read_gray(dir, "gt_spec_mask.png")?.map(|&v| v >= 128),
        sun,
    })
}

/// Sunlight-presence decisions of the fine search against the ground truth.
#[derive(Clone, Copy, Debug, Default, Serialize)]
struct Presence {
    true_positive: usize,
    false_positive: usize,
    false_negative: usize,
    true_negative: usize,
}

/// Results with one source of semantics.
#[derive(Debug, Serialize)]
struct SourceReport {
    semantics: String,
    scenes: usize,
    sunny_scenes: usize,
    /// Scenes whose semantic map gave no room geometry (no floor), skipped.
    failed_scenes: Vec<String>,
    coarse_top1: ErrorSummary,
    coarse_best_of_k: ErrorSummary,
    fine: ErrorSummary,
    presence: Presence,
    spec_vs_gt_spec_mask: MaskCounts,
    spec_vs_strong_spec: MaskCounts,
    sun_vs_gt_sun_mask: MaskCounts,
    /// Each sunny scene's fine-search errors, `(scene id, errors)`.
    #[serde(rename = "fine_errors")]
    errors: Vec<(String, AngleErrors)>,
}

#[derive(Serialize)]
struct BenchEntry {
    scene: String,
    #[serde(flatten)]
    timings: SearchTimings,
}

#[derive(Serialize)]
struct EvalReport {
    seed: u64,
    count: u64,
    height: usize,
    width: usize,
    sources: Vec<SourceReport>,
    bench: Vec<BenchEntry>,
}

#[derive(Default)]
struct Accumulator {
    top1: Vec<AngleErrors>,
    best_k: Vec<AngleErrors>,
    fine: Vec<AngleErrors>,
    fine_named: Vec<(String, AngleErrors)>,
    presence: Presence,
    spec: MaskCounts,
    strong: MaskCounts,
    sun: MaskCounts,
    scenes: usize,
    sunny: usize,
    failed: Vec<String>,
}

/// The fine search a row runs.
#[derive(Clone, Copy)]
enum Fine<'a> {
    /// The search alone, on the map as given.
    Search(&'a FineParams),
    /// The `sun_direction` stage's search ([`pano_lighting::kinds::find_sun`]) on the map
    /// as given: the second field is its relabelled map ([`unlabel_sunlit_windows`]). The
    /// coarse candidates come from the map as given, as the `coarse_masks` stage seeds the
    /// search in the pipeline.
    Stage(&'a SunDirectionParams, &'a Grid<u8>),
}

/// Runs masks and searches of one scene with one semantic map and adds them up.
fn evaluate(
    sc: &EvalScene,
    sem: &Grid<u8>,
    strong_spec: f32,
    fine: Fine<'_>,
    out: Option<&Path>,
    acc: &mut Accumulator,
) -> anyhow::Result<()> {
    acc.scenes += 1;
    let search = match SunSearch::new(sem) {
        Ok(s) => s,
        Err(pano_lighting::LightingError::Room(e)) => {
            acc.failed.push(format!("{}: {e}", sc.id));
            return Ok(());
        }
        Err(e) => return Err(e).with_context(|| format!("{}: sun search", sc.id)),
    };
    let cands = search
        .coarse(&sc.rgb, &CoarseParams::default())
        .with_context(|| format!("{}: coarse search", sc.id))?;
    let report = match fine {
        Fine::Search(p) => search.fine(&sc.sunlight, &cands, p),
        Fine::Stage(p, searched) => find_sun_on(searched, &sc.sunlight, cands.clone(), p),
    }
    .with_context(|| format!("{}: fine search", sc.id))?;
    let spec_mask = coarse_spec_mask(sem, &SpecMaskParams::default());
    let sun_mask = search.sunlight_mask(&cands, &SunMaskParams::default());
    acc.spec.add(&MaskCounts::compare(&spec_mask, &sc.gt_spec));
    let strong = Grid::from_vec(
        sc.spec.height,
        sc.spec.width,
        sc.spec.data.iter().map(|&v| v >= strong_spec).collect(),
    );
    acc.strong.add(&MaskCounts::compare(&spec_mask, &strong));
    acc.sun.add(&MaskCounts::compare(&sun_mask, &sc.gt_sun));
    match (sc.sun, report.present) {
        (Some(_), true) => acc.presence.true_positive += 1,
        (Some(_), false) => acc.presence.false_negative += 1,
        (None, true) => acc.presence.false_positive += 1,
        (None, false) => acc.presence.true_negative += 1,
    }
    if let Some((e, a)) = sc.sun {
        acc.sunny += 1;
        let truth = geometry::report_angles_to_dir(e, a);
        // A missing candidate list counts as the worst error (the search found nothing).
        let none = AngleErrors {
            elevation: 90.0,
            azimuth: 180.0,
            angle: 180.0,
        };
        let errs: Vec<AngleErrors> = cands
            .iter()
            .map(|c| angle_errors(c.direction(), truth))
            .collect();
        acc.top1.push(errs.first().copied().unwrap_or(none));
        acc.best_k.push(
            errs.iter()
                .copied()
                .min_by(|x, y| x.angle.total_cmp(&y.angle))
                .unwrap_or(none),
        );
        let f = angle_errors(report.direction(), truth);
        acc.fine.push(f);
        acc.fine_named.push((sc.id.clone(), f));
    }
    if let Some(dir) = out {
        let d = dir.join(&sc.id);
        std::fs::create_dir_all(&d).with_context(|| format!("creating {}", d.display()))?;
        let write = |name: &str, bytes: Vec<u8>| -> anyhow::Result<()> {
            let p = d.join(name);
            std::fs::write(&p, bytes).with_context(|| format!("writing {}", p.display()))
        };
        write("coarse_spec.png", encode_mask_png(&spec_mask)?)?;
        write("coarse_sun.png", encode_mask_png(&sun_mask)?)?;
        write("sun.json", report.to_json()?)?;
        let searched = match fine {
            Fine::Search(_) => sem,
            Fine::Stage(_, m) => m,
        };
        write("semantic.png", io::encode_gray8(searched)?)?;
        let lum = sc
            .sunlight
            .map(|&v| (v.clamp(0.0, 1.0) * 255.0).round() as u8);
        write("sunlight_luminance.png", io::encode_gray8(&lum)?)?;
    }
    Ok(())
}

impl Accumulator {
    fn finish(self, semantics: &str) -> SourceReport {
        SourceReport {
            semantics: semantics.into(),
            scenes: self.scenes,
            sunny_scenes: self.sunny,
            failed_scenes: self.failed,
            coarse_top1: ErrorSummary::from_errors(&self.top1),
            coarse_best_of_k: ErrorSummary::from_errors(&self.best_k),
            fine: ErrorSummary::from_errors(&self.fine),
            presence: self.presence,
            spec_vs_gt_spec_mask: self.spec,
            spec_vs_strong_spec: self.strong,
            sun_vs_gt_sun_mask: self.sun,
            errors: self.fine_named,
        }
    }
}

fn pct(v: f64) -> String {
    if v.is_nan() {
        "   -".into()
    } else {
        format!("{:4.0}%", v * 100.0)
    }
}

fn print_source(r: &SourceReport) {
    println!(
        "\n== semantics: {} ({} scenes, {} with direct sun{}) ==",
        r.semantics,
        r.scenes,
        r.sunny_scenes,
        if r.failed_scenes.is_empty() {
            String::new()
        } else {
            format!(", {} without room geometry", r.failed_scenes.len())
        }
    );
    let rows = [
        ("coarse top-1", &r.coarse_top1),
        ("coarse best top-K", &r.coarse_best_of_k),
        ("fine (1 deg)", &r.fine),
    ];
    println!("sun direction (scenes with direct sun)");
    println!(
        "  {:<18} {:>6} {:>6} {:>6} {:>6} {:>9} {:>9} {:>9}",
        "", "el<=5", "el<=10", "ang<=5", "ang<=10", "el med", "az med", "ang med"
    );
    for (name, s) in rows {
        println!(
            "  {:<18} {:>6} {:>6} {:>6} {:>6} {:>9.2} {:>9.2} {:>9.2}",
            name,
            pct(s.elevation_within_5),
            pct(s.elevation_within_10),
            pct(s.angle_within_5),
            pct(s.angle_within_10),
            s.elevation_median,
            s.azimuth_median,
            s.angle_median
        );
    }
    let head: Vec<String> = (0..HISTOGRAM_BINS)
        .map(|b| {
            let lo = b as f32 * HISTOGRAM_BIN_DEG;
            if b + 1 == HISTOGRAM_BINS {
                format!(">={lo:.0}")
            } else {
                format!("{lo:.0}-{:.0}", lo + HISTOGRAM_BIN_DEG)
            }
        })
        .collect();
    println!("elevation error histogram (deg)");
    println!(
        "  {:<18} {}",
        "",
        head.iter().map(|h| format!("{h:>6}")).collect::<String>()
    );
    for (name, s) in rows {
        println!(
            "  {:<18} {}",
            name,
            s.elevation_histogram
                .iter()
                .map(|c| format!("{c:>6}"))
                .collect::<String>()
        );
    }
    let p = &r.presence;
    println!(
        "sunlight presence (fine): {} true pos, {} false pos, {} false neg, {} true neg",
        p.true_positive, p.false_positive, p.false_negative, p.true_negative
    );
    println!("coarse masks (pixels over all scenes)");
    println!(
        "  {:<34} {:>7} {:>9} {:>6}",
        "", "recall", "precision", "IoU"
    );
    for (name, c) in [
        ("coarse_spec vs gt_spec_mask", &r.spec_vs_gt_spec_mask),
        ("coarse_spec vs strong specular", &r.spec_vs_strong_spec),
        ("coarse_sun vs gt_sun_mask", &r.sun_vs_gt_sun_mask),
    ] {
        println!(
            "  {:<34} {:>7} {:>9} {:>6}",
            name,
            pct(c.recall()),
            pct(c.precision()),
            pct(c.iou())
        );
    }
    let mut worst = r.errors.clone();
    worst.sort_by(|a, b| b.1.angle.total_cmp(&a.1.angle));
    let list: Vec<String> = worst
        .iter()
        .take(3)
        .map(|(id, e)| format!("{id} {:.1}", e.angle))
        .collect();
    println!("  largest fine errors (deg): {}", list.join(", "));
}

fn print_bench(t: &[BenchEntry]) {
    println!("\nsearch timings, median of 3 (targets at 256x512 on 1 core: coarse < 50 ms, fine < 1000 ms)");
    for BenchEntry { scene, timings: s } in t {
        println!(
            "  {scene} threads {:2}: precompute {:6.2} ms, coarse {:7.2} ms (thread cpu {:7.2}), fine {:8.2} ms (thread cpu {:8.2}), {} + {} samples",
            s.threads,
            s.precompute_ms,
            s.coarse_ms,
            s.coarse_cpu_ms,
            s.fine_ms,
            s.fine_cpu_ms,
            s.inner_samples,
            s.ring_samples
        );
    }
}

/// Loads scene `k` of the split, rendered or from `--scenes`.
fn load_scene(args: &EvalArgs, synth: Option<&Synth>, k: u64) -> anyhow::Result<EvalScene> {
    let id = scene_id(args.seed, k);
    match (&args.scenes, synth) {
        (Some(dir), _) => scene_from_dir(&dir.join(&id), &id),
        (None, Some(s)) => Ok(scene_from_synth(
            s.render(args.seed, k)
                .with_context(|| format!("rendering {id}"))?,
        )),
        (None, None) => bail!("no scene source"),
    }
}

/// `base` with its window class taken from `windows`: pixels that `windows` labels window
/// become window, and `base`'s window pixels that `windows` does not label window take
/// `windows`' label there.
fn with_windows_of(base: &Grid<u8>, windows: &Grid<u8>) -> Grid<u8> {
    use pano_core::semantic::WINDOW;
    let mut out = base.clone();
    for (o, &w) in out.data.iter_mut().zip(&windows.data) {
        if w == WINDOW || *o == WINDOW {
            *o = w;
        }
    }
    out
}

/// `panodecomp eval-lighting`.
pub fn eval(args: EvalArgs) -> anyhow::Result<ExitCode> {
    if args.count == 0 {
        bail!("--count must be at least 1");
    }
    let synth = if args.scenes.is_none() {
        let (h, w) = args.size;
        let mut cfg = SynthConfig::new(h, w);
        cfg.textures_dir = match args.textures.as_deref() {
            Some("none") => None,
            Some(d) => Some(PathBuf::from(d)),
            None => Some(PathBuf::from(DEFAULT_TEXTURES)).filter(|p| p.is_dir()),
        };
        Some(Synth::new(cfg).context("synthetic renderer")?)
    } else {
        None
    };
    let bench_n = if args.bench || args.bench_only {
        args.count.min(5)
    } else {
        0
    };
    let mut bench = Vec::new();
    let mut gt = Accumulator::default();
    let mut pred = Accumulator::default();
    let mut e2e = Accumulator::default();
    // Diagnostic: the predicted sunlight searched on the ground-truth semantics, which
    // separates the two sources of the end-to-end error (not a product figure).
    let mut e2e_gt_sem = Accumulator::default();
    let mut e2e_gt_windows = Accumulator::default();
    let mut e2e_pred_windows = Accumulator::default();
    let e2e_models = if args.end_to_end {
        let p = pano_learn::effects_model::shipped_in(&args.models);
        Some((
            pano_learn::effects_data::MaskPredictor::load(&args.models)
                .with_context(|| format!("loading the models of {}", args.models.display()))?,
            pano_learn::effects_model::EffectsModel::load(
                &p,
                pano_nn::precision::default_precision(),
            )
            .with_context(|| format!("loading {}", p.display()))?,
        ))
    } else {
        None
    };
    let e2e_stage = {
        let d = SunDirectionParams::default();
        SunDirectionParams {
            sunlit_threshold: args.sunlit_threshold.unwrap_or(d.sunlit_threshold),
            min_sunlit_fraction: args.min_sunlit_fraction.unwrap_or(d.min_sunlit_fraction),
            min_score: args.min_score.unwrap_or(d.min_score),
            window_sunlit_threshold: args
                .window_sunlit_threshold
                .unwrap_or(d.window_sunlit_threshold),
            ..d
        }
    };
    let e2e_fine = e2e_stage.fine();
    let mut sweep = PresenceSweep::default();
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    for k in 0..args.count {
        if args.bench_only && k >= bench_n {
            break;
        }
        let sc = load_scene(&args, synth.as_ref(), k)?;
        if k < bench_n {
            for threads in [1, cores] {
                let timings =
                    time_searches(&sc.semantic, &sc.rgb.luminance(), &sc.sunlight, threads, 3)
                        .with_context(|| format!("{}: timing", sc.id))?;
                bench.push(BenchEntry {
                    scene: sc.id.clone(),
                    timings,
                });
            }
        }
        if args.bench_only {
            continue;
        }
        let out_gt = args.out.as_ref().map(|o| o.join("gt_semantics"));
        evaluate(
            &sc,
            &sc.semantic,
            args.strong_spec,
            Fine::Search(&FineParams::default()),
            out_gt.as_deref(),
            &mut gt,
        )?;
        if let Some(dir) = &args.pred_semantics {
            let sem = read_gray(&dir.join(&sc.id), "semantic.png")?;
            if sem.height != sc.semantic.height || sem.width != sc.semantic.width {
                bail!(
                    "{}: predicted semantic map is {}x{}, the scene {}x{}",
                    sc.id,
                    sem.height,
                    sem.width,
                    sc.semantic.height,
                    sc.semantic.width
                );
            }
            let out_pred = args.out.as_ref().map(|o| o.join("pred_semantics"));
            evaluate(
                &sc,
                &sem,
                args.strong_spec,
                Fine::Search(&FineParams::default()),
                out_pred.as_deref(),
                &mut pred,
            )?;
        }
        if let Some((predictor, effects)) = &e2e_models {
            // Predictions only: the scene's ground truth is used for scoring, never as input.
            let m = predictor.predict(&sc.rgb)?;
            let layout = effects.layout_for(&m.semantic);
            let e = effects.predict_at(&sc.rgb, layout.as_ref(), args.effects_height)?;
            let mut pred_sc = sc.clone();
            pred_sc.sunlight = e.sunlight.luminance();
            let out_e2e = args.out.as_ref().map(|o| o.join("end_to_end"));
            // The pipeline's path: coarse candidates on the predicted map (`coarse_masks`),
            // then the `sun_direction` stage's search (`find_sun`: relabel, then search
            // the relabelled map, which the diagnostics below reuse).
            let refined = unlabel_sunlit_windows(
                &m.semantic,
                &pred_sc.sunlight,
                e2e_stage.window_sunlit_threshold,
            );
            evaluate(
                &pred_sc,
                &m.semantic,
                args.strong_spec,
                Fine::Stage(&e2e_stage, &refined),
                out_e2e.as_deref(),
                &mut e2e,
            )?;
            evaluate(
                &pred_sc,
                &sc.semantic,
                args.strong_spec,
                Fine::Search(&e2e_fine),
                None,
                &mut e2e_gt_sem,
            )?;
            if args.window_swap {
                evaluate(
                    &pred_sc,
                    &with_windows_of(&refined, &sc.semantic),
                    args.strong_spec,
                    Fine::Search(&e2e_fine),
                    None,
                    &mut e2e_gt_windows,
                )?;
                evaluate(
                    &pred_sc,
                    &with_windows_of(&sc.semantic, &refined),
                    args.strong_spec,
                    Fine::Search(&e2e_fine),
                    None,
                    &mut e2e_pred_windows,
                )?;
            }
            if args.presence_sweep {
                sweep.add(&pred_sc, &refined)?;
            }
        }
        if !args.json {
            eprint!("\r{}/{} scenes", k + 1, args.count);
        }
    }
    if !args.json {
        eprintln!();
    }
    let (h, w) = match &args.scenes {
        Some(_) => (0, 0),
        None => args.size,
    };
    let mut sources = Vec::new();
    if !args.bench_only {
        sources.push(gt.finish("ground truth"));
        if args.pred_semantics.is_some() {
            sources.push(pred.finish("predicted"));
        }
        if args.end_to_end {
            sources.push(e2e.finish("end to end: predicted semantics + predicted sunlight"));
            sources
                .push(e2e_gt_sem.finish("diagnostic: ground-truth semantics + predicted sunlight"));
            if args.window_swap {
                sources.push(e2e_gt_windows.finish(
                    "diagnostic: predicted semantics with ground-truth windows + predicted sunlight",
                ));
                sources.push(e2e_pred_windows.finish(
                    "diagnostic: ground-truth semantics with predicted windows + predicted sunlight",
                ));
            }
        }
    }
    let report = EvalReport {
        seed: args.seed,
        count: args.count,
        height: h,
        width: w,
        sources,
        bench,
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "eval-lighting: seed {}, {} scenes{}",
            report.seed,
            report.count,
            if h > 0 {
                format!(" at {h}x{w}")
            } else {
                String::new()
            }
        );
        for s in &report.sources {
            print_source(s);
        }
        if !report.bench.is_empty() {
            print_bench(&report.bench);
        }
    }
    if args.presence_sweep {
        sweep.print();
    }
    Ok(ExitCode::SUCCESS)
}

/// Presence parameters over a grid, end to end: each scene's fine search runs once per
/// sunlit threshold (with presence switched off), and every (threshold, share, score)
/// triple's decision is then read from the scene's sunlit share and best score.
#[derive(Default)]
struct PresenceSweep {
    scenes: Vec<SweepScene>,
}

/// One scene of the sweep: the true sun (elevation, azimuth) when present, and the
/// outcome at each sunlit threshold.
type SweepScene = (Option<(f32, f32)>, Vec<SweepOutcome>);

/// One scene's fine search at one sunlit threshold: (sunlit share, best score, angle error
/// to the true sun when there is one).
type SweepOutcome = (f32, f32, Option<f32>);

impl PresenceSweep {
    const THRESHOLDS: [f32; 7] = [0.01, 0.02, 0.03, 0.05, 0.08, 0.12, 0.2];
    const SHARES: [f32; 6] = [0.001, 0.005, 0.01, 0.02, 0.04, 0.08];
    const SCORES: [f32; 6] = [0.02, 0.05, 0.1, 0.15, 0.2, 0.3];

    fn add(&mut self, sc: &EvalScene, sem: &Grid<u8>) -> anyhow::Result<()> {
        let search = match SunSearch::new(sem) {
            Ok(s) => s,
            Err(pano_lighting::LightingError::Room(_)) => {
                self.scenes.push((sc.sun, Vec::new()));
                return Ok(());
            }
            Err(e) => return Err(e).with_context(|| format!("{}: sun search", sc.id)),
        };
        let cands = search.coarse(&sc.rgb, &CoarseParams::default())?;
        let mut per = Vec::new();
        for t in Self::THRESHOLDS {
            let p = FineParams {
                sunlit_threshold: t,
                min_sunlit_fraction: 0.0,
                min_score: 0.0,
                ..Default::default()
            };
            let r = search.fine(&sc.sunlight, &cands, &p)?;
            let share = search.sunlit_fraction(&sc.sunlight, t)?;
            let err = sc.sun.map(|(e, a)| {
                angle_errors(r.direction(), geometry::report_angles_to_dir(e, a)).angle
            });
            per.push((share, if r.present { r.score } else { 0.0 }, err));
        }
        self.scenes.push((sc.sun, per));
        Ok(())
    }

    fn print(&self) {
        let mut rows = Vec::new();
        for (ti, t) in Self::THRESHOLDS.iter().enumerate() {
            for f in Self::SHARES {
                for m in Self::SCORES {
                    let (mut right, mut within10, mut sunny) = (0usize, 0usize, 0usize);
                    for (truth, per) in &self.scenes {
                        let (share, score, err) = per.get(ti).copied().unwrap_or((0.0, 0.0, None));
                        let present = share >= f && share > 0.0 && score >= m;
                        right += usize::from(present == truth.is_some());
                        if truth.is_some() {
                            sunny += 1;
                            within10 += usize::from(present && err.is_some_and(|e| e <= 10.0));
                        }
                    }
                    rows.push((right, within10, sunny, *t, f, m));
                }
            }
        }
        rows.sort_by_key(|r| std::cmp::Reverse(r.0 + r.1));
        println!(
            "presence sweep over {} scenes (end to end), best first by correct presence + sunny scenes found within 10 deg:",
            self.scenes.len()
        );
        println!("sunlit_threshold min_sunlit_fraction min_score | presence correct | found within 10 deg");
        for (right, w10, sunny, t, f, m) in rows.iter().take(15) {
            println!(
                "{t:>16} {f:>19} {m:>9} | {right:>3}/{:<3} | {w10:>3}/{sunny}",
                self.scenes.len()
            );
        }
    }
}
