//! Synthetic rooms rendered for the integration tests: `h x 2h`, no supersampling, few
//! specular samples (light enough for a test, the ground truth is exact all the same).
// Each test binary uses only part of this module.
#![allow(dead_code)]

use pano_learn::data::Scene;
use pano_synth::{render_scene, SynthConfig};

/// Rooms `0..n` of data seed `seed` at `h x 2h` with `spec_samples` specular samples.
pub fn render(seed: u64, n: u64, h: usize, spec_samples: usize) -> Vec<pano_synth::Scene> {
    let cfg = SynthConfig {
        supersampling: 1,
        spec_samples,
        ..SynthConfig::new(h, 2 * h)
    };
    (0..n)
        .map(|k| {
            render_scene(&cfg, seed, k)
                .unwrap_or_else(|e| panic!("render room {k} of seed {seed}: {e}"))
        })
        .collect()
}

/// [`render`] with 2 specular samples, as the learners see the rooms (HDR and layout
/// loaded).
pub fn scenes(seed: u64, n: u64, h: usize) -> Vec<Scene> {
    render(seed, n, h, 2)
        .into_iter()
        .map(|s| Scene {
            id: s.id,
            rgb: s.rgb,
            semantic: s.semantic,
            hdr: Some(s.image_hdr),
            layout: Some(s.layout),
        })
        .collect()
}

/// [`scenes`] rendered with the CC0 floor textures and outdoor panoramas of `shared`
/// (`../shared/data`) where they exist, as `panodecomp synth` does by default.
pub fn scenes_with_data(seed: u64, n: u64, h: usize, shared: &std::path::Path) -> Vec<Scene> {
    let cfg = SynthConfig {
        supersampling: 1,
        spec_samples: 2,
        textures_dir: Some(shared.join("textures")).filter(|p| p.is_dir()),
        outdoor_dir: Some(shared.join("outdoor")).filter(|p| p.is_dir()),
        ..SynthConfig::new(h, 2 * h)
    };
    (0..n)
        .map(|k| {
            let s = render_scene(&cfg, seed, k)
                .unwrap_or_else(|e| panic!("render room {k} of seed {seed}: {e}"));
            Scene {
                id: s.id,
                rgb: s.rgb,
                semantic: s.semantic,
                hdr: Some(s.image_hdr),
                layout: Some(s.layout),
            }
        })
        .collect()
}
