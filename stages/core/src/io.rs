//! Validated image I/O for panoramas.
//!
//! Reading: JPEG and PNG (8 and 16 bit, values scaled to [0,1], still sRGB-encoded),
//! OpenEXR and Radiance `.hdr` (linear float). Before any pixel is decoded the header is
//! checked: zero bytes, unknown format, zero size, absurd size (memory) and, for panoramas,
//! the 2:1 aspect. After decoding: truncation and non-finite values.
//! Writing: PNG (8 or 16 bit, gray or RGB) and EXR (float32 RGB).

use crate::error::ImageError;
use crate::image::{Grid, Image};
use std::io::Cursor;
use std::path::Path;

/// What the stored values of a decoded image mean.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Encoding {
    /// 8-bit integer samples, sRGB-encoded, scaled to [0,1].
    Srgb8,
    /// 16-bit integer samples, sRGB-encoded, scaled to [0,1].
    Srgb16,
    /// Linear float radiance (EXR, HDR).
    LinearFloat,
}

/// The container format, recognised from the file's magic bytes (never its extension).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    Jpeg,
    Png,
    Exr,
    Hdr,
}

impl Format {
    pub fn name(self) -> &'static str {
        match self {
            Format::Jpeg => "JPEG",
            Format::Png => "PNG",
            Format::Exr => "OpenEXR",
            Format::Hdr => "Radiance HDR",
        }
    }
    fn image_format(self) -> image::ImageFormat {
        match self {
            Format::Jpeg => image::ImageFormat::Jpeg,
            Format::Png => image::ImageFormat::Png,
            Format::Exr => image::ImageFormat::OpenExr,
            Format::Hdr => image::ImageFormat::Hdr,
        }
    }
}

/// Limits and checks applied while reading.
#[derive(Clone, Copy, Debug)]
pub struct ReadOptions {
    /// Largest accepted width (pixels).
    pub max_width: usize,
    /// Largest accepted height (pixels).
    pub max_height: usize,
    /// Require the equirectangular 2:1 aspect (`width == 2 * height`).
    pub require_panorama: bool,
}

impl Default for ReadOptions {
    /// 16384x8192 is the largest panorama accepted: 134 Mpx, 1.6 GB as float RGB.
    fn default() -> Self {
        ReadOptions {
            max_width: 16384,
            max_height: 8192,
            require_panorama: true,
        }
    }
}

impl ReadOptions {
    /// Options for ordinary (non-panorama) images such as textures.
    pub fn any_aspect() -> Self {
        ReadOptions {
            require_panorama: false,
            ..Default::default()
        }
    }
}

/// A decoded image with the meaning of its values.
#[derive(Clone, Debug)]
pub struct Decoded {
    pub image: Image,
    pub format: Format,
    pub encoding: Encoding,
}

/// Recognises the container format from magic bytes.
pub fn sniff(bytes: &[u8]) -> Option<Format> {
    if bytes.starts_with(&[0xFF, 0xD8, 0xFF]) {
        Some(Format::Jpeg)
    } else if bytes.starts_with(&[0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A]) {
        Some(Format::Png)
    } else if bytes.starts_with(&[0x76, 0x2F, 0x31, 0x01]) {
        Some(Format::Exr)
    } else if bytes.starts_with(b"#?RADIANCE") || bytes.starts_with(b"#?RGBE") {
        Some(Format::Hdr)
    } else {
        None
    }
}

/// Reads and validates an image file. The item named in errors is the path.
pub fn read_image(path: &Path, opts: &ReadOptions) -> Result<Decoded, ImageError> {
    let item = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| ImageError::Io {
        item: item.clone(),
        source,
    })?;
    decode_image(&bytes, &item, opts)
}

