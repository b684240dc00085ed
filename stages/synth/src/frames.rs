//! Ground truth in the camera frame of `CONVENTIONS.md`: the `layout.json` layout and the
//! `sun.json` sun direction (reporting convention), converted from the room frame.

use crate::math::{dir_to_angles, rot_z, DVec3};
use crate::scene::{LampMount, SceneDesc};
use pano_core::layout::{Lamp, LampKind, Layout, Opening};
use serde::{Deserialize, Serialize};

/// `sun.json` of a synthetic scene.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SunTruth {
    /// Whether direct sunlight reaches any pixel.
    pub present: bool,
    /// Direction toward the sun (0 and 0 when there is no sun).
    pub elevation_deg: f32,
    pub azimuth_deg: f32,
    /// 1 for ground truth with a sun, 0 without.
    pub score: f32,
    /// Ground truth has no candidate list.
    pub coarse: Vec<[f32; 2]>,
    /// Angular radius of the rendered sun disk (degrees; 0 without sun).
    pub angular_radius_deg: f32,
    /// Pixels of `gt_sun_mask.png`.
    pub sunlit_pixels: usize,
}

impl SceneDesc {
    /// A room-frame point in the camera frame.
    pub fn to_camera(&self, p: DVec3) -> DVec3 {
        rot_z(p - self.camera, -self.yaw)
    }

    /// A room-frame direction in the camera frame.
    pub fn dir_to_camera(&self, d: DVec3) -> DVec3 {
        rot_z(d, -self.yaw)
    }

    fn v3(&self, p: DVec3) -> [f32; 3] {
        let c = self.to_camera(p);
        [c.x as f32, c.y as f32, c.z as f32]
    }

    fn opening(&self, wall: usize, r: &crate::scene::Rect, open: bool) -> Opening {
        Opening {
            wall,
            u0: r.u0 as f32,
            u1: r.u1 as f32,
            bottom: r.z0 as f32,
            top: r.z1 as f32,
            open,
            corners: self.walls[wall].corners(r).map(|q| self.v3(q)),
        }
    }

    /// The layout in the camera frame.
    pub fn layout(&self) -> Layout {
        let lamps = self
            .lamps
            .iter()
            .map(|l| match (l.mount, l.rect) {
                (LampMount::Sconce(k), Some(r)) => Lamp {
                    kind: LampKind::Sconce,
                    wall: Some(k),
                    polygon: self.walls[k]
                        .corners(&r)
                        .iter()
                        .map(|&q| self.v3(q))
                        .collect(),
                },
                _ => Lamp {
                    kind: LampKind::Ceiling,
                    wall: None,
                    polygon: l
                        .polygon
                        .iter()
                        .map(|q| self.v3(DVec3::new(q.x, q.y, self.height)))
                        .collect(),
                },
            })
            .collect();
        Layout {
            camera_height: self.camera.z as f32,
            ceiling_height: self.height as f32,
            floor_polygon: self
                .polygon
                .iter()
                .map(|q| {
                    let c = self.to_camera(DVec3::new(q.x, q.y, 0.0));
                    [c.x as f32, c.y as f32]
                })
                .collect(),
            windows: self
                .windows
                .iter()
                .map(|w| self.opening(w.wall, &w.rect, false))
                .collect(),
            doors: self
                .doors
                .iter()
                .map(|d| self.opening(d.wall, &d.rect, d.open))
                .collect(),
            lamps,
            nadir_occluder_deg: self.tripod.map(|(a, _)| a.to_degrees() as f32),
        }
    }

    /// The sun ground truth given the number of sunlit pixels.
    pub fn sun_truth(&self, sunlit_pixels: usize) -> SunTruth {
        match &self.sun {
            Some(s) if sunlit_pixels > 0 => {
                let (az, el) = dir_to_angles(self.dir_to_camera(s.dir));
                let (az, el) = (az.to_degrees(), el.to_degrees());
                let az = if az <= -180.0 { az + 360.0 } else { az };
                SunTruth {
                    present: true,
                    elevation_deg: el as f32,
                    azimuth_deg: az as f32,
                    score: 1.0,
                    coarse: vec![],
                    angular_radius_deg: s.radius.to_degrees() as f32,
                    sunlit_pixels,
                }
            }
            _ => SunTruth {
                present: false,
                elevation_deg: 0.0,
                azimuth_deg: 0.0,
                score: 0.0,
                coarse: vec![],
                angular_radius_deg: 0.0,
                sunlit_pixels: 0,
            },
        }
    }
}
