//! Post-processing of a predicted semantic map (the paper's rules): no floor in the top
//! half and no ceiling in the bottom half; the floor is one region, connected across the
//! seam (the largest wrap-aware component; the others are relabelled); lamp pixels are kept
//! only where the estimated HDR luminance exceeds a threshold (1.5 in camera units).
//! Removed pixels take the most frequent valid class among their neighbours.

use pano_core::filters::{largest_component, Connectivity};
use pano_core::semantic::{fill_from_neighbours, CEILING, FLOOR, LAMP};
use pano_core::{Grid, Image};

/// Which rules to apply.
#[derive(Clone, Copy, Debug)]
pub struct PostParams {
    /// Lamp pixels need an estimated HDR luminance above this (when an HDR map is given).
    pub lamp_hdr_threshold: f32,
}

/// Default of [`PostParams::lamp_hdr_threshold`]. Chosen on the dev split (seed 7100) with
/// the session-13 student (`panodecomp eval --lamp-hdr-threshold`): lamp IoU 82.6 at 1.5
/// against 75.5 at 2 (the estimated HDR of the synthetic lamps lies between 2 and 3, so 3
/// removes almost all of them).
pub const LAMP_HDR_THRESHOLD: f32 = 1.5;

impl Default for PostParams {
    fn default() -> Self {
        PostParams {
            lamp_hdr_threshold: LAMP_HDR_THRESHOLD,
        }
    }
}

/// Applies the rules; `hdr` is the estimated linear HDR panorama of the same size.
pub fn postprocess(sem: &Grid<u8>, hdr: Option<&Image>, p: &PostParams) -> Grid<u8> {
    let (h, w) = (sem.height, sem.width);
    let mut out = sem.clone();
    let mut bad = Grid::new(h, w, false);
    for i in 0..h {
        for j in 0..w {
            let c = *sem.get(i, j);
            if (c == FLOOR && i < h / 2) || (c == CEILING && i >= h / 2) {
                bad.set(i, j, true);
            }
        }
    }
    let floor = sem.map(|&c| c == FLOOR);
    let floor_top_ok = Grid::from_vec(
        h,
        w,
        floor
            .data
            .iter()
            .zip(&bad.data)
            .map(|(&f, &b)| f && !b)
            .collect(),
    );
    let keep = largest_component(&floor_top_ok, Connectivity::Four);
    for k in 0..h * w {
        if floor.data[k] && !keep.data[k] {
            bad.data[k] = true;
        }
    }
    if let Some(hdr) = hdr {
        if (hdr.height, hdr.width) == (h, w) {
            let lum = hdr.luminance();
            for k in 0..h * w {
                if sem.data[k] == LAMP && lum.data[k] <= p.lamp_hdr_threshold {
                    bad.data[k] = true;
                }
            }
        }
    }
    fill_from_neighbours(&mut out, &bad);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use pano_core::semantic::WALL;

    #[test]
    fn rules_remove_misplaced_floor_ceiling_and_dim_lamps() {
        let (h, w) = (16usize, 32usize);
        let mut sem = Grid::new(h, w, WALL);
        for i in 12..h {
            for j in 0..w {
                sem.set(i, j, FLOOR);
            }
        }
        sem.set(2, 5, FLOOR); // floor in the top half
        sem.set(14, 8, CEILING); // ceiling in the bottom half
        sem.set(9, 20, FLOOR); // a floor island (bottom half, disconnected)
        sem.set(3, 3, LAMP); // dim lamp
        sem.set(3, 30, LAMP); // bright lamp
        let mut hdr = Image::filled(h, w, 3, 0.5);
        hdr.pixel_mut(3, 30).copy_from_slice(&[5.0, 5.0, 5.0]);
        let out = postprocess(&sem, Some(&hdr), &PostParams::default());
        assert_eq!(*out.get(2, 5), WALL);
        assert_eq!(*out.get(14, 8), FLOOR);
        assert_eq!(*out.get(9, 20), WALL);
        assert_eq!(*out.get(3, 3), WALL);
        assert_eq!(*out.get(3, 30), LAMP);
        // The floor band wraps across the seam and stays one piece.
        assert_eq!(*out.get(15, 0), FLOOR);
        assert_eq!(*out.get(15, 31), FLOOR);
    }
}
