//! `panodecomp bench hires`: the time of the `hires` stage's work on one full-resolution
//! panorama (default 1024x2048): the guided upsampling of the components
//! ([`pano_learn::hires::upsample_components`]) and the encoding of its five PNG files,
//! median of `--reps` runs after a warm-up, wall and CPU seconds (all threads), with the
//! load average beside them.
//!
//! The working-size inputs stand in for the removal stages' outputs: the photo
//! area-resized to 256x512, a diffuse image 8% below it, and an ambient image that
//! darkens a sunlit patch of the floor (so the ambient pass runs, as on a sunny room).

use anyhow::Context;
use cpu_time::ProcessTime;
use pano_core::resize::resize_area;
use pano_core::{color, Image};
use pano_learn::hires::{upsample_components, HiresParams};
use serde_json::json;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

#[derive(clap::Args)]
pub struct HiresBenchArgs {
    /// A 2:1 8-bit photo (PNG/JPEG) used as the original; default a procedural
    /// textured panorama of `--height` rows.
    #[arg(long)]
    pub input: Option<PathBuf>,
    /// Rows of the procedural original (columns = 2 x rows).
    #[arg(long, default_value_t = 1024)]
    pub height: usize,
    /// Timed runs (after one warm-up); the median is reported.
    #[arg(long, default_value_t = 5)]
    pub reps: usize,
    /// Rayon threads (default: RAYON_NUM_THREADS or the cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// One JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// A deterministic textured 8-bit panorama: floor-like tiles, a wall gradient and
/// pixel noise (so the PNG encoder sees photo-like entropy).
fn procedural(h: usize) -> Image {
    let w = 2 * h;
    let mut img = Image::new(h, w, 3);
    let mut st = 0x9e37_79b9_7f4a_7c15u64;
    for i in 0..h {
        for j in 0..w {
            st = st
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let noise = ((st >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * 0.04;
            let tile = if (i / 16 + j / 32) % 2 == 0 {
                0.08
            } else {
                0.0
            };
            let floor = i > h / 2;
            let base = if floor {
                0.35 + tile
            } else {
                0.55 + 0.2 * i as f32 / h as f32
            };
            for c in 0..3 {
                let v = base + noise + 0.05 * c as f32;
                img.pixel_mut(i, j)[c] = color::quantize8(v);
            }
        }
    }
    img
}

fn load_avg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "unknown".into())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

pub fn bench(args: HiresBenchArgs) -> anyhow::Result<ExitCode> {
    let full = match &args.input {
        Some(p) => pano_learn::data::read_srgb(p).with_context(|| format!("{}", p.display()))?,
        None => procedural(args.height),
    };
    if full.channels != 3 || full.width != 2 * full.height || full.height < 256 {
        anyhow::bail!(
            "the original must be a 2:1 RGB image of at least 256 rows, got {}x{}x{}",
            full.height,
            full.width,
            full.channels
        );
    }
    let rgb = resize_area(&full, 256, 512);
    let diffuse = rgb.map(|v| color::quantize8(0.92 * v));
    let mut ambient = diffuse.clone();
    for i in 170..215 {
        for j in 180..300 {
            for v in ambient.pixel_mut(i, j) {
                *v = color::quantize8(0.7 * *v);
            }
        }
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads.unwrap_or(0))
        .build()?;
    let p = HiresParams::default();
    let load_start = load_avg();
    // Wall seconds and CPU seconds (all threads of the process: robust to other load).
    let (t_up, t_enc, threads) = pool.install(|| -> anyhow::Result<_> {
        let (mut up, mut enc) = (Vec::new(), Vec::new());
        for rep in 0..=args.reps {
            let (t, c) = (Instant::now(), ProcessTime::now());
            let hi = upsample_components(&full, &rgb, &diffuse, &ambient, &p);
            let t_up = (t.elapsed().as_secs_f64(), c.elapsed().as_secs_f64());
            let (t, c) = (Instant::now(), ProcessTime::now());
            let mut bytes = 0;
            for img in [&full, &hi.spec, &hi.sunlight, &hi.diffuse, &hi.ambient] {
                bytes += pano_core::io::encode_png8(img)?.len();
            }
            std::hint::black_box(bytes);
            if rep > 0 {
                up.push(t_up);
                enc.push((t.elapsed().as_secs_f64(), c.elapsed().as_secs_f64()));
            }
        }
        Ok((up, enc, rayon::current_num_threads()))
    })?;
    let med = |v: &[(f64, f64)], cpu: bool| {
        median(v.iter().map(|t| if cpu { t.1 } else { t.0 }).collect())
    };
    let (up, enc) = (med(&t_up, false), med(&t_enc, false));
    let (up_cpu, enc_cpu) = (med(&t_up, true), med(&t_enc, true));
    let load_end = load_avg();
    if args.json {
        let r = json!({"size": format!("{}x{}", full.height, full.width), "threads": threads,
            "reps": args.reps, "upsample_s": up, "png_encode_s": enc, "stage_s": up + enc,
            "upsample_cpu_s": up_cpu, "png_encode_cpu_s": enc_cpu, "stage_cpu_s": up_cpu + enc_cpu,
            "load_avg_start": load_start, "load_avg_end": load_end});
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        println!(
            "hires {}x{} ({} threads, median of {}; load {load_start} -> {load_end}): guided upsampling {:.3} s + 5 PNGs {:.3} s = {:.3} s per panorama (CPU {:.3} + {:.3} = {:.3} s)",
            full.height, full.width, threads, args.reps, up, enc, up + enc, up_cpu, enc_cpu, up_cpu + enc_cpu
        );
    }
    Ok(ExitCode::SUCCESS)
}
