//! Surface re-texturing, a training augmentation of labelled panoramas (issue 13).
//!
//! Real floors are carpet, stained concrete, patterned parquet and tiles; the renderer's are
//! cleaner, and the student calls the real ones wall. Given a panorama's labels, this
//! multiplies the floor, and less often the walls and the ceiling, by a random pattern laid
//! out on the surface itself, so that it is foreshortened as a real texture is: floor and
//! ceiling points are placed on their planes (camera height 1, the ceiling at a random
//! height), wall points on a cylinder around the camera. A pattern is a mix of large
//! stains (value noise at 0.5-3 units), stripes or a checkerboard (planks, tiles, carpet
//! tiles: period 0.1-1 unit, random orientation) and a colour tint (carpets and paints).
//! Labels never change; the lighting already in the image is kept, because the pattern
//! multiplies it.

use pano_core::geometry::{col_to_azimuth, pixel_to_dir};
use pano_core::semantic::{CEILING, FLOOR, WALL};
use pano_core::{Grid, Image};
use pano_synth::noise::value_noise;
use pano_synth::rng::{hash, unit};
use rand::Rng;
use serde::{Deserialize, Serialize};
use std::f32::consts::PI;

/// Probabilities and strengths of the re-texturing.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RetextureParams {
    /// Chance that the floor, the walls, the ceiling are re-textured in one sample.
    pub floor: f64,
    pub wall: f64,
    pub ceiling: f64,
    /// Largest pattern contrast (relative modulation, 0..1).
    pub max_contrast: f32,
}

impl Default for RetextureParams {
    fn default() -> Self {
        RetextureParams {
            floor: 0.6,
            wall: 0.3,
            ceiling: 0.2,
            max_contrast: 0.45,
        }
    }
}

/// One random surface pattern.
#[derive(Clone, Copy, Debug)]
struct Pattern {
    seed: u64,
    stain_scale: f32,
    stain: f32,
    period: f32,
    stripe: f32,
    checker: bool,
    angle: f32,
    tint: [f32; 3],
}

impl Pattern {
    fn draw(rng: &mut impl Rng, max_contrast: f32) -> Pattern {
        let tinted = rng.random_bool(0.6);
        let mut tint = [1.0f32; 3];
        if tinted {
            let base = rng.random_range(0.55f32..1.25);
            for t in &mut tint {
                *t = base * rng.random_range(0.8f32..1.2);
            }
        }
        Pattern {
            seed: rng.random(),
            stain_scale: rng.random_range(0.5f32..3.0),
            stain: if rng.random_bool(0.6) {
                rng.random_range(0.0..max_contrast)
            } else {
                0.0
            },
            period: rng.random_range(0.1f32..1.0),
            stripe: if rng.random_bool(0.6) {
                rng.random_range(0.0..max_contrast)
            } else {
                0.0
            },
            checker: rng.random_bool(0.4),
            angle: rng.random_range(0.0..PI),
            tint,
        }
    }

    /// The multiplier at surface coordinates `(u, v)`, per channel.
    fn at(&self, u: f32, v: f32) -> [f32; 3] {
        let (s, c) = self.angle.sin_cos();
        let (a, b) = (c * u + s * v, -s * u + c * v);
        let scale = f64::from(self.stain_scale);
        let noise = value_noise(f64::from(u) / scale, f64::from(v) / scale, self.seed) as f32;
        let mut m = 1.0 - self.stain * noise;
        if self.stripe > 0.0 {
            let fa = (a / self.period).rem_euclid(1.0);
            let wave = if self.checker {
                let fb = (b / self.period).rem_euclid(1.0);
                if (fa < 0.5) == (fb < 0.5) {
                    1.0
                } else {
                    0.0
                }
            } else {
                // Planks: each strip its own shade.
                let strip = (a / self.period).floor() as i64;
                unit(hash(&[self.seed, 0x57A1, strip as u64])) as f32
            };
            m *= 1.0 - self.stripe * wave;
        }
        [m * self.tint[0], m * self.tint[1], m * self.tint[2]]
    }
}

