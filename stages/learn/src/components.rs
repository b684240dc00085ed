//! The four appearance components of CONVENTIONS (`I = diffuse + spec`,
//! `diffuse = ambient + sunlight`, 8-bit sRGB-encoded, additive) as the removal stages
//! handle them: loading a synthetic scene's ground truth, the naive subtractions the
//! networks are measured against, the masks derived from predicted components, and the
//! final 8-bit quantisation that keeps the written files exactly additive.

use crate::data::read_srgb;
use crate::error::{LearnError, Result};
use candle_core::{Device, Tensor};
use pano_core::filters::{dilate, Structure};
use pano_core::{color, Grid, Image};
use std::path::Path;

/// A panorama's components (sRGB floats in [0, 1]).
#[derive(Clone, Debug)]
pub struct Components {
    pub diffuse: Image,
    pub ambient: Image,
    pub spec: Image,
    pub sunlight: Image,
}

/// The ground-truth components of a synthetic scene folder (`diffuse.png`, `ambient.png`,
/// `spec.png`, `sunlight.png`): for training and evaluation only, never for inference.
pub fn load_gt_components(dir: &Path) -> Result<Components> {
    let read = |name: &str| read_srgb(&dir.join(name));
    let c = Components {
        diffuse: read("diffuse.png")?,
        ambient: read("ambient.png")?,
        spec: read("spec.png")?,
        sunlight: read("sunlight.png")?,
    };
    let dims = |i: &Image| (i.height, i.width, i.channels);
    let d = dims(&c.diffuse);
    if [&c.ambient, &c.spec, &c.sunlight]
        .iter()
        .any(|i| dims(i) != d)
    {
        return Err(LearnError::BadFile {
            path: dir.into(),
            reason: "component images differ in size".into(),
        });
    }
    Ok(c)
}

fn zip_map(a: &Image, b: &Image, f: impl Fn(f32, f32) -> f32) -> Image {
    Image::from_vec(
        a.height,
        a.width,
        a.channels,
        a.data.iter().zip(&b.data).map(|(&x, &y)| f(x, y)).collect(),
    )
}

/// `clamp(a - b, 0, a)`: the naive removal of an additive layer `b` from `a`
/// (`I - I_spec` for the diffuse image, `I_diff - I_sunl` for the ambient one).
pub fn subtract(a: &Image, b: &Image) -> Image {
    zip_map(a, b, |x, y| (x - y).clamp(0.0, x.max(0.0)))
}

/// Pixels where a component is visible: its largest channel reaches `threshold`
/// (sRGB units), dilated by `dilate_px` (wrap-aware square).
pub fn component_mask(c: &Image, threshold: f32, dilate_px: usize) -> Grid<bool> {
    let ch = c.channels.max(1);
    let m = Grid::from_vec(
        c.height,
        c.width,
        c.data
            .chunks_exact(ch)
            .map(|p| p.iter().copied().fold(0.0f32, f32::max) >= threshold)
            .collect(),
    );
    dilate(&m, dilate_px, Structure::Square)
}

/// Dilation radius of the component masks at a panorama height: 1 pixel per 64 rows
/// (2 at 128x256, 4 at 256x512), at least 1.
pub fn mask_dilation(height: usize) -> usize {
    (height / 64).max(1)
}

/// The 8-bit files of a decomposition, made exactly additive: `diffuse` is clamped to
/// `[0, I]` and quantised, `spec = I - diffuse`; `ambient` is clamped to `[0, diffuse]`,
/// `sunlight = diffuse - ambient` (all on 8-bit codes, so the PNGs add up exactly).
/// `rgb` must already hold 8-bit values (the ingest stage's `@image`). `diffuse` and
/// `ambient` (of `rgb`'s size) are rewritten in place: at full resolution every fresh
/// image costs its page faults.
pub fn additive_8bit(rgb: &Image, mut diffuse: Image, mut ambient: Image) -> Components {
    use rayon::prelude::*;
    let q = color::quantize8;
    let (h, w, c) = (rgb.height, rgb.width, rgb.channels);
    assert_eq!(
        (diffuse.data.len(), ambient.data.len()),
        (rgb.data.len(), rgb.data.len()),
        "components of another size than the image"
    );
    let (mut spec, mut sunlight) = (Image::new(h, w, c), Image::new(h, w, c));
    // One pass over the pixels, parallel over rows (full-resolution images).
    let row = (w * c).max(1);
    diffuse
        .data
        .par_chunks_mut(row)
        .zip(ambient.data.par_chunks_mut(row))
        .zip(
            spec.data
                .par_chunks_mut(row)
                .zip(sunlight.data.par_chunks_mut(row)),
        )
        .zip(rgb.data.par_chunks(row))
        .for_each(|(((dd, da), (ds, du)), ri)| {
            for ((((d, a), s), u), &i) in dd.iter_mut().zip(da).zip(ds).zip(du).zip(ri) {
                let dq = q(d.clamp(0.0, i.max(0.0)));
                let aq = q(a.clamp(0.0, dq));
                *d = dq;
                *a = aq;
                *s = q((i - dq).max(0.0));
                *u = q((dq - aq).max(0.0));
            }
        });
    Components {
        diffuse,
        ambient,
        spec,
        sunlight,
    }
}

