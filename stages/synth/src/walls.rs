//! Wall finishes: a paint tint per wall (accent walls), a wall texture (smooth, orange-peel
//! plaster, wallpaper stripes, painted brick) and a crown trim along the ceiling, all
//! labelled wall.

use crate::noise::{fbm, line_coverage};
use crate::scene::{Rgb, SceneDesc};

/// The texture of the painted walls.
#[derive(Clone, Debug, Default, PartialEq)]
pub enum WallTexture {
    #[default]
    Smooth,
    /// Plaster or orange peel: fine noise of relative amplitude `amount`.
    Plaster { amount: f64 },
    /// Wallpaper with vertical stripes of period `pitch` and relative `contrast`.
    Stripes { pitch: f64, contrast: f64 },
    /// Painted brick: courses `course` high, bricks `brick` long, mortar lines.
    Brick { course: f64, brick: f64 },
}

/// How the walls are finished.
#[derive(Clone, Debug, Default)]
pub struct WallFinish {
    /// Multiplier of the paint per wall (empty: 1 everywhere).
    pub tints: Vec<Rgb>,
    pub texture: WallTexture,
    /// Height (metres) and albedo of a crown trim under the ceiling.
    pub crown: Option<(f64, Rgb)>,
}

impl WallFinish {
    fn tint(&self, k: usize) -> Rgb {
        self.tints.get(k).copied().unwrap_or(Rgb::ONE)
    }
}

impl SceneDesc {
    /// Whether a wall point lies on the crown trim.
    pub fn on_crown(&self, z: f64) -> bool {
        matches!(self.wall_finish.crown, Some((h, _)) if z > self.height - h)
    }

    /// Albedo of wall `k` at `(u, z)`; `detail` false gives the plain mean (for blurry
    /// reflections and the radiosity patches).
    pub fn wall_albedo(&self, k: usize, u: f64, z: f64, fw: f64, detail: bool) -> Rgb {
        let f = &self.wall_finish;
        let paint = self.wall_material.base * f.tint(k);
        if !detail {
            return paint;
        }
        let m = &self.wall_material;
        let uu = u + 17.0 * k as f64;
        let n = fbm(uu * 0.7, z * 0.7, m.salt, 4, fw * 0.7);
        let fine = fbm(uu * 40.0, z * 40.0, m.salt ^ 0x51, 2, fw * 40.0);
        let mut a = paint * (1.0 + m.variation * n + 0.01 * fine) as f32;
        match f.texture {
            WallTexture::Smooth => {}
            WallTexture::Plaster { amount } => {
                let p = fbm(uu * 120.0, z * 120.0, m.salt ^ 0x9A, 3, fw * 120.0);
                a *= (1.0 + amount * p) as f32;
            }
            WallTexture::Stripes { pitch, contrast } => {
                let t = (uu / pitch).fract();
                let blur = crate::math::smoothstep(0.3, 1.0, fw / pitch);
                let s = if t < 0.5 { 1.0 } else { 1.0 - contrast };
                a *= (s * (1.0 - blur) + (1.0 - 0.5 * contrast) * blur) as f32;
            }
            WallTexture::Brick { course, brick } => {
                let row = (z / course).floor();
                let fz = z - row * course;
                let off = if row as i64 % 2 == 0 {
                    0.0
                } else {
                    0.5 * brick
                };
                let fu = (uu + off) - ((uu + off) / brick).floor() * brick;
                let cz = line_coverage(fz.min(course - fz), 0.012, fw);
                let cu = line_coverage(fu.min(brick - fu), 0.012, fw);
                let c = (cz + cu - cz * cu) as f32;
                let tone = 1.0
                    + 0.06
                        * (crate::rng::unit(crate::rng::hash(&[
                            row as i64 as u64,
                            ((uu + off) / brick).floor() as i64 as u64,
                            m.salt,
                        ])) - 0.5) as f32;
                a = a * tone * (1.0 - 0.3 * c);
            }
        }
        a
    }

    /// Albedo of the crown trim.
    pub fn crown_albedo(&self) -> Rgb {
        self.wall_finish.crown.map(|(_, a)| a).unwrap_or(Rgb::ONE)
    }
}
