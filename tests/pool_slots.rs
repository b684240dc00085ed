//! The pool never stalls: a worker holds a slot only while its stage computes, so pools with
//! one and with two slots run the shipped main pipeline (every stage) over 16 inputs to the
//! end, alone and with three jobs submitted together, and `submit` of the shipped pipeline
//! needs only `--input` (its relative sink is placed under the data root).

mod common;
use common::pool::*;
use common::*;
use std::ffi::OsStr;
use std::path::Path;
use std::process::Command;

const INPUTS: usize = 16;

/// 16 rendered rooms as plain image files in `dir` (no ground truth).
fn rendered_inputs(d: &Path, dir: &Path) {
    let synth = d.join("synth");
    let out = Command::new(bin())
        .args([
            "synth",
            "--count",
            &INPUTS.to_string(),
            "--seed",
            "5",
            "--size",
            "256x512",
        ])
        .arg("--out")
        .arg(&synth)
        .output()
        .expect("synth");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    std::fs::create_dir_all(dir).expect("in");
    for e in std::fs::read_dir(&synth).expect("scenes").flatten() {
        if e.path().join("rgb.png").is_file() {
            let name = format!("{}.png", e.file_name().to_string_lossy());
            std::fs::copy(e.path().join("rgb.png"), dir.join(name)).expect("copy");
        }
    }
    assert_eq!(std::fs::read_dir(dir).expect("in").count(), INPUTS);
}

fn items_written(out: &Path) -> usize {
    std::fs::read_dir(out)
        .map(|r| {
            r.flatten()
                .filter(|e| e.path().join("semantic.png").is_file())
                .count()
        })
        .unwrap_or(0)
}

fn main_pipeline() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines/decompose.yaml")
}

fn run_pool(slots: usize) {
    let d = tmpdir(&format!("slots{slots}"));
    let root = d.join("root");
    rendered_inputs(&d, &root.join("in"));
    let state = d.join("state");
    let server = start(&state, &root, slots);
    // One job, with only --input: the sink `../out/decompose` lands under the root.
    let input = root.join("in");
    let (code, id, err) = submit_with(
        &state,
        &main_pipeline(),
        &[OsStr::new("--input"), input.as_os_str()],
    );
    assert_eq!(code, Some(0), "{err}");
    let v = wait_state(&server, &id, "done", 600);
    assert_eq!(v["summary"]["done"], INPUTS as u64, "{v}");
    assert_eq!(items_written(&root.join("out/decompose")), INPUTS);
    // Three jobs submitted together, each to its own folder, all run to the end.
    let mut ids = Vec::new();
    for k in 0..3 {
        let out = root.join(format!("out{k}"));
        let (code, id, err) = submit_with(
            &state,
            &main_pipeline(),
            &[
                OsStr::new("--input"),
                input.as_os_str(),
                OsStr::new("--out"),
                out.as_os_str(),
            ],
        );
        assert_eq!(code, Some(0), "{err}");
        ids.push((id, out));
    }
    for (id, out) in &ids {
        let v = wait_state(&server, id, "done", 600);
        assert_eq!(v["summary"]["done"], INPUTS as u64, "{v}");
        assert_eq!(items_written(out), INPUTS);
    }
}

#[test]
fn a_pool_with_one_slot_runs_the_main_pipeline_to_the_end() {
    run_pool(1);
}

#[test]
fn a_pool_with_two_slots_runs_the_main_pipeline_to_the_end() {
    run_pool(2);
}

#[test]
fn a_sink_outside_the_roots_is_refused_with_how_to_fix_it() {
    let d = tmpdir("slots-sink");
    let root = d.join("root");
    write_panoramas(&root.join("in"), 1, 64);
    let state = d.join("state");
    let server = start(&state, &root, 1);
    let p = d.join("abs.yaml");
    std::fs::write(
        &p,
        format!(
            "name: abs\nsource:\n  dir: {}\nstages:\n  - id: preview\n    kind: preview\nsink:\n  dir: {}\n",
            root.join("in").display(),
            d.join("elsewhere").display()
        ),
    )
    .expect("pipeline");
    let (code, _, err) = submit(&state, &p);
    assert_ne!(code, Some(0));
    assert!(err.contains("submit with `--out DIR`"), "{err}");
    // Limits: a stage asking for more workers than the pool allows gets a 4xx.
    std::fs::write(
        &p,
        format!(
            "name: big\nsource:\n  dir: {}\nstages:\n  - id: preview\n    kind: preview\n    workers: 500\nsink:\n  dir: {}\n",
            root.join("in").display(),
            root.join("out").display()
        ),
    )
    .expect("pipeline");
    let (code, _, err) = submit(&state, &p);
    assert_ne!(code, Some(0));
    assert!(
        err.contains("500 workers") && err.contains("--max-workers"),
        "{err}"
    );
    drop(server);
}
