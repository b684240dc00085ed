//! Training and evaluation samples of the lighting-effects network.
//!
//! Every sample carries the project's own PREDICTED semantics and coarse masks, made the
//! way the main pipeline makes them (the `hdr` -> `semantic` (post-processed with the HDR
//! lamp rule) -> `coarse_masks` stages, through the same library calls in
//! [`MaskPredictor`]), never the renderer's ground truth: the paper's losses only see what
//! a real photograph would give. Synthetic samples also carry their ground-truth
//! components and semantics, used by the supervised losses and by evaluation only.
//!
//! Predictions are cached per scene under a cache folder (`semantic_pred.png`,
//! `coarse_spec_pred.png`, `coarse_sun_pred.png`), keyed by the sha256 of the two models
//! (`models.json`), so the trainings of all variants share them.

use crate::data::{read_real_hdr, read_srgb, resize_labels, scene_dirs, tonemap_ldr};
use crate::effects::Effects;
use crate::error::{LearnError, Result};
use crate::hdr::HdrEstimator;
use crate::net::{sha256_file, Net};
use crate::postprocess::{postprocess, PostParams};
use crate::segment::Segmenter;
use pano_core::io;
use pano_core::{resize, Grid, Image};
use pano_lighting::{coarse_spec_mask, CoarseParams, SpecMaskParams, SunMaskParams, SunSearch};
use std::path::{Path, PathBuf};

/// The pipeline's working size: predictions are made at this height (the semantic
/// student's), whatever size a sample is trained at.
pub const PREDICT_HEIGHT: usize = 256;

/// One sample: the image, predicted semantics and coarse masks, optional ground truth.
#[derive(Clone, Debug)]
pub struct EffectsSample {
    pub id: String,
    /// sRGB floats in [0, 1].
    pub rgb: Image,
    /// Predicted (post-processed) semantics.
    pub semantic: Grid<u8>,
    /// Coarse specular mask from the predicted semantics.
    pub coarse_spec: Grid<bool>,
    /// Coarse sunlight mask from the predicted semantics and the coarse sun search.
    pub coarse_sun: Grid<bool>,
    /// Ground-truth components (synthetic scenes).
    pub gt: Option<Effects>,
    /// Ground-truth semantics (synthetic scenes; evaluation only).
    pub gt_semantic: Option<Grid<u8>>,
    /// Ground-truth masks `gt_spec_mask.png`, `gt_sun_mask.png` (evaluation only).
    pub gt_masks: Option<(Grid<bool>, Grid<bool>)>,
}

/// Predicted semantics and coarse masks of one panorama.
#[derive(Clone, Debug)]
pub struct PredictedMasks {
    pub semantic: Grid<u8>,
    pub coarse_spec: Grid<bool>,
    pub coarse_sun: Grid<bool>,
}

/// The pipeline's semantics and coarse masks as library calls: HDR estimate, semantic
/// student, post-processing with the HDR lamp rule, coarse specular mask, coarse sun
/// search (5 deg, top 5) and its sunlight mask, all with the stages' default parameters.
pub struct MaskPredictor {
    hdr: HdrEstimator,
    seg: Segmenter,
    /// sha256 of the two models (cache key).
    pub key: String,
}

impl MaskPredictor {
    /// Loads `hdr.safetensors` and `semantic_student.safetensors` from `models`.
    pub fn load(models: &Path) -> Result<MaskPredictor> {
        let hp = models.join("hdr.safetensors");
        let sp = models.join("semantic_student.safetensors");
        let key = format!("{}+{}", sha256_file(&hp)?, sha256_file(&sp)?);
        Ok(MaskPredictor {
            hdr: HdrEstimator::new(Net::load(&hp)?)?,
            seg: Segmenter::new(Net::load(&sp)?)?,
            key,
        })
    }

