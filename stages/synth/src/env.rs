//! Real outdoor HDR panoramas (the CC0 skies of `../shared/data/outdoor` when present) as
//! what the windows show: loaded once, their sun located (the brightest pixel, when it stands
//! far above the sky), then rotated in azimuth and scaled per scene so that the scene's sun
//! lines up with the sun in the picture.

use crate::error::SynthError;
use crate::math::{dir_to_angles, DVec3, PI};
use crate::scene::Rgb;
use pano_core::io::{self, ReadOptions};
use pano_core::Image;
use std::path::Path;
use std::sync::Arc;

/// One outdoor environment map (linear radiance, equirectangular per `CONVENTIONS.md`).
#[derive(Debug)]
pub struct EnvMap {
    pub name: String,
    pub image: Image,
    /// Direction toward the sun in the map's own frame, if the sun is in view.
    pub sun: Option<DVec3>,
    /// Mean luminance of the sky above the horizon, sun excluded.
    pub sky_mean: f32,
    /// Luminance cap for the light a window gives (removes the sun's disc).
    pub cap: f32,
}

/// An environment map placed in a scene: turned by `yaw` about +Z and scaled by `gain`.
#[derive(Clone, Debug)]
pub struct EnvView {
    pub map: Arc<EnvMap>,
    pub yaw: f64,
    pub gain: f32,
}

impl EnvMap {
    /// Loads a Radiance HDR or EXR panorama.
    pub fn load(path: &Path) -> Result<EnvMap, SynthError> {
        let name = path
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let image = io::read_image(path, &ReadOptions::default())
            .map_err(|source| SynthError::Texture {
                path: path.display().to_string(),
                source,
            })?
            .image;
        let lum = image.luminance();
        let (h, w) = (image.height, image.width);
        let mut sky: Vec<f32> = lum.data[..(h / 2) * w]
            .iter()
            .copied()
            .filter(|v| v.is_finite())
            .collect();
        let median = if sky.is_empty() {
            0.0
        } else {
            let k = (sky.len() - 1) / 2;
            *sky.select_nth_unstable_by(k, |a, b| a.total_cmp(b)).1
        };
        let cap = (median * 12.0).max(1e-6);
        let mut best = (0.0f32, 0usize);
        let mut sum = 0.0f64;
        for (p, &v) in lum.data[..(h / 2) * w].iter().enumerate() {
            if v.is_finite() {
                sum += v.min(cap) as f64;
                if v > best.0 {
                    best = (v, p);
                }
            }
        }
        let sky_mean = (sum / ((h / 2) * w).max(1) as f64) as f32;
        // The sun: a pixel at least 50 times the sky median, above the horizon.
        let sun = (best.0 > 50.0 * median && median > 0.0).then(|| {
            let (i, j) = (best.1 / w, best.1 % w);
            crate::math::pixel_dir(i as f64 + 0.5, j as f64 + 0.5, h, w)
        });
        Ok(EnvMap {
            name,
            image,
            sun,
            sky_mean,
            cap,
        })
    }

    /// Bilinear radiance along a direction of the map's frame (wrapping in azimuth).
    pub fn sample(&self, d: DVec3) -> Rgb {
        let (az, el) = dir_to_angles(d);
        let (h, w) = (self.image.height, self.image.width);
        let x = (az + PI) / (2.0 * PI) * w as f64 - 0.5;
        let y = ((0.5 * PI - el) / PI * h as f64 - 0.5).clamp(0.0, (h - 1) as f64);
        let (x0, y0) = (x.floor(), y.floor());
        let (fx, fy) = ((x - x0) as f32, (y - y0) as f32);
        let c0 = (x0 as i64).rem_euclid(w as i64) as usize;
        let c1 = (c0 + 1) % w;
        let r0 = y0 as usize;
        let r1 = (r0 + 1).min(h - 1);
        let p = |r: usize, c: usize| {
            let s = self.image.pixel(r, c);
            Rgb::new(s[0], s[1], s[2])
        };
        let top = p(r0, c0) * (1.0 - fx) + p(r0, c1) * fx;
        let bot = p(r1, c0) * (1.0 - fx) + p(r1, c1) * fx;
        let v = top * (1.0 - fy) + bot * fy;
        if v.is_finite() {
            v.max(Rgb::ZERO)
        } else {
            Rgb::ZERO
        }
    }
}

impl EnvView {
    /// The map's direction of a room-frame direction.
    fn to_map(&self, d: DVec3) -> DVec3 {
        crate::math::rot_z(d, -self.yaw)
    }

    /// Radiance seen along room-frame direction `d`.
    pub fn radiance(&self, d: DVec3) -> Rgb {
        self.map.sample(self.to_map(d)) * self.gain
    }

    /// Radiance with the sun's disc clipped off (for the light windows give the room; the
    /// sun itself is the separate direct sun).
    pub fn radiance_no_sun(&self, d: DVec3) -> Rgb {
        let v = self.map.sample(self.to_map(d));
        let l = 0.2126 * v.x + 0.7152 * v.y + 0.0722 * v.z;
        let v = if l > self.map.cap {
            v * (self.map.cap / l)
        } else {
            v
        };
        v * self.gain
    }

    /// The room-frame direction toward the map's sun, if it has one.
    pub fn sun_dir(&self) -> Option<DVec3> {
        self.map.sun.map(|s| crate::math::rot_z(s, self.yaw))
    }
}

/// The yaw that turns a map's sun to azimuth `az` (room frame, CONVENTIONS angles):
/// `rot_z` by `yaw` turns counter-clockwise seen from above, which lowers the azimuth
/// (measured from +Y toward +X) by `yaw`.
pub fn yaw_for_sun(map: &EnvMap, az: f64) -> f64 {
    match map.sun {
        Some(s) => dir_to_angles(s).0 - az,
        None => 0.0,
    }
}

/// Loads every `.hdr` / `.exr` of a folder, sorted by name.
pub fn load_dir(dir: &Path) -> Result<Vec<Arc<EnvMap>>, SynthError> {
    let rd = std::fs::read_dir(dir).map_err(|e| SynthError::Io {
        path: dir.display().to_string(),
        source: e,
    })?;
    let mut paths: Vec<_> = rd
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension()
                .map(|x| matches!(x.to_string_lossy().to_lowercase().as_str(), "hdr" | "exr"))
                .unwrap_or(false)
        })
        .collect();
    paths.sort();
    paths
        .iter()
        .map(|p| EnvMap::load(p).map(Arc::new))
        .collect()
}
