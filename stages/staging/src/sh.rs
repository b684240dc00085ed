//! Order-2 spherical harmonics irradiance (Ramamoorthi and Hanrahan 2001): the radiance
//! around a point projected on 9 coefficients, from which the irradiance for any normal is
//! a quadratic form. Used for the inserted objects, lit by the room as seen from their
//! centre.

use glam::Vec3A;
use std::f32::consts::PI;

fn basis(d: Vec3A) -> [f32; 9] {
    let (x, y, z) = (d.x, d.y, d.z);
    [
        0.282_095,
        0.488_603 * y,
        0.488_603 * z,
        0.488_603 * x,
        1.092_548 * x * y,
        1.092_548 * y * z,
        0.315_392 * (3.0 * z * z - 1.0),
        1.092_548 * x * z,
        0.546_274 * (x * x - y * y),
    ]
}

/// Nine RGB coefficients of a radiance distribution.
#[derive(Clone, Debug, Default)]
pub struct ShIrradiance {
    c: [Vec3A; 9],
}

impl ShIrradiance {
    /// Projects `radiance(direction)` sampled on an equirectangular grid of `rows x 2 rows`.
    pub fn project(rows: usize, radiance: impl Fn(Vec3A) -> Vec3A) -> ShIrradiance {
        let (h, w) = (rows.max(4), 2 * rows.max(4));
        let mut c = [Vec3A::ZERO; 9];
        let dphi = PI / h as f32;
        let dtheta = 2.0 * PI / w as f32;
        for i in 0..h {
            let phi = PI / 2.0 - (i as f32 + 0.5) * dphi;
            let omega = phi.cos() * dphi * dtheta;
            for j in 0..w {
                let theta = (j as f32 + 0.5) * dtheta - PI;
                let d = Vec3A::new(phi.cos() * theta.sin(), phi.cos() * theta.cos(), phi.sin());
                let l = radiance(d) * omega;
                for (k, b) in basis(d).iter().enumerate() {
                    c[k] += l * *b;
                }
            }
        }
        ShIrradiance { c }
    }

    /// Irradiance on a surface with unit normal `n`.
    pub fn irradiance(&self, n: Vec3A) -> Vec3A {
        let a = [
            PI,
            2.0 * PI / 3.0,
            2.0 * PI / 3.0,
            2.0 * PI / 3.0,
            PI / 4.0,
            PI / 4.0,
            PI / 4.0,
            PI / 4.0,
            PI / 4.0,
        ];
        let b = basis(n);
        let mut e = Vec3A::ZERO;
        for k in 0..9 {
            e += self.c[k] * (a[k] * b[k]);
        }
        e.max(Vec3A::ZERO)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn uniform_radiance_gives_pi_and_a_sky_gives_more_upward() {
        let sh = ShIrradiance::project(32, |_| Vec3A::ONE);
        for n in [Vec3A::Z, Vec3A::X, -Vec3A::Y] {
            let e = sh.irradiance(n);
            assert!((e.x - PI).abs() < 0.02, "{e}");
        }
        let sky = ShIrradiance::project(32, |d| Vec3A::splat(if d.z > 0.0 { 1.0 } else { 0.0 }));
        let (up, down) = (sky.irradiance(Vec3A::Z).x, sky.irradiance(-Vec3A::Z).x);
        // Exact: pi up, 0 down; order 2 rings a little.
        assert!((up - PI).abs() < 0.25 && down < 0.25, "{up} {down}");
    }
}