    /// Semantics and coarse masks of an sRGB panorama at its own size.
    pub fn predict(&self, rgb: &Image) -> Result<PredictedMasks> {
        let hdr = self.hdr.estimate(rgb)?;
        let (sem, _) = self.seg.segment_pano(rgb)?;
        let sem = postprocess(&sem, Some(&hdr), &PostParams::default());
        let coarse_spec = coarse_spec_mask(&sem, &SpecMaskParams::default());
        let coarse_sun = match SunSearch::new(&sem) {
            Ok(search) => {
                let c = search
                    .coarse(rgb, &CoarseParams::default())
                    .map_err(|e| LearnError::Data(e.to_string()))?;
                search.sunlight_mask(&c, &SunMaskParams::default())
            }
            // No floor: no geometry, no sunlight can be placed (as the stage does).
            Err(_) => Grid::new(sem.height, sem.width, false),
        };
        Ok(PredictedMasks {
            semantic: sem,
            coarse_spec,
            coarse_sun,
        })
    }

    /// [`MaskPredictor::predict`] through the cache folder `cache/<id>/`.
    pub fn predict_cached(&self, rgb: &Image, cache: &Path, id: &str) -> Result<PredictedMasks> {
        let dir = cache.join(id);
        let key_path = dir.join("models.json");
        let names = [
            "semantic_pred.png",
            "coarse_spec_pred.png",
            "coarse_sun_pred.png",
        ];
        let fresh = std::fs::read_to_string(&key_path)
            .map(|k| k == self.key)
            .unwrap_or(false)
            && names.iter().all(|n| dir.join(n).is_file());
        if fresh {
            let sem = io::read_gray8(&dir.join(names[0]))?;
            let spec = io::read_gray8(&dir.join(names[1]))?.map(|&v| v >= 128);
            let sun = io::read_gray8(&dir.join(names[2]))?.map(|&v| v >= 128);
            if (sem.height, sem.width) == (rgb.height, rgb.width) {
                return Ok(PredictedMasks {
                    semantic: sem,
                    coarse_spec: spec,
                    coarse_sun: sun,
                });
            }
        }
        let m = self.predict(rgb)?;
        std::fs::create_dir_all(&dir).map_err(|e| LearnError::io(&dir, e))?;
        let gray = |g: &Grid<bool>| g.map(|&v| if v { 255u8 } else { 0 });
        io::write_gray8(&dir.join(names[0]), &m.semantic)?;
        io::write_gray8(&dir.join(names[1]), &gray(&m.coarse_spec))?;
        io::write_gray8(&dir.join(names[2]), &gray(&m.coarse_sun))?;
        std::fs::write(&key_path, &self.key).map_err(|e| LearnError::io(&key_path, e))?;
        Ok(m)
    }
}

fn bool_resize(g: &Grid<bool>, h: usize) -> Grid<bool> {
    resize_labels(&g.map(|&v| u8::from(v)), h, 2 * h).map(|&v| v > 0)
}

/// Resizes a whole sample to height `h` (images by area, label maps by nearest).
pub fn resize_sample(s: &EffectsSample, h: usize) -> EffectsSample {
    if s.rgb.height == h {
        return s.clone();
    }
    let img = |i: &Image| resize::resize_area(i, h, 2 * h);
    let lab = |g: &Grid<u8>| resize_labels(g, h, 2 * h);
    EffectsSample {
        id: s.id.clone(),
        rgb: img(&s.rgb),
        semantic: lab(&s.semantic),
        coarse_spec: bool_resize(&s.coarse_spec, h),
        coarse_sun: bool_resize(&s.coarse_sun, h),
        gt: s.gt.as_ref().map(|e| Effects {
            spec: img(&e.spec),
            sunlight: img(&e.sunlight),
        }),
        gt_semantic: s.gt_semantic.as_ref().map(lab),
        gt_masks: s
            .gt_masks
            .as_ref()
            .map(|(a, b)| (bool_resize(a, h), bool_resize(b, h))),
    }
}

fn read_mask(p: &Path) -> Result<Grid<bool>> {
    Ok(io::read_gray8(p)?.map(|&v| v >= 128))
}

