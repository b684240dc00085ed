//! Surface materials: procedural wood planks, tiles and carpet (or a CC0 image texture) for
//! the floor with a GGX specular lobe (none on carpet), and off-white walls and ceiling with
//! a low-frequency variation. Albedos are linear RGB; every lookup takes the pixel footprint
//! (metres) so that fine detail is filtered rather than aliased.

use crate::noise::{fbm, line_coverage, value_noise};
use crate::rng::{hash, unit};
use crate::scene::Rgb;
use crate::texture::Texture;
use std::sync::Arc;

/// The pattern of a floor.
#[derive(Clone, Debug)]
pub enum FloorPattern {
    Wood {
        plank_width: f64,
        plank_length: f64,
        along_x: bool,
        base: Rgb,
        variation: f64,
        grain: f64,
    },
    Tiles {
        size: f64,
        grout_width: f64,
        grout: Rgb,
        base: Rgb,
        variation: f64,
        marble: f64,
    },
    Carpet {
        base: Rgb,
        variation: f64,
    },
    /// Printed laminate planks ([`crate::floors::laminate_albedo`]).
    Laminate {
        plank_width: f64,
        plank_length: f64,
        along_x: bool,
        base: Rgb,
        prints: u64,
    },
    /// Concrete with saw-cut joints ([`crate::floors::concrete_albedo`]).
    Concrete {
        base: Rgb,
        joint: f64,
    },
    Image {
        texture: Arc<Texture>,
        /// Metres covered by one texture tile.
        tile_m: f64,
        tint: Rgb,
        rotate: bool,
    },
    /// A staging edit's texture ([`crate::edit`]): laid out in the camera frame, so that
    /// `(u, v) = rot_z(p - origin, -yaw) / tile_m`.
    Staged {
        texture: Arc<Texture>,
        tile_m: f64,
        origin: crate::math::DVec2,
        yaw: f64,
    },
}

/// A floor: pattern plus specular parameters.
#[derive(Clone, Debug)]
pub struct FloorMaterial {
    pub pattern: FloorPattern,
    /// GGX width `alpha` of the specular lobe; `None` for a matte floor (carpet).
    pub roughness: Option<f64>,
    /// Normal-incidence Fresnel reflectance.
    pub f0: f64,
    pub salt: u64,
    /// Mean albedo (for the radiosity patches).
    pub mean_albedo: Rgb,
}

