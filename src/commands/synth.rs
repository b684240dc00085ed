//! `panodecomp synth`: renders synthetic empty rooms with ground truth into `--out/<id>/`,
//! optionally with contact sheets; `panodecomp bench synth`: rendering throughput.

use anyhow::{bail, Context};
use pano_core::io::{self, ReadOptions};
use pano_synth::{scene_id, sheet, with_threads, Synth, SynthConfig};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Mutex;
use std::time::Instant;

const DEFAULT_TEXTURES: &str = "../shared/data/textures";
const DEFAULT_OUTDOOR: &str = "../shared/data/outdoor";

#[derive(clap::Args)]
#[command(
    after_help = "Each scene folder holds rgb.png (camera image: noise + JPEG), semantic.png, \
semantic_color.png, diffuse.png, ambient.png, spec.png, sunlight.png (8-bit sRGB, additive: clean \
image = diffuse + spec, diffuse = ambient + sunlight), image_hdr.exr, diffuse_hdr.exr, ambient_hdr.exr \
(linear camera units, 1 = clip), gt_sun_mask.png, gt_spec_mask.png (0/255), sun.json, layout.json \
(camera frame, metres) and scene.json. The same --seed gives byte-identical files."
)]
pub struct SynthArgs {
    /// Number of scenes.
    #[arg(long, default_value_t = 8)]
    count: u64,
    /// Run seed; scene k of a seed is the same whatever --count or --first is.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Index of the first scene.
    #[arg(long, default_value_t = 0)]
    first: u64,
    /// Panorama size HxW (2:1), e.g. 256x512 or 1024x2048.
    #[arg(long, default_value = "256x512", value_parser = panodecomp::pipeline::parse_size)]
    size: (usize, usize),
    /// Output folder; scene k goes to OUT/synth_s<seed>_<k>/.
    #[arg(long)]
    out: PathBuf,
    /// Folder of floor textures (.jpg/.png); `none` for procedural materials only.
    /// Default: ../shared/data/textures when it exists.
    #[arg(long)]
    textures: Option<String>,
    /// Folder of outdoor HDR panoramas (.hdr/.exr) seen through the windows; `none` for the
    /// procedural sky only. Default: ../shared/data/outdoor when it exists.
    #[arg(long)]
    outdoor: Option<String>,
    /// Worker threads (0 = one per core).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Sub-pixel rays per axis.
    #[arg(long, default_value_t = 2)]
    supersampling: usize,
    /// Share of the scenes drawn as large open spaces (halls, open-plan floors: 4.8-22 m,
    /// ceilings up to 5.8 m, more windows and lamps). 0 renders every recorded split as it
    /// was; the training sets of issue 13 use 0.2 (`pano_synth::generate::hall_of`).
    #[arg(long, default_value_t = 0.0)]
    hall_fraction: f64,
    /// GGX reflection rays per sub-pixel ray on glossy floors (default 8, 4 above 512 rows).
    #[arg(long)]
    spec_samples: Option<usize>,
    /// Also write a contact sheet of one scene with all its components to this PNG.
    #[arg(long)]
    sheet: Option<PathBuf>,
    /// Which rendered scene (offset from --first) goes on --sheet.
    #[arg(long, default_value_t = 0)]
    sheet_index: u64,
    /// Folder of real HDR panoramas (.hdr/.exr) to tone-map next to the synthetic images.
    #[arg(long)]
    compare_real: Option<PathBuf>,
    /// Write the synthetic-vs-real comparison sheet (up to 8 scenes) to this PNG.
    #[arg(long)]
    sheet_compare: Option<PathBuf>,
    /// Panel height (pixels) of the sheets.
    #[arg(long, default_value_t = 128)]
    panel_height: usize,
}

fn textures_dir(arg: &Option<String>) -> Option<PathBuf> {
    data_dir(arg, DEFAULT_TEXTURES)
}

/// `none` -> no folder; a path -> that folder; absent -> `default` when it exists.
fn data_dir(arg: &Option<String>, default: &str) -> Option<PathBuf> {
    match arg.as_deref() {
        Some("none") => None,
        Some(p) => Some(PathBuf::from(p)),
        None => Some(PathBuf::from(default)).filter(|p| p.is_dir()),
    }
}

fn write_png(path: &Path, img: &pano_core::Image) -> anyhow::Result<()> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("creating {}", parent.display()))?;
    }
    io::write_png8(path, img).with_context(|| format!("writing {}", path.display()))
}

