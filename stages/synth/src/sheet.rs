//! Contact sheets for people: panels resized with area filtering, tiled in a grid, each with
//! a small label drawn from an 8x8 bitmap font. Used for `docs/scene_sheet.png` (one scene
//! with all its components) and `docs/synth_vs_real.png` (synthetic next to real rooms).

use crate::Scene;
use font8x8::{UnicodeFonts, BASIC_FONTS};
use pano_core::{color, resize, semantic, Grid, Image};

/// Draws `text` at `(x, y)` (top-left, pixels) in white with a dark outline, `scale` x 8 px.
pub fn draw_label(img: &mut Image, text: &str, x: usize, y: usize, scale: usize) {
    let mut put = |px: isize, py: isize, v: f32| {
        if px >= 0 && py >= 0 && (px as usize) < img.width && (py as usize) < img.height {
            let p = img.pixel_mut(py as usize, px as usize);
            for c in p.iter_mut() {
                *c = v;
            }
        }
    };
    for pass in 0..2 {
        for (k, ch) in text.chars().enumerate() {
            let Some(glyph) = BASIC_FONTS.get(ch) else {
                continue;
            };
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..8 {
                    if bits & (1 << col) == 0 {
                        continue;
                    }
                    for sy in 0..scale {
                        for sx in 0..scale {
                            let px = (x + (k * 8 + col) * scale + sx) as isize;
                            let py = (y + row * scale + sy) as isize;
                            if pass == 0 {
                                for (dx, dy) in [(-1, 0), (1, 0), (0, -1), (0, 1)] {
                                    put(px + dx, py + dy, 0.0);
                                }
                            } else {
                                put(px, py, 1.0);
                            }
                        }
                    }
                }
            }
        }
    }
}

/// A labelled panel of `height x 2 height` from a 3-channel (or 1-channel) [0,1] image.
pub fn panel(img: &Image, height: usize, label: &str) -> Image {
    let rgb = if img.channels == 1 {
        Image::from_vec(
            img.height,
            img.width,
            3,
            img.data.iter().flat_map(|&v| [v, v, v]).collect(),
        )
    } else {
        img.clone()
    };
    let mut p = resize::resize_area(&rgb, height, 2 * height);
    draw_label(&mut p, label, 4, 4, 1);
    p
}

/// Tiles equal-size panels in `cols` columns with a 2-pixel dark gap.
pub fn tile(panels: &[Image], cols: usize) -> Image {
    if panels.is_empty() {
        return Image::new(1, 1, 3);
    }
    let (ph, pw) = (panels[0].height, panels[0].width);
    let rows = panels.len().div_ceil(cols);
    let gap = 2;
    let (h, w) = (rows * ph + (rows - 1) * gap, cols * pw + (cols - 1) * gap);
    let mut out = Image::filled(h, w, 3, 0.08);
    for (k, p) in panels.iter().enumerate() {
        let (r0, c0) = ((k / cols) * (ph + gap), (k % cols) * (pw + gap));
        for i in 0..ph.min(p.height) {
            for j in 0..pw.min(p.width) {
                let s = p.pixel(i, j);
                let d = out.pixel_mut(r0 + i, c0 + j);
                d.copy_from_slice(&s[..3]);
            }
        }
    }
    out
}

fn mask_image(m: &Grid<u8>) -> Image {
    crate::camera::codes_to_image(&m.data, m.height, m.width, 1)
}

/// One scene with all its components and masks.
pub fn scene_sheet(s: &Scene, panel_height: usize) -> Image {
    let boost = |img: &Image, k: f32| img.map(|v| (v * k).min(1.0));
    let hdr_view = color::tonemap_srgb(&s.image_hdr, 0.125);
    let panels = vec![
        panel(&s.rgb, panel_height, "rgb (camera)"),
        panel(&semantic::colorize(&s.semantic), panel_height, "semantic"),
        panel(&s.diffuse, panel_height, "diffuse"),
        panel(&s.ambient, panel_height, "ambient"),
        panel(&boost(&s.spec, 3.0), panel_height, "specular x3"),
        panel(&s.sunlight, panel_height, "sunlight"),
        panel(&mask_image(&s.spec_mask), panel_height, "gt_spec_mask"),
        panel(&mask_image(&s.sun_mask), panel_height, "gt_sun_mask"),
        panel(&hdr_view, panel_height, "image_hdr at -3 EV"),
        panel(
            &color::tonemap_srgb(&s.ambient_hdr, 0.125),
            panel_height,
            "ambient_hdr at -3 EV",
        ),
    ];
    tile(&panels, 2)
}

/// A real HDR panorama tone-mapped like a camera (median luminance to 0.2, sRGB, clip).
pub fn tonemap_real(hdr: &Image) -> Image {
    let e = color::auto_exposure(hdr, 0.5, 0.2);
    color::tonemap_srgb(hdr, e)
}

/// Synthetic camera images next to tone-mapped real panoramas.
pub fn compare_sheet(
    synth: &[(String, Image)],
    real: &[(String, Image)],
    panel_height: usize,
    cols: usize,
) -> Image {
    let mut panels: Vec<Image> = synth
        .iter()
        .map(|(n, im)| panel(im, panel_height, n))
        .collect();
    for (n, im) in real {
        panels.push(panel(&tonemap_real(im), panel_height, &format!("REAL {n}")));
    }
    tile(&panels, cols)
}
