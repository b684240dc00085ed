//! Helpers shared by the integration tests: temporary folders, test panoramas written with
//! pano-core, and the path of the built binary.
#![allow(dead_code)]

pub mod nats;

pub mod pool;

use pano_core::{io, Image};
use std::path::{Path, PathBuf};

/// A fresh folder under the system temp dir (`tempfile`), removed with everything in it
/// when the test that made it ends, unless it ends by panicking (then it stays, to be
/// looked at). A full test run writes several GB of pipeline state; left behind, run after
/// run, it filled the machine's disk.
pub struct TmpDir(tempfile::TempDir);

impl std::ops::Deref for TmpDir {
    type Target = Path;
    fn deref(&self) -> &Path {
        self.0.path()
    }
}

impl AsRef<Path> for TmpDir {
    fn as_ref(&self) -> &Path {
        self.0.path()
    }
}

impl Drop for TmpDir {
    fn drop(&mut self) {
        self.0.disable_cleanup(std::thread::panicking());
    }
}

pub fn tmpdir(name: &str) -> TmpDir {
    TmpDir(
        tempfile::Builder::new()
            .prefix(&format!("panodecomp-it-{name}-"))
            .tempdir()
            .expect("tmp dir"),
    )
}

pub fn bin() -> PathBuf {
    PathBuf::from(env!("CARGO_BIN_EXE_panodecomp"))
}

/// A smooth synthetic 2:1 panorama whose content depends on `k`.
pub fn panorama(k: usize, h: usize) -> Image {
    let w = 2 * h;
    let mut img = Image::new(h, w, 3);
    for i in 0..h {
        for j in 0..w {
            let p = img.pixel_mut(i, j);
            p[0] = ((i * 7 + j * 3 + k * 31) % 255) as f32 / 255.0;
            p[1] = (i as f32 / h as f32).powf(0.8);
            p[2] = ((k * 13 + j) % w) as f32 / w as f32;
        }
    }
    img
}

/// Writes `n` valid PNG panoramas `pano_000.png ...` into `dir`.
pub fn write_panoramas(dir: &Path, n: usize, h: usize) {
    std::fs::create_dir_all(dir).expect("dir");
    for k in 0..n {
        io::write_png8(&dir.join(format!("pano_{k:03}.png")), &panorama(k, h)).expect("png");
    }
}

/// Writes the bad inputs of the issue: truncated JPEG, zero bytes, text named .jpg,
/// wrong aspect, NaN EXR.
pub fn write_bad_inputs(dir: &Path) {
    std::fs::create_dir_all(dir).expect("dir");
    let good = panorama(1, 64);
    let jpg = io::encode_jpeg(&good, 90).expect("jpeg");
    std::fs::write(dir.join("bad_truncated.jpg"), &jpg[..jpg.len() / 2]).expect("w");
    std::fs::write(dir.join("bad_zero.jpg"), b"").expect("w");
    std::fs::write(dir.join("bad_text.jpg"), b"just some text, not a photo\n").expect("w");
    io::write_png8(&dir.join("bad_square.png"), &Image::filled(64, 64, 3, 0.5)).expect("w");
    let mut nan = good.map(|v| v * 3.0);
    nan.data[100] = f32::NAN;
    io::write_exr(&dir.join("bad_nan.exr"), &nan).expect("w");
}

/// Writes a pipeline file reading `input` and writing to `out`.
pub fn write_pipeline(path: &Path, input: &Path, out: &Path, preview_width: usize, workers: usize) {
    let yaml = format!(
        "name: it\nsource:\n  dir: {}\n  size: 64x128\n  workers: {workers}\nretry: {{ max_attempts: 2, backoff_ms: 10 }}\nstages:\n  - id: preview\n    kind: preview\n    params: {{ width: {preview_width} }}\n    workers: {workers}\n  - id: overlay\n    kind: preview\n    params: {{ width: 64, semantic_overlay: 0.5, file: overlay.jpg }}\nsink:\n  dir: {}\n",
        input.display(),
        out.display()
    );
    std::fs::write(path, yaml).expect("pipeline");
}

/// All files under `dir` with their contents, relative paths sorted.
pub fn tree(dir: &Path) -> Vec<(String, Vec<u8>)> {
    fn walk(base: &Path, d: &Path, out: &mut Vec<(String, Vec<u8>)>) {
        if let Ok(rd) = std::fs::read_dir(d) {
            for e in rd.flatten() {
                let p = e.path();
                if p.is_dir() {
                    walk(base, &p, out);
                } else {
                    let rel = p
                        .strip_prefix(base)
                        .map(|r| r.display().to_string())
                        .unwrap_or_default();
                    out.push((rel, std::fs::read(&p).unwrap_or_default()));
                }
            }
        }
    }
    let mut v = Vec::new();
    walk(dir, dir, &mut v);
    v.sort();
    v
}

