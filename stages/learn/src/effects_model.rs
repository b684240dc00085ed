//! The lighting-effects model that inference loads: one effects network
//! ([`crate::effects::EffectsNet`], a `.safetensors` file) or an ensemble of several
//! (a `.ensemble.json` file), whose components are averaged with a weight per member and
//! per component.
//!
//! Independently trained networks make partly independent mistakes on where a faint
//! specular lies, so their mean ranks the floor's pixels better than either alone (models/
//! README.md, "Lighting effects", session 18). The sunlight may come from other members, or
//! other weights, than the specular: a member with weight 0 for a component is not
//! averaged into it (every member still runs once), and one with weight 0 for both is
//! refused.
//!
//! The ensemble file lists its members, paths relative to the file's own folder; each
//! must resolve inside that folder, links followed:
//!
//! ```json
//! { "members": [
//!     { "model": "effects.safetensors", "spec": 1.0, "sunlight": 1.0 },
//!     { "model": "effects_deep.safetensors", "spec": 1.0, "sunlight": 0.0 } ] }
//! ```
//!
//! The file may also name a [`SunlightFilter`] (`"sunlight_filter": {"low": 0.01, "peak":
//! 0.3}`): the ensemble's sunlight then loses every faint region without a bright core
//! ([`crate::sunlight_filter`]), after the mean. It is part of the model, so every tool
//! that loads the model (the `effects` stage, `eval effects`, `eval-lighting`, the removal
//! data) sees the same sunlight, and the model's sha covers it. Only an ensemble file
//! names a filter: a single `.safetensors` network is loaded unfiltered, and `eval
//! effects` also shows the shipped ensemble without it ([`EffectsModel::with_sunlight_filter`]).
//!
//! Each member's components are made consistent ([`crate::effects::consistent`]) and
//! area-resized back to the input's size as a single network's are; the weighted means are
//! made consistent again, so `0 <= spec <= I` and `0 <= sunlight <= I - spec` hold for the
//! ensemble too.

use crate::effects::{at_input_size, consistent, working_image, Effects, EffectsNet, InputMode};
use crate::error::{LearnError, Result};
use crate::net::{sha256_file, Net};
use crate::sunlight_filter::SunlightFilter;
use candle_core::Tensor;
use pano_core::layout::Layout;
use pano_core::{Grid, Image};
use pano_nn::precision::Precision;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::{Path, PathBuf};

/// File-name ending of an ensemble description.
pub const ENSEMBLE_SUFFIX: &str = ".ensemble.json";

/// One member as written in the ensemble file.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MemberFile {
    /// Weights of the member (its `.json` spec beside them), relative to the ensemble file.
    pub model: PathBuf,
    /// Weight of its specular in the mean (normalised over the members).
    pub spec: f32,
    /// Weight of its sunlight in the mean (normalised over the members).
    pub sunlight: f32,
}

/// An ensemble file.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnsembleFile {
    pub members: Vec<MemberFile>,
    /// Faint sunlight regions removed after the mean (none when absent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sunlight_filter: Option<SunlightFilter>,
}

/// A loaded member: the network and its normalised weights.
pub struct Member {
    pub net: EffectsNet,
    pub spec: f32,
    pub sunlight: f32,
}

/// The effects model of inference: its members (one network, weights 1, for a
/// `.safetensors` file).
pub struct EffectsModel {
    members: Vec<Member>,
    sunlight_filter: Option<SunlightFilter>,
}

/// Whether `path` names an ensemble description (by its ending).
pub fn is_ensemble(path: &Path) -> bool {
    path.to_str().is_some_and(|s| s.ends_with(ENSEMBLE_SUFFIX))
}

/// The shipped effects model in a models folder: `effects.ensemble.json` where it exists,
/// else `effects.safetensors`. Every tool that takes `--models DIR` loads this, as the
/// pipelines' `effects` stage does.
pub fn shipped_in(dir: &Path) -> PathBuf {
    let e = dir.join(format!("effects{ENSEMBLE_SUFFIX}"));
    if e.is_file() {
        e
    } else {
        dir.join("effects.safetensors")
    }
}

