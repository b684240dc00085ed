//! A loss-curve PNG: log-scale loss against step, drawn into a small RGB image with
//! labelled axes. Hand-written (a polyline, axes, and labels in the 8x8 bitmap font of
//! the `font8x8` crate, which pano-synth's sheets use too) to avoid pulling a plotting
//! crate and its font stack into the build for one diagnostic picture.

use pano_core::Image;

/// A curve to plot: its `(step, value)` points and RGB colour.
pub type Curve<'a> = (&'a [(f64, f64)], [f32; 3]);

/// Draws the curves (each a list of `(step, value)` with its RGB colour) on white,
/// y on a log10 scale, with light grid lines at every decade, axes labelled "step" and
/// "loss (log scale)".
pub fn plot_curves(curves: &[Curve<'_>], width: usize, height: usize) -> Image {
    plot_curves_labelled(curves, width, height, "step", "loss (log scale)")
}

/// Draws `text` in `colour` with its top-left corner at `(x, y)` (8x8 bitmap font).
pub fn draw_text(img: &mut Image, text: &str, x: usize, y: usize, colour: [f32; 3]) {
    use font8x8::{UnicodeFonts, BASIC_FONTS};
    for (k, ch) in text.chars().enumerate() {
        let Some(glyph) = BASIC_FONTS.get(ch) else {
            continue;
        };
        for (row, bits) in glyph.iter().enumerate() {
            for col in 0..8 {
                let (px, py) = (x + k * 8 + col, y + row);
                if bits & (1 << col) != 0 && px < img.width && py < img.height {
                    img.pixel_mut(py, px).copy_from_slice(&colour);
                }
            }
        }
    }
}

/// [`plot_curves`] with the given axis titles; the y axis is labelled at every decade
/// (`1e-2`), the x axis at its ends and middle.
pub fn plot_curves_labelled(
    curves: &[Curve<'_>],
    width: usize,
    height: usize,
    x_label: &str,
    y_label: &str,
) -> Image {
    let mut img = Image::filled(height, width, 3, 1.0);
    let black = [0.0, 0.0, 0.0];
    let pts: Vec<(f64, f64)> = curves
        .iter()
        .flat_map(|(c, _)| c.iter().copied())
        .filter(|&(_, v)| v.is_finite() && v > 0.0)
        .collect();
    if pts.is_empty() || width < 120 || height < 80 {
        return img;
    }
    let (x0, x1) = pts
        .iter()
        .fold((f64::MAX, f64::MIN), |a, p| (a.0.min(p.0), a.1.max(p.0)));
    let (y0, y1) = pts.iter().fold((f64::MAX, f64::MIN), |a, p| {
        (a.0.min(p.1.log10()), a.1.max(p.1.log10()))
    });
    let (y0, y1) = (y0.floor(), y1.ceil().max(y0.floor() + 1.0));
    // Margins: left for the decade labels, bottom for the step labels and title.
    let (ml, mr, mt, mb) = (52.0, 16.0, 22.0, 34.0);
    let sx = |x: f64| ml + (x - x0) / (x1 - x0).max(1e-9) * (width as f64 - ml - mr);
    let sy = |y: f64| height as f64 - mb - (y - y0) / (y1 - y0) * (height as f64 - mt - mb);
    let put = |img: &mut Image, x: f64, y: f64, c: [f32; 3]| {
        if x >= 0.0 && y >= 0.0 && (x as usize) < width && (y as usize) < height {
            img.pixel_mut(y as usize, x as usize).copy_from_slice(&c);
        }
    };
    let (left, right) = (ml as usize, width - mr as usize);
    let (top, bottom) = (mt as usize, height - mb as usize);
    let mut d = y0;
    while d <= y1 {
        let y = sy(d);
        for x in left..right {
            put(&mut img, x as f64, y, [0.85, 0.85, 0.85]);
        }
        let label = format!("1e{}", d as i64);
        let lx = left.saturating_sub(6 + 8 * label.len());
        draw_text(&mut img, &label, lx, (y as usize).saturating_sub(4), black);
        d += 1.0;
    }
    for x in left..right {
        put(&mut img, x as f64, bottom as f64, black);
    }
    for y in top..=bottom {
        put(&mut img, left as f64, y as f64, black);
    }
    for xv in [x0, 0.5 * (x0 + x1), x1] {
        let label = format!("{}", xv.round() as i64);
        let x = sx(xv) as usize;
        for y in bottom..bottom + 4 {
            put(&mut img, x as f64, y as f64, black);
        }
        let lx = x
            .saturating_sub(4 * label.len())
            .min(width - 8 * label.len().min(width / 8));
        draw_text(&mut img, &label, lx, bottom + 6, black);
    }
    let tx = (left + right) / 2 - 4 * x_label.len().min(left + right);
    draw_text(&mut img, x_label, tx, bottom + 18, black);
    draw_text(&mut img, y_label, 4, 6, black);
    for (c, colour) in curves {
        let c: Vec<(f64, f64)> = c
            .iter()
            .copied()
            .filter(|&(_, v)| v.is_finite() && v > 0.0)
            .collect();
        for pair in c.windows(2) {
            let (ax, ay) = (sx(pair[0].0), sy(pair[0].1.log10()));
            let (bx, by) = (sx(pair[1].0), sy(pair[1].1.log10()));
            let n = ((bx - ax).abs().max((by - ay).abs()).ceil() as usize).max(1);
            for k in 0..=n {
                let t = k as f64 / n as f64;
                put(&mut img, ax + t * (bx - ax), ay + t * (by - ay), *colour);
            }
        }
    }
    img
}

/// A moving average over `window` points (for readable noisy curves).
pub fn smooth(points: &[(f64, f64)], window: usize) -> Vec<(f64, f64)> {
    let w = window.max(1);
    (0..points.len())
        .map(|i| {
            let a = i.saturating_sub(w - 1);
            let s: f64 = points[a..=i].iter().map(|p| p.1).sum();
            (points[i].0, s / (i - a + 1) as f64)
        })
        .collect()
}