/// Decodes and validates an image held in memory; `item` names it in errors.
pub fn decode_image(bytes: &[u8], item: &str, opts: &ReadOptions) -> Result<Decoded, ImageError> {
    let item = item.to_string();
    if bytes.is_empty() {
        return Err(ImageError::Empty { item });
    }
    let format = sniff(bytes).ok_or_else(|| ImageError::NotAnImage {
        item: item.clone(),
        hint: not_an_image_hint(bytes),
    })?;
    let fname = format.name();
    // PNG stores its size at a fixed offset in IHDR: check it before the decoder reads on,
    // so a header claiming 100000x50000 is refused however the rest of the file looks.
    if format == Format::Png && bytes.len() >= 24 && &bytes[12..16] == b"IHDR" {
        let w = u32::from_be_bytes([bytes[16], bytes[17], bytes[18], bytes[19]]) as usize;
        let h = u32::from_be_bytes([bytes[20], bytes[21], bytes[22], bytes[23]]) as usize;
        check_size(&item, w, h, opts)?;
    }
    let reader = image::ImageReader::with_format(Cursor::new(bytes), format.image_format());
    let (w, h) = reader
        .into_dimensions()
        .map_err(|e| classify(e, &item, fname))?;
    let (w, h) = (w as usize, h as usize);
    check_size(&item, w, h, opts)?;
    if format == Format::Jpeg && !jpeg_has_end_marker(bytes) {
        return Err(ImageError::Truncated {
            item,
            format: fname,
            detail: "no end-of-image marker (FFD9): the file was cut short".into(),
        });
    }
    let mut reader = image::ImageReader::with_format(Cursor::new(bytes), format.image_format());
    let mut limits = image::Limits::default();
    limits.max_image_width = Some(opts.max_width as u32);
    limits.max_image_height = Some(opts.max_height as u32);
    limits.max_alloc = Some((opts.max_width * opts.max_height * 16) as u64);
    reader.limits(limits);
    let dynimg = reader.decode().map_err(|e| classify(e, &item, fname))?;
    let (image, encoding) = to_float_rgb(dynimg);
    if encoding == Encoding::LinearFloat {
        if let Some((count, row, col)) = image.first_non_finite() {
            return Err(ImageError::NonFinite {
                item,
                count,
                row,
                col,
            });
        }
    }
    Ok(Decoded {
        image,
        format,
        encoding,
    })
}

fn check_size(item: &str, w: usize, h: usize, opts: &ReadOptions) -> Result<(), ImageError> {
    if w == 0 || h == 0 {
        return Err(ImageError::ZeroSize {
            item: item.into(),
            width: w,
            height: h,
        });
    }
    if w > opts.max_width || h > opts.max_height {
        return Err(ImageError::TooLarge {
            item: item.into(),
            width: w,
            height: h,
            max_width: opts.max_width,
            max_height: opts.max_height,
        });
    }
    if opts.require_panorama && w != 2 * h {
        return Err(ImageError::NotPanorama {
            item: item.into(),
            width: w,
            height: h,
        });
    }
    Ok(())
}

fn not_an_image_hint(bytes: &[u8]) -> String {
    let head = &bytes[..bytes.len().min(512)];
    let printable = head
        .iter()
        .filter(|&&b| b == b'\n' || b == b'\r' || b == b'\t' || (0x20..0x7f).contains(&b))
        .count();
    if printable * 10 >= head.len() * 9 {
        "; the file looks like text".into()
    } else {
        format!("; first bytes {:02x?}", &head[..head.len().min(8)])
    }
}

/// A complete JPEG ends with the EOI marker; some writers pad a few zero bytes after it.
fn jpeg_has_end_marker(bytes: &[u8]) -> bool {
    let mut end = bytes.len();
    while end > 0 && bytes[end - 1] == 0 {
        end -= 1;
    }
    end >= 2 && bytes[end - 2] == 0xFF && bytes[end - 1] == 0xD9
}

