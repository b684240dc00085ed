//! The data of the removal networks' training and evaluation commands: synthetic scene
//! folders with their ground-truth components, the real HDR panoramas (no ground truth),
//! and the *predicted* inputs the removal stages see at inference (specular and sunlight
//! from the effects network, semantics from the student network), computed at the
//! scenes' own size (the semantics cached beside each scene, `pred-<model hash>-*.png`).

use anyhow::{bail, Context};
use pano_core::filters::gaussian_blur;
use pano_core::io;
use pano_core::resize::resize_area;
use pano_core::{Grid, Image};
use pano_learn::components::{load_gt_components, Components};
use pano_learn::data::{read_srgb, resize_labels, scene_dirs};
use pano_learn::effects_model::EffectsModel;
use pano_learn::net::{sha256_file, Net};
use pano_learn::postprocess::{postprocess, PostParams};
use pano_learn::segment::Segmenter;
use pano_learn::train_removal::RemovalSample;
use std::path::{Path, PathBuf};

/// Where the specular and sunlight inputs come from.
pub enum EffectsSource {
    /// The effects network and its weights' sha256.
    Net(Box<EffectsModel>, String),
    /// TRAINING / EVALUATION ONLY, until the effects network exists: the ground-truth
    /// components blurred (sigma 1 px) and re-gained per scene (0.6..1.2 for specular,
    /// 0.7..1.1 for sunlight), so that the removal networks see imperfect inputs. No stage
    /// ever uses it: stages read the effects stage's predictions.
    DegradedGroundTruth,
}

/// The height the pipelines' `effects` stage runs its network at (`decompose.yaml` and
/// `stage.yaml`: `params: { height: 128 }`; a test checks that they agree): the components
/// are predicted there and area-resized back.
pub const EFFECTS_HEIGHT: usize = 128;

/// The networks that make the removal stages' inputs.
pub struct Predictors {
    effects: EffectsSource,
    semantic: Segmenter,
    semantic_hash: String,
}

fn id_hash(id: &str) -> u64 {
    id.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
    })
}

impl Predictors {
    /// `effects = None` selects [`EffectsSource::DegradedGroundTruth`].
    pub fn load(effects: Option<&Path>, semantic: &Path) -> anyhow::Result<Predictors> {
        let net = |p: &Path| Net::load(p).with_context(|| format!("loading {}", p.display()));
        let effects = match effects {
            Some(p) => EffectsSource::Net(
                Box::new(
                    EffectsModel::load(p, pano_nn::precision::default_precision())
                        .with_context(|| format!("loading {}", p.display()))?,
                ),
                EffectsModel::sha256(p).with_context(|| format!("hashing {}", p.display()))?,
            ),
            None => EffectsSource::DegradedGroundTruth,
        };
        Ok(Predictors {
            effects,
            semantic: Segmenter::new(net(semantic)?)?,
            semantic_hash: sha256_file(semantic)?,
        })
    }

    /// What made the inputs (for the manifest).
    pub fn describe(&self) -> String {
        match &self.effects {
            EffectsSource::Net(_, sha) => format!("effects network {}", &sha[..12]),
            EffectsSource::DegradedGroundTruth => {
                "stand-in: ground-truth spec/sunlight blurred and re-gained".into()
            }
        }
    }

    /// Predicted specular and sunlight of an sRGB panorama (`gt` only for the stand-in).
    fn effects(
        &self,
        id: &str,
        rgb: &Image,
        sem: &Grid<u8>,
        gt: Option<&Components>,
    ) -> anyhow::Result<(Image, Image)> {
        match &self.effects {
            EffectsSource::Net(net, _) => {
                let layout = net.layout_for(sem);
                let e = net.predict_at(rgb, layout.as_ref(), Some(EFFECTS_HEIGHT))?;
                Ok((e.spec, e.sunlight))
            }
            EffectsSource::DegradedGroundTruth => {
                let g = gt.with_context(|| format!("{id}: the stand-in needs ground truth"))?;
                let h = id_hash(id);
                let gain = |lo: f32, hi: f32, k: u64| {
                    lo + (hi - lo) * (((h >> (8 * k)) & 0xff) as f32 / 255.0)
                };
                let (gs, gl) = (gain(0.6, 1.2, 0), gain(0.7, 1.1, 1));
                let spec = gaussian_blur(&g.spec, 1.0).map(|v| (v * gs).clamp(0.0, 1.0));
                let sun = gaussian_blur(&g.sunlight, 1.0).map(|v| (v * gl).clamp(0.0, 1.0));
                Ok((spec, sun))
            }
        }
    }

    /// Predicted (post-processed) semantics of an sRGB panorama.
    fn semantics(&self, rgb: &Image) -> anyhow::Result<Grid<u8>> {
        let (sem, _) = self.semantic.segment_pano(rgb)?;
        Ok(postprocess(&sem, None, &PostParams::default()))
    }

    /// Specular, sunlight and semantics of an sRGB panorama.
    pub fn predict(
        &self,
        id: &str,
        rgb: &Image,
        gt: Option<&Components>,
    ) -> anyhow::Result<(Image, Image, Grid<u8>)> {
        let m = self.semantics(rgb)?;
        let (s, l) = self.effects(id, rgb, &m, gt)?;
        Ok((s, l, m))
    }

