//! Window labels that the predicted sunlight contradicts. Direct sunlight lands on the floor
//! and the walls, never on a window pane (the view through it is not lit by the sun in the
//! room), yet a segmentation network readily labels a bright sun patch on a wall or the floor
//! "window". For the sun search such a label is doubly wrong: the patch leaves the floor and
//! walls that the search matches, and it becomes a window that the sun would shine through.
//!
//! [`unlabel_sunlit_windows`] relabels window pixels whose sunlight luminance exceeds a
//! threshold by their neighbours' classes ([`pano_core::semantic::fill_from_neighbours`]).
//! It reads predictions only: the semantic map and the sunlight of the `effects` stage.

use pano_core::semantic::{fill_from_neighbours, WINDOW};
use pano_core::Grid;

/// `sem` with its window pixels whose `sunlight` luminance (8-bit sRGB-encoded scale,
/// 0..1) exceeds `threshold` relabelled from their neighbours; `threshold <= 0` or a
/// sunlight image of another size leaves `sem` as it is.
pub fn unlabel_sunlit_windows(sem: &Grid<u8>, sunlight: &Grid<f32>, threshold: f32) -> Grid<u8> {
    let mut out = sem.clone();
    if threshold <= 0.0 || (sunlight.height, sunlight.width) != (sem.height, sem.width) {
        return out;
    }
    let bad = Grid::from_vec(
        sem.height,
        sem.width,
        sem.data
            .iter()
            .zip(&sunlight.data)
            .map(|(&c, &s)| c == WINDOW && s > threshold)
            .collect(),
    );
    if bad.count() > 0 {
        fill_from_neighbours(&mut out, &bad);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use pano_core::semantic::{FLOOR, WALL};

    #[test]
    fn a_sunlit_window_patch_on_a_wall_becomes_wall_and_a_dark_window_stays() {
        let (h, w) = (16usize, 32usize);
        let mut sem = Grid::new(h, w, WALL);
        for i in h / 2..h {
            for j in 0..w {
                sem.set(i, j, FLOOR);
            }
        }
        // A real window (not sunlit) and a false one on a sunlit wall patch.
        for i in 3..6 {
            for j in 2..6 {
                sem.set(i, j, WINDOW);
            }
            for j in 20..24 {
                sem.set(i, j, WINDOW);
            }
        }
        let mut sun = Grid::new(h, w, 0.0f32);
        for i in 2..7 {
            for j in 19..25 {
                sun.set(i, j, 0.5);
            }
        }
        let out = unlabel_sunlit_windows(&sem, &sun, 0.08);
        for i in 3..6 {
            for j in 2..6 {
                assert_eq!(*out.get(i, j), WINDOW);
            }
            for j in 20..24 {
                assert_eq!(*out.get(i, j), WALL);
            }
        }
        assert_eq!(unlabel_sunlit_windows(&sem, &sun, 0.0).data, sem.data);
    }

    /// The analytic box room with its sun patches labelled window, as a segmentation
    /// network does: the `sun_direction` stage's search ([`crate::kinds::find_sun`]) loses
    /// the sun without the relabelling, and finds it with the default threshold.
    #[test]
    fn the_stage_search_recovers_the_sun_once_sunlit_false_windows_are_relabelled() {
        use crate::box_scene::BoxScene;
        use crate::kinds::{find_sun, SunDirectionParams};
        use pano_core::geometry;
        let scene = BoxScene::example();
        let truth = geometry::report_angles_to_dir(35.0, 12.0);
        let r = scene.render(128, Some(truth));
        let mut corrupted = r.semantic.clone();
        for (c, &lit) in corrupted.data.iter_mut().zip(&r.sun_mask.data) {
            if lit {
                *c = WINDOW;
            }
        }
        let error_with = |threshold: f32| {
            let p = SunDirectionParams {
                window_sunlit_threshold: threshold,
                ..Default::default()
            };
            let rep = find_sun(&corrupted, &r.sunlight, Vec::new(), &p).expect("search");
            (
                rep.present,
                geometry::angle_between_deg(rep.direction(), truth),
            )
        };
        let (present, err) = error_with(0.0);
        assert!(
            !present || err > 10.0,
            "without relabelling the sun was found ({err} deg)"
        );
        let (present, err) = error_with(SunDirectionParams::default().window_sunlit_threshold);
        assert!(
            present && err <= 2.0,
            "relabelled: present {present}, {err} deg"
        );
    }
}