/// A `(1, h, w, C)` NHWC tensor of images of one size stacked along the channels, each
/// with `offset` added (`-0.5` centres sRGB the way every network input of the project is).
pub fn stack_tensor(parts: &[(&Image, f32)]) -> Result<Tensor> {
    let Some((first, _)) = parts.first() else {
        return Err(LearnError::Data("no images to stack".into()));
    };
    let (h, w) = (first.height, first.width);
    if parts.iter().any(|(i, _)| (i.height, i.width) != (h, w)) {
        return Err(LearnError::Data("stacked images differ in size".into()));
    }
    let c: usize = parts.iter().map(|(i, _)| i.channels).sum();
    let mut v = Vec::with_capacity(h * w * c);
    for p in 0..h * w {
        for (img, off) in parts {
            let k = img.channels;
            v.extend(img.data[p * k..(p + 1) * k].iter().map(|x| x + off));
        }
    }
    Ok(Tensor::from_vec(v, (1, h, w, c), &Device::Cpu)?)
}

/// A mask as a one-channel image (1 inside, 0 outside).
pub fn mask_image(m: &Grid<bool>) -> Image {
    Image::from_vec(
        m.height,
        m.width,
        1,
        m.data.iter().map(|&b| f32::from(u8::from(b))).collect(),
    )
}

/// Semantic ids as a one-hot image of [`pano_core::semantic::NUM_CLASSES`] channels
/// (ids beyond the table count as "other").
pub fn one_hot_image(sem: &Grid<u8>) -> Image {
    let n = pano_core::semantic::NUM_CLASSES;
    let mut img = Image::new(sem.height, sem.width, n);
    for (k, &id) in sem.data.iter().enumerate() {
        let id = if (id as usize) < n { id as usize } else { 0 };
        img.data[k * n + id] = 1.0;
    }
    img
}

/// A `(1, h, w, c)` tensor back to an image.
pub fn tensor_image(t: &Tensor) -> Result<Image> {
    let (_, h, w, c) = t.dims4()?;
    Ok(Image::from_vec(h, w, c, t.flatten_all()?.to_vec1::<f32>()?))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eight_bit_components_add_up_exactly() {
        let rgb = Image::from_vec(1, 3, 1, vec![200.0 / 255.0, 10.0 / 255.0, 1.0]);
        // A diffuse above the image, one below zero, an ambient above the diffuse.
        let diffuse = Image::from_vec(1, 3, 1, vec![0.9, -0.2, 0.5004]);
        let ambient = Image::from_vec(1, 3, 1, vec![0.3, 0.1, 0.9]);
        let c = additive_8bit(&rgb, diffuse.clone(), ambient.clone());
        for k in 0..3 {
            let code = |v: f32| (v * 255.0).round() as i32;
            assert_eq!(
                code(c.diffuse.data[k]) + code(c.spec.data[k]),
                code(rgb.data[k])
            );
            assert_eq!(
                code(c.ambient.data[k]) + code(c.sunlight.data[k]),
                code(c.diffuse.data[k])
            );
            assert!(c.spec.data[k] >= 0.0 && c.sunlight.data[k] >= 0.0);
        }
        assert_eq!(c.diffuse.data[0], rgb.data[0]);
        assert_eq!(c.diffuse.data[1], 0.0);
    }

    #[test]
    fn masks_threshold_the_largest_channel_and_dilate() {
        let mut s = Image::new(8, 16, 3);
        s.pixel_mut(4, 0)[2] = 0.1;
        s.pixel_mut(2, 8)[0] = 0.01;
        let m = component_mask(&s, 0.05, 1);
        assert!(*m.get(4, 15) && *m.get(5, 1) && !*m.get(2, 8));
        assert_eq!(m.count(), 9);
    }
}
