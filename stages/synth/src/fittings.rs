//! Window and door fittings: blinds lowered over the glass (labelled window), door leaf
//! styles (flat, panelled, closet doors with two to four leaves, louvred or not; labelled
//! door) and their albedo patterns.

use crate::noise::line_coverage;
use crate::scene::{Door, Rgb};

/// Horizontal slat blinds covering a window's glass from `bottom` (metres above the floor)
/// up to the top of the frame.
#[derive(Clone, Debug)]
pub struct Blind {
    pub bottom: f64,
    /// Slat spacing (metres).
    pub pitch: f64,
    pub albedo: Rgb,
    /// Fraction of the outdoor light that passes between the slats.
    pub openness: f32,
}

impl Blind {
    /// Albedo at height `z` for a footprint `fw`: slats with dark gaps, a bottom rail.
    pub fn albedo(&self, z: f64, fw: f64) -> Rgb {
        if z - self.bottom < 0.03 {
            return self.albedo * 0.85;
        }
        let t = z - (z / self.pitch).floor() * self.pitch;
        let gap = line_coverage(t.min(self.pitch - t), 0.12 * self.pitch, fw);
        self.albedo * (1.0 - 0.6 * gap as f32)
    }
}

/// The style of a door leaf.
#[derive(Clone, Debug, PartialEq)]
pub enum DoorStyle {
    Flat,
    /// Raised panels: `rows` rows of two panels.
    Panels {
        rows: usize,
    },
    /// A closet: `leaves` narrow leaves side by side (bifold or sliding), louvred or not.
    Closet {
        leaves: usize,
        louvred: bool,
    },
}

/// Albedo of a closed door's leaf at wall coordinates `(u, z)` (footprint `fw`).
pub fn leaf_albedo(door: &Door, u: f64, z: f64, fw: f64) -> Rgb {
    let base = door.leaf_albedo;
    let (r, c) = (door.rect, door.casing);
    let (u0, u1, top) = (r.u0 + c, r.u1 - c, r.z1 - c);
    let groove = |d: f64| line_coverage(d, 0.008, fw) as f32;
    match &door.style {
        DoorStyle::Flat => base,
        DoorStyle::Panels { rows } => {
            let w = u1 - u0;
            let mx = 0.12 * w;
            let rows = (*rows).max(1);
            let ph = (top - 0.25) / rows as f64;
            let a = u - u0;
            let b = z - 0.12;
            // Panel outlines: two columns, `rows` rows, a stile in the middle.
            let col = if a < 0.5 * w { 0.0 } else { 0.5 * w };
            let pa = a - col;
            let pb = b - (b / ph).floor() * ph;
            let inside =
                pa > mx * 0.5 && pa < 0.5 * w - mx * 0.5 && b > 0.0 && b < ph * rows as f64;
            if !inside {
                return base;
            }
            let d = (pa - mx * 0.5)
                .min(0.5 * w - mx * 0.5 - pa)
                .min(pb - 0.04)
                .min(ph - 0.04 - pb);
            base * (1.0 - 0.35 * groove(d.abs()))
        }
        DoorStyle::Closet { leaves, louvred } => {
            let n = (*leaves).max(1) as f64;
            let lw = (u1 - u0) / n;
            let a = u - u0;
            let fa = a - (a / lw).floor() * lw;
            let seam = groove(fa.min(lw - fa));
            let mut f = 1.0 - 0.6 * seam;
            if *louvred && (0.15..top - 0.15).contains(&z) && fa > 0.06 && fa < lw - 0.06 {
                let pitch = 0.035;
                let t = z - (z / pitch).floor() * pitch;
                f *= 0.75 + 0.35 * (t / pitch) as f32;
            }
            // A small knob near the middle of each leaf's free edge.
            if (z - 1.0).abs() < 0.02 && (fa - (lw - 0.05)).abs() < 0.015 {
                return Rgb::splat(0.15);
            }
            base * f
        }
    }
}
