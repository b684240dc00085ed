//! More floors for domain randomisation: printed laminate planks and (polished or raw)
//! concrete, plus a wider range of wood tones and glossy lacquered wood (strong window
//! reflections) and more carpet colours. Albedos are linear; lookups take the footprint.

use crate::materials::{FloorMaterial, FloorPattern};
use crate::noise::{fbm, line_coverage};
use crate::rng::{hash, unit};
use crate::scene::Rgb;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// Printed laminate: uniform planks whose print repeats every `prints` planks.
pub fn laminate_albedo(
    x: f64,
    y: f64,
    fw: f64,
    (plank_width, plank_length, along_x): (f64, f64, bool),
    base: Rgb,
    prints: u64,
    salt: u64,
) -> Rgb {
    let (a, b) = if along_x { (x, y) } else { (y, x) };
    let row = (b / plank_width).floor();
    let fb = b - row * plank_width;
    let offset = unit(hash(&[row as i64 as u64, salt, 11])) * plank_length;
    let col = ((a + offset) / plank_length).floor();
    let fa = a + offset - col * plank_length;
    let print = hash(&[row as i64 as u64, col as i64 as u64, salt, 12]) % prints.max(1);
    let g = fbm(
        fa * 2.0 + 13.0 * print as f64,
        fb * 50.0 + 7.0 * print as f64,
        salt ^ 0x1A,
        5,
        fw * 50.0,
    );
    let tone = 1.0 + 0.05 * (unit(hash(&[print, salt, 13])) - 0.5);
    let cov_b = line_coverage(fb.min(plank_width - fb), 0.002, fw);
    let cov_a = line_coverage(fa.min(plank_length - fa), 0.002, fw);
    let seam = 1.0 - 0.35 * (cov_a + cov_b - cov_a * cov_b);
    base * ((tone * (1.0 + 0.22 * g)) * seam) as f32
}

/// Concrete: low-frequency blotches, fine speckle and saw-cut joints every `joint` metres.
pub fn concrete_albedo(x: f64, y: f64, fw: f64, base: Rgb, joint: f64, salt: u64) -> Rgb {
    let low = fbm(x * 0.6, y * 0.6, salt ^ 0xC0, 4, fw * 0.6);
    let mid = fbm(x * 4.0, y * 4.0, salt ^ 0xC1, 4, fw * 4.0);
    let speck = fbm(x * 150.0, y * 150.0, salt ^ 0xC2, 2, fw * 150.0);
    let fx = x - (x / joint).floor() * joint;
    let fy = y - (y / joint).floor() * joint;
    let cx = line_coverage(fx.min(joint - fx), 0.005, fw);
    let cy = line_coverage(fy.min(joint - fy), 0.005, fw);
    let cut = 1.0 - 0.5 * (cx + cy - cx * cy);
    base * ((1.0 + 0.3 * low + 0.12 * mid + 0.1 * speck) * cut) as f32
}

fn rgb(r: f64, g: f64, b: f64) -> Rgb {
    Rgb::new(r as f32, g as f32, b as f32)
}

/// Wood tones from blonde to ebony (linear albedo).
const WOODS: [[f64; 3]; 9] = [
    [0.55, 0.40, 0.24],
    [0.45, 0.30, 0.16],
    [0.36, 0.20, 0.10],
    [0.28, 0.14, 0.07],
    [0.14, 0.08, 0.045],
    [0.07, 0.045, 0.03],
    [0.40, 0.36, 0.30],
    [0.30, 0.27, 0.24],
    [0.50, 0.25, 0.13],
];

/// Carpet colours: beige, greys, blues, greens, browns.
const CARPETS: [[f64; 3]; 8] = [
    [0.50, 0.44, 0.35],
    [0.38, 0.37, 0.36],
    [0.22, 0.22, 0.23],
    [0.16, 0.19, 0.27],
    [0.25, 0.27, 0.20],
    [0.33, 0.24, 0.17],
    [0.60, 0.58, 0.54],
    [0.42, 0.33, 0.30],
];

/// Re-draws or adjusts the floor: a third of the rooms get laminate or concrete; wood is
/// re-toned over a wider palette and often lacquered (low roughness, strong reflections);
/// carpets take more colours and a pile texture strength.
pub fn randomise(floor: &mut FloorMaterial, rng: &mut ChaCha8Rng) -> bool {
    let mut changed = true;
    let r: f64 = rng.random();
    if r < 0.17 {
        let tone = WOODS[rng.random_range(0..WOODS.len())];
        floor.pattern = FloorPattern::Laminate {
            plank_width: rng.random_range(0.14..0.24),
            plank_length: rng.random_range(1.0..1.4),
            along_x: rng.random_bool(0.5),
            base: rgb(tone[0], tone[1], tone[2]) * rng.random_range(0.85..1.2) as f32,
            prints: rng.random_range(4..9),
        };
        floor.roughness = Some(rng.random_range(0.05..0.25));
        floor.f0 = rng.random_range(0.035..0.05);
    } else if r < 0.3 {
        let g = rng.random_range(0.18..0.5);
        floor.pattern = FloorPattern::Concrete {
            base: rgb(
                g,
                g * rng.random_range(0.96..1.02),
                g * rng.random_range(0.92..1.02),
            ),
            joint: rng.random_range(2.0..4.5),
        };
        // Polished concrete reflects; raw concrete is matte.
        floor.roughness = if rng.random_bool(0.6) {
            Some(rng.random_range(0.04..0.2))
        } else {
            None
        };
        floor.f0 = rng.random_range(0.03..0.045);
    } else {
        match &mut floor.pattern {
            FloorPattern::Wood { base, .. } => {
                let t = WOODS[rng.random_range(0..WOODS.len())];
                *base = rgb(t[0], t[1], t[2]) * rng.random_range(0.85..1.15) as f32;
                if rng.random_bool(0.5) {
                    // Lacquered: a sharp, strong reflection of the windows.
                    floor.roughness = Some(rng.random_range(0.015..0.08));
                    floor.f0 = rng.random_range(0.04..0.06);
                }
            }
            FloorPattern::Carpet { base, variation } => {
                let t = CARPETS[rng.random_range(0..CARPETS.len())];
                *base = rgb(t[0], t[1], t[2]) * rng.random_range(0.85..1.15) as f32;
                *variation = rng.random_range(0.03..0.15);
            }
            _ => changed = false,
        }
    }
    floor.mean_albedo = floor.estimate_mean();
    changed
}