/// A pattern with probability `chance`.
fn pick(rng: &mut impl Rng, chance: f64, max_contrast: f32) -> Option<Pattern> {
    if rng.random_bool(chance.clamp(0.0, 1.0)) {
        Some(Pattern::draw(rng, max_contrast))
    } else {
        None
    }
}

/// Re-textures the floor, walls and ceiling of `img` (sRGB, labels `sem` of the same size)
/// at random; see the module doc.
pub fn retexture(img: &Image, sem: &Grid<u8>, p: &RetextureParams, rng: &mut impl Rng) -> Image {
    let mut out = img.clone();
    if (img.height, img.width) != (sem.height, sem.width) || img.channels < 3 {
        return out;
    }
    let floor = pick(rng, p.floor, p.max_contrast);
    let wall = pick(rng, p.wall, p.max_contrast);
    let ceiling = pick(rng, p.ceiling, p.max_contrast);
    if floor.is_none() && wall.is_none() && ceiling.is_none() {
        return out;
    }
    let ceiling_height: f32 = rng.random_range(0.6..2.5);
    let (h, w) = (img.height, img.width);
    for i in 0..h {
        for j in 0..w {
            let [x, y, z] = pixel_to_dir(i, j, h, w);
            let (pattern, u, v) = match *sem.get(i, j) {
                // The floor plane one unit below the camera.
                FLOOR if z < -1e-3 => match floor {
                    Some(pt) => (pt, x / -z, y / -z),
                    None => continue,
                },
                CEILING if z > 1e-3 => match ceiling {
                    Some(pt) => (pt, x * ceiling_height / z, y * ceiling_height / z),
                    None => continue,
                },
                // A cylinder of radius 2 around the camera.
                WALL => match wall {
                    Some(pt) => {
                        let r = (x * x + y * y).sqrt().max(1e-6);
                        (pt, 2.0 * col_to_azimuth(j as f32, w), 2.0 * z / r)
                    }
                    None => continue,
                },
                _ => continue,
            };
            let m = pattern.at(u, v);
            let k = out.index(i, j);
            for (v, f) in out.data[k..k + 3].iter_mut().zip(m) {
                *v = (*v * f).clamp(0.0, 1.0);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use pano_core::semantic::{DOOR, WINDOW};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Re-texturing of the floor only, with chance `floor`.
    fn floor_only(floor: f64) -> RetextureParams {
        RetextureParams {
            floor,
            wall: 0.0,
            ceiling: 0.0,
            ..RetextureParams::default()
        }
    }

    fn scene() -> (Image, Grid<u8>) {
        let (h, w) = (32usize, 64usize);
        let mut sem = Grid::new(h, w, WALL);
        for i in 0..h {
            for j in 0..w {
                let l = if i < 8 {
                    CEILING
                } else if i >= 22 {
                    FLOOR
                } else if (10..20).contains(&j) {
                    WINDOW
                } else if (30..34).contains(&j) {
                    DOOR
                } else {
                    WALL
                };
                sem.set(i, j, l);
            }
        }
        (Image::filled(h, w, 3, 0.5), sem)
    }

    #[test]
    fn only_the_chosen_surfaces_change_and_they_vary() {
        let (img, sem) = scene();
        let p = floor_only(1.0);
        let mut changed_floor = 0;
        for seed in 0..8 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let out = retexture(&img, &sem, &p, &mut rng);
            let mut values = Vec::new();
            for k in 0..sem.data.len() {
                let same = (0..3).all(|c| out.data[3 * k + c] == img.data[3 * k + c]);
                if sem.data[k] == FLOOR {
                    values.push(out.data[3 * k]);
                    changed_floor += usize::from(!same);
                } else {
                    assert!(same, "seed {seed}: class {} changed", sem.data[k]);
                }
            }
            assert!(values.iter().all(|v| (0.0..=1.0).contains(v)));
        }
        assert!(changed_floor > 8 * 64 * 5, "{changed_floor}");
    }

    #[test]
    fn nothing_changes_at_zero_chance() {
        let (img, sem) = scene();
        let p = floor_only(0.0);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        assert_eq!(retexture(&img, &sem, &p, &mut rng), img);
    }
}
