//! The committed weights in `models/` load, and on four held-out synthetic rooms
//! (seed 9001, rendered here at 256x512 with light sampling) the post-processed student
//! stays close to what those weights scored when committed (mIoU 0.72; floor 0.96, wall
//! 0.94, lamp 0.94), far above a model that only knows floor, ceiling and wall (mIoU about
//! 0.4); the HDR network's log error beats the LDR image's, overall and where it clips.

use pano_core::semantic::{FLOOR, LAMP, WALL};
use pano_learn::eval::{evaluate, EvalModels};
use pano_learn::hdr::HdrEstimator;
use pano_learn::net::Net;
use pano_learn::segment::Segmenter;
use std::path::Path;

mod common;

fn model(name: &str) -> Net {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../models")
        .join(name);
    Net::load(&p).unwrap_or_else(|e| panic!("committed model {}: {e}", p.display()))
}

#[test]
fn committed_models_segment_held_out_rooms() {
    let scenes = common::scenes(9001, 4, 256);
    let m = EvalModels {
        student: Some(Segmenter::new(model("semantic_student.safetensors")).expect("student")),
        teacher: None,
        hdr: Some(HdrEstimator::new(model("hdr.safetensors")).expect("hdr")),
    };
    let r = evaluate(&scenes, &m, false).expect("eval");
    let st = r.student_post.expect("student");
    eprintln!("student+post mIoU {:.3} on 4 held-out rooms", st.miou);
    assert!(st.miou > 0.65, "mIoU {:.3}", st.miou);
    let iou = |c: u8| st.per_class[c as usize].1.unwrap_or(0.0);
    let (floor, wall, lamp) = (iou(FLOOR), iou(WALL), iou(LAMP));
    assert!(
        floor > 0.9 && wall > 0.85 && lamp > 0.8,
        "floor {floor:.3} wall {wall:.3} lamp {lamp:.3}"
    );
    let h = r.hdr.expect("hdr");
    assert!(h.log_rmse < h.log_rmse_ldr, "{h:?}");
    assert!(h.log_rmse_saturated < h.log_rmse_ldr_saturated, "{h:?}");
}
