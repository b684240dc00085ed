//! Portable math: the transcendental functions the renderer uses, from `libm` (a pure-Rust
//! port of musl's libm) so that every machine computes bit-identical images, and small
//! vector helpers on `glam::DVec3` (room frame, metres, Z up).

pub use glam::{DVec2, DVec3};

pub const PI: f64 = std::f64::consts::PI;

#[inline]
pub fn sin(x: f64) -> f64 {
    libm::sin(x)
}
#[inline]
pub fn cos(x: f64) -> f64 {
    libm::cos(x)
}
#[inline]
pub fn tan(x: f64) -> f64 {
    libm::tan(x)
}
#[inline]
pub fn atan2(y: f64, x: f64) -> f64 {
    libm::atan2(y, x)
}
#[inline]
pub fn acos(x: f64) -> f64 {
    libm::acos(x.clamp(-1.0, 1.0))
}
#[inline]
pub fn exp(x: f64) -> f64 {
    libm::exp(x)
}
#[inline]
pub fn ln(x: f64) -> f64 {
    libm::log(x)
}
#[inline]
pub fn pow(x: f64, y: f64) -> f64 {
    libm::pow(x, y)
}
#[inline]
pub fn powf(x: f32, y: f32) -> f32 {
    libm::powf(x, y)
}

/// Smooth Hermite step from 0 at `e0` to 1 at `e1`.
#[inline]
pub fn smoothstep(e0: f64, e1: f64, x: f64) -> f64 {
    if e1 <= e0 {
        return if x < e0 { 0.0 } else { 1.0 };
    }
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

#[inline]
pub fn lerp(a: f64, b: f64, t: f64) -> f64 {
    a + (b - a) * t
}

/// Unit direction of spherical angles (azimuth theta, elevation phi) per CONVENTIONS.md.
#[inline]
pub fn angles_to_dir(theta: f64, phi: f64) -> DVec3 {
    let (st, ct) = (sin(theta), cos(theta));
    let (sp, cp) = (sin(phi), cos(phi));
    DVec3::new(cp * st, cp * ct, sp)
}

/// Spherical angles (azimuth theta, elevation phi) of a direction (need not be unit length),
/// the inverse of [`angles_to_dir`].
#[inline]
pub fn dir_to_angles(d: DVec3) -> (f64, f64) {
    (atan2(d.x, d.y), atan2(d.z, (d.x * d.x + d.y * d.y).sqrt()))
}

/// The unit direction of a continuous pixel position (pixel centres at `+0.5`).
#[inline]
pub fn pixel_dir(row: f64, col: f64, height: usize, width: usize) -> DVec3 {
    let theta = (col / width as f64) * 2.0 * PI - PI;
    let phi = PI / 2.0 - (row / height as f64) * PI;
    angles_to_dir(theta, phi)
}

/// Linear -> sRGB-encoded (IEC 61966-2-1), clipped to [0, 1]: pano-core's curve with the
/// portable [`powf`].
#[inline]
pub fn linear_to_srgb(x: f32) -> f32 {
    pano_core::color::linear_to_srgb_with(x, powf)
}

/// sRGB-encoded -> linear: pano-core's curve with the portable [`powf`].
#[inline]
pub fn srgb_to_linear(x: f32) -> f32 {
    pano_core::color::srgb_to_linear_with(x, powf)
}

/// The 8-bit code of a linear camera value by direct evaluation: round(255 sRGB(clip(x))).
#[inline]
pub fn encode8_direct(x: f32) -> u8 {
    (linear_to_srgb(x) * 255.0).round() as u8
}

/// `THRESHOLDS[k]` is the smallest non-negative f32 whose code is `k + 1` (found by bisection
/// over the f32 bit patterns of the direct formula, which is monotonic).
fn thresholds() -> &'static [f32; 255] {
    static T: std::sync::OnceLock<[f32; 255]> = std::sync::OnceLock::new();
    T.get_or_init(|| {
        let mut t = [0.0f32; 255];
        for (k, slot) in t.iter_mut().enumerate() {
            let want = (k + 1) as u8;
            // Smallest bit pattern b in [0, bits(1.0)] with encode8_direct(b) >= want.
            let (mut lo, mut hi) = (0u32, 1.0f32.to_bits());
            while lo < hi {
                let mid = lo + (hi - lo) / 2;
                if encode8_direct(f32::from_bits(mid)) >= want {
                    hi = mid;
                } else {
                    lo = mid + 1;
                }
            }
            *slot = f32::from_bits(lo);
        }
        t
    })
}

/// The 8-bit code of a linear camera value, round(255 sRGB(clip(x))), by table lookup
/// (identical to [`encode8_direct`], about 20x faster).
#[inline]
pub fn encode8(x: f32) -> u8 {
    if x.is_nan() || x <= 0.0 {
        return 0;
    }
    let t = thresholds();
    t.partition_point(|&th| th <= x) as u8
}

/// Rotation about +Z by `yaw` radians applied to `v`.
#[inline]
pub fn rot_z(v: DVec3, yaw: f64) -> DVec3 {
    let (s, c) = (sin(yaw), cos(yaw));
    DVec3::new(c * v.x - s * v.y, s * v.x + c * v.y, v.z)
}

/// An orthonormal basis `(t, b)` completing the unit normal `n` (Duff et al. 2017).
#[inline]
pub fn basis(n: DVec3) -> (DVec3, DVec3) {
    let sign = if n.z >= 0.0 { 1.0 } else { -1.0 };
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    (
        DVec3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x),
        DVec3::new(b, sign + n.y * n.y * a, -n.y),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pixel_dir_matches_pano_core_convention() {
        let (h, w) = (32, 64);
        for &(i, j) in &[(0usize, 0usize), (5, 17), (16, 32), (31, 63)] {
            let a = pixel_dir(i as f64 + 0.5, j as f64 + 0.5, h, w);
            let b = pano_core::geometry::pixel_to_dir(i, j, h, w);
            for k in 0..3 {
                assert!((a[k] - b[k] as f64).abs() < 1e-5, "{i} {j}: {a:?} vs {b:?}");
            }
        }
    }

    #[test]
    fn table_encoding_equals_direct_encoding() {
        for k in 0..200_000u32 {
            let x = k as f32 / 150_000.0;
            assert_eq!(encode8(x), encode8_direct(x), "at {x}");
        }
        for &th in thresholds().iter() {
            assert_eq!(encode8(th), encode8_direct(th));
            let below = f32::from_bits(th.to_bits() - 1);
            assert_eq!(encode8(below), encode8_direct(below));
        }
        assert_eq!(encode8(-1.0), 0);
        assert_eq!(encode8(7.0), 255);
    }

    #[test]
    fn srgb_matches_pano_core_and_basis_is_orthonormal() {
        for k in 0..=50 {
            let x = k as f32 / 50.0;
            assert!((linear_to_srgb(x) - pano_core::color::linear_to_srgb(x)).abs() < 1e-6);
            assert!((srgb_to_linear(linear_to_srgb(x)) - x).abs() < 1e-5);
        }
        let n = DVec3::new(0.3, -0.4, 0.866).normalize();
        let (t, b) = basis(n);
        assert!(t.dot(n).abs() < 1e-12 && b.dot(n).abs() < 1e-12 && t.dot(b).abs() < 1e-12);
        assert!((t.length() - 1.0).abs() < 1e-12 && (b.length() - 1.0).abs() < 1e-12);
    }
}
