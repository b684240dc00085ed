//! The outdoor view through the windows: a sky (clear with a sun glow, or overcast), a
//! skyline of trees and buildings near the horizon and the ground, as radiance per
//! direction in the room frame (the outdoors is far away, so it depends on direction only),
//! or a real outdoor HDR panorama ([`crate::env`]).

use crate::math::{atan2, exp, DVec3, PI};
use crate::noise::value_noise;
use crate::scene::Rgb;

/// One sinusoid of the skyline height (integer frequency so that it wraps in azimuth).
#[derive(Clone, Debug)]
pub struct Wave {
    pub freq: f64,
    pub amp: f64,
    pub phase: f64,
}

/// Parameters of the outdoor environment.
#[derive(Clone, Debug)]
pub struct Outdoor {
    pub zenith: Rgb,
    pub horizon: Rgb,
    pub ground: Rgb,
    pub skyline_base: f64,
    pub skyline: Vec<Wave>,
    pub skyline_color: Rgb,
    /// Direction toward the sun and the radiance of its glow in the sky, if clear.
    pub sun: Option<(DVec3, Rgb)>,
    pub salt: u64,
    /// A real outdoor HDR panorama shown instead of the procedural sky and ground.
    pub env: Option<crate::env::EnvView>,
}

impl Outdoor {
    /// Skyline elevation (radians) at an azimuth.
    fn skyline_height(&self, az: f64) -> f64 {
        let mut h = self.skyline_base;
        for w in &self.skyline {
            h += w.amp * crate::math::sin(w.freq * az + w.phase);
        }
        h.max(0.0)
    }

    /// Radiance seen along unit direction `d` (room frame).
    pub fn radiance(&self, d: DVec3) -> Rgb {
        if let Some(env) = &self.env {
            return env.radiance(d);
        }
        let (az, el) = crate::math::dir_to_angles(d);
        if el < 0.0 {
            // Ground: brighter toward the horizon, with some texture.
            let n = value_noise(az * 40.0, el * 40.0, self.salt ^ 0x6A0D);
            let g = 0.75 + 0.25 * exp(el * 6.0) + 0.15 * (n - 0.5);
            return self.ground * g as f32;
        }
        let h = self.skyline_height(az);
        if el < h {
            let n = value_noise(az * 60.0, el * 60.0, self.salt ^ 0x7EE5);
            let m = value_noise(az * 9.0, el * 9.0, self.salt ^ 0x3B1D);
            let f = 0.65 + 0.5 * n * m + 0.35 * (el / h.max(1e-6));
            return self.skyline_color * f as f32;
        }
        let t = (el / (0.5 * PI)).clamp(0.0, 1.0).sqrt() as f32;
        let mut c = self.horizon * (1.0 - t) + self.zenith * t;
        if let Some((s, glow)) = self.sun {
            let cosang = d.dot(s).clamp(-1.0, 1.0);
            let ang = crate::math::acos(cosang);
            c += glow * (exp(-ang / 0.25) + 0.15 * exp(-ang / 1.0)) as f32;
        }
        c
    }

    /// Mean radiance seen through a vertical window with outward normal `n_out` (horizontal),
    /// above (`upper`) or below the horizon, weighted by the cosine to `n_out`. Used as the
    /// uniform radiance of the window's upper and lower halves in the lighting.
    pub fn window_mean(&self, n_out: DVec3, upper: bool) -> Rgb {
        let base = atan2(n_out.x, n_out.y);
        let mut sum = Rgb::ZERO;
        let mut wsum = 0.0f64;
        let steps = 16;
        for i in 0..steps {
            for j in 0..steps {
                let az = base + ((i as f64 + 0.5) / steps as f64 - 0.5) * 0.9 * PI;
                let e = (j as f64 + 0.5) / steps as f64 * 0.45 * PI;
                let el = if upper { e } else { -e };
                let d = crate::math::angles_to_dir(az, el);
                let w = d.dot(n_out).max(0.0) * crate::math::cos(el);
                let r = match &self.env {
                    Some(env) => env.radiance_no_sun(d),
                    None => self.radiance(d),
                };
                sum += r * w as f32;
                wsum += w;
            }
        }
        sum / wsum.max(1e-12) as f32
    }
}