fn classify(e: image::ImageError, item: &str, format: &'static str) -> ImageError {
    let detail = e.to_string();
    let lower = detail.to_lowercase();
    let truncated = matches!(&e, image::ImageError::IoError(io) if io.kind() == std::io::ErrorKind::UnexpectedEof)
        || lower.contains("eof")
        || lower.contains("end of file")
        || lower.contains("unexpected end")
        || lower.contains("truncat")
        || lower.contains("not enough data")
        || lower.contains("no more data");
    if let image::ImageError::Limits(_) = &e {
        return ImageError::Corrupt {
            item: item.into(),
            format,
            detail: format!("decoding would exceed the memory limit: {detail}"),
        };
    }
    if truncated {
        ImageError::Truncated {
            item: item.into(),
            format,
            detail,
        }
    } else {
        ImageError::Corrupt {
            item: item.into(),
            format,
            detail,
        }
    }
}

fn to_float_rgb(img: image::DynamicImage) -> (Image, Encoding) {
    use image::DynamicImage as D;
    let (w, h) = (img.width() as usize, img.height() as usize);
    match img {
        D::ImageLuma8(_) | D::ImageLumaA8(_) | D::ImageRgb8(_) | D::ImageRgba8(_) => {
            let rgb = img.to_rgb8();
            let data = rgb.as_raw().iter().map(|&v| v as f32 / 255.0).collect();
            (Image::from_vec(h, w, 3, data), Encoding::Srgb8)
        }
        D::ImageLuma16(_) | D::ImageLumaA16(_) | D::ImageRgb16(_) | D::ImageRgba16(_) => {
            let rgb = img.to_rgb16();
            let data = rgb.as_raw().iter().map(|&v| v as f32 / 65535.0).collect();
            (Image::from_vec(h, w, 3, data), Encoding::Srgb16)
        }
        other => {
            let rgb = other.to_rgb32f();
            (
                Image::from_vec(h, w, 3, rgb.into_raw()),
                Encoding::LinearFloat,
            )
        }
    }
}

/// Reads a single-channel 8-bit PNG (class ids, masks) as a grid.
pub fn read_gray8(path: &Path) -> Result<Grid<u8>, ImageError> {
    let item = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|source| ImageError::Io {
        item: item.clone(),
        source,
    })?;
    if bytes.is_empty() {
        return Err(ImageError::Empty { item });
    }
    let img = image::load_from_memory(&bytes).map_err(|e| classify(e, &item, "PNG"))?;
    let g = img.to_luma8();
    Ok(Grid::from_vec(
        g.height() as usize,
        g.width() as usize,
        g.into_raw(),
    ))
}

fn to_u8(v: f32) -> u8 {
    crate::color::round_unsigned(v.clamp(0.0, 1.0) * 255.0) as u8
}

fn to_u16(v: f32) -> u16 {
    crate::color::round_unsigned(v.clamp(0.0, 1.0) * 65535.0) as u16
}

fn encode_err(item: &str, format: &'static str, e: impl std::fmt::Display) -> ImageError {
    ImageError::Encode {
        item: item.into(),
        format,
        detail: e.to_string(),
    }
}

/// Encodes a 1- or 3-channel [0,1] image as an 8-bit PNG.
pub fn encode_png8(img: &Image) -> Result<Vec<u8>, ImageError> {
    let raw: Vec<u8> = img.data.iter().map(|&v| to_u8(v)).collect();
    let color = match img.channels {
        1 => image::ExtendedColorType::L8,
        3 => image::ExtendedColorType::Rgb8,
        c => return Err(encode_err("image", "PNG", format!("{c} channels"))),
    };
    encode_png_raw(&raw, img.width, img.height, color)
}

/// Encodes a 1- or 3-channel [0,1] image as a 16-bit PNG.
pub fn encode_png16(img: &Image) -> Result<Vec<u8>, ImageError> {
    let color = match img.channels {
        1 => image::ExtendedColorType::L16,
        3 => image::ExtendedColorType::Rgb16,
        c => return Err(encode_err("image", "PNG", format!("{c} channels"))),
    };
    // The PNG encoder takes native-endian 16-bit samples as bytes.
    let mut raw = Vec::with_capacity(img.data.len() * 2);
    for &v in &img.data {
        raw.extend_from_slice(&to_u16(v).to_ne_bytes());
    }
    encode_png_raw(&raw, img.width, img.height, color)
}