/// Reads every `.hdr`/`.exr` panorama of a folder, sorted by name.
fn read_real(dir: &Path) -> anyhow::Result<Vec<(String, pano_core::Image)>> {
    let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("reading {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| matches!(p.extension().and_then(|x| x.to_str()), Some("hdr" | "exr")))
        .collect();
    paths.sort();
    let mut out = Vec::new();
    for p in paths {
        let d = io::read_image(&p, &ReadOptions::default())
            .with_context(|| format!("reading {}", p.display()))?;
        let name = p
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        out.push((name, d.image));
    }
    Ok(out)
}

pub fn run(args: SynthArgs) -> anyhow::Result<ExitCode> {
    let (h, w) = args.size;
    let mut cfg = SynthConfig::new(h, w);
    cfg.textures_dir = textures_dir(&args.textures);
    cfg.outdoor_dir = data_dir(&args.outdoor, DEFAULT_OUTDOOR);
    cfg.supersampling = args.supersampling;
    cfg.hall_fraction = args.hall_fraction;
    if let Some(n) = args.spec_samples {
        cfg.spec_samples = n;
    }
    let synth = Synth::new(cfg).context("setting up the renderer")?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let indices: Vec<u64> = (args.first..args.first + args.count).collect();
    let failures = Mutex::new(Vec::new());
    let sheet_scene = Mutex::new(None);
    let compare = Mutex::new(Vec::new());
    let want_sheet = args.sheet.is_some();
    let want_compare = args.sheet_compare.is_some();
    let t0 = Instant::now();
    let (_, threads) = with_threads(args.threads, || {
        synth.render_many(args.seed, &indices, |k, res| {
            let id = scene_id(args.seed, k);
            let outcome = res.and_then(|scene| {
                scene.write_to(&args.out.join(&id))?;
                if want_sheet && k == args.first + args.sheet_index {
                    if let Ok(mut s) = sheet_scene.lock() {
                        *s = Some(sheet::scene_sheet(&scene, args.panel_height));
                    }
                }
                if want_compare && k < args.first + 8 {
                    if let Ok(mut c) = compare.lock() {
                        c.push((k, scene.rgb.clone()));
                    }
                }
                Ok(())
            });
            match outcome {
                Ok(()) => eprintln!("{id}: done"),
                Err(e) => {
                    eprintln!("{id}: FAILED: {e}");
                    if let Ok(mut f) = failures.lock() {
                        f.push(id);
                    }
                }
            }
        })
    })?;
    let secs = t0.elapsed().as_secs_f64();
    eprintln!(
        "rendered {} scenes of {h}x{w} in {secs:.1} s ({:.3} scenes/s, {threads} threads) into {}",
        args.count,
        args.count as f64 / secs.max(1e-9),
        args.out.display()
    );
    if let (Some(path), Some(img)) = (&args.sheet, sheet_scene.into_inner().ok().flatten()) {
        write_png(path, &img)?;
        eprintln!("wrote {}", path.display());
    }
    if let Some(path) = &args.sheet_compare {
        let mut synth_imgs = compare.into_inner().unwrap_or_default();
        synth_imgs.sort_by_key(|(k, _)| *k);
        let named: Vec<(String, pano_core::Image)> = synth_imgs
            .into_iter()
            .map(|(k, im)| (format!("synth {k}"), im))
            .collect();
        let real = match &args.compare_real {
            Some(d) => read_real(d)?,
            None => {
                bail!("--sheet-compare needs --compare-real DIR (a folder of real .hdr panoramas)")
            }
        };
        let img = sheet::compare_sheet(&named, &real, args.panel_height, 4);
        write_png(path, &img)?;
        eprintln!("wrote {}", path.display());
    }
    let failed = failures.into_inner().unwrap_or_default();
    if failed.is_empty() {
        Ok(ExitCode::SUCCESS)
    } else {
        eprintln!("{} of {} scenes failed", failed.len(), args.count);
        Ok(ExitCode::from(3))
    }
}

#[derive(clap::Args)]
pub struct SynthBenchArgs {
    /// Sizes to measure, comma-separated HxW.
    #[arg(long, default_value = "256x512,1024x2048", value_delimiter = ',', value_parser = panodecomp::pipeline::parse_size)]
    sizes: Vec<(usize, usize)>,
    /// Scenes per size at 256x512 (a quarter of it, at least 2, above 512 rows).
    #[arg(long, default_value_t = 16)]
    count: u64,
    /// Worker threads (0 = one per core).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Run seed.
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Folder of floor textures; `none` for procedural only (default as for `synth`).
    #[arg(long)]
    textures: Option<String>,
}

/// CPU seconds (user + system) used by this process so far, where `/proc` tells (Linux,
/// 100 ticks per second); used to report a figure that does not depend on machine load.
pub(crate) fn cpu_seconds() -> Option<f64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
    let rest = stat.rsplit_once(')')?.1;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let utime: f64 = f.get(11)?.parse().ok()?;
    let stime: f64 = f.get(12)?.parse().ok()?;
    Some((utime + stime) / 100.0)
}

pub fn bench(args: SynthBenchArgs) -> anyhow::Result<ExitCode> {
    for &(h, w) in &args.sizes {
        let mut cfg = SynthConfig::new(h, w);
        cfg.textures_dir = textures_dir(&args.textures);
        let synth = Synth::new(cfg).context("setting up the renderer")?;
        let count = if h > 512 {
            (args.count / 4).max(2)
        } else {
            args.count.max(1)
        };
        let indices: Vec<u64> = (0..count).collect();
        let errors = Mutex::new(Vec::new());
        let t0 = Instant::now();
        let c0 = cpu_seconds();
        let (_, threads) = with_threads(args.threads, || {
            synth.render_many(args.seed, &indices, |k, r| {
                // Include the encoding of every file, as `synth` does (without disk writes).
                let res = r.and_then(|s| s.encode_files().map(|f| f.len()));
                if let Err(e) = res {
                    if let Ok(mut v) = errors.lock() {
                        v.push(format!("scene {k}: {e}"));
                    }
                }
            })
        })?;
        let secs = t0.elapsed().as_secs_f64();
        let cpu = match (c0, cpu_seconds()) {
            (Some(a), Some(b)) => format!(", {:.2} CPU-s/scene", (b - a) / count as f64),
            _ => String::new(),
        };
        let errs = errors.into_inner().unwrap_or_default();
        if !errs.is_empty() {
            bail!("rendering failed: {}", errs.join("; "));
        }
        println!(
            "synth {h}x{w}: {count} scenes in {secs:.2} s = {:.3} scenes/s ({:.2} s/scene), {threads} threads{cpu}",
            count as f64 / secs,
            secs / count as f64
        );
    }
    Ok(ExitCode::SUCCESS)
}
