//! The floor's mirror image of the room: for each floor pixel, what a mirror lying on the
//! floor would show there, looked up in the panorama itself through the room's layout.
//!
//! An upright camera sees the mirror reflection of a room point in the point's own column
//! (the reflected ray stays in the vertical plane through the camera), but at an elevation
//! that depends on how far the wall is: a window at elevation `a` over a wall at distance `d`
//! (camera height 1) is reflected at `-atan(tan a + 2 / d)`, not at `-a`. The effects
//! network's flipped copy of the panorama ([`crate::effects`]) puts `-a` at `a`; this image
//! puts the reflection where a glossy floor shows it, so the network only has to judge how
//! glossy the floor is and how rough.
//!
//! Floor pixel `(i, j)` at elevation `-b` meets the floor at horizontal distance `r = 1 /
//! tan b`. Its reflected ray climbs at `b` from there and meets the wall of column `j`
//! (distance `d`) at height `z = (d - r) tan b` above the floor, or the ceiling (height `c`)
//! when `z > c`. The image holds the panorama's colour at that point's own pixel (linearly
//! interpolated between rows), and black where the column has no wall distance or the
//! pixel does not see the floor (`r >= d`: it sees a wall below the horizon).

use pano_core::geometry::{elevation_to_row, row_to_elevation};
use pano_core::layout::Layout;
use pano_core::room::CAMERA_HEIGHT;
use pano_core::{Grid, Image};

/// The floor's mirror image of `rgb` under `layout` (any size: the layout is in camera
/// height units and the columns are read at `rgb`'s width); same size and channels.
pub fn floor_reflection(rgb: &Image, layout: &Layout) -> Image {
    let (h, w, ch) = (rgb.height, rgb.width, rgb.channels);
    let dist = crate::layout::column_distances(layout, w);
    let s = CAMERA_HEIGHT / layout.camera_height.max(1e-6);
    let ceiling = (layout.ceiling_height * s).max(CAMERA_HEIGHT + 1e-3);
    let mut out = Image::new(h, w, ch);
    for i in (h / 2)..h {
        let b = -row_to_elevation(i as f32, h);
        if b <= 1e-3 {
            continue;
        }
        let tb = b.tan();
        let r = CAMERA_HEIGHT / tb;
        for (j, d) in dist.iter().enumerate() {
            let Some(d) = *d else { continue };
            if r >= d {
                continue;
            }
            let z = (d - r) * tb;
            let e = if z <= ceiling {
                (z - CAMERA_HEIGHT).atan2(d)
            } else {
                (ceiling - CAMERA_HEIGHT).atan2(r + ceiling / tb)
            };
            let y = elevation_to_row(e, h).clamp(0.0, (h - 1) as f32);
            let (y0, t) = (y.floor() as usize, y.fract());
            let y1 = (y0 + 1).min(h - 1);
            let (a, bb, o) = (rgb.index(y0, j), rgb.index(y1, j), out.index(i, j));
            for c in 0..ch {
                out.data[o + c] = rgb.data[a + c] * (1.0 - t) + rgb.data[bb + c] * t;
            }
        }
    }
    out
}

/// The room layout the `layout` stage would estimate, with its default settings, from a
/// predicted semantic map; `None` when it cannot (no floor to place walls on).
pub fn predicted_layout(sem: &Grid<u8>) -> Option<Layout> {
    crate::layout::estimate_layout(sem, &crate::layout::LayoutParams::default())
        .ok()
        .map(|e| e.layout)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A square room 4 x 4 around the camera (walls at distance 2 on the axes), ceiling 2.5.
    pub(crate) fn square_room() -> Layout {
        Layout {
            camera_height: 1.0,
            ceiling_height: 2.5,
            floor_polygon: vec![[-2.0, -2.0], [2.0, -2.0], [2.0, 2.0], [-2.0, 2.0]],
            windows: Vec::new(),
            doors: Vec::new(),
            lamps: Vec::new(),
            nadir_occluder_deg: None,
        }
    }

    #[test]
    fn a_wall_point_is_reflected_at_the_mirrored_geometry_not_the_flipped_row() {
        let (h, w) = (128, 256);
        // A bright band on the wall of the centre column (facing +Y, distance 2) from 1.6
        // to 2.0 above the floor: elevations atan(0.6 / 2) .. atan(1.0 / 2).
        let mut img = Image::new(h, w, 3);
        let j = w / 2;
        for i in 0..h {
            let e = row_to_elevation(i as f32, h);
            let z = 1.0 + 2.0 * e.tan();
            if (1.6..=2.0).contains(&z) {
                for c in 0..3 {
                    let k = img.index(i, j) + c;
                    img.data[k] = 1.0;
                }
            }
        }
        let r = floor_reflection(&img, &square_room());
        // Its mirror image lies 1.6 .. 2.0 below the floor: elevations -atan(2.6 / 2) ..
        // -atan(3.0 / 2).
        let lit: Vec<f32> = (0..h)
            .filter(|&i| r.data[r.index(i, j)] > 0.5)
            .map(|i| row_to_elevation(i as f32, h).to_degrees())
            .collect();
        assert!(!lit.is_empty(), "no reflection");
        let (lo, hi) = (
            -(3.0f32 / 2.0).atan().to_degrees(),
            -(2.6f32 / 2.0).atan().to_degrees(),
        );
        for e in &lit {
            assert!(
                *e >= lo - 1.5 && *e <= hi + 1.5,
                "reflection at {e} deg, not in {lo}..{hi}"
            );
        }
        // The flipped row (a naive mirror) would put it at +-17..27 deg: far from there.
        assert!(lit.iter().all(|e| *e < -40.0));
        // Nothing above the horizon, nothing in other columns.
        assert!((0..h / 2).all(|i| r.data[r.index(i, j)] == 0.0));
        assert!((0..h).all(|i| r.data[r.index(i, j + 20)] == 0.0));
    }

    #[test]
    fn no_floor_no_layout() {
        use pano_core::semantic;
        let sem = Grid::new(16, 32, semantic::WALL);
        assert!(predicted_layout(&sem).is_none());
    }
}
