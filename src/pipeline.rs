//! Pipeline files: the YAML schema, its parsing with positions, and validation.
//!
//! A pipeline is a source (images in a directory or matching a glob, a manifest with one
//! path or id per line, or the synthetic-scene generator), a DAG of stages (`id`, `kind`,
//! `params`, `workers`, `threads`, `inputs`), a sink writing each item's outputs in the
//! layout of `CONVENTIONS.md`, a retry policy and queue bounds.
//!
//! The source is ingested by an implicit stage with id `input`, of the ingest kind the
//! source declares ([`SourceSpec::ingest_kind`]).
//!
//! Validation does everything that can be known before a job starts: every kind exists, its
//! `params` parse into the kind's typed struct (stored in canonical form, which job ids and
//! cache keys hash), and every input port of every stage is wired to exactly one output port
//! of the same type ([`Binding`]). `inputs: { port: stage }` (or `port: stage.output_port`)
//! names the provider; a port left out is wired to the one stage that provides a port of its
//! name, and is an error when none or several do. Ground-truth ports (`gt.*`) feed only
//! evaluation kinds. Nothing depends on the order anything is written in.
//!
//! Every error names the file, line and column and says what is wrong.

use crate::registry::{Registry, Role, StageKind};
pub use pano_contract::parse_size;
use serde::Deserialize;
use serde_saphyr::Spanned;
use std::collections::{BTreeMap, HashMap};
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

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
    /// `port: stage` or `port: stage.output_port`.
    #[serde(default)]
    inputs: BTreeMap<String, Spanned<String>>,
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

/// One wired input port: the value of `port` comes from output port `output` of `stage`.
#[derive(Clone, Debug, PartialEq, Eq, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
pub struct Binding {
    pub port: String,
    pub stage: String,
    pub output: String,
}

