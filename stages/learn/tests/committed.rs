//! The committed weights in `models/` load and keep the scores they were committed with,
//! a few points of margin below the measured figures (models/README.md):
//! - on four held-out synthetic rooms (seed 9001, rendered here at 256x512 with light
//!   sampling, with the CC0 textures and outdoor panoramas of `../shared/data` when
//!   present, as the training data was), the post-processed student and the voting
//!   baseline with the same post-processing, and the student beats the baseline;
//! - on the hand-labelled real development set (`data/real_labels`, images from
//!   `../shared/data/real`; skipped with a message when absent);
//! - the HDR network's log error beats the LDR image's, overall and where it clips.

use pano_learn::eval::{evaluate, EvalModels, EvalReport};
use pano_learn::hdr::HdrEstimator;
use pano_learn::net::Net;
use pano_learn::real_labels::load_real_set;
use pano_learn::segment::Segmenter;
use std::path::{Path, PathBuf};

mod common;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn model(name: &str) -> Net {
    let p = root().join("models").join(name);
    Net::load(&p).unwrap_or_else(|e| panic!("committed model {}: {e}", p.display()))
}

fn models() -> EvalModels {
    EvalModels {
        student: Some(Segmenter::new(model("semantic_student.safetensors")).expect("student")),
        teacher: Some(Segmenter::new(model("semantic_teacher.safetensors")).expect("teacher")),
        hdr: Some(HdrEstimator::new(model("hdr.safetensors")).expect("hdr")),
    }
}

fn miou(r: &Option<pano_learn::metrics::IouReport>) -> f64 {
    r.as_ref().map(|r| r.miou).expect("report")
}

fn print(name: &str, r: &EvalReport) {
    for (n, rep) in [
        ("student+post", &r.student_post),
        ("voting+post", &r.voting_post),
    ] {
        if let Some(rep) = rep {
            let per: Vec<String> = rep
                .per_class
                .iter()
                .map(|(c, v)| format!("{c} {:.3}", v.unwrap_or(f64::NAN)))
                .collect();
            eprintln!("{name} {n}: mIoU {:.3} ({})", rep.miou, per.join(", "));
        }
    }
}

#[test]
fn committed_models_segment_held_out_rooms() {
    let shared = root().join("../shared/data");
    let scenes = common::scenes_with_data(9001, 4, 256, &shared);
    let r = evaluate(&scenes, &models(), true).expect("eval");
    print("synthetic", &r);
    let (st, vote) = (miou(&r.student_post), miou(&r.voting_post));
    assert!(st > STUDENT_SYNTH_BAR, "student+post mIoU {st:.3}");
    assert!(vote > VOTING_SYNTH_BAR, "voting+post mIoU {vote:.3}");
    // The paper's claim, on synthetic rooms: the student beats voting with the same
    // post-processing (measured 0.815 against 0.750).
    assert!(
        st > vote + STUDENT_OVER_VOTING_SYNTH,
        "student+post {st:.3} against voting+post {vote:.3}"
    );
    let h = r.hdr.expect("hdr");
    assert!(h.log_rmse < h.log_rmse_ldr, "{h:?}");
    assert!(h.log_rmse_saturated < h.log_rmse_ldr_saturated, "{h:?}");
}

#[test]
fn committed_models_on_the_real_development_set() {
    let images = root().join("../shared/data/real");
    if !images.is_dir() {
        eprintln!("skipped: {} is absent", images.display());
        return;
    }
    let (scenes, missing) =
        load_real_set(&root().join("data/real_labels"), &[images], 256, 512).expect("labels");
    assert!(missing.is_empty(), "labelled images missing: {missing:?}");
    assert_eq!(scenes.len(), 5);
    let r = evaluate(&scenes, &models(), true).expect("eval");
    print("real", &r);
    let (st, vote) = (miou(&r.student_post), miou(&r.voting_post));
    assert!(st > STUDENT_REAL_BAR, "student+post mIoU {st:.3}");
    assert!(vote > VOTING_REAL_BAR, "voting+post mIoU {vote:.3}");
    // ... and on the real set (measured 0.391 against 0.361).
    assert!(
        st > vote + STUDENT_OVER_VOTING_REAL,
        "student+post {st:.3} against voting+post {vote:.3}"
    );
}

// Bars: the figures measured by these tests for the committed models, minus a margin of
// 3 points (see models/README.md for the full evaluation).
const STUDENT_SYNTH_BAR: f64 = 0.81; // measured 0.844 (session 19's student, lamp rule 1.5; session 15's: 0.815)
const VOTING_SYNTH_BAR: f64 = 0.72; // measured 0.750 (session 14's teacher)
const STUDENT_OVER_VOTING_SYNTH: f64 = 0.06; // measured 0.094
const STUDENT_REAL_BAR: f64 = 0.38; // measured 0.415 (session 19's student; session 15's: 0.391)
const VOTING_REAL_BAR: f64 = 0.33; // measured 0.361 (session 14's teacher)
const STUDENT_OVER_VOTING_REAL: f64 = 0.02; // measured 0.054
