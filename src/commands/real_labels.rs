//! `panodecomp real-labels`: tools for the hand-labelled real development set
//! (`data/real_labels/*.json`, see `pano_learn::real_labels`): `grid` writes each real
//! panorama tone-mapped with a labelled `[u, v]` grid (what the annotator reads polygon
//! vertices from), `overlay` writes each annotation blended over its photo and a sheet of
//! all of them (to check the labels by eye), optionally next to the student's prediction
//! (`docs/real_semantic_sheet.png`).

use anyhow::Context;
use pano_core::{io, resize, Image};
use pano_learn::data::{read_real_hdr, real_hdr_paths, tonemap_ldr};
use pano_learn::hdr::HdrEstimator;
use pano_learn::net::Net;
use pano_learn::postprocess::{postprocess, PostParams};
use pano_learn::real_labels::{load_real_set, overlay};
use pano_learn::segment::Segmenter;
use pano_synth::sheet;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct RealLabelsArgs {
    #[command(subcommand)]
    what: RealLabelsWhat,
}

#[derive(clap::Subcommand)]
enum RealLabelsWhat {
    /// Tone-mapped panoramas with a labelled [u, v] grid, for annotating.
    Grid {
        /// Folder of real HDR panoramas.
        #[arg(long, default_value = "../shared/data/real")]
        images: PathBuf,
        #[arg(long)]
        out: PathBuf,
        /// Output height (width = 2 x height).
        #[arg(long, default_value_t = 512)]
        height: usize,
        /// Also write crops of this many equal parts in u (over v 0.15..0.85), for reading
        /// vertices closely.
        #[arg(long, default_value_t = 0)]
        crops: usize,
    },
    /// Each annotation over its photo, and a sheet of all of them.
    Overlay {
        #[arg(long, default_value = "data/real_labels")]
        labels: PathBuf,
        /// Folders searched for the labelled images.
        #[arg(long, default_value = "../shared/data/real")]
        images: Vec<PathBuf>,
        #[arg(long)]
        out: PathBuf,
        #[arg(long, default_value_t = 512)]
        height: usize,
        /// Also write the sheet of all overlays (panels `--panel-height` high) here.
        #[arg(long)]
        sheet: Option<PathBuf>,
        #[arg(long, default_value_t = 192)]
        panel_height: usize,
        /// Add the post-processed student's prediction (HDR from the HDR network) from the
        /// models of this folder to the sheet.
        #[arg(long)]
        models: Option<PathBuf>,
    },
}

/// The student and HDR networks of a models folder.
struct Predictor {
    student: Segmenter,
    hdr: HdrEstimator,
}

impl Predictor {
    fn load(dir: &Path) -> anyhow::Result<Predictor> {
        let net = |n: &str| {
            let p = dir.join(n);
            Net::load(&p).with_context(|| format!("loading {}", p.display()))
        };
        Ok(Predictor {
            student: Segmenter::new(net("semantic_student.safetensors")?)?,
            hdr: HdrEstimator::new(net("hdr.safetensors")?)?,
        })
    }

    /// The post-processed student semantics of an sRGB panorama.
    fn predict(&self, rgb: &Image) -> anyhow::Result<pano_core::Grid<u8>> {
        let hdr = self.hdr.estimate(rgb)?;
        let (sem, _) = self.student.segment_pano(rgb)?;
        Ok(postprocess(&sem, Some(&hdr), &PostParams::default()))
    }
}

fn write_png(path: &Path, img: &Image) -> anyhow::Result<()> {
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(parent)
            .with_context(|| format!("creating {}", parent.display()))?;
    }
    let bytes = io::encode_png8(img).with_context(|| format!("encoding {}", path.display()))?;
    std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
}

