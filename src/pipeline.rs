//! Pipeline files: the YAML schema, its parsing with positions, and validation.
//!
//! A pipeline is a source (images in a directory or matching a glob, a manifest with one
//! path or id per line, or the synthetic-scene generator), a DAG of stages (`id`, `kind`,
//! `params`, `workers`, `threads`, `inputs`), a sink writing each item's outputs in the
//! layout of `CONVENTIONS.md`, a retry policy and queue bounds.
//!
//! The source is ingested by an implicit stage with id `input`: `decode` for files,
//! `synth` for synthetic scenes. Stages without `inputs` read from `input`.
//!
//! Every error names the file, line and column and says what is wrong.

use crate::registry::Registry;
use serde::Deserialize;
use serde_saphyr::Spanned;
use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::path::{Path, PathBuf};

/// The id of the implicit ingest stage.
pub const INPUT_STAGE: &str = "input";

/// A position in a pipeline file (1-based; 0 when unknown).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Pos {
    pub line: u64,
    pub column: u64,
}

impl Pos {
    fn of<T>(s: &Spanned<T>) -> Pos {
        Pos {
            line: s.referenced.line(),
            column: s.referenced.column(),
        }
    }
}

/// A validation error with its position.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfigError {
    pub file: String,
    pub pos: Pos,
    pub message: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}:{}:{}: {}",
            self.file, self.pos.line, self.pos.column, self.message
        )
    }
}

impl std::error::Error for ConfigError {}

/// All errors of one file (validation reports every problem it finds, not just the first).
#[derive(Debug, Clone)]
pub struct ConfigErrors(pub Vec<ConfigError>);

impl fmt::Display for ConfigErrors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (k, e) in self.0.iter().enumerate() {
            if k > 0 {
                writeln!(f)?;
            }
            write!(f, "{e}")?;
        }
        Ok(())
    }
}

impl std::error::Error for ConfigErrors {}

// ---------------------------------------------------------------- raw schema (as written)

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPipeline {
    name: Spanned<String>,
    source: RawSource,
    #[serde(default)]
    queue: Option<QueueConfig>,
    #[serde(default)]
    retry: Option<RetryPolicy>,
    stages: Vec<RawStage>,
    sink: RawSink,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSink {
    dir: Spanned<PathBuf>,
    #[serde(default)]
    stages: Option<Vec<Spanned<String>>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSource {
    #[serde(default)]
    dir: Option<Spanned<String>>,
    #[serde(default)]
    glob: Option<Spanned<String>>,
    #[serde(default)]
    manifest: Option<Spanned<String>>,
    #[serde(default)]
    synth: Option<SynthSource>,
    /// Working size of the ingest stage, `HxW` (default 256x512).
    #[serde(default)]
    size: Option<Spanned<String>>,
    #[serde(default)]
    workers: Option<usize>,
    #[serde(default)]
    threads: Option<usize>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStage {
    id: Spanned<String>,
    kind: Spanned<String>,
    #[serde(default)]
    params: Option<Spanned<serde_json::Value>>,
    #[serde(default)]
    workers: Option<usize>,
    #[serde(default)]
    threads: Option<usize>,
    #[serde(default)]
    inputs: Vec<Spanned<String>>,
}

// ---------------------------------------------------------------- validated pipeline

/// The synthetic-scene source: scenes `first .. first + count` of a seed.
#[derive(Clone, Debug, Deserialize, serde::Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SynthSource {
    pub count: u64,
    #[serde(default = "default_seed")]
    pub seed: u64,
    #[serde(default)]
    pub first: u64,
}

fn default_seed() -> u64 {
    1
}

/// Where items come from.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum SourceSpec {
    /// Every image file (jpg, jpeg, png, exr, hdr) directly in a directory, sorted by name.
    Dir(PathBuf),
    /// Files matching a glob pattern (`*` and `?` in the last path component), sorted.
    Glob(PathBuf),
    /// A text file with one path (relative to the file) or id per line.
    Manifest(PathBuf),
    Synth(SynthSource),
}

/// Queue bounds of every stage: items and bytes.
#[derive(Clone, Debug, Deserialize, serde::Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct QueueConfig {
    #[serde(default = "default_capacity")]
    pub capacity: usize,
    /// Upper bound of the bytes of artifacts waiting in one queue, in MiB.
    #[serde(default = "default_max_mib")]
    pub max_mib: usize,
}

fn default_capacity() -> usize {
    16
}
fn default_max_mib() -> usize {
    256
}

impl Default for QueueConfig {
    fn default() -> Self {
        QueueConfig {
            capacity: default_capacity(),
            max_mib: default_max_mib(),
        }
    }
}

