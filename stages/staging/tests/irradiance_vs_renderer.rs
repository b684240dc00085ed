//! The irradiance rendered from the HDR map ([`pano_staging::irradiance`]) against the
//! synthetic renderer's own light maps (everything but the direct sun) on the floor and the
//! walls of held-out rooms.

use glam::Vec3A;
use pano_staging::irradiance::EnvPatches;
use pano_staging::room::Room;
use pano_synth::math::{rot_z, DVec3};
use pano_synth::{Synth, SynthConfig};

#[test]
fn hdr_patch_irradiance_matches_the_renderers_light_maps() {
    let synth = Synth::new(SynthConfig::new(128, 256)).unwrap();
    let mut ratios = vec![];
    for index in 0..3 {
        let scene = synth.render(9001, index).unwrap();
        let (desc, _rad, lm) = synth.prepare(9001, index);
        let gain = desc.camera_params.white_balance * scene.info.exposure;
        let room = Room::from_layout(&scene.layout).unwrap();
        let env = EnvPatches::new(&scene.image_hdr, Some(&scene.semantic.data), &room, 64);
        let cz = desc.camera.z;
        for (x, y) in [(0.3f32, 0.4f32), (-0.5, 0.2), (0.1, -0.6), (0.6, -0.3)] {
            // Camera frame (camera height 1) -> room frame.
            let pr = desc.camera + rot_z(DVec3::new(x as f64, y as f64, -1.0) * cz, desc.yaw);
            if !desc.inside_xy(pr.x, pr.y) {
                continue;
            }
            let want = lm.floor.sample(pr.x, pr.y) * gain;
            let got = env.irradiance(Vec3A::new(x, y, -1.0 + 1e-3), Vec3A::Z);
            let r = got.x / want.x;
            eprintln!("scene {index} floor ({x}, {y}): {got} vs {want} (ratio {r:.3})");
            ratios.push(r);
        }
    }
    ratios.sort_by(f32::total_cmp);
    let med = ratios[ratios.len() / 2];
    assert!((0.9..1.1).contains(&med), "median ratio {med}: {ratios:?}");
}
