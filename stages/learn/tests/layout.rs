//! Room layout from ground-truth semantics of held-out synthetic rooms (seed 9001): the
//! per-column wall distance of the estimated polygon (raw and Manhattan) must match the
//! ground-truth layout scaled to camera height 1, and the fitted ceiling height too.

use pano_learn::layout::{estimate_layout, layout_errors, LayoutParams};

mod common;

#[test]
fn layout_from_true_semantics_matches_the_ground_truth_room() {
    let mut errs = Vec::new();
    let mut manhattan_used = 0;
    let mut ceil_errs = Vec::new();
    for (k, s) in common::render(9001, 4, 128, 1).into_iter().enumerate() {
        for manhattan in [false, true] {
            let est = estimate_layout(
                &s.semantic,
                &LayoutParams {
                    manhattan,
                    ..LayoutParams::default()
                },
            )
            .expect("layout");
            manhattan_used += usize::from(est.manhattan);
            assert_eq!(est.layout.camera_height, 1.0);
            assert!(est.layout.signed_area() > 0.0, "counter-clockwise polygon");
            let (wall, ceiling) = layout_errors(&est.layout, &s.layout, 256);
            errs.push((k, manhattan, wall.expect("columns hitting both polygons")));
            ceil_errs.push(ceiling);
        }
    }
    eprintln!("median relative wall-distance errors (scene, manhattan, err): {errs:?}");
    for &(k, m, e) in &errs {
        assert!(
            e < 0.05,
            "scene {k} manhattan={m}: median relative wall-distance error {e:.3}"
        );
    }
    assert!(
        manhattan_used >= 3,
        "Manhattan fit succeeded on {manhattan_used} of 4 rooms"
    );
    for e in ceil_errs {
        assert!(e < 0.1, "ceiling height relative error {e:.3}");
    }
}