/// How often a failing item is retried before it goes to the dead-letter list.
#[derive(Clone, Debug, Deserialize, serde::Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct RetryPolicy {
    #[serde(default = "default_attempts")]
    pub max_attempts: u32,
    /// Delay before the first retry, doubled at each further one.
    #[serde(default = "default_backoff")]
    pub backoff_ms: u64,
}

fn default_attempts() -> u32 {
    3
}
fn default_backoff() -> u64 {
    100
}

impl Default for RetryPolicy {
    fn default() -> Self {
        RetryPolicy {
            max_attempts: default_attempts(),
            backoff_ms: default_backoff(),
        }
    }
}

/// Where and what the sink writes.
#[derive(Clone, Debug, Deserialize, serde::Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SinkConfig {
    /// Output folder: one sub-folder per item (the input's stem or the scene id).
    pub dir: PathBuf,
    /// Stages whose files are written (default: all).
    #[serde(default)]
    pub stages: Option<Vec<String>>,
}

/// One stage of the validated graph.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StageSpec {
    pub id: String,
    pub kind: String,
    /// Parameters as given (validated by the stage kind).
    pub params: serde_json::Value,
    pub workers: usize,
    pub threads: usize,
    pub inputs: Vec<String>,
}

/// A validated pipeline: stages in a topological order, `input` first.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Pipeline {
    pub name: String,
    pub source: SourceSpec,
    /// Working size of the ingest stage.
    pub size: (usize, usize),
    pub queue: QueueConfig,
    pub retry: RetryPolicy,
    pub stages: Vec<StageSpec>,
    pub sink: SinkConfig,
    /// When not empty (jobs of a pool), every input file must lie under one of these
    /// folders; checked per item as the source reads it, symlinks resolved.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub input_roots: Vec<std::path::PathBuf>,
}

