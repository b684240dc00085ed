//! The stage contract and the registry mapping `kind:` names to implementations.
//!
//! A [`StageKind`] describes a kind (name, version, parameter check, model hash) and makes
//! one [`Stage`] per worker, so models load once per worker. A stage maps an item and the
//! artifacts of its upstream stages to new [`Artifacts`]; it knows nothing of queues,
//! caches or retries. Vision code lives in the `stages/` crates; `crate::kinds` adapts it.

use crate::artifacts::Artifacts;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;

/// Where an item's content comes from.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum Locator {
    /// An image file.
    File(PathBuf),
    /// Synthetic scene `index` of `seed`.
    Synth { seed: u64, index: u64 },
    /// A bare id from a manifest (no file behind it).
    Id(String),
}

/// One unit of work: a panorama.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Item {
    /// The item's name: the input's stem, the scene id or the manifest id. Names the output folder.
    pub id: String,
    pub locator: Locator,
}

/// What a stage sees of one item.
pub struct StageInput<'a> {
    pub item: &'a Item,
    /// The input file's bytes, for the ingest stage of file sources (already read to hash
    /// them); `None` otherwise, or on a retry (the stage then reads the file itself).
    pub content: Option<&'a [u8]>,
    /// Artifacts of the stage's inputs, in the order the pipeline lists them.
    pub upstream: &'a [(String, Arc<Artifacts>)],
}

impl StageInput<'_> {
    /// The first upstream artifact with this name.
    pub fn get(&self, name: &str) -> Result<&[u8], StageError> {
        self.upstream
            .iter()
            .find_map(|(_, a)| a.get(name))
            .ok_or_else(|| StageError::MissingInput {
                name: name.into(),
                from: self
                    .upstream
                    .iter()
                    .map(|(s, _)| s.clone())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }

    /// Whether some upstream stage produced this artifact.
    pub fn has(&self, name: &str) -> bool {
        self.upstream.iter().any(|(_, a)| a.get(name).is_some())
    }
}

/// Why a stage failed on an item.
#[derive(Debug, thiserror::Error)]
pub enum StageError {
    /// The input itself is bad (truncated, not 2:1, ...): retrying cannot help.
    #[error("bad input: {0}")]
    BadInput(String),
    /// A required artifact was not produced upstream: a pipeline wiring problem.
    #[error("needs artifact `{name}`, which none of its inputs ({from}) produced")]
    MissingInput { name: String, from: String },
    /// A failure that may succeed on retry (I/O, resources).
    #[error("{0}")]
    Transient(String),
    /// The stage's code failed.
    #[error("{0}")]
    Failed(String),
}

impl StageError {
    /// Whether the retry policy applies.
    pub fn retryable(&self) -> bool {
        matches!(self, StageError::Transient(_) | StageError::Failed(_))
    }
}

/// One worker's instance of a stage.
pub trait Stage: Send {
    fn process(&mut self, input: &StageInput<'_>) -> Result<Artifacts, StageError>;
}

/// A stage kind, as named by `kind:` in a pipeline.
pub trait StageKind: Send + Sync {
    fn name(&self) -> &'static str;
    /// Bumped when the kind's output for the same inputs and parameters changes.
    fn version(&self) -> u32;
    fn description(&self) -> &'static str;
    /// Ingest kinds read the source item and run implicitly as stage `input`.
    fn is_ingest(&self) -> bool {
        false
    }
    /// Checks parameters and returns them in canonical form (defaults filled in), which is
    /// what the cache key hashes.
    fn check_params(&self, params: &serde_json::Value) -> Result<serde_json::Value, String>;
    /// Names of the parameters that are paths the stage reads (model weights, texture
    /// folders): the pool confines them like source paths.
    fn path_params(&self) -> &'static [&'static str] {
        &[]
    }
    /// Hash of the model weights the stage loads, if any.
    fn model_hash(&self, _params: &serde_json::Value) -> Result<Option<String>, StageError> {
        Ok(None)
    }
    /// Makes one worker's stage (loads models).
    fn instantiate(&self, params: &serde_json::Value) -> Result<Box<dyn Stage>, StageError>;
}

/// Parses parameters into a typed struct (`null` means all defaults) and back to canonical JSON.
pub fn typed_params<P>(params: &serde_json::Value) -> Result<(P, serde_json::Value), String>
where
    P: serde::de::DeserializeOwned + serde::Serialize,
{
    let v = if params.is_null() {
        serde_json::json!({})
    } else {
        params.clone()
    };
    let p: P = serde_json::from_value(v).map_err(|e| e.to_string())?;
    let canon = serde_json::to_value(&p).map_err(|e| e.to_string())?;
    Ok((p, canon))
}

/// The kinds a pipeline can name.
#[derive(Clone, Default)]
pub struct Registry {
    kinds: BTreeMap<&'static str, Arc<dyn StageKind>>,
}

impl Registry {
    pub fn empty() -> Registry {
        Registry::default()
    }

    /// Every kind the project provides.
    pub fn standard() -> Registry {
        let mut r = Registry::empty();
        crate::kinds::register_all(&mut r);
        r
    }

    pub fn register(&mut self, kind: Arc<dyn StageKind>) {
        self.kinds.insert(kind.name(), kind);
    }

    pub fn get(&self, name: &str) -> Option<Arc<dyn StageKind>> {
        self.kinds.get(name).cloned()
    }

    /// Names of the kinds a pipeline's `stages:` may use.
    pub fn pipeline_kinds(&self) -> Vec<&'static str> {
        self.kinds
            .values()
            .filter(|k| !k.is_ingest())
            .map(|k| k.name())
            .collect()
    }
}
