//! `panodecomp eval diffuse|ambient|hires|removal-sheet`: the removal stages on held-out
//! synthetic scenes (seed 9001), from the same predicted inputs the pipeline uses.
//! - `diffuse`: the paper's Table 2 (PSNR all / strong, SSIM): naive `I - I_spec`, the
//!   paper's objective without each term, full, supervised, hybrid, the shipped model;
//! - `ambient`: the inpainting network against naive `I_diff - I_sunl`, PSNR inside the
//!   sunlit region and over the image, with a picture sheet;
//! - `hires`: the guided upsampling against bicubic, PSNR of every component against the
//!   ground truth rendered at the high resolution, and its time per panorama;
//! - `removal-sheet`: a picture sheet of pipeline output folders.

use super::removal_data::{synthetic_samples, Predictors};
use super::train_removal::weights;
use anyhow::{bail, Context};
use pano_core::resize::resize_area;
use pano_core::{color, Image};
use pano_learn::ambient::AmbientNet;
use pano_learn::components::{load_gt_components, subtract, Components};
use pano_learn::data::read_srgb;
use pano_learn::diffuse::DiffuseNet;
use pano_learn::eval_removal::{
    ambient_row, diffuse_row, peak_specular, strong_scenes, AmbientRow, DiffuseRow,
};
use pano_learn::hires::{bicubic, upsample_components, HiresParams};
use pano_learn::image_metrics::psnr;
use pano_learn::manifest;
use pano_learn::net::Net;
use pano_learn::shading_ratio::apply_shading_ratio;
use pano_learn::train_removal::RemovalSample;
use pano_synth::sheet::{panel, tile};
use serde_json::{json, Map};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

#[derive(clap::Args, Clone)]
pub struct RemovalEvalCommon {
    /// Held-out scene folders (`panodecomp synth --seed 9001`).
    #[arg(long)]
    data: PathBuf,
    #[arg(long, default_value_t = 10_000)]
    limit: usize,
    /// Folder of the shipped weights (effects, semantic_student, diffuse, ambient).
    #[arg(long, default_value = "models")]
    models: PathBuf,
    /// Folder of the variants' weights (ablations, supervised, hybrid); default --models.
    #[arg(long)]
    variants: Option<PathBuf>,
    /// Store the figures in <models>/manifest.json.
    #[arg(long)]
    update_manifest: bool,
    /// Also write the report as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Specular / sunlight inputs from degraded ground truth instead of the effects
    /// network (development only, until the effects network exists).
    #[arg(long)]
    standin: bool,
}

#[derive(clap::Args)]
pub struct SheetArgs {
    /// Pipeline output folders (one per panorama), in the order of the rows.
    #[arg(long, num_args = 1.., required = true)]
    dirs: Vec<PathBuf>,
    /// Panel height of the full panoramas.
    #[arg(long, default_value_t = 128)]
    panel_height: usize,
    #[arg(long)]
    out: PathBuf,
}

#[derive(clap::Args)]
pub struct AmbientEvalArgs {
    #[command(flatten)]
    common: RemovalEvalCommon,
    /// Write a sheet (diffuse | naive | network | ground truth) of the sunniest scenes.
    #[arg(long)]
    pictures: Option<PathBuf>,
    #[arg(long, default_value_t = 4)]
    picture_scenes: usize,
}

#[derive(clap::Subcommand)]
pub enum RemovalEvalWhat {
    /// The paper's Table 2: diffuse PSNR (all / strong scenes) and SSIM.
    Diffuse(RemovalEvalCommon),
    /// The ambient (inpainting) network against naive sunlight subtraction.
    Ambient(AmbientEvalArgs),
    /// Guided upsampling of the components against bicubic, at the scenes' size.
    Hires(RemovalEvalCommon),
    /// A picture sheet of pipeline output folders (input, spec, sunlight, diffuse, ambient,
    /// high-resolution crops).
    RemovalSheet(SheetArgs),
}

/// `panodecomp eval diffuse|ambient|hires|removal-sheet`.
pub fn eval(w: RemovalEvalWhat) -> anyhow::Result<ExitCode> {
    match w {
        RemovalEvalWhat::Diffuse(a) => eval_diffuse(a),
        RemovalEvalWhat::Ambient(a) => eval_ambient(a),
        RemovalEvalWhat::Hires(a) => eval_hires(a),
        RemovalEvalWhat::RemovalSheet(a) => sheet(a),
    }
}

fn predictors(a: &RemovalEvalCommon) -> anyhow::Result<Predictors> {
    let effects = pano_learn::effects_model::shipped_in(&a.models);
    let effects = if a.standin {
        None
    } else {
        Some(effects.as_path())
    };
    Predictors::load(effects, &a.models.join("semantic_student.safetensors"))
}