impl Pipeline {
    /// Parses and validates pipeline text; `file` names it in errors, `base` resolves
    /// relative paths (the directory of the file).
    pub fn parse(
        text: &str,
        file: &str,
        base: &Path,
        registry: &Registry,
    ) -> Result<Pipeline, ConfigErrors> {
        let err = |pos: Pos, message: String| ConfigError {
            file: file.to_string(),
            pos,
            message,
        };
        let raw: RawPipeline = serde_saphyr::from_str(text).map_err(|e| {
            let message = yaml_message(&e);
            let pos = e
                .location()
                .map(|l| Pos {
                    line: l.line(),
                    column: l.column(),
                })
                .filter(|p| p.line > 0)
                .or_else(|| unknown_key_position(text, &message))
                .unwrap_or_default();
            ConfigErrors(vec![err(pos, message)])
        })?;
        let mut errors = Vec::new();

        // Source.
        let src = &raw.source;
        let spos = [&src.dir, &src.glob, &src.manifest, &src.size]
            .iter()
            .find_map(|s| s.as_ref().map(Pos::of))
            .unwrap_or_else(|| Pos::of(&raw.name));
        let resolve = |p: &str| {
            let p = PathBuf::from(p);
            if p.is_absolute() {
                p
            } else {
                base.join(p)
            }
        };
        let mut kinds = Vec::new();
        if let Some(d) = &src.dir {
            kinds.push(SourceSpec::Dir(resolve(&d.value)));
        }
        if let Some(g) = &src.glob {
            kinds.push(SourceSpec::Glob(resolve(&g.value)));
        }
        if let Some(m) = &src.manifest {
            kinds.push(SourceSpec::Manifest(resolve(&m.value)));
        }
        if let Some(s) = &src.synth {
            kinds.push(SourceSpec::Synth(s.clone()));
        }
        let source = match kinds.len() {
            1 => kinds.pop(),
            0 => {
                errors.push(err(
                    spos,
                    "source needs one of `dir`, `glob`, `manifest` or `synth`".into(),
                ));
                None
            }
            _ => {
                errors.push(err(
                    spos,
                    "source must have exactly one of `dir`, `glob`, `manifest`, `synth`".into(),
                ));
                None
            }
        };
        let size = match src
            .size
            .as_ref()
            .map(|s| parse_size(&s.value))
            .unwrap_or(Ok((256, 512)))
        {
            Ok(s) => s,
            Err(m) => {
                errors.push(err(spos, format!("source.size: {m}")));
                (256, 512)
            }
        };
        let ingest_kind = match &source {
            Some(SourceSpec::Synth(_)) => "synth",
            _ => "decode",
        };
        let mut stages = vec![StageSpec {
            id: INPUT_STAGE.into(),
            kind: ingest_kind.into(),
            params: serde_json::json!({ "size": format!("{}x{}", size.0, size.1) }),
            workers: src.workers.unwrap_or(1).max(1),
            threads: src.threads.unwrap_or(1).max(1),
            inputs: vec![],
        }];

        // Stages: ids, kinds, params.
        let mut positions: HashMap<String, Pos> = HashMap::new();
        positions.insert(INPUT_STAGE.into(), spos);
        for st in &raw.stages {
            let id = st.id.value.clone();
            let ipos = Pos::of(&st.id);
            if id == INPUT_STAGE {
                errors.push(err(
                    ipos,
                    format!("stage id `{INPUT_STAGE}` is reserved for the source's ingest stage"),
                ));
                continue;
            }
            if !id
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
                || id.is_empty()
            {
                errors.push(err(
                    ipos,
                    format!("stage id `{id}` must be letters, digits, `_` or `-`"),
                ));
            }
            if positions.insert(id.clone(), ipos).is_some() {
                errors.push(err(ipos, format!("duplicate stage id `{id}`")));
                continue;
            }
            let kpos = Pos::of(&st.kind);
            let params = st
                .params
                .as_ref()
                .map(|p| p.value.clone())
                .unwrap_or(serde_json::Value::Null);
            match registry.get(&st.kind.value) {
                None => errors.push(err(
                    kpos,
                    format!("unknown stage kind `{}`; known kinds: {}", st.kind.value, registry.pipeline_kinds().join(", ")),
                )),
                Some(k) if k.is_ingest() => errors.push(err(
                    kpos,
                    format!("stage kind `{}` is the ingest stage of a source and runs implicitly as stage `{INPUT_STAGE}`", st.kind.value),
                )),
                Some(k) => {
                    if let Err(m) = k.check_params(&params) {
                        let ppos = st.params.as_ref().map(Pos::of).unwrap_or(kpos);
                        errors.push(err(ppos, format!("bad params for stage `{id}` (kind `{}`): {m}", st.kind.value)));
                    }
                }
            }
            let inputs: Vec<String> = if st.inputs.is_empty() {
                vec![INPUT_STAGE.into()]
            } else {
                st.inputs.iter().map(|s| s.value.clone()).collect()
            };
            stages.push(StageSpec {
                id,
                kind: st.kind.value.clone(),
                params,
                workers: st.workers.unwrap_or(1),
                threads: st.threads.unwrap_or(1),
                inputs,
            });
            if st.workers == Some(0) || st.threads == Some(0) {
                errors.push(err(ipos, "workers and threads must be at least 1".into()));
            }
        }
        // Inputs exist.
        for (st, raw_st) in stages.iter().skip(1).zip(&raw.stages) {
            for inp in &raw_st.inputs {
                if !positions.contains_key(&inp.value) {
                    errors.push(err(
                        Pos::of(inp),
                        format!(
                            "stage `{}` has input `{}`, which is not a stage of this pipeline",
                            st.id, inp.value
                        ),
                    ));
                }
            }
        }
        // Cycles (Kahn's algorithm); report one stage of each cycle.
        let order = if errors.is_empty() {
            match topo_order(&stages) {
                Ok(o) => Some(o),
                Err(cyclic) => {
                    for id in cyclic {
                        errors.push(err(
                            positions[&id],
                            format!("stage `{id}` is part of a cycle: a pipeline must be a DAG"),
                        ));
                    }
                    None
                }
            }
        } else {
            None
        };
        // Sink.
        let mut sink = SinkConfig {
            dir: raw.sink.dir.value.clone(),
            stages: raw
                .sink
                .stages
                .as_ref()
                .map(|l| l.iter().map(|s| s.value.clone()).collect()),
        };
        if sink.dir.is_relative() {
            sink.dir = base.join(&sink.dir);
        }
        for s in raw.sink.stages.iter().flatten() {
            if !positions.contains_key(&s.value) {
                errors.push(err(
                    Pos::of(s),
                    format!("sink.stages names `{}`, which is not a stage", s.value),
                ));
            }
        }
        let queue = raw.queue.clone().unwrap_or_default();
        if queue.capacity == 0 || queue.max_mib == 0 {
            errors.push(err(
                spos,
                "queue.capacity and queue.max_mib must be at least 1".into(),
            ));
        }
        let retry = raw.retry.clone().unwrap_or_default();
        if retry.max_attempts == 0 {
            errors.push(err(spos, "retry.max_attempts must be at least 1".into()));
        }
        if !errors.is_empty() {
            return Err(ConfigErrors(errors));
        }
        let (Some(source), Some(order)) = (source, order) else {
            return Err(ConfigErrors(vec![err(spos, "invalid pipeline".into())]));
        };
        let by_id: BTreeMap<String, StageSpec> =
            stages.into_iter().map(|s| (s.id.clone(), s)).collect();
        let stages = order
            .into_iter()
            .filter_map(|id| by_id.get(&id).cloned())
            .collect();
        Ok(Pipeline {
            name: raw.name.value,
            source,
            size,
            queue,
            retry,
            stages,
            sink,
            input_roots: Vec::new(),
        })
    }

