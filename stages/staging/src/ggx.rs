//! The GGX microfacet lobe used for floor reflections: visible-normal sampling (Heitz
//! 2018), Smith masking and Schlick's Fresnel, in a local frame whose z is the surface
//! normal. With visible-normal sampling the per-sample estimator of `f cos / pdf` is
//! `F(v.h) G1(l)`.

use glam::Vec3A;
use std::f32::consts::PI;

/// Schlick's approximation of the Fresnel reflectance.
#[inline]
pub fn schlick(f0: f32, cos: f32) -> f32 {
    let m = (1.0 - cos).clamp(0.0, 1.0);
    let m2 = m * m;
    f0 + (1.0 - f0) * m2 * m2 * m
}

/// Smith's `G1` of GGX for direction `l` (local frame).
#[inline]
pub fn smith_g1(l: Vec3A, alpha: f32) -> f32 {
    let c2 = (l.z * l.z).max(1e-12);
    let tan2 = (1.0 - c2) / c2;
    2.0 / (1.0 + (1.0 + alpha * alpha * tan2).sqrt())
}

/// A GGX microfacet normal from the distribution of normals visible from `v`.
#[inline]
pub fn sample_vndf(v: Vec3A, alpha: f32, u1: f32, u2: f32) -> Vec3A {
    let vh = Vec3A::new(alpha * v.x, alpha * v.y, v.z).normalize();
    let lensq = vh.x * vh.x + vh.y * vh.y;
    let t1 = if lensq > 1e-14 {
        Vec3A::new(-vh.y, vh.x, 0.0) / lensq.sqrt()
    } else {
        Vec3A::X
    };
    let t2 = vh.cross(t1);
    let r = u1.sqrt();
    let phi = 2.0 * PI * u2;
    let p1 = r * phi.cos();
    let mut p2 = r * phi.sin();
    let s = 0.5 * (1.0 + vh.z);
    p2 = (1.0 - s) * (1.0 - p1 * p1).max(0.0).sqrt() + s * p2;
    let nh = t1 * p1 + t2 * p2 + vh * (1.0 - p1 * p1 - p2 * p2).max(0.0).sqrt();
    Vec3A::new(alpha * nh.x, alpha * nh.y, nh.z.max(1e-9)).normalize()
}

/// A hashed value in [0, 1) (splitmix64 of `a`, `b`).
#[inline]
pub fn hash01(a: u64, b: u64) -> f32 {
    let mut z = a
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(b.wrapping_mul(0xBF58_476D_1CE4_E5B9));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 40) as f32 / (1u64 << 24) as f32
}

/// `k`-th of `n` stratified reflection directions of the lobe at a floor point (normal +Z)
/// seen from `v` (unit, toward the viewer), rotated by the pixel's hash `key`; `None` when
/// the direction goes below the floor. Returns `(l, weight = F(v.h) G1(l))`.
#[inline]
pub fn floor_lobe_sample(
    v: Vec3A,
    alpha: f32,
    f0: f32,
    k: usize,
    n: usize,
    key: u64,
) -> Option<(Vec3A, f32)> {
    let u1 = ((k as f32 + 0.5) / n as f32 + hash01(key, 1)).fract();
    let u2 = ((k as f32 * 0.618_034) + hash01(key, 2)).fract();
    let h = sample_vndf(v, alpha, u1, u2);
    let vh = v.dot(h);
    let l = h * (2.0 * vh) - v;
    if l.z <= 1e-4 {
        return None;
    }
    Some((l, schlick(f0, vh.max(0.0)) * smith_g1(l, alpha)))
}
