//! Direct light at a surface point, noise-free: windows and lamps as uniform area lights
//! through Lambert's polygon formula (each window split at the point's horizon into a sky
//! half and a ground half, both at the mean outdoor radiance seen through it), and the sun
//! as a disk of stratified directions whose rays must leave the room through window glass.

use crate::math::{atan2, DVec3};
use crate::scene::{Rect, Rgb, SceneDesc};

/// Clips a convex polygon to the half-space `n . (q - p) >= 0`.
fn clip_to_hemisphere(poly: &[DVec3], p: DVec3, n: DVec3, out: &mut Vec<DVec3>) {
    out.clear();
    let m = poly.len();
    for k in 0..m {
        let a = poly[k];
        let b = poly[(k + 1) % m];
        let da = n.dot(a - p);
        let db = n.dot(b - p);
        if da >= 0.0 {
            out.push(a);
        }
        if (da >= 0.0) != (db >= 0.0) {
            let t = da / (da - db);
            out.push(a + (b - a) * t);
        }
    }
}

/// Irradiance at `p` (normal `n`) from a planar polygon of unit radiance: Lambert's formula
/// `E = 1/2 |sum_i Theta_i (Gamma_i . n)|` on the part of the polygon above the tangent plane.
pub fn polygon_irradiance(p: DVec3, n: DVec3, poly: &[DVec3]) -> f64 {
    let mut clipped = Vec::with_capacity(poly.len() + 2);
    clip_to_hemisphere(poly, p, n, &mut clipped);
    let m = clipped.len();
    if m < 3 {
        return 0.0;
    }
    let mut sum = 0.0;
    for k in 0..m {
        let a = (clipped[k] - p).normalize_or_zero();
        let b = (clipped[(k + 1) % m] - p).normalize_or_zero();
        let c = a.cross(b);
        let len = c.length();
        if len < 1e-15 {
            continue;
        }
        let theta = atan2(len, a.dot(b));
        sum += theta * c.dot(n) / len;
    }
    0.5 * sum.abs()
}

impl SceneDesc {
    /// Fraction of five points of a polygon (centre and inset corners) not hidden from `p`
    /// by a wall; 1 in a convex room.
    fn polygon_visibility(&self, p: DVec3, poly: &[DVec3]) -> f64 {
        if self.convex {
            return 1.0;
        }
        let c = poly.iter().fold(DVec3::ZERO, |s, &q| s + q) / poly.len() as f64;
        let mut vis = if self.blocked(p, c) { 0.0 } else { 1.0 };
        let step = (poly.len() / 4).max(1);
        let mut n = 1.0;
        for q in poly.iter().step_by(step).take(4) {
            let s = c + (*q - c) * 0.9;
            n += 1.0;
            if !self.blocked(p, s) {
                vis += 1.0;
            }
        }
        vis / n
    }

    /// Irradiance at `p` with normal `n` from the windows (outdoor light) and emitters
    /// (lamps, open doors): everything direct except the sun.
    pub fn direct_ambient(&self, p: DVec3, n: DVec3) -> Rgb {
        let mut e = Rgb::ZERO;
        for w in &self.windows {
            let wall = &self.walls[w.wall];
            if wall.distance(p) <= 1e-7 {
                continue;
            }
            let r = w.rect;
            let g = w.glass_fraction * self.glass_transmission as f64;
            let quad = |z0: f64, z1: f64| wall.corners(&Rect { z0, z1, ..r });
            let full = quad(r.z0, r.z1);
            let vis = self.polygon_visibility(p, &full);
            if vis <= 0.0 {
                continue;
            }
            if p.z < r.z1 {
                let q = quad(r.z0.max(p.z), r.z1);
                e += w.sky_radiance * (g * vis * polygon_irradiance(p, n, &q)) as f32;
            }
            if p.z > r.z0 {
                let q = quad(r.z0, r.z1.min(p.z));
                e += w.ground_radiance * (g * vis * polygon_irradiance(p, n, &q)) as f32;
            }
        }
        for em in &self.emitters {
            if em.normal.dot(p - em.polygon[0]) <= 1e-7 {
                continue;
            }
            let vis = self.polygon_visibility(p, &em.polygon);
            if vis > 0.0 {
                e += em.radiance * (vis * polygon_irradiance(p, n, &em.polygon)) as f32;
            }
        }
        e
    }

