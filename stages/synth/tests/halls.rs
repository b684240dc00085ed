//! Large open spaces (`SynthConfig::hall_fraction`): about that share of the scenes are
//! halls, larger and higher than the 3-8 m rooms, with more windows and lamps; every other
//! scene is drawn exactly as with the default (no halls).

mod common;

use common::*;
use pano_synth::generate::hall_of;

fn plan_size(d: &pano_synth::scene::SceneDesc) -> f64 {
    (d.bbox_max - d.bbox_min).max_element()
}

#[test]
fn a_share_of_the_scenes_are_halls_and_the_others_are_unchanged() {
    let plain = synth(small_config());
    let mut cfg = small_config();
    cfg.hall_fraction = 0.2;
    let halls = synth(cfg);
    let n = 120u64;
    let (mut count, mut bigger) = (0, 0);
    for k in 0..n {
        let a = plain.describe(11, k);
        let b = halls.describe(11, k);
        if hall_of(b.salt, 0.2).is_some() {
            count += 1;
            // The plan is at least 1.6 times the room drawn without halls, and so is the
            // number of windows and lamps at least what it was.
            assert!(plan_size(&b) >= 1.6 * plan_size(&a) - 1e-9, "scene {k}");
            assert!(b.height > 1.15 * a.height - 1e-9, "scene {k}");
            if b.windows.len() > a.windows.len() {
                bigger += 1;
            }
        } else {
            assert_eq!(format!("{a:?}"), format!("{b:?}"), "scene {k} changed");
        }
    }
    // 120 draws at p = 0.2: 24 expected, 12..40 holds with probability > 0.999.
    assert!((12..=40).contains(&count), "{count} halls of {n}");
    assert!(
        bigger * 2 >= count,
        "{bigger} of {count} halls have more windows"
    );
}