    /// [`Predictors::predict`] with the semantics cached in the scene folder.
    fn predict_cached(
        &self,
        dir: &Path,
        id: &str,
        rgb: &Image,
        gt: Option<&Components>,
    ) -> anyhow::Result<(Image, Image, Grid<u8>)> {
        let pm = dir.join(format!("pred-{}-semantic.png", &self.semantic_hash[..12]));
        let m = if pm.is_file() {
            io::read_gray8(&pm)?
        } else {
            let m = self.semantics(rgb)?;
            io::write_gray8(&pm, &m)?;
            m
        };
        let (s, l) = self.effects(id, rgb, &m, gt)?;
        Ok((s, l, m))
    }
}

/// Area-resizes every image of a sample to `height` rows (in the sRGB-encoded space,
/// where the components are additive: area resizing is linear, so they stay additive).
fn resized(s: RemovalSample, height: usize) -> RemovalSample {
    if s.rgb.height == height {
        return s;
    }
    let r = |i: &Image| resize_area(i, height, 2 * height);
    RemovalSample {
        id: s.id,
        rgb: r(&s.rgb),
        spec: r(&s.spec),
        sunlight: r(&s.sunlight),
        semantic: resize_labels(&s.semantic, height, 2 * height),
        gt: s.gt.map(|g| pano_learn::components::Components {
            diffuse: r(&g.diffuse),
            ambient: r(&g.ambient),
            spec: r(&g.spec),
            sunlight: r(&g.sunlight),
        }),
    }
}

/// Synthetic samples (at most `limit`) of the scene folders under `root`, predicted at
/// their own size and resized to `height` (`None`: kept).
pub fn synthetic_samples(
    root: &Path,
    limit: usize,
    height: Option<usize>,
    pred: &Predictors,
) -> anyhow::Result<Vec<RemovalSample>> {
    let dirs: Vec<PathBuf> = scene_dirs(root)?.into_iter().take(limit).collect();
    let mut out = Vec::with_capacity(dirs.len());
    for d in &dirs {
        let id = d
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default();
        let rgb = read_srgb(&d.join("rgb.png"))?;
        let gt =
            load_gt_components(d).with_context(|| format!("ground truth of {}", d.display()))?;
        if (gt.diffuse.height, gt.diffuse.width) != (rgb.height, rgb.width) {
            bail!("{}: components and rgb.png differ in size", d.display());
        }
        let (spec, sunlight, semantic) = pred.predict_cached(d, &id, &rgb, Some(&gt))?;
        let s = RemovalSample {
            id,
            rgb,
            spec,
            sunlight,
            semantic,
            gt: Some(gt),
        };
        out.push(match height {
            Some(h) => resized(s, h),
            None => s,
        });
    }
    Ok(out)
}

/// Samples without ground truth from the real HDR panoramas under `root` (tone-mapped as
/// the decode stage does, at `work_height`, then resized to `height`), `copies` per HDR at
/// random exposures in [1/2, 2] (seeded). An absent folder gives none.
pub fn real_samples(
    root: &Path,
    work_height: usize,
    height: usize,
    copies: usize,
    seed: u64,
    pred: &Predictors,
) -> anyhow::Result<Vec<RemovalSample>> {
    use rand::Rng;
    let paths = match pano_learn::data::real_hdr_paths(root) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("no real panoramas ({e}): none used");
            return Ok(Vec::new());
        }
    };
    let mut rng = pano_learn::trainer::step_rng(seed ^ 0x5EA1, 0);
    let mut out = Vec::new();
    for p in &paths {
        let hdr = pano_learn::data::read_real_hdr(p)?;
        let hdr = resize_area(&hdr, work_height, 2 * work_height);
        for k in 0..copies {
            let exposure = 2f32.powf(rng.random_range(-1.0f32..1.0));
            let rgb = pano_learn::data::tonemap_ldr(&hdr.map(|v| v * exposure));
            let stem = p.file_stem().map(|s| s.to_string_lossy().into_owned());
            let id = format!("{}_{k}", stem.unwrap_or_default());
            let (spec, sunlight, semantic) = pred.predict(&id, &rgb, None)?;
            out.push(resized(
                RemovalSample {
                    id,
                    rgb,
                    spec,
                    sunlight,
                    semantic,
                    gt: None,
                },
                height,
            ));
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::EFFECTS_HEIGHT;
    use panodecomp::pipeline::Pipeline;
    use std::path::Path;

    /// The removal networks are trained and evaluated on effects predicted at the height the
    /// pipelines' `effects` stage runs at: the constant and the YAML must agree.
    #[test]
    fn effects_height_matches_the_pipelines() {
        let registry = panodecomp::registry::standard();
        let root = Path::new(env!("CARGO_MANIFEST_DIR"));
        for file in ["pipelines/decompose.yaml", "pipelines/stage.yaml"] {
            let (p, _) = Pipeline::load(&root.join(file), &registry).expect("pipeline");
            let effects: Vec<_> = p.stages.iter().filter(|s| s.kind == "effects").collect();
            assert_eq!(effects.len(), 1, "{file}: one effects stage");
            assert_eq!(
                effects[0].params["height"].as_u64(),
                Some(EFFECTS_HEIGHT as u64),
                "{file}: the effects stage's height is not EFFECTS_HEIGHT"
            );
        }
    }
}