    /// Cosine-weighted fraction of the sun disk that reaches `p` (normal `n`) through window
    /// glass: `1/K sum_k max(0, n . s_k) vis_k`. Exact visibility for each sample direction.
    pub fn sun_fraction(&self, p: DVec3, n: DVec3) -> f64 {
        let Some(sun) = &self.sun else { return 0.0 };
        if n.dot(sun.dir) <= -0.05 {
            return 0.0;
        }
        let margin_tan = crate::math::tan(sun.radius) * 1.05;
        let mut acc = 0.0;
        for w in &self.windows {
            let wall = &self.walls[w.wall];
            let denom = -(wall.n.x * sun.dir.x + wall.n.y * sun.dir.y);
            if denom <= 1e-9 {
                continue;
            }
            let dist = wall.distance(p);
            if dist < 0.0 {
                continue;
            }
            // Quick reject with the central direction and the penumbra margin.
            let t = dist / denom;
            let uv = wall.uv(p + sun.dir * t);
            // Sample hits spread by at most ~t tan(r) / cos^2 around the central hit.
            let m = 3.0 * t * margin_tan / (denom.clamp(0.05, 1.0) * denom.clamp(0.05, 1.0)) + 1e-3;
            let r = w.rect;
            if uv.x < r.u0 - m || uv.x > r.u1 + m || uv.y < r.z0 - m || uv.y > r.z1 + m {
                continue;
            }
            for s in &sun.samples {
                let c = n.dot(*s);
                if c <= 0.0 {
                    continue;
                }
                let dn = -(wall.n.x * s.x + wall.n.y * s.y);
                if dn <= 1e-9 {
                    continue;
                }
                let q = p + *s * (dist / dn);
                let uv = wall.uv(q);
                if w.is_glass(uv.x, uv.y) && !self.blocked(p, q) && !self.objects_block(p, q) {
                    acc += c;
                }
            }
        }
        acc / self.sun.as_ref().map_or(1, |s| s.samples.len()) as f64
    }

    /// Direct sun irradiance at `p` with normal `n`.
    pub fn sun_irradiance(&self, p: DVec3, n: DVec3) -> Rgb {
        match &self.sun {
            Some(s) => s.irradiance * self.sun_fraction(p, n) as f32,
            None => Rgb::ZERO,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::PI;

    #[test]
    fn lambert_formula_matches_known_form_factors() {
        // A huge square above the point covers the hemisphere: E = pi.
        let big = [
            DVec3::new(-1e4, -1e4, 1.0),
            DVec3::new(1e4, -1e4, 1.0),
            DVec3::new(1e4, 1e4, 1.0),
            DVec3::new(-1e4, 1e4, 1.0),
        ];
        let e = polygon_irradiance(DVec3::ZERO, DVec3::Z, &big);
        assert!((e - PI).abs() < 1e-3, "{e}");
        // A small square of area A at distance d straight above: E ~ A / d^2.
        let a = 0.01;
        let sq = [
            DVec3::new(-a, -a, 3.0),
            DVec3::new(a, -a, 3.0),
            DVec3::new(a, a, 3.0),
            DVec3::new(-a, a, 3.0),
        ];
        let e = polygon_irradiance(DVec3::ZERO, DVec3::Z, &sq);
        let want = (2.0 * a) * (2.0 * a) / 9.0;
        assert!((e - want).abs() / want < 1e-3, "{e} vs {want}");
        // A vertical unit square next to the point: compare with midpoint quadrature of
        // E = integral cos_p cos_q / r^2 dA.
        let p = DVec3::new(0.5, 0.4, 0.0);
        let quad = [
            DVec3::new(0.0, 1.0, 0.0),
            DVec3::new(1.0, 1.0, 0.0),
            DVec3::new(1.0, 1.0, 1.0),
            DVec3::new(0.0, 1.0, 1.0),
        ];
        let e = polygon_irradiance(p, DVec3::Z, &quad);
        let m = 400;
        let mut num = 0.0;
        for i in 0..m {
            for j in 0..m {
                let q = DVec3::new(
                    (i as f64 + 0.5) / m as f64,
                    1.0,
                    (j as f64 + 0.5) / m as f64,
                );
                let d = q - p;
                let r2 = d.length_squared();
                let cp = d.z / r2.sqrt();
                let cq = d.y / r2.sqrt();
                num += cp * cq / r2 / (m * m) as f64;
            }
        }
        assert!((e - num).abs() / num < 2e-3, "{e} vs {num}");
        // Below the horizon: nothing.
        let below: Vec<DVec3> = sq.iter().map(|q| DVec3::new(q.x, q.y, -q.z)).collect();
        assert_eq!(polygon_irradiance(DVec3::ZERO, DVec3::Z, &below), 0.0);
    }

    #[test]
    fn clipping_keeps_half_of_a_straddling_polygon() {
        // A vertical square centred on the tangent plane: only the upper half counts.
        let full = [
            DVec3::new(-1.0, 2.0, -1.0),
            DVec3::new(1.0, 2.0, -1.0),
            DVec3::new(1.0, 2.0, 1.0),
            DVec3::new(-1.0, 2.0, 1.0),
        ];
        let upper = [
            DVec3::new(-1.0, 2.0, 0.0),
            DVec3::new(1.0, 2.0, 0.0),
            DVec3::new(1.0, 2.0, 1.0),
            DVec3::new(-1.0, 2.0, 1.0),
        ];
        let a = polygon_irradiance(DVec3::ZERO, DVec3::Z, &full);
        let b = polygon_irradiance(DVec3::ZERO, DVec3::Z, &upper);
        assert!((a - b).abs() < 1e-12 && a > 0.0);
    }
}
