//! `eval staging --predicted`: the project's own decomposition of the held-out inputs, made
//! by the same code path as `pipelines/stage.yaml`. The pipeline file is loaded, its staging
//! stages (`floor_material`, `sun_change`, `insert`, `albedo`) are dropped, its source is a
//! folder holding the scenes' camera images (as a real photo would come in), and the job
//! runs in-process to the end. Each scene's folder then holds the predicted semantics,
//! layout, sun, diffuse, ambient and HDR map, which become a [`Decomposition`]. Nothing here
//! reads ground truth: the inputs are the camera images only.

use anyhow::{bail, Context};
use pano_core::io::{self, ReadOptions};
use pano_core::Image;
use pano_staging::components::sun_of_report;
use pano_staging::Decomposition;
use panodecomp::job::{self, JobRecord};
use panodecomp::pipeline::Pipeline;
use panodecomp::runtime::{fair::FairShare, progress::JobProgress};
use panodecomp::store::Store;
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

/// The stage kinds that stage (they are re-run by the evaluation itself).
const STAGING_KINDS: [&str; 4] = ["floor_material", "sun_change", "insert", "albedo"];

/// Runs `pipeline` (its decomposition stages) on `inputs` (`(scene id, camera image)`) in
/// the fresh folder `work`, and returns each scene's predicted decomposition, or the reason
/// the pipeline failed it.
pub fn predict(
    pipeline: &Path,
    inputs: &[(String, Image)],
    work: &Path,
) -> anyhow::Result<Vec<Result<Decomposition, String>>> {
    let Some((_, first)) = inputs.first() else {
        return Ok(Vec::new());
    };
    if work.exists() {
        std::fs::remove_dir_all(work).with_context(|| format!("clearing {}", work.display()))?;
    }
    let dir = work.join("inputs");
    std::fs::create_dir_all(&dir)?;
    for (id, img) in inputs {
        io::write_png8(&dir.join(format!("{id}.png")), img)
            .with_context(|| format!("writing the input of {id}"))?;
    }
    let registry = panodecomp::registry::standard();
    let (mut p, yaml) = Pipeline::load(pipeline, &registry)
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| format!("loading {}", pipeline.display()))?;
    p.stages
        .retain(|s| !STAGING_KINDS.contains(&s.kind.as_str()));
    for s in &p.stages {
        if let Some(i) = s.inputs.iter().find(|i| {
            !p.stages.iter().any(|t| &t.id == *i) && *i != panodecomp::pipeline::INPUT_STAGE
        }) {
            bail!(
                "stage `{}` of {} reads staging stage `{i}`",
                s.id,
                pipeline.display()
            );
        }
    }
    p.size = (first.height, first.width);
    p.set_input_dir(dir, &registry)
        .map_err(|e| anyhow::anyhow!("{}: {e}", pipeline.display()))?;
    let out = work.join("out");
    p.sink.dir = out.clone();
    // The files a decomposition is read from (two stages write `spec.png`: keep one out).
    let wanted = [
        "hdr",
        "semantic",
        "layout",
        "sun_direction",
        "diffuse",
        "ambient",
    ];
    let mut written = vec![panodecomp::pipeline::INPUT_STAGE.to_string()];
    written.extend(
        p.stages
            .iter()
            .filter(|s| wanted.contains(&s.kind.as_str()))
            .map(|s| s.id.clone()),
    );
    p.sink.stages = Some(written);
    let store = Store::open(&work.join("state"))?;
    let workers: usize = p.stages.iter().map(|s| s.workers).sum();
    let mut record = JobRecord::new(p, yaml);
    let summary = job::run(
        &store,
        &registry,
        &mut record,
        Arc::new(AtomicBool::new(false)),
        FairShare::new(workers),
        JobProgress::new(),
    )
    .with_context(|| format!("job {}", record.id))?;
    eprintln!(
        "predicted decomposition: {} scenes done, {} failed in {:.1} s ({})",
        summary.done,
        summary.failed,
        summary.elapsed_s,
        pipeline.display()
    );
    let dead = store.dead_letters(&record.id)?;
    Ok(inputs
        .iter()
        .map(|(id, img)| {
            if let Some(d) = dead.iter().find(|d| &d.item == id) {
                return Err(format!("stage {}: {}", d.stage, d.error));
            }
            read(&out.join(id), img).map_err(|e| format!("{e:#}"))
        })
        .collect())
}

/// A scene's predicted decomposition from its output folder.
fn read(dir: &Path, input: &Image) -> anyhow::Result<Decomposition> {
    let image = |name: &str| -> anyhow::Result<Image> {
        let p = dir.join(name);
        Ok(io::read_image(&p, &ReadOptions::default())
            .with_context(|| format!("reading {}", p.display()))?
            .image)
    };
    let json = |name: &str| -> anyhow::Result<serde_json::Value> {
        let p = dir.join(name);
        let b = std::fs::read(&p).with_context(|| format!("reading {}", p.display()))?;
        serde_json::from_slice(&b).with_context(|| format!("parsing {}", p.display()))
    };
    let sun = json("sun.json")?;
    let sun = sun_of_report(&sun);
    let sem = dir.join("semantic.png");
    Ok(Decomposition {
        input: input.clone(),
        diffuse: image("diffuse.png")?,
        ambient: image("ambient.png")?,
        semantic: io::read_gray8(&sem).with_context(|| format!("reading {}", sem.display()))?,
        layout: serde_json::from_value(json("layout.json")?).context("layout.json")?,
        hdr: image("hdr.exr")?,
        sun,
    })
}