/// A synthetic scene folder (from `panodecomp synth`) as a sample at [`PREDICT_HEIGHT`],
/// with its predictions (cached) and ground truth.
pub fn synthetic_sample(dir: &Path, pred: &MaskPredictor, cache: &Path) -> Result<EffectsSample> {
    let id = dir
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let rgb = read_srgb(&dir.join("rgb.png"))?;
    if rgb.width != 2 * rgb.height {
        return Err(LearnError::BadFile {
            path: dir.join("rgb.png"),
            reason: format!("{}x{} is not 2:1", rgb.height, rgb.width),
        });
    }
    let spec = read_srgb(&dir.join("spec.png"))?;
    let sunlight = read_srgb(&dir.join("sunlight.png"))?;
    let gt_sem = io::read_gray8(&dir.join("semantic.png"))?;
    let gt_spec = read_mask(&dir.join("gt_spec_mask.png"))?;
    let gt_sun = read_mask(&dir.join("gt_sun_mask.png"))?;
    for (name, h, w) in [
        ("spec.png", spec.height, spec.width),
        ("sunlight.png", sunlight.height, sunlight.width),
        ("semantic.png", gt_sem.height, gt_sem.width),
        ("gt_spec_mask.png", gt_spec.height, gt_spec.width),
        ("gt_sun_mask.png", gt_sun.height, gt_sun.width),
    ] {
        if (h, w) != (rgb.height, rgb.width) {
            return Err(LearnError::BadFile {
                path: dir.join(name),
                reason: "size differs from rgb.png".into(),
            });
        }
    }
    // The predicted fields are filled in by `with_predictions`, at the working size.
    let (h, w) = (rgb.height, rgb.width);
    let full = EffectsSample {
        id: id.clone(),
        rgb,
        semantic: Grid::new(h, w, 0),
        coarse_spec: Grid::new(h, w, false),
        coarse_sun: Grid::new(h, w, false),
        gt: Some(Effects { spec, sunlight }),
        gt_semantic: Some(gt_sem),
        gt_masks: Some((gt_spec, gt_sun)),
    };
    with_predictions(&full, pred, Some(cache))
}

/// A sample (its predicted fields ignored) at [`PREDICT_HEIGHT`] with its predicted
/// semantics and coarse masks, through the cache folder when one is given.
pub fn with_predictions(
    s: &EffectsSample,
    pred: &MaskPredictor,
    cache: Option<&Path>,
) -> Result<EffectsSample> {
    let (h, w) = (s.rgb.height, s.rgb.width);
    let blank = EffectsSample {
        semantic: Grid::new(h, w, 0),
        coarse_spec: Grid::new(h, w, false),
        coarse_sun: Grid::new(h, w, false),
        ..s.clone()
    };
    let mut s = resize_sample(&blank, PREDICT_HEIGHT);
    let m = match cache {
        Some(c) => pred.predict_cached(&s.rgb, c, &s.id)?,
        None => pred.predict(&s.rgb)?,
    };
    s.semantic = m.semantic;
    s.coarse_spec = m.coarse_spec;
    s.coarse_sun = m.coarse_sun;
    Ok(s)
}

/// All synthetic scene folders under `root` (at most `limit`) as samples.
pub fn synthetic_samples(
    root: &Path,
    limit: usize,
    pred: &MaskPredictor,
    cache: &Path,
) -> Result<Vec<EffectsSample>> {
    scene_dirs(root)?
        .iter()
        .take(limit)
        .map(|d| synthetic_sample(d, pred, cache))
        .collect()
}

/// A real HDR panorama tone-mapped as the `decode` stage does (median luminance to 0.18,
/// clip, sRGB, 8 bits) at [`PREDICT_HEIGHT`], with its predictions; no ground truth.
pub fn real_sample(path: &Path, pred: &MaskPredictor, cache: &Path) -> Result<EffectsSample> {
    let hdr = read_real_hdr(path)?;
    if hdr.width != 2 * hdr.height {
        return Err(LearnError::BadFile {
            path: path.into(),
            reason: format!("{}x{} is not 2:1", hdr.height, hdr.width),
        });
    }
    let hdr = resize::resize_area(&hdr, PREDICT_HEIGHT, 2 * PREDICT_HEIGHT);
    let rgb = tonemap_ldr(&hdr);
    let id = format!(
        "real_{}",
        path.file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_default()
    );
    let m = pred.predict_cached(&rgb, cache, &id)?;
    Ok(EffectsSample {
        id,
        rgb,
        semantic: m.semantic,
        coarse_spec: m.coarse_spec,
        coarse_sun: m.coarse_sun,
        gt: None,
        gt_semantic: None,
        gt_masks: None,
    })
}

/// The default cache folder of a data folder: `<data>.masks` beside it.
pub fn default_cache(data: &Path) -> PathBuf {
    let mut s = data.as_os_str().to_os_string();
    s.push(".masks");
    PathBuf::from(s)
}
