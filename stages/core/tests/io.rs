//! Image I/O: round trips, the real HDR panoramas, and every bad-input case with its
//! specific error.

use pano_core::io::{self, Encoding, Format, ReadOptions};
use pano_core::{Image, ImageError};
use std::path::PathBuf;

/// A scratch folder of one test, removed when it is dropped.
fn scratch() -> tempfile::TempDir {
    tempfile::tempdir().expect("tmp dir")
}

fn gradient(h: usize, w: usize) -> Image {
    let mut img = Image::new(h, w, 3);
    for i in 0..h {
        for j in 0..w {
            let p = img.pixel_mut(i, j);
            p[0] = j as f32 / w as f32;
            p[1] = i as f32 / h as f32;
            p[2] = 0.25;
        }
    }
    img
}

fn shared_real() -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/real");
    if p.is_dir() {
        Some(p)
    } else {
        eprintln!("skipping: ../shared/data/real not present");
        None
    }
}

#[test]
fn png8_png16_exr_round_trip() {
    let dir = scratch();
    let tmp = |name: &str| dir.path().join(name);
    let img = gradient(32, 64);
    let p8 = tmp("a8.png");
    io::write_png8(&p8, &img).expect("write");
    let d = io::read_image(&p8, &ReadOptions::default()).expect("read");
    assert_eq!((d.format, d.encoding), (Format::Png, Encoding::Srgb8));
    for (a, b) in d.image.data.iter().zip(&img.data) {
        assert!((a - b).abs() <= 0.5 / 255.0 + 1e-6);
    }
    let p16 = tmp("a16.png");
    io::write_png16(&p16, &img).expect("write");
    let d = io::read_image(&p16, &ReadOptions::default()).expect("read");
    assert_eq!(d.encoding, Encoding::Srgb16);
    for (a, b) in d.image.data.iter().zip(&img.data) {
        assert!((a - b).abs() <= 0.5 / 65535.0 + 1e-6);
    }
    let hdr = img.map(|v| v * 40.0);
    let pe = tmp("a.exr");
    io::write_exr(&pe, &hdr).expect("write");
    let d = io::read_image(&pe, &ReadOptions::default()).expect("read");
    assert_eq!((d.format, d.encoding), (Format::Exr, Encoding::LinearFloat));
    assert_eq!(d.image.data, hdr.data);
    let pj = tmp("a.jpg");
    io::write_bytes(&pj, &io::encode_jpeg(&img, 95).expect("jpeg")).expect("write");
    let d = io::read_image(&pj, &ReadOptions::default()).expect("read");
    assert_eq!(d.format, Format::Jpeg);
    let mean_err: f32 = d
        .image
        .data
        .iter()
        .zip(&img.data)
        .map(|(a, b)| (a - b).abs())
        .sum::<f32>()
        / img.data.len() as f32;
    assert!(mean_err < 0.02);
}

#[test]
fn the_four_real_hdr_panoramas_load() {
    let Some(dir) = shared_real() else { return };
    for name in [
        "lebombo_1k.hdr",
        "st_fagans_interior_1k.hdr",
        "empty_warehouse_01_1k.hdr",
        "studio_small_03_1k.hdr",
    ] {
        let d = io::read_image(&dir.join(name), &ReadOptions::default())
            .unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!((d.image.width, d.image.height), (1024, 512), "{name}");
        assert_eq!((d.format, d.encoding), (Format::Hdr, Encoding::LinearFloat));
        let max = d.image.data.iter().cloned().fold(0.0f32, f32::max);
        assert!(
            max > 1.0,
            "{name}: an HDR panorama has values above 1 (max {max})"
        );
        let small = pano_core::resize::resize_panorama(&d.image, 256);
        assert_eq!((small.height, small.width), (256, 512));
    }
}

fn expect_kind(path: &std::path::Path, kind: &str) -> ImageError {
    match io::read_image(path, &ReadOptions::default()) {
        Ok(_) => panic!("{}: expected a {kind} error", path.display()),
        Err(e) => {
            assert_eq!(e.kind(), kind, "{}: {e}", path.display());
            assert!(
                e.to_string().contains(&path.display().to_string()),
                "error names the item: {e}"
            );
            e
        }
    }
}

#[test]
fn every_bad_input_gives_its_specific_error() {
    let dir = scratch();
    let tmp = |name: &str| dir.path().join(name);
    let img = gradient(64, 128);
    // Zero bytes.
    let p = tmp("empty.jpg");
    std::fs::write(&p, b"").expect("write");
    expect_kind(&p, "empty");
    // A text file named .jpg.
    let p = tmp("text.jpg");
    std::fs::write(&p, b"this is not an image, just some words\n").expect("write");
    let e = expect_kind(&p, "not_an_image");
    assert!(e.to_string().contains("text"));
    // Truncated JPEG (cut in the middle of the entropy-coded data).
    let jpg = io::encode_jpeg(&img, 90).expect("jpeg");
    let p = tmp("trunc.jpg");
    std::fs::write(&p, &jpg[..jpg.len() / 2]).expect("write");
    expect_kind(&p, "truncated");
    // Truncated PNG.
    let png = io::encode_png8(&img).expect("png");
    let p = tmp("trunc.png");
    std::fs::write(&p, &png[..png.len() * 2 / 3]).expect("write");
    let e = io::read_image(&p, &ReadOptions::default()).expect_err("truncated png");
    assert!(matches!(e.kind(), "truncated" | "corrupt"), "{e}");
    // Not 2:1.
    let p = tmp("square.png");
    io::write_png8(&p, &gradient(64, 64)).expect("write");
    let e = expect_kind(&p, "not_panorama");
    assert!(e.to_string().contains("64x64"));
    assert!(io::read_image(&p, &ReadOptions::any_aspect()).is_ok());
    // Absurd size: a valid PNG header claiming 100000x50000 (rejected before decoding).
    let p = tmp("huge.png");
    std::fs::write(&p, huge_png_header(100_000, 50_000)).expect("write");
    let e = expect_kind(&p, "too_large");
    assert!(e.to_string().contains("100000x50000"));
    // NaN and Inf in an EXR.
    let mut bad = img.clone();
    bad.data[3 * 128 * 3 + 5 * 3 + 1] = f32::NAN;
    bad.data[10] = f32::INFINITY;
    let p = tmp("nan.exr");
    io::write_exr(&p, &bad).expect("write");
    let e = expect_kind(&p, "non_finite");
    assert!(e.to_string().contains("2 non-finite"), "{e}");
    // A missing file.
    let e = io::read_image(&tmp("missing.png"), &ReadOptions::default()).expect_err("missing");
    assert_eq!(e.kind(), "io");
}

/// The PNG signature and an IHDR chunk (with a correct CRC) for an image of the given size.
fn huge_png_header(w: u32, h: u32) -> Vec<u8> {
    let mut v = vec![0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A];
    let mut chunk = b"IHDR".to_vec();
    chunk.extend_from_slice(&w.to_be_bytes());
    chunk.extend_from_slice(&h.to_be_bytes());
    chunk.extend_from_slice(&[8, 2, 0, 0, 0]);
    v.extend_from_slice(&13u32.to_be_bytes());
    v.extend_from_slice(&chunk);
    v.extend_from_slice(&crc32(&chunk).to_be_bytes());
    v
}

fn crc32(data: &[u8]) -> u32 {
    let mut crc = 0xFFFF_FFFFu32;
    for &b in data {
        crc ^= b as u32;
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}