fn bad(path: &Path, reason: impl Into<String>) -> LearnError {
    LearnError::BadFile {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

/// The ensemble file at `path`, checked, with its weights normalised per component.
fn read_ensemble(path: &Path) -> Result<EnsembleFile> {
    let bytes = std::fs::read(path).map_err(|e| LearnError::io(path, e))?;
    let mut f: EnsembleFile =
        serde_json::from_slice(&bytes).map_err(|e| bad(path, format!("ensemble: {e}")))?;
    if f.members.is_empty() {
        return Err(bad(path, "an ensemble needs at least one member"));
    }
    if let Some(filter) = &f.sunlight_filter {
        filter.check().map_err(|e| bad(path, e))?;
    }
    for m in &f.members {
        let ok = |w: f32| w.is_finite() && w >= 0.0;
        if !ok(m.spec) || !ok(m.sunlight) {
            return Err(bad(
                path,
                format!("{}: weights must be finite and >= 0", m.model.display()),
            ));
        }
        if m.spec == 0.0 && m.sunlight == 0.0 {
            return Err(bad(
                path,
                format!("{}: a member with both weights 0", m.model.display()),
            ));
        }
    }
    let total = |w: fn(&MemberFile) -> f32| f.members.iter().map(w).sum::<f32>();
    let (ts, tl) = (total(|m| m.spec), total(|m| m.sunlight));
    for (name, t) in [("spec", ts), ("sunlight", tl)] {
        if !(t > 0.0 && t.is_finite()) {
            return Err(bad(
                path,
                format!("no member has a {name} weight, or their sum is not finite"),
            ));
        }
    }
    for m in &mut f.members {
        m.spec /= ts;
        m.sunlight /= tl;
    }
    Ok(f)
}

/// A member's weights file, resolved: it must lie inside the ensemble's folder, links
/// followed, so that a pipeline confined to data roots (`pool::confine` checks the `model`
/// parameter) cannot reach further through an ensemble.
fn member_path(ensemble: &Path, m: &MemberFile) -> Result<PathBuf> {
    let dir = ensemble.parent().unwrap_or_else(|| Path::new("."));
    let canon = |p: &Path| std::fs::canonicalize(p).map_err(|e| LearnError::io(p, e));
    let (dir, member) = (canon(dir)?, canon(&dir.join(&m.model))?);
    if !member.starts_with(&dir) {
        return Err(bad(
            ensemble,
            format!(
                "{}: a member must be a relative path inside the ensemble's folder (it \
                 resolves to {})",
                m.model.display(),
                member.display()
            ),
        ));
    }
    Ok(member)
}

impl EffectsModel {
    /// Loads a network (`.safetensors`) or an ensemble (`.ensemble.json`), every network at
    /// precision `p`.
    pub fn load(path: &Path, p: Precision) -> Result<EffectsModel> {
        if !is_ensemble(path) {
            return Ok(EffectsModel {
                members: vec![Member {
                    net: EffectsNet::new(Net::load(path)?.with_precision(p))?,
                    spec: 1.0,
                    sunlight: 1.0,
                }],
                sunlight_filter: None,
            });
        }
        let f = read_ensemble(path)?;
        let mut members = Vec::with_capacity(f.members.len());
        for m in &f.members {
            let mp = member_path(path, m)?;
            if is_ensemble(&mp) {
                return Err(bad(
                    path,
                    "an ensemble's members are networks, not ensembles",
                ));
            }
            members.push(Member {
                net: EffectsNet::new(Net::load(&mp)?.with_precision(p))?,
                spec: m.spec,
                sunlight: m.sunlight,
            });
        }
        Ok(EffectsModel {
            members,
            sunlight_filter: f.sunlight_filter,
        })
    }

    /// The sunlight filter applied after the mean, if any.
    pub fn sunlight_filter(&self) -> Option<SunlightFilter> {
        self.sunlight_filter
    }

    /// The same model with another sunlight filter (`None`: the networks' mean as it is;
    /// `eval effects` reports the shipped ensemble both ways).
    pub fn with_sunlight_filter(mut self, filter: Option<SunlightFilter>) -> EffectsModel {
        self.sunlight_filter = filter;
        self
    }

    /// Hex sha256 identifying the model (the stages' `model_hash`): the file's for a
    /// network; for an ensemble, that of its description and every member's sha.
    pub fn sha256(path: &Path) -> Result<String> {
        if !is_ensemble(path) {
            return sha256_file(path);
        }
        let f = read_ensemble(path)?;
        let mut h = Sha256::new();
        h.update(std::fs::read(path).map_err(|e| LearnError::io(path, e))?);
        for m in &f.members {
            h.update(sha256_file(&member_path(path, m)?)?.as_bytes());
        }
        Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
    }

    /// The members, with their normalised weights.
    pub fn members(&self) -> &[Member] {
        &self.members
    }

    /// The most any member reads besides RGB and elevation (a reflecting member needs the
    /// layout).
    pub fn mode(&self) -> InputMode {
        self.members
            .iter()
            .map(|m| m.net.mode())
            .max()
            .unwrap_or(InputMode::Plain)
    }

    /// Refuses a working size that some member cannot run at.
    pub fn check_size(&self, h: usize, w: usize) -> Result<()> {
        self.members
            .iter()
            .try_for_each(|m| m.net.net.check_size(h, w))
    }

    /// The layout the model reads, from predicted semantics (see
    /// [`EffectsNet::layout_for`]).
    pub fn layout_for(&self, sem: &Grid<u8>) -> Option<Layout> {
        self.members.iter().find_map(|m| m.net.layout_for(sem))
    }

    /// The components of an sRGB panorama at working height `height` (see
    /// [`EffectsNet::predict_at`]): one network's, or the ensemble's weighted means, with
    /// the ensemble's sunlight filter applied to the sunlight.
    pub fn predict_at(
        &self,
        rgb: &Image,
        layout: Option<&Layout>,
        height: Option<usize>,
    ) -> Result<Effects> {
        let mut e = self.mean_at(rgb, layout, height)?;
        if let Some(f) = &self.sunlight_filter {
            f.apply(&mut e.sunlight);
        }
        Ok(e)
    }

    /// The members' weighted means, before the sunlight filter.
    fn mean_at(
        &self,
        rgb: &Image,
        layout: Option<&Layout>,
        height: Option<usize>,
    ) -> Result<Effects> {
        if let [one] = self.members.as_slice() {
            return one.net.predict_at(rgb, layout, height);
        }
        // Sized for RGB: a member refuses any other input before anything is added.
        let n = rgb.height * rgb.width * 3;
        let zero = || Image::from_vec(rgb.height, rgb.width, 3, vec![0.0; n]);
        let (mut spec, mut sunlight) = (zero(), zero());
        // The working-size image, and the network input of each input mode, are made once
        // and shared by the members; each member's components are brought back to the
        // input's size as a single network's are.
        let small = working_image(rgb, height);
        let work = small.as_ref().unwrap_or(rgb);
        self.check_size(work.height, work.width)?;
        let mut inputs: Vec<(InputMode, Tensor)> = Vec::new();
        for m in &self.members {
            let mode = m.net.mode();
            let k = match inputs.iter().position(|(md, _)| *md == mode) {
                Some(k) => k,
                None => {
                    inputs.push((mode, m.net.input(work, layout)?));
                    inputs.len() - 1
                }
            };
            let e = at_input_size(
                rgb,
                small.is_some(),
                m.net.predict_input(work, &inputs[k].1)?,
            );
            for (acc, (c, w)) in [
                (&mut spec, (&e.spec, m.spec)),
                (&mut sunlight, (&e.sunlight, m.sunlight)),
            ] {
                if w > 0.0 {
                    acc.data
                        .iter_mut()
                        .zip(&c.data)
                        .for_each(|(a, v)| *a += w * v);
                }
            }
        }
        Ok(consistent(rgb, spec, sunlight))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::net::NetSpec;

    /// A small random effects network saved in `dir` as `name.safetensors`.
    fn save_net(dir: &Path, name: &str, seed: u64) -> PathBuf {
        let mut spec: NetSpec = serde_json::from_str(include_str!("../../../models/effects.json"))
            .expect("the committed effects spec");
        spec.unet.channels = vec![4, 8];
        spec.unet.bottleneck = 8;
        let net = Net::new(spec, seed).expect("net");
        let p = dir.join(format!("{name}.safetensors"));
        net.save(&p).expect("save");
        p
    }

    fn write(dir: &Path, body: &str) -> PathBuf {
        let p = dir.join("e.ensemble.json");
        std::fs::write(&p, body).expect("write");
        p
    }

    fn panorama() -> Image {
        let (h, w) = (16, 32);
        let data = (0..h * w * 3)
            .map(|k| 0.2 + 0.6 * ((k * 37 % 101) as f32 / 101.0))
            .collect();
        Image::from_vec(h, w, 3, data)
    }

    #[test]
    fn an_ensemble_is_the_weighted_mean_of_its_members_per_component() {
        let t = tempfile::tempdir().expect("tmp");
        let a = save_net(t.path(), "a", 1);
        let b = save_net(t.path(), "b", 2);
        let e = write(
            t.path(),
            r#"{"members": [{"model": "a.safetensors", "spec": 3, "sunlight": 1},
                            {"model": "b.safetensors", "spec": 1, "sunlight": 0}]}"#,
        );
        let rgb = panorama();
        let p = Precision::Fp32;
        // Each member alone, at the input's height and at working height 8.
        let alone = |path: &Path, height| {
            EffectsModel::load(path, p)
                .expect("member")
                .predict_at(&rgb, None, height)
                .expect("member")
        };
        let (ea, eb) = (alone(&a, None), alone(&b, None));
        let (sa, sb) = (alone(&a, Some(8)), alone(&b, Some(8)));
        let ens = EffectsModel::load(&e, p).expect("ensemble");
        let got = ens.predict_at(&rgb, None, None).expect("ensemble");
        // At a working height the members share the resized input, and each is brought
        // back to the input's size as it would be alone.
        let sg = ens
            .predict_at(&rgb, None, Some(8))
            .expect("ensemble at height 8");
        assert_eq!(sg.spec.height, rgb.height);
        let three_to_one = |x: &Image, y: &Image| -> Vec<f32> {
            x.data
                .iter()
                .zip(&y.data)
                .map(|(x, y)| 0.75 * x + 0.25 * y)
                .collect()
        };
        let (want_spec, want_small) = (
            three_to_one(&ea.spec, &eb.spec),
            three_to_one(&sa.spec, &sb.spec),
        );
        let close = |g: &[f32], w: &[f32]| g.iter().zip(w).all(|(a, b)| (a - b).abs() < 1e-5);
        assert!(close(&got.spec.data, &want_spec), "spec is 3:1 of a and b");
        assert!(
            close(&sg.spec.data, &want_small),
            "at height 8 too, spec is 3:1 of a and b"
        );
        // The sunlight is a's alone, made consistent again under the mean specular.
        let want_sun: Vec<f32> = ea
            .sunlight
            .data
            .iter()
            .zip(rgb.data.iter().zip(&want_spec))
            .map(|(l, (i, s))| l.min((i - s).max(0.0)))
            .collect();
        assert!(
            close(&got.sunlight.data, &want_sun),
            "sunlight is a's alone"
        );
        assert!(ea
            .spec
            .data
            .iter()
            .zip(&eb.spec.data)
            .any(|(x, y)| (x - y).abs() > 1e-3));
        // The hash names the description and its members: another member changes it.
        let h1 = EffectsModel::sha256(&e).expect("sha");
        save_net(t.path(), "b", 3);
        assert_ne!(h1, EffectsModel::sha256(&e).expect("sha"));
        assert_eq!(
            EffectsModel::sha256(&a).expect("sha"),
            sha256_file(&a).expect("sha")
        );
    }

    #[test]
    fn an_ensembles_sunlight_filter_applies_after_the_mean_and_names_the_model() {
        let t = tempfile::tempdir().expect("tmp");
        save_net(t.path(), "a", 1);
        save_net(t.path(), "b", 2);
        let p = Precision::Fp32;
        let rgb = panorama();
        let members = r#""members": [{"model": "a.safetensors", "spec": 1, "sunlight": 1},
                                     {"model": "b.safetensors", "spec": 1, "sunlight": 1}]"#;
        let plain = write(t.path(), &format!("{{{members}}}"));
        let mean = EffectsModel::load(&plain, p).expect("ensemble");
        assert!(mean.sunlight_filter().is_none());
        let before = mean.predict_at(&rgb, None, None).expect("mean");
        let h_plain = EffectsModel::sha256(&plain).expect("sha");
        // Levels inside the range of the two members' mean sunlight, so that the filter
        // both keeps and removes pixels whichever the random networks' output.
        let lum = before.sunlight.luminance();
        let max = lum.data.iter().copied().fold(0.0f32, f32::max);
        let min = lum.data.iter().copied().fold(f32::MAX, f32::min);
        assert!(max > min, "the random networks predict varying sunlight");
        let filter = SunlightFilter {
            low: min + 0.6 * (max - min),
            peak: min + 0.9 * (max - min),
        };
        let filtered = write(
            t.path(),
            &format!(
                r#"{{{members}, "sunlight_filter": {{"low": {}, "peak": {}}}}}"#,
                filter.low, filter.peak
            ),
        );
        let m = EffectsModel::load(&filtered, p).expect("filtered ensemble");
        assert_eq!(m.sunlight_filter(), Some(filter));
        assert_ne!(EffectsModel::sha256(&filtered).expect("sha"), h_plain);
        let got = m.predict_at(&rgb, None, None).expect("filtered");
        let mut want = before.sunlight.clone();
        let zeroed = filter.apply(&mut want);
        assert_eq!(got.sunlight.data, want.data, "the filter of the mean");
        assert!(zeroed > 0, "some pixels are zeroed");
        // Regions above `low` with a pixel above `peak` stay as the mean made them.
        let kept = got
            .sunlight
            .data
            .iter()
            .zip(&before.sunlight.data)
            .filter(|(g, b)| **g > 0.0 && g == b)
            .count();
        assert!(kept > 0, "the region with the brightest pixel stays");
        assert_eq!(got.spec.data, before.spec.data, "the specular is untouched");
        // Without the filter the model is the plain mean again.
        let raw = m
            .with_sunlight_filter(None)
            .predict_at(&rgb, None, None)
            .expect("raw");
        assert_eq!(raw.sunlight.data, before.sunlight.data);
    }

    #[test]
    fn a_bad_ensemble_is_refused_with_its_reason() {
        let t = tempfile::tempdir().expect("tmp");
        save_net(t.path(), "a", 1);
        let p = Precision::Fp32;
        for (body, reason) in [
            (r#"{"members": []}"#, "at least one member"),
            (
                r#"{"members": [{"model": "a.safetensors", "spec": 0, "sunlight": 0}]}"#,
                "both weights 0",
            ),
            (
                r#"{"members": [{"model": "a.safetensors", "spec": 1, "sunlight": -1}]}"#,
                ">= 0",
            ),
            (
                r#"{"members": [{"model": "a.safetensors", "spec": 1, "sunlight": 0}]}"#,
                "no member has a sunlight weight",
            ),
            (r#"{"members": [{"model": "a.safetensors"}]}"#, "ensemble:"),
            (
                r#"{"members": [{"model": "a.safetensors", "spec": 1, "sunlight": 1}],
                    "sunlight_filter": {"low": 0.5, "peak": 0.1}}"#,
                "is above peak",
            ),
        ] {
            let e = write(t.path(), body);
            let err = match EffectsModel::load(&e, p) {
                Ok(_) => panic!("{body} was accepted"),
                Err(err) => err.to_string(),
            };
            assert!(err.contains(reason), "{body}: {err}");
        }
        let e = write(
            t.path(),
            r#"{"members": [{"model": "missing.safetensors", "spec": 1, "sunlight": 1}]}"#,
        );
        assert!(EffectsModel::load(&e, p).is_err());
        // A member inside the folder by name that links outside it.
        let inner = t.path().join("inner");
        std::fs::create_dir(&inner).expect("mkdir");
        std::os::unix::fs::symlink(t.path().join("a.safetensors"), inner.join("a.safetensors"))
            .expect("link");
        std::os::unix::fs::symlink(t.path().join("a.json"), inner.join("a.json")).expect("link");
        let e = inner.join("e.ensemble.json");
        std::fs::write(
            &e,
            r#"{"members": [{"model": "a.safetensors", "spec": 1, "sunlight": 1}]}"#,
        )
        .expect("write");
        let err = match EffectsModel::load(&e, p) {
            Ok(_) => panic!("a member linking outside was accepted"),
            Err(err) => err.to_string(),
        };
        assert!(err.contains("resolves to"), "{err}");
        // A path that leaves the folder by `..`, or an absolute one, is refused the same way.
        let absolute = t.path().join("a.safetensors");
        for model in ["../a.safetensors", absolute.to_str().expect("utf-8 path")] {
            let body = serde_json::json!({"members": [{"model": model, "spec": 1, "sunlight": 1}]});
            std::fs::write(&e, body.to_string()).expect("write");
            let err = match EffectsModel::load(&e, p) {
                Ok(_) => panic!("{model} was accepted"),
                Err(err) => err.to_string(),
            };
            assert!(
                err.contains("inside the ensemble's folder"),
                "{model}: {err}"
            );
        }
    }
}