fn held_out(a: &RemovalEvalCommon) -> anyhow::Result<(Predictors, Vec<RemovalSample>)> {
    let pred = predictors(a)?;
    let s = synthetic_samples(&a.data, a.limit, None, &pred)
        .with_context(|| format!("held-out scenes of {}", a.data.display()))?;
    if let Some(bad) = s
        .iter()
        .find(|s| super::provenance::scene_seed(&s.id) != Some(super::provenance::HELD_OUT_SEED))
    {
        eprintln!(
            "warning: {} is not a held-out scene (seed 9001): the figures are not held-out",
            bad.id
        );
    }
    Ok((pred, s))
}

fn gt(s: &RemovalSample) -> anyhow::Result<&Components> {
    s.gt.as_ref()
        .with_context(|| format!("{} has no ground truth", s.id))
}

fn load_diffuse(path: &Path) -> anyhow::Result<Option<DiffuseNet>> {
    if !path.is_file() {
        eprintln!("{} not found: row skipped", path.display());
        return Ok(None);
    }
    let net = Net::load(path).with_context(|| format!("loading {}", path.display()))?;
    Ok(Some(DiffuseNet::new(net)?))
}

/// The rows of Table 2 after the naive one: (label, weights stem, folder is variants).
const DIFFUSE_ROWS: &[(&str, &str, bool)] = &[
    ("full without L_adv", "diffuse_no_adv", true),
    ("full without L_recon", "diffuse_no_recon", true),
    ("full without L_perc", "diffuse_no_perc", true),
    ("full without L_excl", "diffuse_no_excl", true),
    ("full (paper's loss)", "diffuse_paper", true),
    ("supervised", "diffuse_supervised", true),
    ("hybrid", "diffuse_hybrid", true),
    ("shipped (models/diffuse)", "diffuse", false),
];

fn print_diffuse(r: &DiffuseRow) {
    println!(
        "{:<28} {:>9.2} {:>12.2} {:>7.4}",
        r.name, r.psnr_all, r.psnr_strong, r.ssim
    );
}

fn eval_diffuse(a: RemovalEvalCommon) -> anyhow::Result<ExitCode> {
    let t0 = Instant::now();
    let (_, samples) = held_out(&a)?;
    let gts: Vec<&Image> = samples
        .iter()
        .map(|s| gt(s).map(|g| &g.diffuse))
        .collect::<anyhow::Result<_>>()?;
    let peaks: Vec<f32> = samples
        .iter()
        .map(|s| gt(s).map(|g| peak_specular(&g.spec)))
        .collect::<anyhow::Result<_>>()?;
    let strong = strong_scenes(&peaks);
    let n_strong = strong.iter().filter(|&&s| s).count();
    let (h, w) = (samples[0].rgb.height, samples[0].rgb.width);
    println!(
        "held-out split: {} scenes of {h}x{w} from {}; strong = the {n_strong} with the highest peak specular",
        samples.len(),
        a.data.display()
    );
    println!(
        "{:<28} {:>9} {:>12} {:>7}",
        "diffuse", "PSNR all", "PSNR strong", "SSIM"
    );
    let mut rows = Vec::new();
    let naive: Vec<Image> = samples.iter().map(|s| subtract(&s.rgb, &s.spec)).collect();
    rows.push(diffuse_row("naive I - I_spec", &naive, &gts, &strong));
    print_diffuse(&rows[0]);
    let vdir = a.variants.clone().unwrap_or_else(|| a.models.clone());
    for &(label, stem, variant) in DIFFUSE_ROWS {
        let dir = if variant { &vdir } else { &a.models };
        let Some(net) = load_diffuse(&weights(dir, stem))? else {
            continue;
        };
        let preds: Vec<Image> = samples
            .iter()
            .map(|s| net.remove(&s.rgb, &s.spec))
            .collect::<Result<_, _>>()?;
        let r = diffuse_row(label, &preds, &gts, &strong);
        print_diffuse(&r);
        rows.push(r);
    }
    println!("paper (full method, real data): PSNR all 33.3, strong 25.3");
    println!("({:.0} s)", t0.elapsed().as_secs_f64());
    let report = json!({"split": {"data": a.data.display().to_string(), "scenes": samples.len(),
        "size": format!("{h}x{w}"), "strong_scenes": n_strong}, "rows": rows});
    finish(&a, "diffuse", "table2", report)
}

