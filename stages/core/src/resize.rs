//! Area resampling: every output pixel is the coverage-weighted mean of the input pixels
//! under its footprint (exact for any ratio, down or up). Used to bring panoramas of any
//! 2:1 size to the working size 256x512.

use crate::image::Image;
use rayon::prelude::*;

/// For each output index, the list of (input index, weight) covering it; weights sum to 1.
fn footprints(n_in: usize, n_out: usize) -> Vec<Vec<(usize, f32)>> {
    let scale = n_in as f64 / n_out as f64;
    (0..n_out)
        .map(|o| {
            let a = o as f64 * scale;
            let b = (o + 1) as f64 * scale;
            let mut v = Vec::new();
            let mut k = a.floor() as usize;
            while (k as f64) < b && k < n_in {
                let lo = a.max(k as f64);
                let hi = b.min((k + 1) as f64);
                if hi > lo {
                    v.push((k, ((hi - lo) / (b - a)) as f32));
                }
                k += 1;
            }
            v
        })
        .collect()
}

/// Area-resizes an image to `height x width`.
pub fn resize_area(img: &Image, height: usize, width: usize) -> Image {
    if img.height == height && img.width == width {
        return img.clone();
    }
    let c = img.channels;
    let fx = footprints(img.width, width);
    let fy = footprints(img.height, height);
    // Both passes are independent per output row: parallel over rows.
    let row = (width * c).max(1);
    let mut tmp = Image::new(img.height, width, c);
    tmp.data
        .par_chunks_mut(row)
        .enumerate()
        .for_each(|(i, dst)| {
            for (j, fp) in fx.iter().enumerate() {
                let o = j * c;
                for &(k, wt) in fp {
                    let s = img.index(i, k);
                    for ch in 0..c {
                        dst[o + ch] += wt * img.data[s + ch];
                    }
                }
            }
        });
    let mut out = Image::new(height, width, c);
    out.data
        .par_chunks_mut(row)
        .zip(fy.par_iter())
        .for_each(|(dst, fp)| {
            for &(k, wt) in fp {
                let src = &tmp.data[k * row..(k + 1) * row];
                for (d, s) in dst.iter_mut().zip(src) {
                    *d += wt * s;
                }
            }
        });
    out
}

/// Area-resizes a panorama so its height is `height` (width `2 * height`).
pub fn resize_panorama(img: &Image, height: usize) -> Image {
    resize_area(img, height, 2 * height)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn area_resize_preserves_mean_and_averages_blocks() {
        let mut img = Image::new(4, 8, 1);
        for (k, v) in img.data.iter_mut().enumerate() {
            *v = k as f32;
        }
        let small = resize_area(&img, 2, 4);
        assert!((small.data[0] - (0.0 + 1.0 + 8.0 + 9.0) / 4.0).abs() < 1e-5);
        let m1: f32 = img.data.iter().sum::<f32>() / 32.0;
        let m2: f32 = small.data.iter().sum::<f32>() / 8.0;
        assert!((m1 - m2).abs() < 1e-4);
        let odd = resize_area(&img, 3, 6);
        let m3: f32 = odd.data.iter().sum::<f32>() / 18.0;
        assert!((m1 - m3).abs() < 1e-4);
    }
}
