//! `pipelines/decompose.yaml` itself, end to end through the CLI: on its embedded default
//! source (synthetic rooms) every stage's files are present and plausible per CONVENTIONS;
//! the same scenes given as plain image files, with no ground truth at all, give
//! byte-identical outputs (ground truth cannot reach an inference stage); and on the real
//! CC0 panoramas of `../shared/data/real` the exit code and the failed-item list are as
//! documented. A pipeline whose reflecting effects network has no `layout` stage to read
//! fails its items with that reason.

mod common;
use common::*;
use pano_core::io::{self, ReadOptions};
use std::path::{Path, PathBuf};
use std::process::Command;

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn run(args: &[&std::ffi::OsStr]) -> (Option<i32>, String) {
    let out = Command::new(bin())
        .arg("run")
        .arg("pipelines/decompose.yaml")
        .args(args)
        .current_dir(repo())
        .output()
        .expect("run");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).to_string(),
    )
}

/// Every file the main pipeline writes today, per CONVENTIONS.
const FILES: &[&str] = &[
    "rgb.png",
    "hdr.exr",
    "semantic.png",
    "semantic_color.png",
    "layout.json",
    "coarse_spec.png",
    "coarse_sun.png",
    "spec.png",
    "sunlight.png",
    "sun.json",
    "preview.jpg",
];

/// The files of one item folder are present and plausible.
fn check_item(dir: &Path) {
    for f in FILES {
        assert!(dir.join(f).is_file(), "{} lacks {f}", dir.display());
    }
    let rgb = io::read_image(&dir.join("rgb.png"), &ReadOptions::default()).expect("rgb");
    assert_eq!((rgb.image.height, rgb.image.width), (256, 512));
    let sem = io::read_gray8(&dir.join("semantic.png")).expect("semantic.png");
    assert_eq!((sem.height, sem.width), (256, 512));
    assert!(sem.data.iter().all(|&c| c <= 6), "class ids 0..6");
    let floor = sem.data.iter().filter(|&&c| c == 1).count() as f64 / sem.data.len() as f64;
    let ceiling = sem.data.iter().filter(|&&c| c == 2).count() as f64 / sem.data.len() as f64;
    assert!(
        floor > 0.02 && ceiling > 0.02,
        "{}: floor {floor}, ceiling {ceiling}",
        dir.display()
    );
    // No floor in the top half, no ceiling in the bottom half (post-processing).
    let half = sem.height / 2 * sem.width;
    assert!(sem.data[..half].iter().all(|&c| c != 1));
    assert!(sem.data[half..].iter().all(|&c| c != 2));
    let hdr = io::read_image(&dir.join("hdr.exr"), &ReadOptions::default()).expect("hdr.exr");
    assert_eq!((hdr.image.height, hdr.image.width), (256, 512));
    assert!(hdr.image.data.iter().all(|v| v.is_finite() && *v >= 0.0));
    let mean = hdr.image.data.iter().sum::<f32>() / hdr.image.data.len() as f32;
    assert!(mean > 0.0, "HDR is black");
    let layout: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("layout.json")).expect("layout"))
            .expect("layout.json is JSON");
    assert_eq!(layout["camera_height"], 1.0);
    let ceiling_h = layout["ceiling_height"].as_f64().expect("ceiling_height");
    assert!(
        (0.2..20.0).contains(&ceiling_h),
        "ceiling height {ceiling_h}"
    );
    let poly = layout["floor_polygon"].as_array().expect("floor_polygon");
    assert!(poly.len() >= 3, "floor polygon of {} corners", poly.len());
    for m in ["coarse_spec.png", "coarse_sun.png"] {
        let g = io::read_gray8(&dir.join(m)).expect("mask");
        assert_eq!((g.height, g.width), (256, 512));
        assert!(g.data.iter().all(|&v| v == 0 || v == 255), "{m} is a mask");
        // Masks lie on the floor or walls, never on the ceiling.
        for (k, &v) in g.data.iter().enumerate() {
            if v == 255 {
                assert_ne!(sem.data[k], 2, "{m} marks ceiling");
            }
        }
    }
    for c in ["spec.png", "sunlight.png"] {
        let img = io::read_image(&dir.join(c), &ReadOptions::default()).expect("component");
        assert_eq!((img.image.height, img.image.width), (256, 512), "{c}");
        assert!(
            img.image.data.iter().all(|v| (0.0..=1.0).contains(v)),
            "{c}"
        );
    }
    let sun: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("sun.json")).expect("sun.json"))
            .expect("sun.json is JSON");
    assert!(sun["present"].is_boolean(), "{sun}");
    let el = sun["elevation_deg"].as_f64().expect("elevation");
    let az = sun["azimuth_deg"].as_f64().expect("azimuth");
    assert!(
        (0.0..=90.0).contains(&el) && (-180.0..=180.0).contains(&az),
        "{sun}"
    );
    let spec = io::read_gray8(&dir.join("coarse_spec.png")).expect("spec");
    assert!(
        spec.data
            .iter()
            .zip(&sem.data)
            .all(|(&m, &c)| m == 0 || c == 1),
        "the coarse specular mask is floor only"
    );
}

fn outputs(dir: &Path) -> Vec<(String, Vec<u8>)> {
    tree(dir)
        .into_iter()
        .filter(|(n, _)| !n.contains("/gt/"))
        .collect()
}

