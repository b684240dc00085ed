//! The held-out evaluation: per-class IoU and mIoU of the student (raw and
//! post-processed), of the teacher applied directly to the panorama and of the 14-view
//! voting baseline (raw and with the same post-processing as the student); HDR log-RMSE (against the LDR-as-HDR baseline) and the IoU of lamp
//! masks (student lamps, lamps refined by the estimated HDR, and the estimated-HDR mask of the lamp rule); the
//! wall-distance and ceiling-height errors of the layout from the predicted semantics.

use crate::data::Scene;
use crate::error::{LearnError, Result};
use crate::hdr::{is_saturated, HdrEstimator};
use crate::layout::{estimate_layout, layout_errors, LayoutParams};
use crate::metrics::{log_sq_error, log_sq_error_masked, mask_overlap, Confusion, IouReport};
use crate::postprocess::{postprocess, PostParams};
use crate::segment::Segmenter;
use pano_core::color;
use pano_core::semantic::{class_mask, LAMP};
use serde::Serialize;
use std::time::Instant;

/// The networks under evaluation (any may be absent).
pub struct EvalModels {
    pub student: Option<Segmenter>,
    pub teacher: Option<Segmenter>,
    pub hdr: Option<HdrEstimator>,
}

/// HDR measures.
#[derive(Clone, Debug, Serialize)]
pub struct HdrReport {
    /// RMSE of ln(1 + HDR), estimate against ground truth, all pixels and channels.
    pub log_rmse: f64,
    /// The same for the LDR image taken as the HDR (no estimation).
    pub log_rmse_ldr: f64,
    /// ... restricted to pixels saturated in the LDR (where the estimate matters).
    pub log_rmse_saturated: f64,
    pub log_rmse_ldr_saturated: f64,
    /// IoU of the ground-truth lamp mask and: the student's lamp pixels,
    pub lamp_iou_student: Option<f64>,
    /// the student's lamps kept where the estimated HDR exceeds the lamp rule's threshold,
    pub lamp_iou_refined: Option<f64>,
    /// the estimated-HDR mask of the lamp rule alone (bright windows included).
    pub lamp_iou_hdr_only: Option<f64>,
}

/// Everything `panodecomp eval` prints.
#[derive(Clone, Debug, Serialize)]
pub struct EvalReport {
    pub scenes: usize,
    pub size: (usize, usize),
    pub student: Option<IouReport>,
    pub student_post: Option<IouReport>,
    pub teacher_pano: Option<IouReport>,
    pub voting: Option<IouReport>,
    /// The voting baseline with the student's post-processing (a like-for-like comparison).
    pub voting_post: Option<IouReport>,
    pub hdr: Option<HdrReport>,
    /// Median over scenes of the median relative per-column wall-distance error of the
    /// Manhattan layout from the post-processed student semantics (camera height 1).
    pub layout_wall_distance_error: Option<f64>,
    /// Median over scenes of the relative error of the ceiling height above the camera.
    pub layout_ceiling_error: Option<f64>,
    pub seconds: f64,
}

fn ratio((i, u): (u64, u64)) -> Option<f64> {
    (u > 0).then(|| i as f64 / u as f64)
}

fn add(a: &mut (u64, u64), b: (u64, u64)) {
    a.0 += b.0;
    a.1 += b.1;
}

/// Evaluates on `scenes` (at their own size); `voting` also runs the 14-view baseline.
/// Post-processing with the default [`PostParams`] (the `semantic` stage's).
pub fn evaluate(scenes: &[Scene], m: &EvalModels, voting: bool) -> Result<EvalReport> {
    evaluate_with(scenes, m, voting, &PostParams::default())
}

