//! Panorama augmentations that keep the geometry conventions: horizontal rotation (a
//! circular column shift), mirroring, and a photometric gain.

use pano_core::{Grid, Image};

/// Shifts columns by `shift` (a rotation about the vertical axis) and optionally mirrors.
pub fn roll_flip_image(img: &Image, shift: usize, flip: bool) -> Image {
    let (h, w, c) = (img.height, img.width, img.channels);
    let mut out = Image::new(h, w, c);
    for i in 0..h {
        for j in 0..w {
            let s = src_col(j, w, shift, flip);
            let (a, b) = (img.index(i, s), out.index(i, j));
            out.data[b..b + c].copy_from_slice(&img.data[a..a + c]);
        }
    }
    out
}

/// [`roll_flip_image`] for label grids.
pub fn roll_flip_grid(g: &Grid<u8>, shift: usize, flip: bool) -> Grid<u8> {
    let (h, w) = (g.height, g.width);
    let mut out = Grid::new(h, w, 0u8);
    for i in 0..h {
        for j in 0..w {
            out.set(i, j, *g.get(i, src_col(j, w, shift, flip)));
        }
    }
    out
}

/// The source column of output column `j` under [`roll_flip_image`].
pub(crate) fn src_col(j: usize, w: usize, shift: usize, flip: bool) -> usize {
    let j = if flip { w - 1 - j } else { j };
    (j + shift) % w
}

/// Multiplies sRGB values by `gain`, clipped to [0, 1].
pub fn gain(img: &Image, gain: f32) -> Image {
    img.map(|v| (v * gain).clamp(0.0, 1.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roll_and_flip_move_columns() {
        let g = Grid::from_vec(1, 4, vec![0u8, 1, 2, 3]);
        assert_eq!(roll_flip_grid(&g, 1, false).data, vec![1, 2, 3, 0]);
        assert_eq!(roll_flip_grid(&g, 0, true).data, vec![3, 2, 1, 0]);
    }
}