/// One stage of the validated graph.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct StageSpec {
    pub id: String,
    pub kind: String,
    /// Canonical parameters: the kind's typed struct with every default filled in.
    pub params: serde_json::Value,
    pub workers: usize,
    pub threads: usize,
    /// The wired input ports, by port name.
    pub bindings: Vec<Binding>,
    /// The stages feeding it (from `bindings`, sorted, each once).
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
            let pattern = resolve(&g.value);
            let name = pattern
                .file_name()
                .map(|n| n.to_string_lossy().to_string())
                .unwrap_or_default();
            if let Err(m) = crate::source::file_pattern(&name) {
                errors.push(err(Pos::of(g), format!("source.glob: {m}")));
            }
            kinds.push(SourceSpec::Glob(pattern));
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
        // Without a valid source (an error is reported above), validate the rest against
        // the ingest kind of a directory source.
        let ingest_kind = source
            .as_ref()
            .unwrap_or(&SourceSpec::Dir(PathBuf::new()))
            .ingest_kind();
        let ingest_params = serde_json::json!({ "size": format!("{}x{}", size.0, size.1) });
        let ingest_params = registry
            .get(ingest_kind)
            .ok_or_else(|| format!("the registry has no ingest kind `{ingest_kind}`"))
            .and_then(|k| k.canonical_params(&ingest_params))
            .unwrap_or_else(|m| {
                errors.push(err(spos, m));
                ingest_params
            });
        let mut stages = vec![StageSpec {
            id: INPUT_STAGE.into(),
            kind: ingest_kind.into(),
            params: ingest_params,
            workers: src.workers.unwrap_or(1).max(1),
            threads: src.threads.unwrap_or(1).max(1),
            bindings: vec![],
            inputs: vec![],
        }];
        let mut kinds_of: HashMap<String, Arc<dyn StageKind>> = HashMap::new();
        if let Some(k) = registry.get(ingest_kind) {
            kinds_of.insert(INPUT_STAGE.into(), k);
        }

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
            let mut params = st
                .params
                .as_ref()
                .map(|p| p.value.clone())
                .unwrap_or(serde_json::Value::Null);
            match registry.get(&st.kind.value) {
                None => errors.push(err(
                    kpos,
                    format!("unknown stage kind `{}`; known kinds: {}", st.kind.value, registry.pipeline_kinds().join(", ")),
                )),
                Some(k) if k.role() == Role::Ingest => errors.push(err(
                    kpos,
                    format!("stage kind `{}` is the ingest stage of a source and runs implicitly as stage `{INPUT_STAGE}`", st.kind.value),
                )),
                Some(k) => {
                    match k.canonical_params(&params) {
                        Ok(c) => params = c,
                        Err(m) => {
                            let ppos = st.params.as_ref().map(Pos::of).unwrap_or(kpos);
                            errors.push(err(ppos, format!("bad params for stage `{id}` (kind `{}`): {m}", st.kind.value)));
                        }
                    }
                    kinds_of.insert(id.clone(), k);
                }
            }
            stages.push(StageSpec {
                id,
                kind: st.kind.value.clone(),
                params,
                workers: st.workers.unwrap_or(1),
                threads: st.threads.unwrap_or(1),
                bindings: vec![],
                inputs: vec![],
            });
            if st.workers == Some(0) || st.threads == Some(0) {
                errors.push(err(ipos, "workers and threads must be at least 1".into()));
            }
        }
        // Ports: every input port wired to one output port of the same type.
        if errors.is_empty() {
            for (k, raw_st) in raw.stages.iter().enumerate() {
                let st = &stages[k + 1];
                let Some(kind) = kinds_of.get(&st.id) else {
                    continue;
                };
                match wire(st, kind.as_ref(), &raw_st.inputs, &kinds_of, &stages) {
                    Ok(b) => {
                        let mut inputs: Vec<String> = b.iter().map(|b| b.stage.clone()).collect();
                        inputs.sort();
                        inputs.dedup();
                        if inputs.is_empty() {
                            // A stage that reads nothing still runs once per item, after the
                            // ingest stage.
                            inputs.push(INPUT_STAGE.into());
                        }
                        stages[k + 1].bindings = b;
                        stages[k + 1].inputs = inputs;
                    }
                    Err(es) => {
                        for (pos, m) in es {
                            errors.push(err(pos.unwrap_or(Pos::of(&raw_st.kind)), m));
                        }
                    }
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

    /// Replaces the source by a directory of images (`--input`), and the ingest stage by
    /// the kind that source declares. The wiring stays valid only if the new ingest kind
    /// provides every port the old one fed, so the pipeline is validated anew.
    pub fn set_input_dir(&mut self, dir: PathBuf, registry: &Registry) -> Result<(), String> {
        let source = SourceSpec::Dir(dir);
        let kind = source.ingest_kind();
        let k = registry
            .get(kind)
            .ok_or_else(|| format!("the registry has no ingest kind `{kind}`"))?;
        let outputs: Vec<&str> = k.outputs().iter().map(|p| p.name).collect();
        for s in &self.stages {
            for b in s.bindings.iter().filter(|b| b.stage == INPUT_STAGE) {
                if !outputs.contains(&b.output.as_str()) {
                    return Err(format!(
                        "stage `{}` reads `{}` from the source's ingest stage, which a file source (kind `{kind}`) does not provide",
                        s.id, b.output
                    ));
                }
            }
        }
        self.source = source;
        if let Some(st) = self.stages.iter_mut().find(|s| s.id == INPUT_STAGE) {
            let size = serde_json::json!({ "size": format!("{}x{}", self.size.0, self.size.1) });
            st.kind = kind.into();
            st.params = k.canonical_params(&size)?;
        }
        Ok(())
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

/// Topological order of the stages, or the ids left in cycles.
type PortErrors = Vec<(Option<Pos>, String)>;

/// Wires the input ports of stage `st` (kind `kind`): explicitly from `inputs:`, else to the
/// single stage of the pipeline that provides a port of that name.
fn wire(
    st: &StageSpec,
    kind: &dyn StageKind,
    explicit: &BTreeMap<String, Spanned<String>>,
    kinds_of: &HashMap<String, Arc<dyn StageKind>>,
    stages: &[StageSpec],
) -> Result<Vec<Binding>, PortErrors> {
    let mut errors: PortErrors = Vec::new();
    let ports = kind.inputs();
    let names = || {
        let n: Vec<String> = ports.iter().map(|p| format!("`{}`", p.name)).collect();
        if n.is_empty() {
            "none".to_string()
        } else {
            n.join(", ")
        }
    };
    for (port, v) in explicit {
        if !ports.iter().any(|p| p.name == port) {
            errors.push((
                Some(Pos::of(v)),
                format!(
                    "stage `{}` (kind `{}`) has no input port `{port}`; its input ports: {}",
                    st.id,
                    kind.name(),
                    names()
                ),
            ));
        }
    }
    let mut bindings = Vec::new();
    for port in &ports {
        let (provider, output, pos) = match explicit.get(port.name) {
            Some(v) => {
                let (sid, out) = v.value.split_once('.').unwrap_or((&v.value, port.name));
                (sid.to_string(), out.to_string(), Some(Pos::of(v)))
            }
            None => {
                let candidates: Vec<&StageSpec> = stages
                    .iter()
                    .filter(|s| s.id != st.id)
                    .filter(|s| {
                        kinds_of
                            .get(&s.id)
                            .is_some_and(|k| k.outputs().iter().any(|o| o.name == port.name))
                    })
                    .collect();
                match candidates.as_slice() {
                    [] if !port.required => continue,
                    [] => {
                        errors.push((
                            None,
                            format!(
                                "input port `{}` ({}) of stage `{}` has no provider: no stage of this pipeline provides `{}`",
                                port.name, port.ty, st.id, port.name
                            ),
                        ));
                        continue;
                    }
                    [one] => (one.id.clone(), port.name.to_string(), None),
                    many => {
                        let ids: Vec<String> = many.iter().map(|s| format!("`{}`", s.id)).collect();
                        errors.push((
                            None,
                            format!(
                                "input port `{}` of stage `{}` is ambiguous: {} all provide it; say which with `inputs: {{ {}: {} }}`",
                                port.name,
                                st.id,
                                ids.join(", "),
                                port.name,
                                many[0].id
                            ),
                        ));
                        continue;
                    }
                }
            }
        };
        if provider == st.id {
            errors.push((
                pos,
                format!("stage `{}` cannot feed its own port `{}`", st.id, port.name),
            ));
            continue;
        }
        let Some(pk) = kinds_of.get(&provider) else {
            errors.push((
                pos,
                format!(
                    "stage `{}` wires port `{}` to `{provider}`, which is not a stage of this pipeline",
                    st.id, port.name
                ),
            ));
            continue;
        };
        let outs = pk.outputs();
        let Some(out) = outs.iter().find(|o| o.name == output) else {
            let list: Vec<String> = outs.iter().map(|o| format!("`{}`", o.name)).collect();
            errors.push((
                pos,
                format!(
                    "stage `{provider}` (kind `{}`) provides no port `{output}`, which stage `{}` wires to its port `{}`; it provides: {}",
                    pk.name(),
                    st.id,
                    port.name,
                    if list.is_empty() { "nothing".into() } else { list.join(", ") }
                ),
            ));
            continue;
        };
        if out.is_ground_truth() && kind.role() != Role::Evaluation {
            errors.push((
                pos,
                format!(
                    "stage `{}` (kind `{}`) would read ground truth `{provider}.{output}`: ground truth feeds only evaluation kinds",
                    st.id,
                    kind.name()
                ),
            ));
            continue;
        }
        if out.ty != port.ty {
            errors.push((
                pos,
                format!(
                    "type mismatch: input port `{}` of stage `{}` takes {}, but `{provider}.{output}` is {}",
                    port.name, st.id, port.ty, out.ty
                ),
            ));
            continue;
        }
        bindings.push(Binding {
            port: port.name.to_string(),
            stage: provider,
            output,
        });
    }
    if errors.is_empty() {
        Ok(bindings)
    } else {
        Err(errors)
    }
}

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