/// [`evaluate`] with other post-processing parameters (for choosing them on a
/// development split).
pub fn evaluate_with(
    scenes: &[Scene],
    m: &EvalModels,
    voting: bool,
    post_params: &PostParams,
) -> Result<EvalReport> {
    let t0 = Instant::now();
    let first = scenes
        .first()
        .ok_or_else(|| LearnError::Data("no evaluation scenes".into()))?;
    let mut c_stu = Confusion::default();
    let mut c_post = Confusion::default();
    let mut c_tea = Confusion::default();
    let mut c_vote = Confusion::default();
    let mut c_vote_post = Confusion::default();
    let (mut se, mut se_ldr, mut n) = (0.0f64, 0.0f64, 0u64);
    let (mut ss, mut ss_ldr, mut ns) = (0.0f64, 0.0f64, 0u64);
    let (mut l_stu, mut l_ref, mut l_hdr) = ((0, 0), (0, 0), (0, 0));
    let (mut lay_err, mut ceil_err) = (Vec::new(), Vec::new());
    for s in scenes {
        let gt_lamp = class_mask(&s.semantic, LAMP);
        let est_hdr = match (&m.hdr, &s.hdr) {
            (Some(net), Some(gt)) => {
                let est = net.estimate(&s.rgb)?;
                let ldr = s.rgb.map(color::srgb_to_linear);
                let saturated: Vec<bool> = s.rgb.data.chunks_exact(3).map(is_saturated).collect();
                let (a, k) = log_sq_error(&est, gt);
                let (b, _) = log_sq_error(&ldr, gt);
                let (c, ks) = log_sq_error_masked(&est, gt, &saturated);
                let (d, _) = log_sq_error_masked(&ldr, gt, &saturated);
                se += a;
                se_ldr += b;
                n += k;
                ss += c;
                ss_ldr += d;
                ns += ks;
                let bright = est.luminance().map(|&v| v > post_params.lamp_hdr_threshold);
                add(&mut l_hdr, mask_overlap(&bright, &gt_lamp));
                Some(est)
            }
            _ => None,
        };
        if let Some(st) = &m.student {
            let (pred, _) = st.segment_pano(&s.rgb)?;
            c_stu.add(&s.semantic, &pred);
            let post = postprocess(&pred, est_hdr.as_ref(), post_params);
            c_post.add(&s.semantic, &post);
            add(&mut l_stu, mask_overlap(&class_mask(&pred, LAMP), &gt_lamp));
            add(&mut l_ref, mask_overlap(&class_mask(&post, LAMP), &gt_lamp));
            if let Some(gt) = &s.layout {
                if let Ok(est) = estimate_layout(&post, &LayoutParams::default()) {
                    let (wall, ceiling) = layout_errors(&est.layout, gt, post.width);
                    lay_err.extend(wall);
                    ceil_err.push(ceiling);
                }
            }
        }
        if let Some(te) = &m.teacher {
            let (pred, _) = te.segment_pano(&s.rgb)?;
            c_tea.add(&s.semantic, &pred);
            if voting {
                let vote = te.segment_by_voting(&s.rgb)?;
                c_vote.add(&s.semantic, &vote);
                let post = postprocess(&vote, est_hdr.as_ref(), post_params);
                c_vote_post.add(&s.semantic, &post);
            }
        }
    }
    let hdr = (n > 0).then(|| HdrReport {
        log_rmse: (se / n as f64).sqrt(),
        log_rmse_ldr: (se_ldr / n as f64).sqrt(),
        log_rmse_saturated: (ss / ns.max(1) as f64).sqrt(),
        log_rmse_ldr_saturated: (ss_ldr / ns.max(1) as f64).sqrt(),
        lamp_iou_student: m.student.as_ref().and(ratio(l_stu)),
        lamp_iou_refined: m.student.as_ref().and(ratio(l_ref)),
        lamp_iou_hdr_only: ratio(l_hdr),
    });
    Ok(EvalReport {
        scenes: scenes.len(),
        size: (first.rgb.height, first.rgb.width),
        student: m.student.as_ref().map(|_| c_stu.report()),
        student_post: m.student.as_ref().map(|_| c_post.report()),
        teacher_pano: m.teacher.as_ref().map(|_| c_tea.report()),
        voting: (m.teacher.is_some() && voting).then(|| c_vote.report()),
        voting_post: (m.teacher.is_some() && voting).then(|| c_vote_post.report()),
        hdr,
        layout_wall_distance_error: median(&mut lay_err),
        layout_ceiling_error: median(&mut ceil_err),
        seconds: t0.elapsed().as_secs_f64(),
    })
}

fn median(v: &mut [f64]) -> Option<f64> {
    v.sort_by(|a, b| a.total_cmp(b));
    v.get(v.len() / 2).copied()
}

/// A text table of an IoU report.
pub fn format_iou(name: &str, r: &IouReport) -> String {
    let mut s = format!("{name:<22}");
    for (_, v) in &r.per_class {
        match v {
            Some(v) => s.push_str(&format!(" {:>6.1}", 100.0 * v)),
            None => s.push_str("      -"),
        }
    }
    s.push_str(&format!(
        " | mIoU {:5.1}  acc {:5.1}",
        100.0 * r.miou,
        100.0 * r.pixel_accuracy
    ));
    s
}

/// A text table of a report's row-normalised confusion matrix (% of each ground-truth
/// class's pixels, by predicted class).
pub fn format_confusion(r: &IouReport) -> String {
    let mut s = format!("{:<22}", "gt \\ predicted %");
    for (n, _) in &r.per_class {
        s.push_str(&format!(" {n:>6}"));
    }
    for ((n, _), row) in r.per_class.iter().zip(&r.confusion) {
        s.push_str(&format!("\n{n:<22}"));
        for v in row {
            s.push_str(&format!(" {:>6.1}", 100.0 * v));
        }
    }
    s
}
