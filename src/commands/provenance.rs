//! Where trained weights come from, shared by every `train` command: the held-out split a
//! training refuses, the data seeds of the scenes it read, and the fields every
//! `models/manifest.json` entry starts with (file, sha256, exact command, data seeds,
//! scenes, resolution, steps, wall time, threads), and the `--init` weights a fine-tuning
//! starts from.

use anyhow::{bail, Context};
use pano_learn::manifest;
use pano_learn::net::{sha256_file, Net, NetSpec};
use pano_learn::trainer::TrainSummary;
use serde_json::{json, Map, Value};
use std::path::Path;

/// The held-out synthetic split: no `train` command reads it.
pub const HELD_OUT_SEED: u64 = 9001;

/// The command line as typed.
pub fn command_line() -> String {
    std::env::args().collect::<Vec<_>>().join(" ")
}

/// The synth seed of a scene id (`synth_s<seed>_<k>`).
pub fn scene_seed(id: &str) -> Option<u64> {
    id.strip_prefix("synth_s")?.split('_').next()?.parse().ok()
}

/// The distinct synth seeds of scene ids, sorted.
pub fn data_seeds<'a>(ids: impl IntoIterator<Item = &'a str>) -> Vec<u64> {
    let mut v: Vec<u64> = ids.into_iter().filter_map(scene_seed).collect();
    v.sort_unstable();
    v.dedup();
    v
}

/// Fails when any scene id belongs to the held-out split.
pub fn refuse_held_out<'a>(
    ids: impl IntoIterator<Item = &'a str>,
    root: &Path,
) -> anyhow::Result<()> {
    if data_seeds(ids).contains(&HELD_OUT_SEED) {
        bail!(
            "{} holds held-out scenes (seed {HELD_OUT_SEED}): refusing to train on them",
            root.display()
        );
    }
    Ok(())
}

/// What a finished training tells its manifest entry.
pub struct Trained<'a> {
    pub weights: &'a Path,
    pub seeds: Vec<u64>,
    pub scenes: usize,
    /// Training height (width = 2 x height).
    pub height: usize,
    pub steps: u64,
    pub wall_time_s: f64,
}

/// The first fields of a manifest entry; callers add their own.
pub fn manifest_entry(t: &Trained<'_>) -> anyhow::Result<Map<String, Value>> {
    let mut f = Map::new();
    f.insert(
        "file".into(),
        json!(t
            .weights
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())),
    );
    f.insert("sha256".into(), json!(sha256_file(t.weights)?));
    f.insert("command".into(), json!(command_line()));
    f.insert("data_seed".into(), json!(t.seeds));
    f.insert("train_scenes".into(), json!(t.scenes));
    f.insert(
        "train_resolution".into(),
        json!(format!("{}x{}", t.height, 2 * t.height)),
    );
    f.insert("steps".into(), json!(t.steps));
    f.insert(
        "wall_time_s".into(),
        json!((t.wall_time_s * 10.0).round() / 10.0),
    );
    f.insert("threads".into(), json!(rayon::current_num_threads()));
    Ok(f)
}

/// The `--init` weights of a fine-tuning, which must have the architecture `spec`, with
/// their sha256 (recorded as `initialised_from`).
pub fn load_init(path: &Path, spec: &NetSpec) -> anyhow::Result<(Net, String)> {
    load_init_among(path, std::slice::from_ref(spec))
}

/// [`load_init`] accepting any of `specs` (a network with variants of its input).
pub fn load_init_among(path: &Path, specs: &[NetSpec]) -> anyhow::Result<(Net, String)> {
    let net = Net::load(path).with_context(|| format!("loading --init {}", path.display()))?;
    if !specs.contains(&net.spec) {
        bail!(
            "--init {} has another architecture ({:?}) than asked ({:?})",
            path.display(),
            net.spec,
            specs
        );
    }
    Ok((net, sha256_file(path)?))
}

/// Records a network trained by `pano_learn::trainer::train` in `<out>/manifest.json` as
/// `name`: the common fields, the loss summary, the network's size, precision and spec,
/// then `extra`; prints one line about it.
pub fn record_trained(
    out: &Path,
    name: &str,
    s: &TrainSummary,
    data: Trained<'_>,
    net: &Net,
    extra: Map<String, Value>,
) -> anyhow::Result<()> {
    let mut f = manifest_entry(&data)?;
    f.insert("first_loss".into(), json!(s.first_loss));
    f.insert("final_loss".into(), json!(s.final_loss));
    f.insert("resumed_from".into(), json!(s.resumed_from));
    f.insert("params".into(), json!(net.num_params()));
    f.insert("precision".into(), json!(net.precision.name()));
    f.insert("spec".into(), serde_json::to_value(&net.spec)?);
    f.extend(extra);
    eprintln!(
        "{name}: {} steps in {:.0} s, loss {:.4} -> {:.4}, weights {} (sha256 {})",
        s.steps,
        s.wall_time_s,
        s.first_loss,
        s.final_loss,
        s.weights.display(),
        f["sha256"].as_str().unwrap_or("?")
    );
    manifest::update(&out.join("manifest.json"), name, f)?;
    Ok(())
}