/// A test stage: `(id, kind, [(port, providing stage)])`.
pub type TestStage<'a> = (&'a str, &'a str, &'a [(&'a str, &'a str)]);

/// A pipeline over a manifest whose stages are `(id, kind, [(port, providing stage)])` with
/// one worker each (each port reads the provider's output port of the same name), writing
/// no files.
pub fn manifest_pipeline(
    name: &str,
    manifest: &Path,
    out: &Path,
    queue: panodecomp::pipeline::QueueConfig,
    stages: &[TestStage],
) -> panodecomp::pipeline::Pipeline {
    use panodecomp::pipeline::{
        Binding, Pipeline, RetryPolicy, SinkConfig, SourceSpec, StageSpec, INPUT_STAGE,
    };
    Pipeline {
        name: name.into(),
        source: SourceSpec::Manifest(manifest.to_path_buf()),
        size: (256, 512),
        queue,
        retry: RetryPolicy::default(),
        stages: stages
            .iter()
            .map(|(id, kind, ports)| {
                let mut inputs: Vec<String> = ports.iter().map(|(_, s)| s.to_string()).collect();
                inputs.sort();
                inputs.dedup();
                if inputs.is_empty() && *id != INPUT_STAGE {
                    inputs.push(INPUT_STAGE.into());
                }
                StageSpec {
                    id: id.to_string(),
                    kind: kind.to_string(),
                    params: serde_json::json!({}),
                    workers: 1,
                    threads: 1,
                    bindings: ports
                        .iter()
                        .map(|(port, stage)| Binding {
                            port: port.to_string(),
                            stage: stage.to_string(),
                            output: port.to_string(),
                        })
                        .collect(),
                    inputs,
                }
            })
            .collect(),
        sink: SinkConfig {
            dir: out.to_path_buf(),
            stages: Some(vec![]),
        },
        input_roots: Vec::new(),
    }
}

/// What a test stage computes.
pub type StageFn = fn(
    &panodecomp::registry::StageInput<'_>,
)
    -> Result<panodecomp::artifacts::Artifacts, panodecomp::registry::StageError>;

/// A stage kind for engine tests: a name, whether it ingests, what it computes, and its
/// input and output ports (all JSON-typed).
pub struct FnKind {
    pub name: &'static str,
    pub ingest: bool,
    pub run: StageFn,
    pub inputs: &'static [&'static str],
    pub outputs: &'static [&'static str],
}

struct FnStage(StageFn);

impl panodecomp::registry::Stage for FnStage {
    fn process(
        &mut self,
        input: &panodecomp::registry::StageInput<'_>,
    ) -> Result<panodecomp::artifacts::Artifacts, panodecomp::registry::StageError> {
        (self.0)(input)
    }
}

/// Test kinds take no parameters but the working size an ingest kind is given.
#[derive(Default, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoParams {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    size: Option<String>,
}

impl panodecomp::registry::Kind for FnKind {
    type Params = NoParams;
    fn name(&self) -> &'static str {
        self.name
    }
    fn version(&self) -> u32 {
        1
    }
    fn description(&self) -> &'static str {
        "test stage"
    }
    fn role(&self) -> panodecomp::registry::Role {
        if self.ingest {
            panodecomp::registry::Role::Ingest
        } else {
            panodecomp::registry::Role::Transform
        }
    }
    fn inputs(&self) -> Vec<panodecomp::registry::Port> {
        use panodecomp::registry::{ArtifactType, Port};
        self.inputs
            .iter()
            .map(|n| Port::new(n, ArtifactType::Json))
            .collect()
    }
    fn outputs(&self) -> Vec<panodecomp::registry::Port> {
        use panodecomp::registry::{ArtifactType, Port};
        self.outputs
            .iter()
            .map(|n| Port::new(n, ArtifactType::Json))
            .collect()
    }
    fn instantiate(
        &self,
        _: &NoParams,
    ) -> Result<Box<dyn panodecomp::registry::Stage>, panodecomp::registry::StageError> {
        Ok(Box::new(FnStage(self.run)))
    }
}

/// One test kind: `(name, ingest, run, input ports, output ports)`.
pub type KindSpec = (
    &'static str,
    bool,
    StageFn,
    &'static [&'static str],
    &'static [&'static str],
);

/// A registry of test kinds.
pub fn registry(kinds: &[KindSpec]) -> panodecomp::registry::Registry {
    let mut r = panodecomp::registry::Registry::empty();
    for &(name, ingest, run, inputs, outputs) in kinds {
        r.register(FnKind {
            name,
            ingest,
            run,
            inputs,
            outputs,
        })
        .expect("test kinds are well declared");
    }
    r
}
