//! Wrap-aware image filters for panoramas: dilation/erosion, box and Gaussian blur,
//! connected components. Columns wrap (column `W-1` neighbours column `0`); rows clamp
//! at the poles (replicate), as `CONVENTIONS.md` requires.

use crate::image::{Grid, Image};
use std::collections::VecDeque;

/// Shape of the structuring element of [`dilate`] and [`erode`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Structure {
    /// `(2r+1) x (2r+1)` square (separable, fast).
    Square,
    /// Euclidean disk of radius r.
    Disk,
}

fn morph(mask: &Grid<bool>, radius: usize, shape: Structure, target: bool) -> Grid<bool> {
    // Dilation sets `target = true` wherever a `true` lies within the element; erosion is the
    // dual (dilation of the complement), so both share this code with `target` flipped.
    let (h, w) = (mask.height, mask.width);
    if radius == 0 {
        return mask.clone();
    }
    let r = radius as isize;
    match shape {
        Structure::Square => {
            // Horizontal pass (wrap), then vertical pass (clamp); each with a sliding count.
            let mut tmp = Grid::new(h, w, !target);
            for i in 0..h {
                let row = &mask.data[i * w..(i + 1) * w];
                let mut count: isize = 0;
                for k in -r..=r {
                    if row[k.rem_euclid(w as isize) as usize] == target {
                        count += 1;
                    }
                }
                for j in 0..w {
                    tmp.data[i * w + j] = if count > 0 { target } else { !target };
                    let out_c = (j as isize - r).rem_euclid(w as isize) as usize;
                    let in_c = (j as isize + r + 1).rem_euclid(w as isize) as usize;
                    if row[out_c] == target {
                        count -= 1;
                    }
                    if row[in_c] == target {
                        count += 1;
                    }
                }
            }
            let mut out = Grid::new(h, w, !target);
            for j in 0..w {
                for i in 0..h {
                    let lo = (i as isize - r).max(0) as usize;
                    let hi = ((i as isize + r) as usize).min(h - 1);
                    let hit = (lo..=hi).any(|k| tmp.data[k * w + j] == target);
                    out.data[i * w + j] = if hit { target } else { !target };
                }
            }
            out
        }
        Structure::Disk => {
            let mut offsets = Vec::new();
            for di in -r..=r {
                for dj in -r..=r {
                    if di * di + dj * dj <= r * r {
                        offsets.push((di, dj));
                    }
                }
            }
            let mut out = mask.clone();
            for i in 0..h {
                for j in 0..w {
                    if mask.data[i * w + j] != target {
                        continue;
                    }
                    for &(di, dj) in &offsets {
                        let ii = i as isize + di;
                        if ii < 0 || ii >= h as isize {
                            continue;
                        }
                        let jj = (j as isize + dj).rem_euclid(w as isize) as usize;
                        out.data[ii as usize * w + jj] = target;
                    }
                }
            }
            out
        }
    }
}

/// Wrap-aware binary dilation by `radius` pixels.
pub fn dilate(mask: &Grid<bool>, radius: usize, shape: Structure) -> Grid<bool> {
    morph(mask, radius, shape, true)
}

/// Wrap-aware binary erosion by `radius` pixels (rows beyond the poles count as the edge row).
pub fn erode(mask: &Grid<bool>, radius: usize, shape: Structure) -> Grid<bool> {
    morph(mask, radius, shape, false)
}

/// Separable 1-D filter over a multi-channel image: horizontal with wrap, vertical clamped.
fn separable(img: &Image, kernel: &[f32]) -> Image {
    use rayon::prelude::*;
    let (h, w, c) = (img.height, img.width, img.channels);
    let r = (kernel.len() / 2) as isize;
    let row = (w * c).max(1);
    // Both passes are independent per output row: parallel over rows.
    let mut tmp = Image::new(h, w, c);
    tmp.data
        .par_chunks_mut(row)
        .enumerate()
        .for_each(|(i, dst)| {
            for j in 0..w {
                let o = j * c;
                for (k, &kv) in kernel.iter().enumerate() {
                    let jj = (j as isize + k as isize - r).rem_euclid(w as isize) as usize;
                    let s = img.index(i, jj);
                    for ch in 0..c {
                        dst[o + ch] += kv * img.data[s + ch];
                    }
                }
            }
        });
    let mut out = Image::new(h, w, c);
    out.data
        .par_chunks_mut(row)
        .enumerate()
        .for_each(|(i, dst)| {
            for (k, &kv) in kernel.iter().enumerate() {
                let ii = (i as isize + k as isize - r).clamp(0, h as isize - 1) as usize;
                let src = &tmp.data[ii * w * c..(ii + 1) * w * c];
                for (d, s) in dst.iter_mut().zip(src) {
                    *d += kv * s;
                }
            }
        });
    out
}