fn finish(
    a: &RemovalEvalCommon,
    model: &str,
    key: &str,
    report: serde_json::Value,
) -> anyhow::Result<ExitCode> {
    if let Some(p) = &a.json {
        std::fs::write(p, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    if a.update_manifest {
        let mp = a.models.join("manifest.json");
        let mut f = Map::new();
        f.insert(key.into(), report);
        manifest::update(&mp, model, f)?;
        eprintln!("figures written to {} ({model}.{key})", mp.display());
    }
    Ok(ExitCode::SUCCESS)
}

fn load_shipped(models: &Path) -> anyhow::Result<(DiffuseNet, AmbientNet)> {
    let d = load_diffuse(&weights(models, "diffuse"))?
        .context("the shipped diffuse model models/diffuse.safetensors is needed")?;
    let p = weights(models, "ambient");
    let net = Net::load(&p).with_context(|| format!("loading {}", p.display()))?;
    Ok((d, AmbientNet::new(net)?))
}

/// The coarse sunlight mask the `coarse_masks` stage makes (predicted semantics, coarse
/// sun search on the photo), which the pipeline's ambient stage adds to its region.
pub fn coarse_hint(rgb: &Image, sem: &pano_core::Grid<u8>) -> Option<pano_core::Grid<bool>> {
    let search = pano_lighting::SunSearch::new(sem).ok()?;
    let c = search
        .coarse(rgb, &pano_lighting::CoarseParams::default())
        .ok()?;
    Some(search.sunlight_mask(&c, &pano_lighting::SunMaskParams::default()))
}

fn print_ambient(r: &AmbientRow) {
    println!(
        "{:<26} {:>14.2} {:>10.2} {:>10.2} {:>8.3} {:>14.2}",
        r.name,
        r.psnr_sunlit,
        r.psnr_sunlit_saturated,
        r.psnr_sunlit_unsaturated,
        r.bias_sunlit,
        r.psnr_all
    );
}

fn eval_ambient(a: AmbientEvalArgs) -> anyhow::Result<ExitCode> {
    let c = &a.common;
    let (_, samples) = held_out(c)?;
    let (dnet, mut anet) = load_shipped(&c.models)?;
    // The shipped stage is `AmbientNet`'s default, with or without the shading ratio;
    // every row but the naive ones starts from the same network output.
    let shipped_ratio = anet.ratio.is_some();
    let ratio = anet.ratio.take().unwrap_or_default();
    let shipped = |ratio_row: bool| {
        if ratio_row == shipped_ratio {
            " (shipped)"
        } else {
            ""
        }
    };
    let fill = pano_learn::shading_ratio::RatioParams {
        fill_saturated: true,
        ..ratio
    };
    let mut diffuse = Vec::new();
    let mut naive = Vec::new();
    let mut naive_ratio = Vec::new();
    let mut free_net = Vec::new();
    let mut net_pred = Vec::new();
    let mut net_ratio = Vec::new();
    let mut net_ratio_fill = Vec::new();
    let mut net = Vec::new();
    for s in &samples {
        let d = dnet.remove(&s.rgb, &s.spec)?;
        let n = subtract(&d, &s.sunlight);
        // The predicted sunlit region, as the network re-paints it without the hint.
        let (pred_only, pred_region) = anet.remove(&d, &s.sunlight, &s.semantic, None)?;
        let mut nr = n.clone();
        apply_shading_ratio(&mut nr, &d, &s.sunlight, &s.semantic, &pred_region, &ratio);
        naive_ratio.push(nr);
        naive.push(n);
        net_pred.push(pred_only);
        let hint = coarse_hint(&s.rgb, &s.semantic);
        // One network call for the shipped clamp and for the network free to brighten the
        // naive estimate too (session 5's clamp).
        let corr = anet.correction(&d, &s.sunlight, &s.semantic, hint.as_ref())?;
        free_net.push(corr.apply(&d, false));
        let a = corr.apply(&d, anet.darken_only);
        let dk = anet.darken_only;
        net_ratio.push(corr.ambient(&d, &s.sunlight, &s.semantic, dk, Some(&ratio)));
        net_ratio_fill.push(corr.ambient(&d, &s.sunlight, &s.semantic, dk, Some(&fill)));
        net.push(a);
        diffuse.push(d);
    }
    let gts: Vec<&Components> = samples.iter().map(gt).collect::<anyhow::Result<_>>()?;
    let inputs: Vec<&Image> = samples.iter().map(|s| &s.rgb).collect();
    let rows = [
        ambient_row("naive I_diff - I_sunl", &naive, &gts, &inputs),
        ambient_row("naive + shading ratio", &naive_ratio, &gts, &inputs),
        ambient_row("network free to brighten", &free_net, &gts, &inputs),
        ambient_row("network, predicted region", &net_pred, &gts, &inputs),
        ambient_row(
            &format!("network alone{}", shipped(false)),
            &net,
            &gts,
            &inputs,
        ),
        ambient_row("+ ratio, saturated filled", &net_ratio_fill, &gts, &inputs),
        ambient_row(
            &format!("network + ratio{}", shipped(true)),
            &net_ratio,
            &gts,
            &inputs,
        ),
    ];
    println!(
        "held-out split: {} scenes, {} with a sunlit region; inputs: shipped diffuse, predicted sunlight and semantics",
        samples.len(),
        rows[0].sunlit_scenes
    );
    println!(
        "{:<26} {:>14} {:>10} {:>10} {:>8} {:>14}",
        "ambient", "PSNR sunlit", "saturated", "unsat.", "bias", "PSNR image"
    );
    rows.iter().for_each(print_ambient);
    if let Some(p) = &a.pictures {
        // The sunniest scenes by ground-truth sunlit area.
        let mut order: Vec<usize> = (0..samples.len()).collect();
        let area = |k: usize| {
            gts[k]
                .sunlight
                .data
                .iter()
                .filter(|&&v| v > 4.0 / 255.0)
                .count()
        };
        order.sort_by_key(|&k| std::cmp::Reverse(area(k)));
        let mut panels = Vec::new();
        let ph = 128;
        for &k in order.iter().take(a.picture_scenes) {
            panels.push(panel(
                &diffuse[k],
                ph,
                &format!("{} diffuse", samples[k].id),
            ));
            panels.push(panel(&naive[k], ph, "naive diffuse - sunlight"));
            panels.push(panel(
                &net[k],
                ph,
                &format!("inpainting network alone{}", shipped(false)),
            ));
            panels.push(panel(
                &net_ratio[k],
                ph,
                &format!("network + shading ratio{}", shipped(true)),
            ));
            panels.push(panel(&gts[k].ambient, ph, "ground truth ambient"));
        }
        pano_core::io::write_png8(p, &tile(&panels, 5))?;
        eprintln!("pictures: {}", p.display());
    }
    let report = json!({"split": {"data": c.data.display().to_string(), "scenes": samples.len()}, "rows": rows});
    finish(c, "ambient", "eval", report)
}

/// The working-size photo the decode stage makes of a full-resolution one (area resize in
/// linear light, 8-bit sRGB).
fn working_size(full: &Image, height: usize) -> Image {
    let lin = full.map(color::srgb_to_linear);
    resize_area(&lin, height, 2 * height).map(|v| color::quantize8(color::linear_to_srgb(v)))
}

fn eval_hires(a: RemovalEvalCommon) -> anyhow::Result<ExitCode> {
    let hp = HiresParams::default();
    let pred = predictors(&a)?;
    let (dnet, anet) = load_shipped(&a.models)?;
    let dirs: Vec<PathBuf> = pano_learn::data::scene_dirs(&a.data)?
        .into_iter()
        .take(a.limit)
        .collect();
    let names = ["spec", "sunlight", "diffuse", "ambient"];
    // [pipeline | from ground truth] x [guided | bicubic] x component: (sum PSNR, n)
    let mut sums = [[[(0.0f64, 0usize); 4]; 2]; 2];
    let mut times = Vec::new();
    let mut size = (0, 0);
    for d in &dirs {
        let full = read_srgb(&d.join("rgb.png"))?;
        let g = load_gt_components(d)?;
        size = (full.height, full.width);
        if full.height < 256 {
            bail!(
                "{}: hires evaluation needs scenes above 256x512",
                d.display()
            );
        }
        let rgb = working_size(&full, 256);
        let id = d
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let gt_small = Components {
            diffuse: resize_area(&g.diffuse, 256, 512),
            ambient: resize_area(&g.ambient, 256, 512),
            spec: resize_area(&g.spec, 256, 512),
            sunlight: resize_area(&g.sunlight, 256, 512),
        };
        let (spec, sun, sem) = pred.predict(&id, &rgb, Some(&gt_small))?;
        let diffuse = dnet.remove(&rgb, &spec)?;
        let hint = coarse_hint(&rgb, &sem);
        let (ambient, _) = anet.remove(&diffuse, &sun, &sem, hint.as_ref())?;
        let gt_lo = (gt_small.diffuse.clone(), gt_small.ambient.clone());
        for (src, (dl, al)) in [(0, (&diffuse, &ambient)), (1, (&gt_lo.0, &gt_lo.1))] {
            let t = Instant::now();
            let hi = upsample_components(&full, &rgb, dl, al, &hp);
            if src == 0 {
                times.push(t.elapsed().as_secs_f64());
            }
            let lo = pano_learn::components::additive_8bit(&rgb, dl.clone(), al.clone());
            let bc = bicubic(&full, &lo);
            for (m, c) in [(0, &hi), (1, &bc)] {
                let comps = [&c.spec, &c.sunlight, &c.diffuse, &c.ambient];
                let gts = [&g.spec, &g.sunlight, &g.diffuse, &g.ambient];
                for k in 0..4 {
                    let v = psnr(comps[k], gts[k], None).unwrap_or(f64::NAN);
                    sums[src][m][k].0 += v;
                    sums[src][m][k].1 += 1;
                }
            }
        }
    }
    println!(
        "{} scenes of {}x{} from {} (working size 256x512); PSNR against the ground truth at full size",
        dirs.len(),
        size.0,
        size.1,
        a.data.display()
    );
    println!(
        "{:<44} {:>8} {:>9} {:>8} {:>8}",
        "hires", names[0], names[1], names[2], names[3]
    );
    let mut rows = Vec::new();
    for (src, sname) in [
        (0, "pipeline components"),
        (1, "ground-truth components at 256x512"),
    ] {
        for (m, mname) in [(0, "guided"), (1, "bicubic")] {
            let v: Vec<f64> = sums[src][m]
                .iter()
                .map(|(s, n)| s / (*n).max(1) as f64)
                .collect();
            let label = format!("{sname}, {mname}");
            println!(
                "{label:<44} {:>8.2} {:>9.2} {:>8.2} {:>8.2}",
                v[0], v[1], v[2], v[3]
            );
            rows.push(json!({"row": label, "spec": v[0], "sunlight": v[1], "diffuse": v[2], "ambient": v[3]}));
        }
    }
    let mean_t = times.iter().sum::<f64>() / times.len().max(1) as f64;
    println!(
        "guided upsampling: {:.2} s per panorama on {} threads (mean of {})",
        mean_t,
        rayon::current_num_threads(),
        times.len()
    );
    let report = json!({"data": a.data.display().to_string(), "scenes": dirs.len(),
        "size": format!("{}x{}", size.0, size.1), "rows": rows, "seconds_per_panorama": mean_t,
        "threads": rayon::current_num_threads()});
    finish(&a, "ambient", "hires", report)
}

/// A 2:1 crop of `img` of `h` rows at (top, left) (columns wrap).
fn crop(img: &Image, top: usize, left: usize, h: usize) -> Image {
    let w = 2 * h;
    let mut out = Image::new(h, w, img.channels);
    for i in 0..h {
        for j in 0..w {
            let s = img.index((top + i).min(img.height - 1), (left + j) % img.width);
            let o = out.index(i, j);
            out.data[o..o + img.channels].copy_from_slice(&img.data[s..s + img.channels]);
        }
    }
    out
}

fn sheet(a: SheetArgs) -> anyhow::Result<ExitCode> {
    let names = ["rgb", "spec", "sunlight", "diffuse", "ambient"];
    let mut panels = Vec::new();
    for d in &a.dirs {
        let id = d
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        for n in names {
            let img = read_srgb(&d.join(format!("{n}.png")))
                .with_context(|| format!("{}: {n}.png", d.display()))?;
            let label = if n == "rgb" {
                id.clone()
            } else {
                n.to_string()
            };
            panels.push(panel(&img, a.panel_height, &label));
        }
        // A crop of the floor below the centre column at full resolution (hires/) and
        // the same region of the working-size diffuse, upsampled by pixel repetition.
        let hd = read_srgb(&d.join("hires/diffuse.png"))
            .with_context(|| format!("{}: hires/diffuse.png", d.display()))?;
        let lo = read_srgb(&d.join("diffuse.png"))?;
        let ch = hd.height / 4;
        let (top, left) = (hd.height * 5 / 8, hd.width / 2 - ch);
        let f = lo.height as f64 / hd.height as f64;
        let lo_crop = crop(
            &lo,
            (top as f64 * f) as usize,
            (left as f64 * f) as usize,
            ((ch as f64 * f) as usize).max(1),
        );
        panels.push(panel(
            &crop(&hd, top, left, ch),
            a.panel_height,
            &format!("hires diffuse {}x{}", hd.height, hd.width),
        ));
        panels.push(panel(&lo_crop, a.panel_height, "working-size diffuse"));
    }
    pano_core::io::write_png8(&a.out, &tile(&panels, names.len() + 2))?;
    eprintln!("{}", a.out.display());
    Ok(ExitCode::SUCCESS)
}
