//! The staging ground truth of [`pano_synth::Synth::render_edits`] is the same room
//! photographed by the same camera: an edit that changes nothing reproduces the original
//! `image_hdr` (exposure, lens vignetting and seam, tone curve about the original pivot),
//! and a moved sun changes the image.

mod common;

use common::{small_config, synth};
use pano_synth::edit::EditSpec;

#[test]
fn an_unchanged_sun_reproduces_the_original_through_the_camera_look() {
    let s = synth(small_config());
    // The first sunny scene whose camera has a look (vignette, seam or tone curve).
    let index = (0..50u64)
        .find(|&k| {
            let d = s.describe(9001, k);
            d.sun.is_some() && !d.camera_fx.is_identity()
        })
        .expect("a sunny scene with a camera look among the first 50");
    let desc = s.describe(9001, index);
    let dir = desc.dir_to_camera(desc.sun.as_ref().expect("sunny").dir);
    let (az, el) = (dir.x.atan2(dir.y), dir.z.asin());
    let same = EditSpec {
        sun: Some((el.to_degrees(), az.to_degrees())),
        ..Default::default()
    };
    let moved = EditSpec {
        sun: Some((el.to_degrees() + 10.0, az.to_degrees() + 15.0)),
        ..Default::default()
    };
    let (scene, out) = s.render_edits(9001, index, &[same, moved]).expect("render");
    let orig = &scene.image_hdr.data;
    let rel = |img: &pano_core::Image| {
        img.data
            .iter()
            .zip(orig)
            .map(|(a, b)| (a - b).abs() / b.abs().max(1e-3))
            .fold(0.0f32, f32::max)
    };
    let (d_same, d_moved) = (rel(&out[0]), rel(&out[1]));
    eprintln!(
        "scene {index}: largest relative change, same sun {d_same:.2e}, moved sun {d_moved:.2e}"
    );
    assert!(d_same < 1e-3, "the unchanged sun moved pixels by {d_same}");
    assert!(d_moved > 0.1, "the moved sun changed no pixel: {d_moved}");
}