/// Draws a grid line: every 1/32 of the width and 1/16 of the height, bright every 1/8.
fn draw_grid(img: &mut Image) {
    let (h, w) = (img.height, img.width);
    // A column (row) starts a new cell when its cell index differs from its predecessor's.
    let starts = |k: usize, n: usize, cells: usize| k == 0 || k * cells / n != (k - 1) * cells / n;
    for i in 0..h {
        for j in 0..w {
            let (on_u, on_v) = (starts(j, w, 32), starts(i, h, 16));
            if on_u || on_v {
                let major = (on_u && (j * 32 / w) % 4 == 0) || (on_v && (i * 16 / h) % 2 == 0);
                let p = img.pixel_mut(i, j);
                let c = if major {
                    [1.0, 0.2, 0.2]
                } else {
                    [1.0, 1.0, 0.3]
                };
                for k in 0..3 {
                    p[k] = 0.5 * p[k] + 0.5 * c[k];
                }
            }
        }
    }
    for k in (0..32).step_by(2) {
        let x = k * w / 32 + 2;
        let text = format!("{:02}", (k as f32 / 32.0 * 100.0).round() as u32);
        sheet::draw_label(img, &text, x, 2, 1);
        sheet::draw_label(img, &text, x, h / 2 + 2, 1);
        sheet::draw_label(img, &text, x, h - 10, 1);
    }
    for k in 1..16 {
        let y = k * h / 16 + 2;
        let text = format!("{:02}", (k as f32 / 16.0 * 100.0).round() as u32);
        sheet::draw_label(img, &text, 2, y, 1);
        sheet::draw_label(img, &text, w / 2 + 2, y, 1);
    }
}

pub fn run(args: RealLabelsArgs) -> anyhow::Result<ExitCode> {
    match args.what {
        RealLabelsWhat::Grid {
            images,
            out,
            height,
            crops,
        } => {
            for p in real_hdr_paths(&images)? {
                let hdr = read_real_hdr(&p).with_context(|| format!("reading {}", p.display()))?;
                let hdr = resize::resize_area(&hdr, height, 2 * height);
                let mut img = tonemap_ldr(&hdr);
                draw_grid(&mut img);
                let stem = p.file_stem().map(|s| s.to_string_lossy().into_owned());
                let dst = out.join(format!("{}.png", stem.unwrap_or_default()));
                write_png(&dst, &img)?;
                println!("wrote {}", dst.display());
                let (w, v0, v1) = (img.width, height * 15 / 100, height * 85 / 100);
                for c in 0..crops {
                    let (j0, j1) = (c * w / crops, (c + 1) * w / crops);
                    let mut part = Image::new(v1 - v0, j1 - j0, 3);
                    for i in v0..v1 {
                        for j in j0..j1 {
                            part.pixel_mut(i - v0, j - j0)
                                .copy_from_slice(img.pixel(i, j));
                        }
                    }
                    let name = format!("{}_part{c}.png", dst.with_extension("").display());
                    write_png(Path::new(&name), &part)?;
                }
            }
        }
        RealLabelsWhat::Overlay {
            labels,
            images,
            out,
            height,
            sheet: sheet_path,
            panel_height,
            models,
        } => {
            let predictor = models.as_deref().map(Predictor::load).transpose()?;
            let (scenes, missing) = load_real_set(&labels, &images, height, 2 * height)?;
            for m in &missing {
                eprintln!("{m}: not found in {images:?}, skipped");
            }
            let mut panels = Vec::new();
            for s in &scenes {
                let img = overlay(&s.rgb, &s.semantic, 0.45);
                let dst = out.join(format!("{}.png", s.id));
                write_png(&dst, &img)?;
                println!("wrote {}", dst.display());
                panels.push(sheet::panel(&s.rgb, panel_height, &s.id));
                panels.push(sheet::panel(&img, panel_height, "annotation"));
                if let Some(p) = &predictor {
                    let pred = p.predict(&s.rgb)?;
                    let img = overlay(&s.rgb, &pred, 0.45);
                    panels.push(sheet::panel(&img, panel_height, "student + post"));
                }
            }
            let cols = if predictor.is_some() { 3 } else { 2 };
            if let (Some(p), false) = (sheet_path, panels.is_empty()) {
                write_png(&p, &sheet::tile(&panels, cols))?;
                println!("wrote {}", p.display());
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}
