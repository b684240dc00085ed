//! The committed networks at bf16 against fp32 on held-out synthetic rooms (seed 9001,
//! 256x512): the student's labels agree on at least 99.5% of the pixels (before and after
//! the post-processing), and the HDR network's log residue stays within 0.03 of fp32 at
//! every pixel (its HDR image within 3% relative). Skipped where the CPU has no bf16 path.

use pano_learn::hdr::HdrEstimator;
use pano_learn::net::Net;
use pano_learn::postprocess::{postprocess, PostParams};
use pano_learn::segment::Segmenter;
use pano_nn::precision::{Bf16Path, Precision};
use std::path::Path;

mod common;

fn model(name: &str, p: Precision) -> Net {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../models")
        .join(name);
    Net::load(&path)
        .unwrap_or_else(|e| panic!("committed model {}: {e}", path.display()))
        .with_precision(p)
}

fn bf16_available() -> bool {
    if Bf16Path::detect() == Bf16Path::Fp32 {
        eprintln!("skipped: this CPU has no bf16 path (AMX or AVX512-BF16)");
        return false;
    }
    true
}

fn agreement(a: &[u8], b: &[u8]) -> f64 {
    a.iter().zip(b).filter(|(x, y)| x == y).count() as f64 / a.len() as f64
}

#[test]
fn committed_models_agree_under_bf16() {
    if !bf16_available() {
        return;
    }
    let scenes = common::scenes(9001, 3, 256);
    let seg = |p| Segmenter::new(model("semantic_student.safetensors", p)).expect("student");
    let hdr = |p| HdrEstimator::new(model("hdr.safetensors", p)).expect("hdr");
    let (s32, s16) = (seg(Precision::Fp32), seg(Precision::Bf16));
    let (h32, h16) = (hdr(Precision::Fp32), hdr(Precision::Bf16));
    let pp = PostParams {
        lamp_hdr_threshold: 2.0,
    };
    for sc in &scenes {
        let (l32, _) = s32.segment_pano(&sc.rgb).expect("fp32 labels");
        let (l16, _) = s16.segment_pano(&sc.rgb).expect("bf16 labels");
        let raw = agreement(&l32.data, &l16.data);
        let e32 = h32.estimate(&sc.rgb).expect("fp32 hdr");
        let e16 = h16.estimate(&sc.rgb).expect("bf16 hdr");
        let post = agreement(
            &postprocess(&l32, Some(&e32), &pp).data,
            &postprocess(&l16, Some(&e16), &pp).data,
        );
        // The network's output is the log residue: compare it through the HDR image
        // (hdr = linear(ldr) + exp(residue) - 1).
        let (mut max_log, mut max_rel) = (0f32, 0f32);
        for ((a, b), l) in e32.data.iter().zip(&e16.data).zip(&sc.rgb.data) {
            let lin = pano_core::color::srgb_to_linear(*l);
            let (ra, rb) = (
                (a - lin + 1.0).max(1e-6).ln(),
                (b - lin + 1.0).max(1e-6).ln(),
            );
            max_log = max_log.max((ra - rb).abs());
            max_rel = max_rel.max((a - b).abs() / a.abs().max(1.0));
        }
        eprintln!(
            "{}: labels agree {:.4} raw, {:.4} post-processed; HDR log residue max |d| {:.4}, \
             HDR max relative {:.4}",
            sc.id, raw, post, max_log, max_rel
        );
        assert!(raw >= 0.995 && post >= 0.995, "{}: {raw} / {post}", sc.id);
        assert!(
            l32.data != l16.data || e32.data != e16.data,
            "bf16 ran as fp32"
        );
        assert!(max_log < 0.03, "{}: log residue {max_log}", sc.id);
        assert!(max_rel < 0.03, "{}: hdr {max_rel}", sc.id);
    }
}