impl FloorMaterial {
    /// Linear albedo at floor point `(x, y)` for a pixel footprint `fw` (metres).
    pub fn albedo(&self, x: f64, y: f64, fw: f64) -> Rgb {
        let salt = self.salt;
        match &self.pattern {
            FloorPattern::Wood {
                plank_width,
                plank_length,
                along_x,
                base,
                variation,
                grain,
            } => {
                let (a, b) = if *along_x { (x, y) } else { (y, x) };
                let (pw, pl) = (*plank_width, *plank_length);
                let row = (b / pw).floor();
                let fb = b - row * pw;
                let offset = unit(hash(&[row as i64 as u64, salt, 1])) * pl;
                let col = ((a + offset) / pl).floor();
                let fa = a + offset - col * pl;
                let h = hash(&[row as i64 as u64, col as i64 as u64, salt, 2]);
                let tone = 1.0 + variation * (2.0 * unit(h) - 1.0);
                let hue = 0.06 * (2.0 * unit(h >> 7) - 1.0);
                let g = fbm(
                    a * 1.5 + 37.0 * unit(h >> 3),
                    b * 60.0,
                    salt ^ 0x61A1,
                    5,
                    fw * 60.0,
                );
                let knots = value_noise(a * 4.0, b * 12.0, salt ^ (0x0BAD + h % 97));
                let streak = 1.0 + grain * g - 0.08 * crate::math::smoothstep(0.8, 1.0, knots);
                let seam_w = 0.0015;
                let cov_b = line_coverage(fb.min(pw - fb), 2.0 * seam_w, fw);
                let cov_a = line_coverage(fa.min(pl - fa), 2.0 * seam_w, fw);
                let seam = 1.0 - 0.55 * (cov_a + cov_b - cov_a * cov_b);
                let f = (tone * streak * seam) as f32;
                Rgb::new(
                    base.x * f * (1.0 + hue as f32),
                    base.y * f,
                    base.z * f * (1.0 - hue as f32),
                )
            }
            FloorPattern::Tiles {
                size,
                grout_width,
                grout,
                base,
                variation,
                marble,
            } => {
                let (cx, cy) = ((x / size).floor(), (y / size).floor());
                let (fx, fy) = (x - cx * size, y - cy * size);
                let h = hash(&[cx as i64 as u64, cy as i64 as u64, salt, 3]);
                let tone = 1.0 + variation * (2.0 * unit(h) - 1.0);
                let m = fbm(
                    x * 2.5 + 11.0 * unit(h >> 5),
                    y * 2.5,
                    salt ^ 0x3A,
                    6,
                    fw * 2.5,
                );
                let veins = 1.0 - marble * crate::math::smoothstep(0.0, 0.06, 0.06 - m.abs());
                let tile = *base * (tone * veins) as f32;
                let cov_x = line_coverage(fx.min(size - fx), 2.0 * grout_width, fw);
                let cov_y = line_coverage(fy.min(size - fy), 2.0 * grout_width, fw);
                let cov = (cov_x + cov_y - cov_x * cov_y) as f32;
                tile * (1.0 - cov) + *grout * cov
            }
            FloorPattern::Carpet { base, variation } => {
                let low = fbm(x * 1.2, y * 1.2, salt ^ 0xCA, 4, fw * 1.2);
                let fibre = fbm(x * 300.0, y * 300.0, salt ^ 0xF1, 2, fw * 300.0);
                *base * (1.0 + variation * low + 0.12 * fibre) as f32
            }
            FloorPattern::Laminate {
                plank_width,
                plank_length,
                along_x,
                base,
                prints,
            } => crate::floors::laminate_albedo(
                x,
                y,
                fw,
                (*plank_width, *plank_length, *along_x),
                *base,
                *prints,
                salt,
            ),
            FloorPattern::Concrete { base, joint } => {
                crate::floors::concrete_albedo(x, y, fw, *base, *joint, salt)
            }
            FloorPattern::Image {
                texture,
                tile_m,
                tint,
                rotate,
            } => {
                let (u, v) = if *rotate { (y, x) } else { (x, y) };
                texture.sample(u / tile_m, v / tile_m, fw / tile_m) * *tint
            }
            FloorPattern::Staged {
                texture,
                tile_m,
                origin,
                yaw,
            } => {
                let (sn, cs) = (crate::math::sin(*yaw), crate::math::cos(*yaw));
                let (dx, dy) = (x - origin.x, y - origin.y);
                let (u, v) = (cs * dx + sn * dy, -sn * dx + cs * dy);
                texture.sample(u / tile_m, v / tile_m, fw / tile_m)
            }
        }
    }

    /// Mean albedo over a 4 m x 4 m patch (what the radiosity patches use).
    pub fn estimate_mean(&self) -> Rgb {
        let mut s = Rgb::ZERO;
        let n = 48;
        for i in 0..n {
            for j in 0..n {
                let x = (i as f64 + 0.37) / n as f64 * 4.0;
                let y = (j as f64 + 0.61) / n as f64 * 4.0;
                s += self.albedo(x, y, 0.004);
            }
        }
        s / (n * n) as f32
    }
}

/// A painted surface (wall, ceiling): base colour with a gentle low-frequency variation.
#[derive(Clone, Debug)]
pub struct SurfaceMaterial {
    pub base: Rgb,
    pub variation: f64,
    pub salt: u64,
}

impl SurfaceMaterial {
    /// Albedo at surface coordinates `(u, v)` (metres) for footprint `fw`.
    pub fn albedo(&self, u: f64, v: f64, fw: f64) -> Rgb {
        let n = fbm(u * 0.7, v * 0.7, self.salt, 4, fw * 0.7);
        let fine = fbm(u * 40.0, v * 40.0, self.salt ^ 0x51, 2, fw * 40.0);
        self.base * (1.0 + self.variation * n + 0.01 * fine) as f32
    }
}

/// Schlick's approximation of the Fresnel reflectance.
#[inline]
pub fn schlick(f0: f64, cos: f64) -> f64 {
    let m = (1.0 - cos).clamp(0.0, 1.0);
    let m2 = m * m;
    f0 + (1.0 - f0) * m2 * m2 * m
}
