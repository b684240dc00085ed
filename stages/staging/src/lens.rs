//! The lens gain of a dual-fisheye 360° camera: two lenses back to back on a horizontal
//! axis, each darkening toward 90° from its axis (vignetting, `1 - v theta^4` with `theta`
//! the angle from the axis over 90°), the second with its own gain relative to the first.
//! A panorama's pixels all carry the gain of their own direction, so light gathered from
//! the room (the HDR map's patches) carries the gains of the directions it came from, while
//! a re-rendered surface pixel must carry the gain of its own: an edit is computed on the
//! panorama with the gain divided out ([`Lens::remove`]) and the gain is put back on its
//! result ([`Lens::gain`]). The floor, seen straight down, is the part of a panorama a lens
//! darkens most.

use crate::components::Scene;
use crate::room::pixel_dir;
use glam::Vec3A;

/// A lens model (the identity by default).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lens {
    /// Azimuth (radians, `CONVENTIONS.md`) of the first lens's axis.
    pub axis_azimuth: f32,
    /// Relative fall-off at 90° from the axis.
    pub vignette: f32,
    /// Gain of the second lens relative to the first, per channel.
    pub seam: Vec3A,
}

impl Default for Lens {
    fn default() -> Self {
        Lens {
            axis_azimuth: 0.0,
            vignette: 0.0,
            seam: Vec3A::ONE,
        }
    }
}

impl Lens {
    /// Whether the lens changes nothing.
    pub fn is_identity(&self) -> bool {
        self.vignette == 0.0 && self.seam == Vec3A::ONE
    }

    /// The gain of a camera direction `d` (unit).
    pub fn gain(&self, d: Vec3A) -> Vec3A {
        let axis = Vec3A::new(self.axis_azimuth.sin(), self.axis_azimuth.cos(), 0.0);
        let c = d.dot(axis).clamp(-1.0, 1.0);
        let theta = c.abs().acos() / std::f32::consts::FRAC_PI_2;
        let v = 1.0 - self.vignette * theta.powi(4);
        // The two lenses' images are blended over about 1.5° either side of the seam.
        let t = smoothstep(-0.026, 0.026, c);
        Vec3A::splat(v) * (self.seam * (1.0 - t) + Vec3A::splat(t))
    }

    /// The gain of every pixel of an `h x w` panorama.
    pub fn pixel_gains(&self, h: usize, w: usize) -> Vec<Vec3A> {
        (0..h * w)
            .map(|k| {
                self.gain(pixel_dir(k / w, k % w, h, w))
                    .max(Vec3A::splat(1e-3))
            })
            .collect()
    }

    /// The scene with the lens's gain divided out of its components and its HDR map.
    pub fn remove(&self, sc: &Scene) -> Scene {
        let g = self.pixel_gains(sc.h, sc.w);
        let div = |v: &[Vec3A]| -> Vec<Vec3A> { v.iter().zip(&g).map(|(x, g)| *x / *g).collect() };
        let mut hdr = sc.hdr.clone();
        if hdr.channels == 3 && hdr.height == sc.h && hdr.width == sc.w {
            for (px, g) in hdr.data.chunks_exact_mut(3).zip(&g) {
                px[0] /= g.x;
                px[1] /= g.y;
                px[2] /= g.z;
            }
        }
        Scene {
            h: sc.h,
            w: sc.w,
            a: div(&sc.a),
            s: div(&sc.s),
            p: div(&sc.p),
            class: sc.class.clone(),
            hdr,
            room: sc.room.clone(),
            sun: sc.sun,
            clip: sc.clip.iter().zip(&g).map(|(c, g)| *c / *g).collect(),
        }
    }
}

fn smoothstep(e0: f32, e1: f32, x: f32) -> f32 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gain_is_one_on_the_axis_and_falls_off_toward_the_poles() {
        let lens = Lens {
            axis_azimuth: 0.3,
            vignette: 0.3,
            seam: Vec3A::splat(0.9),
        };
        let on_axis = Vec3A::new(0.3f32.sin(), 0.3f32.cos(), 0.0);
        assert!((lens.gain(on_axis).x - 1.0).abs() < 1e-5);
        assert!((lens.gain(-on_axis).x - 0.9).abs() < 1e-5);
        let down = lens.gain(Vec3A::new(0.0, 0.0, -1.0)).x;
        assert!((down - 0.7 * (0.5 + 0.5 * 0.9)).abs() < 1e-4, "{down}");
        assert!(Lens::default().is_identity());
    }
}
