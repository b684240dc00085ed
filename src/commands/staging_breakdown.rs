//! `eval staging --breakdown`: where the floor edit's error lies. The whole-image squared
//! error of the staged image against the re-render is split by region (floor, walls,
//! ceiling, the rest), and on the floor by term: the PSNR the image would reach if one
//! staged term (ambient, direct sun, specular) of the floor pixels were replaced by the
//! re-render's own term, or if the walls were (or kept the input's light). Evaluation only: it reads the re-render's
//! components.

use glam::Vec3A;
use pano_core::{semantic, Image};
use pano_staging::components::encode;
use pano_staging::floor::FloorResult;
use pano_staging::metrics::psnr;
use pano_staging::Scene;

/// Named figures of one scene, in a fixed order.
pub type Figures = Vec<(&'static str, f64)>;

fn px(img: &Image, k: usize) -> Vec3A {
    Vec3A::new(img.data[3 * k], img.data[3 * k + 1], img.data[3 * k + 2])
}

/// The breakdown of one scene: `gt` is the re-rendered total (8-bit, as scored),
/// `parts` its linear components `[ambient, sun, spec]`, `class` the scene's semantics.
pub fn floor_breakdown(
    r: &FloorResult,
    sc: &Scene,
    gt: &Image,
    parts: &[Image; 3],
    class: &[u8],
) -> Figures {
    let n = class.len();
    let (h, w) = (gt.height, gt.width);
    // Squared error per region, as a share of the whole image's.
    let mut se = [0.0f64; 4];
    for (k, &c) in class.iter().enumerate() {
        let region = match c {
            semantic::FLOOR => 0,
            semantic::WALL => 1,
            semantic::CEILING => 2,
            _ => 3,
        };
        for ch in 0..3 {
            let i = 3 * k + ch;
            se[region] += ((r.rgb.data[i] - gt.data[i]) as f64).powi(2);
        }
    }
    let total: f64 = se.iter().sum::<f64>().max(1e-30);
    let swap = |floor_term: Option<usize>, walls: bool| -> f64 {
        let lin: Vec<Vec3A> = (0..n)
            .map(|k| {
                let mut t = [r.ambient[k], r.sun[k], r.spec[k]];
                let is_floor = class[k] == semantic::FLOOR;
                match floor_term {
                    Some(m) if is_floor && m < 3 => t[m] = px(&parts[m], k),
                    Some(_) if is_floor => {
                        t = [px(&parts[0], k), px(&parts[1], k), px(&parts[2], k)]
                    }
                    _ => {}
                }
                if walls && !is_floor {
                    t = [px(&parts[0], k), px(&parts[1], k), px(&parts[2], k)];
                }
                t[0] + t[1] + t[2]
            })
            .collect();
        psnr(&encode(&lin, h, w), gt)
    };
    // The other surfaces as in the input (no bounce change).
    let unbounced: Vec<Vec3A> = (0..n)
        .map(|k| {
            if class[k] == semantic::FLOOR {
                r.ambient[k] + r.sun[k] + r.spec[k]
            } else {
                sc.a[k] + sc.s[k] + sc.p[k]
            }
        })
        .collect();
    let unbounced = psnr(&encode(&unbounced, h, w), gt);
    // Mean linear ratio staged / re-rendered of each floor term (luminance, where the
    // re-render's term is not tiny).
    let ratio = |m: usize| -> f64 {
        let (mut s, mut c) = (0.0f64, 0usize);
        for k in (0..n).filter(|&k| class[k] == semantic::FLOOR) {
            let t = [r.ambient[k], r.sun[k], r.spec[k]][m];
            let g = px(&parts[m], k);
            let (lt, lg) = (t.x + t.y + t.z, g.x + g.y + g.z);
            if lg > 0.01 {
                s += (lt / lg) as f64;
                c += 1;
            }
        }
        if c == 0 {
            f64::NAN
        } else {
            s / c as f64
        }
    };
    vec![
        ("psnr", psnr(&r.rgb, gt)),
        ("share floor", se[0] / total),
        ("share walls", se[1] / total),
        ("share ceiling", se[2] / total),
        ("share rest", se[3] / total),
        ("psnr | floor ambient exact", swap(Some(0), false)),
        ("psnr | floor sun exact", swap(Some(1), false)),
        ("psnr | floor spec exact", swap(Some(2), false)),
        ("psnr | floor exact", swap(Some(3), false)),
        ("psnr | non-floor exact", swap(None, true)),
        ("psnr | non-floor unbounced", unbounced),
        ("floor ambient staged/true", ratio(0)),
        ("floor sun staged/true", ratio(1)),
        ("floor spec staged/true", ratio(2)),
        ("source scale", r.source_scale as f64),
        (
            "input floor albedo (HDR)",
            r.albedo_in
                .map_or(f64::NAN, |a| ((a[0] + a[1] + a[2]) / 3.0) as f64),
        ),
    ]
}

/// Running means of the figures over scenes (NaN entries skipped).
#[derive(Default)]
pub struct Means {
    sums: Vec<(&'static str, f64, usize)>,
}

impl Means {
    pub fn add(&mut self, f: &Figures) {
        if self.sums.is_empty() {
            self.sums = f.iter().map(|(n, _)| (*n, 0.0, 0)).collect();
        }
        for ((_, s, c), (_, v)) in self.sums.iter_mut().zip(f) {
            if v.is_finite() {
                *s += v;
                *c += 1;
            }
        }
    }

    pub fn print(&self, title: &str) {
        eprintln!("{title}");
        for (n, s, c) in &self.sums {
            eprintln!("  {n:<28} {:>8.3}  ({c} scenes)", s / (*c).max(1) as f64);
        }
    }
}

/// One line of a scene's figures.
pub fn line(f: &Figures) -> String {
    f.iter()
        .map(|(n, v)| format!("{n}={v:.3}"))
        .collect::<Vec<_>>()
        .join(" ")
}
