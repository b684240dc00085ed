//! `pipelines/decompose.yaml` end to end: on two synthetic rooms and on two real CC0
//! panoramas (`../shared/data/real`, skipped with a message when absent) it exits 0 and
//! writes every file of CONVENTIONS for every input, `hires/` included, and the written
//! components add up: `I = diffuse + spec` and `diffuse = ambient + sunlight` within 2/255
//! on average (they are made additive on 8-bit codes, so any difference is a wiring bug:
//! a component from another stage, a resized or re-encoded file).

mod common;

use pano_core::io::{read_image, ReadOptions};
use pano_core::Image;
use std::path::{Path, PathBuf};

const FILES: &[&str] = &[
    "rgb.png",
    "semantic.png",
    "semantic_color.png",
    "hdr.exr",
    "layout.json",
    "coarse_spec.png",
    "coarse_sun.png",
    "spec.png",
    "sunlight.png",
    "diffuse.png",
    "ambient.png",
    "sun.json",
    "hires/rgb.png",
    "hires/spec.png",
    "hires/sunlight.png",
    "hires/diffuse.png",
    "hires/ambient.png",
];

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn read(p: &Path) -> Image {
    read_image(p, &ReadOptions::default())
        .unwrap_or_else(|e| panic!("{}: {e}", p.display()))
        .image
}

/// Mean absolute difference of `a` and `b + c`.
fn mean_gap(a: &Image, b: &Image, c: &Image) -> f32 {
    assert_eq!((a.height, a.width), (b.height, b.width));
    let s: f32 = a
        .data
        .iter()
        .zip(&b.data)
        .zip(&c.data)
        .map(|((a, b), c)| (a - b - c).abs())
        .sum();
    s / a.data.len() as f32
}

fn run(pipeline: &Path, extra: &[&str], out: &Path, state: &Path) {
    let o = std::process::Command::new(common::bin())
        .arg("run")
        .arg(pipeline)
        .args(extra)
        .arg("--out")
        .arg(out)
        .arg("--state")
        .arg(state)
        .current_dir(root())
        .env("RAYON_NUM_THREADS", "2")
        .output()
        .expect("run panodecomp");
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

fn check_outputs(out: &Path, expected_items: usize, hires_rows: Option<usize>) {
    let items: Vec<PathBuf> = std::fs::read_dir(out)
        .expect("out dir")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    assert_eq!(items.len(), expected_items, "{items:?}");
    for d in &items {
        for f in FILES {
            assert!(d.join(f).is_file(), "{} lacks {f}", d.display());
        }
        for (dir, rows) in [("", None), ("hires/", hires_rows)] {
            let get = |n: &str| read(&d.join(format!("{dir}{n}.png")));
            let (i, df, s, a, l) = (
                get("rgb"),
                get("diffuse"),
                get("spec"),
                get("ambient"),
                get("sunlight"),
            );
            if let Some(r) = rows {
                assert_eq!(i.height, r, "{}: {dir}rgb.png size", d.display());
            }
            let g1 = mean_gap(&i, &df, &s);
            let g2 = mean_gap(&df, &a, &l);
            assert!(
                g1 <= 2.0 / 255.0 && g2 <= 2.0 / 255.0,
                "{}{dir}: |I - diffuse - spec| {g1}, |diffuse - ambient - sunlight| {g2}",
                d.display()
            );
        }
    }
}

#[test]
fn decompose_writes_the_full_additive_set_on_synthetic_rooms() {
    let t = common::tmpdir("decompose-synth");
    let yaml = std::fs::read_to_string(root().join("pipelines/decompose.yaml")).expect("yaml");
    assert!(
        yaml.contains("synth: { count: 8, seed: 1 }"),
        "default source changed"
    );
    let p = root()
        .join("pipelines")
        .join(format!(".decompose-test-{}.yaml", std::process::id()));
    std::fs::write(&p, yaml.replace("count: 8", "count: 2")).expect("write yaml");
    run(&p, &[], &t.join("out"), &t.join("state"));
    let _ = std::fs::remove_file(&p);
    // The synthetic source renders at the working size: hires/ is that size.
    check_outputs(&t.join("out"), 2, Some(256));
}

#[test]
fn decompose_writes_the_full_additive_set_on_real_panoramas() {
    let real = root().join("../shared/data/real");
    if !real.is_dir() {
        eprintln!("skipped: {} is absent", real.display());
        return;
    }
    let t = common::tmpdir("decompose-real");
    let input = t.join("input");
    std::fs::create_dir_all(&input).expect("dir");
    // Two of the 1024x512 CC0 HDRs: their hires/ outputs are at their own size, 512x1024.
    for f in ["lebombo_1k.hdr", "studio_small_03_1k.hdr"] {
        std::fs::copy(real.join(f), input.join(f)).expect("copy");
    }
    let input_s = input.display().to_string();
    run(
        &root().join("pipelines/decompose.yaml"),
        &["--input", &input_s],
        &t.join("out"),
        &t.join("state"),
    );
    check_outputs(&t.join("out"), 2, Some(512));
}