    /// Reads, parses and validates a pipeline file; returns it with the file's text.
    pub fn load(path: &Path, registry: &Registry) -> Result<(Pipeline, String), ConfigErrors> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| {
            ConfigErrors(vec![ConfigError {
                file: file.clone(),
                pos: Pos::default(),
                message: format!("cannot read: {e}"),
            }])
        })?;
        let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
        let p = Pipeline::parse(&text, &file, &base, registry)?;
        Ok((p, text))
    }

    /// Replaces the source by a directory of images (`--input`): the ingest stage becomes
    /// `decode`.
    pub fn set_input_dir(&mut self, dir: PathBuf) {
        self.source = SourceSpec::Dir(dir);
        if let Some(st) = self.stages.iter_mut().find(|s| s.id == INPUT_STAGE) {
            st.kind = "decode".into();
        }
    }

    /// Ids of the stages that read from `id`.
    pub fn downstream(&self, id: &str) -> Vec<String> {
        self.stages
            .iter()
            .filter(|s| s.inputs.iter().any(|i| i == id))
            .map(|s| s.id.clone())
            .collect()
    }
}

/// The message of a YAML error without serde-saphyr's own position prefix or snippet.
fn yaml_message(e: &serde_saphyr::Error) -> String {
    let full = e.to_string();
    let first = full.lines().next().unwrap_or("").trim().to_string();
    if first.is_empty() {
        full
    } else {
        first
    }
}

/// The position of the key an "unknown field `k`" message names (serde-saphyr does not
/// always attach a location to serde's unknown-field errors).
fn unknown_key_position(text: &str, message: &str) -> Option<Pos> {
    let key = message.split('`').nth(1)?;
    for (n, line) in text.lines().enumerate() {
        let trimmed = line.trim_start().trim_start_matches("- ");
        if trimmed.starts_with(&format!("{key}:")) {
            let col = line.len() - trimmed.len() + 1;
            return Some(Pos {
                line: n as u64 + 1,
                column: col as u64,
            });
        }
    }
    None
}

/// Parses `HxW` with a 2:1 aspect.
pub fn parse_size(s: &str) -> Result<(usize, usize), String> {
    let (h, w) = s
        .split_once('x')
        .ok_or_else(|| format!("`{s}` is not HxW (e.g. 256x512)"))?;
    let h: usize = h
        .trim()
        .parse()
        .map_err(|_| format!("`{s}`: height is not a number"))?;
    let w: usize = w
        .trim()
        .parse()
        .map_err(|_| format!("`{s}`: width is not a number"))?;
    if h < 16 || w != 2 * h {
        return Err(format!(
            "`{s}`: a panorama size must be HxW with W = 2H (2:1) and H at least 16"
        ));
    }
    if h > 8192 {
        return Err(format!("`{s}`: height above 8192"));
    }
    Ok((h, w))
}

/// Topological order of the stages, or the ids left in cycles.
fn topo_order(stages: &[StageSpec]) -> Result<Vec<String>, Vec<String>> {
    let mut indeg: BTreeMap<&str, usize> = stages.iter().map(|s| (s.id.as_str(), 0)).collect();
    for s in stages {
        if s.id != INPUT_STAGE {
            *indeg.entry(s.id.as_str()).or_default() = s.inputs.len();
        }
    }
    let mut order = Vec::new();
    let mut ready: Vec<&str> = stages
        .iter()
        .filter(|s| indeg[s.id.as_str()] == 0)
        .map(|s| s.id.as_str())
        .collect();
    while let Some(id) = ready.pop() {
        order.push(id.to_string());
        for s in stages {
            let n = s.inputs.iter().filter(|i| *i == id).count();
            if n > 0 {
                let d = indeg.get_mut(s.id.as_str()).expect("stage in map");
                *d -= n;
                if *d == 0 {
                    ready.push(s.id.as_str());
                }
            }
        }
    }
    if order.len() == stages.len() {
        Ok(order)
    } else {
        Err(stages
            .iter()
            .filter(|s| !order.contains(&s.id))
            .map(|s| s.id.clone())
            .collect())
    }
}