/// Box blur with a `(2r+1) x (2r+1)` window (wrap horizontally, replicate vertically).
pub fn box_blur(img: &Image, radius: usize) -> Image {
    if radius == 0 {
        return img.clone();
    }
    let n = 2 * radius + 1;
    separable(img, &vec![1.0 / n as f32; n])
}

/// The normalised 1-D Gaussian kernel of standard deviation `sigma`, truncated at 3 sigma.
pub fn gaussian_kernel(sigma: f32) -> Vec<f32> {
    let r = (3.0 * sigma).ceil().max(1.0) as isize;
    let mut k: Vec<f32> = (-r..=r)
        .map(|x| (-(x * x) as f32 / (2.0 * sigma * sigma)).exp())
        .collect();
    let s: f32 = k.iter().sum();
    for v in &mut k {
        *v /= s;
    }
    k
}

/// Gaussian blur (wrap horizontally, replicate vertically).
pub fn gaussian_blur(img: &Image, sigma: f32) -> Image {
    if sigma <= 0.0 {
        return img.clone();
    }
    separable(img, &gaussian_kernel(sigma))
}

/// Gaussian blur of a scalar grid.
pub fn gaussian_blur_grid(g: &Grid<f32>, sigma: f32) -> Grid<f32> {
    let out = gaussian_blur(&g.to_image(), sigma);
    Grid::from_vec(g.height, g.width, out.data)
}

/// Neighbourhood of [`connected_components`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Connectivity {
    Four,
    Eight,
}

/// Labels the connected regions of `true` pixels, wrapping across the seam. Returns the
/// label grid (0 = background, regions 1..=n) and the pixel count of each region
/// (index 0 unused).
pub fn connected_components(mask: &Grid<bool>, conn: Connectivity) -> (Grid<u32>, Vec<usize>) {
    let (h, w) = (mask.height, mask.width);
    let mut labels = Grid::new(h, w, 0u32);
    let mut sizes = vec![0usize];
    let mut queue = VecDeque::new();
    let nbrs: &[(isize, isize)] = match conn {
        Connectivity::Four => &[(-1, 0), (1, 0), (0, -1), (0, 1)],
        Connectivity::Eight => &[
            (-1, -1),
            (-1, 0),
            (-1, 1),
            (0, -1),
            (0, 1),
            (1, -1),
            (1, 0),
            (1, 1),
        ],
    };
    for start in 0..h * w {
        if !mask.data[start] || labels.data[start] != 0 {
            continue;
        }
        let label = sizes.len() as u32;
        let mut size = 0usize;
        labels.data[start] = label;
        queue.push_back(start);
        while let Some(p) = queue.pop_front() {
            size += 1;
            let (i, j) = ((p / w) as isize, (p % w) as isize);
            for &(di, dj) in nbrs {
                let ii = i + di;
                if ii < 0 || ii >= h as isize {
                    continue;
                }
                let jj = (j + dj).rem_euclid(w as isize);
                let q = ii as usize * w + jj as usize;
                if mask.data[q] && labels.data[q] == 0 {
                    labels.data[q] = label;
                    queue.push_back(q);
                }
            }
        }
        sizes.push(size);
    }
    (labels, sizes)
}

/// The mask of the largest connected region (empty mask if there is none).
pub fn largest_component(mask: &Grid<bool>, conn: Connectivity) -> Grid<bool> {
    let (labels, sizes) = connected_components(mask, conn);
    let best = sizes
        .iter()
        .enumerate()
        .skip(1)
        .max_by_key(|(_, &s)| s)
        .map(|(k, _)| k as u32);
    match best {
        Some(b) => labels.map(|&l| l == b),
        None => Grid::new(mask.height, mask.width, false),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dilation_wraps_across_the_seam() {
        let mut m = Grid::new(8, 16, false);
        m.set(4, 0, true);
        for shape in [Structure::Square, Structure::Disk] {
            let d = dilate(&m, 2, shape);
            assert!(*d.get(4, 15) && *d.get(4, 14) && *d.get(4, 2));
            assert!(!*d.get(4, 13) && !*d.get(4, 3));
            let e = erode(&d, 2, shape);
            assert!(*e.get(4, 0));
        }
    }

    #[test]
    fn components_join_across_the_seam() {
        let mut m = Grid::new(4, 8, false);
        m.set(1, 0, true);
        m.set(1, 7, true);
        m.set(3, 4, true);
        let (_, sizes) = connected_components(&m, Connectivity::Four);
        assert_eq!(sizes[1..].to_vec(), vec![2, 1]);
    }

    #[test]
    fn blur_preserves_mean_and_wraps() {
        let mut img = Image::new(32, 16, 1);
        img.data[16 * 16] = 16.0;
        let b = gaussian_blur(&img, 1.5);
        let s: f32 = b.data.iter().sum();
        assert!((s - 16.0).abs() < 1e-3);
        assert!(b.data[16 * 16 + 15] > 0.5);
        let bb = box_blur(&img, 1);
        assert!((bb.data[15 * 16 + 15] - 16.0 / 9.0).abs() < 1e-5);
    }
}