/// Encodes a grid of bytes (class ids, 0..255 masks) as an 8-bit gray PNG.
pub fn encode_gray8(g: &Grid<u8>) -> Result<Vec<u8>, ImageError> {
    encode_png_raw(&g.data, g.width, g.height, image::ExtendedColorType::L8)
}

fn encode_png_raw(
    raw: &[u8],
    w: usize,
    h: usize,
    color: image::ExtendedColorType,
) -> Result<Vec<u8>, ImageError> {
    use image::ImageEncoder;
    let mut out = Vec::new();
    image::codecs::png::PngEncoder::new(&mut out)
        .write_image(raw, w as u32, h as u32, color)
        .map_err(|e| encode_err("image", "PNG", e))?;
    Ok(out)
}

/// Encodes a 3-channel [0,1] image as JPEG of the given quality (1-100).
pub fn encode_jpeg(img: &Image, quality: u8) -> Result<Vec<u8>, ImageError> {
    use image::ImageEncoder;
    if img.channels != 3 {
        return Err(encode_err(
            "image",
            "JPEG",
            format!("{} channels", img.channels),
        ));
    }
    let raw: Vec<u8> = img.data.iter().map(|&v| to_u8(v)).collect();
    let mut out = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, quality)
        .write_image(
            &raw,
            img.width as u32,
            img.height as u32,
            image::ExtendedColorType::Rgb8,
        )
        .map_err(|e| encode_err("image", "JPEG", e))?;
    Ok(out)
}

/// Encodes a 3-channel (or 1-channel, written as gray RGB) float image as an uncompressed
/// float32 OpenEXR file in memory.
pub fn encode_exr(img: &Image) -> Result<Vec<u8>, ImageError> {
    use exr::prelude::*;
    if img.channels != 3 && img.channels != 1 {
        return Err(encode_err(
            "image",
            "EXR",
            format!("{} channels", img.channels),
        ));
    }
    let c = img.channels;
    let w = img.width;
    let channels = SpecificChannels::rgb(|pos: Vec2<usize>| {
        let i = (pos.y() * w + pos.x()) * c;
        if c == 3 {
            (img.data[i], img.data[i + 1], img.data[i + 2])
        } else {
            (img.data[i], img.data[i], img.data[i])
        }
    });
    let layer = Layer::new(
        (img.width, img.height),
        LayerAttributes::named("rgb"),
        Encoding::SMALL_LOSSLESS,
        channels,
    );
    let exr_image = exr::prelude::Image::from_layer(layer);
    let mut buf = Cursor::new(Vec::new());
    exr_image
        .write()
        .non_parallel()
        .to_buffered(&mut buf)
        .map_err(|e| encode_err("image", "EXR", e))?;
    Ok(buf.into_inner())
}

/// Writes bytes to a file, naming the path in the error.
pub fn write_bytes(path: &Path, bytes: &[u8]) -> Result<(), ImageError> {
    std::fs::write(path, bytes).map_err(|source| ImageError::Io {
        item: path.display().to_string(),
        source,
    })
}

/// Writes an 8-bit PNG.
pub fn write_png8(path: &Path, img: &Image) -> Result<(), ImageError> {
    write_bytes(path, &encode_png8(img)?)
}

/// Writes a 16-bit PNG.
pub fn write_png16(path: &Path, img: &Image) -> Result<(), ImageError> {
    write_bytes(path, &encode_png16(img)?)
}

/// Writes a gray 8-bit PNG of a byte grid.
pub fn write_gray8(path: &Path, g: &Grid<u8>) -> Result<(), ImageError> {
    write_bytes(path, &encode_gray8(g)?)
}

/// Writes a float32 EXR.
pub fn write_exr(path: &Path, img: &Image) -> Result<(), ImageError> {
    write_bytes(path, &encode_exr(img)?)
}