#[test]
fn the_main_pipeline_on_its_default_source_and_on_the_same_images_without_ground_truth() {
    let d = tmpdir("main");
    let out = d.join("out");
    let (code, err) = run(&[
        "--out".as_ref(),
        out.as_os_str(),
        "--state".as_ref(),
        d.join("state").as_os_str(),
    ]);
    assert_eq!(code, Some(0), "{err}");
    let items: Vec<PathBuf> = std::fs::read_dir(&out)
        .expect("out")
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_dir())
        .collect();
    assert_eq!(items.len(), 8, "the default source has 8 scenes");
    let input = d.join("in");
    std::fs::create_dir_all(&input).expect("in");
    for it in &items {
        check_item(it);
        assert!(
            it.join("gt/semantic.png").is_file(),
            "ground truth is written"
        );
        let name = it.file_name().expect("name").to_string_lossy().to_string();
        std::fs::copy(it.join("rgb.png"), input.join(format!("{name}.png"))).expect("copy");
    }
    // The same scenes as plain files: no ground truth anywhere, same outputs byte for byte.
    let out2 = d.join("out_files");
    let (code, err) = run(&[
        "--input".as_ref(),
        input.as_os_str(),
        "--out".as_ref(),
        out2.as_os_str(),
        "--state".as_ref(),
        d.join("state2").as_os_str(),
    ]);
    assert_eq!(code, Some(0), "{err}");
    let a = outputs(&out);
    let b = outputs(&out2);
    assert_eq!(
        a.iter().map(|x| &x.0).collect::<Vec<_>>(),
        b.iter().map(|x| &x.0).collect::<Vec<_>>()
    );
    for ((name, x), (_, y)) in a.iter().zip(&b) {
        assert!(
            x == y,
            "{name} differs when the scene comes without ground truth"
        );
    }
}

#[test]
fn the_main_pipeline_on_the_real_panoramas() {
    let real = repo().join("../shared/data/real");
    if !real.is_dir() {
        eprintln!("skipped: {} is absent", real.display());
        return;
    }
    let d = tmpdir("main-real");
    let out = d.join("out");
    let state = d.join("state");
    let (code, err) = run(&[
        "--input".as_ref(),
        real.as_os_str(),
        "--out".as_ref(),
        out.as_os_str(),
        "--state".as_ref(),
        state.as_os_str(),
    ]);
    let status = |job: Option<&str>| -> serde_json::Value {
        let out = Command::new(bin())
            .args(["status", "--json", "--state"])
            .arg(&state)
            .args(job)
            .output()
            .expect("status");
        serde_json::from_slice(&out.stdout).expect("status --json is JSON")
    };
    let jobs = status(None);
    let job = jobs[0]["id"].as_str().expect("one job").to_string();
    let v = status(Some(&job));
    let failed: Vec<&serde_json::Value> = v["dead_letters"]
        .as_array()
        .map(|a| a.iter().collect())
        .unwrap_or_default();
    // Documented: exit 0 when every item is done, 3 when some failed (each with a reason).
    let n = std::fs::read_dir(&real).expect("real").count();
    if failed.is_empty() {
        assert_eq!(code, Some(0), "{err}");
    } else {
        assert_eq!(code, Some(3), "{err}");
        for f in &failed {
            assert!(
                f["error"].as_str().is_some_and(|e| !e.is_empty()),
                "a failed item has its reason: {f}"
            );
        }
    }
    let mut done = 0;
    for e in std::fs::read_dir(&out).expect("out").flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        if failed.iter().any(|f| f["item"] == name.as_str()) {
            continue;
        }
        check_item(&e.path());
        assert!(
            !e.path().join("gt").exists(),
            "real photos have no ground truth"
        );
        done += 1;
    }
    assert_eq!(done + failed.len(), n, "every panorama is done or failed");
}

/// The shipped effects network reads the floor's mirror image through the room's layout: in
/// a pipeline without a `layout` stage its items fail, each with that reason, and the run
/// goes on to the end (exit 3).
#[test]
fn the_reflecting_effects_network_needs_a_layout_stage() {
    let d = tmpdir("effects-no-layout");
    let yaml = d.join("effects_only.yaml");
    let out = d.join("out");
    std::fs::write(
        &yaml,
        format!(
            "name: effects_only\nsource:\n  synth: {{ count: 2, seed: 3 }}\n  size: 128x256\n  \
             workers: 1\nstages:\n  - id: effects\n    kind: effects\nsink:\n  dir: {}\n  \
             stages: [effects]\n",
            out.display()
        ),
    )
    .expect("yaml");
    let state = d.join("state");
    let run = Command::new(bin())
        .arg("run")
        .arg(&yaml)
        .arg("--state")
        .arg(&state)
        .current_dir(repo())
        .output()
        .expect("run");
    let err = String::from_utf8_lossy(&run.stderr);
    assert_eq!(run.status.code(), Some(3), "{err}");
    let st = Command::new(bin())
        .args(["status", "--json", "--state"])
        .arg(&state)
        .output()
        .expect("status");
    let jobs: serde_json::Value = serde_json::from_slice(&st.stdout).expect("status --json");
    let job = jobs[0]["id"].as_str().expect("one job").to_string();
    let st = Command::new(bin())
        .args(["status", "--json", "--state"])
        .arg(&state)
        .arg(&job)
        .output()
        .expect("status");
    let v: serde_json::Value = serde_json::from_slice(&st.stdout).expect("status --json");
    let failed = v["dead_letters"].as_array().expect("dead letters");
    assert_eq!(failed.len(), 2, "{v}");
    for f in failed {
        let e = f["error"].as_str().unwrap_or_default();
        assert!(e.contains("`layout` stage"), "reason: {e}");
    }
}
