//! Stage kinds: the [`Kind`] trait a kind implements, its object-safe face [`StageKind`] that
//! the engine and the [`Registry`](crate::Registry) hold, and what one worker's [`Stage`] sees
//! of an item ([`StageInput`]).
//!
//! A kind declares its parameters as a typed struct (`#[serde(default, deny_unknown_fields)]`
//! with a `Default`): the pipeline's `params:` are parsed into it and checked once, when the
//! pipeline is validated, and its canonical JSON (every default filled in) is what job ids and
//! cache keys hash. It declares its input and output [`Port`]s, which the pipeline validator
//! wires and type-checks before anything runs. A stage knows nothing of queues, caches or
//! retries: it maps an item and the values of its input ports to new [`Artifacts`].

use crate::artifacts::Artifacts;
use crate::item::Item;
use crate::port::{Port, GT_PREFIX};
use serde::de::DeserializeOwned;
use serde::Serialize;
use std::sync::Arc;

/// What a kind is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// Reads the source item; runs implicitly as stage `input` (the source picks which kind).
    Ingest,
    /// An inference stage: may not read ground truth.
    Transform,
    /// Compares results with ground truth: the only role that may declare `gt.*` inputs.
    Evaluation,
}

/// Why a stage failed on an item.
#[derive(Debug, thiserror::Error)]
pub enum StageError {
    /// The input itself is bad (truncated, not 2:1, ...): retrying cannot help.
    #[error("bad input: {0}")]
    BadInput(String),
    /// A required artifact was not produced upstream.
    #[error("needs `{name}`, which its inputs ({from}) did not produce")]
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

/// `StageError::Failed` from any error: the one helper every kind uses with `map_err`.
pub fn failed(e: impl std::fmt::Display) -> StageError {
    StageError::Failed(e.to_string())
}

/// The value of one wired input port.
#[derive(Clone, Debug)]
pub struct Wired {
    /// The consuming stage's port.
    pub port: String,
    /// The stage that feeds it.
    pub from_stage: String,
    /// That stage's artifacts.
    pub artifacts: Arc<Artifacts>,
    /// The artifact of its output port (`@NAME`).
    pub artifact: String,
}

/// What a stage sees of one item.
pub struct StageInput<'a> {
    pub item: &'a Item,
    /// The input file's bytes, for the ingest stage of file sources (already read to hash
    /// them); `None` otherwise, or on a retry (the stage then reads the file itself).
    pub content: Option<&'a [u8]>,
    /// The wired input ports.
    pub ports: &'a [Wired],
}

impl StageInput<'_> {
    /// The value of input port `port` (`"semantic"`).
    pub fn get(&self, port: &str) -> Result<&[u8], StageError> {
        let name = port;
        let missing = |from: String| StageError::MissingInput {
            name: name.to_string(),
            from,
        };
        let w = self
            .ports
            .iter()
            .find(|w| w.port == name)
            .ok_or_else(|| missing("no stage is wired to this port".into()))?;
        w.artifacts
            .get(&w.artifact)
            .ok_or_else(|| missing(format!("stage `{}`", w.from_stage)))
    }

    /// Whether input port `port` has a value.
    pub fn has(&self, port: &str) -> bool {
        self.get(port).is_ok()
    }
}

/// One worker's instance of a stage.
pub trait Stage: Send {
    fn process(&mut self, input: &StageInput<'_>) -> Result<Artifacts, StageError>;
}

/// A stage kind, written once with its algorithm in its `stages/` crate.
pub trait Kind: Send + Sync + 'static {
    /// The typed parameters (`#[serde(deny_unknown_fields)]`; `#[serde(default)]` with a
    /// `Default` where every parameter has one, `null` parameters parse as `{}`).
    type Params: Serialize + DeserializeOwned + Send + Sync + 'static;

    /// The name a pipeline's `kind:` uses.
    fn name(&self) -> &'static str;
    /// Bumped when the kind's output for the same inputs and parameters changes.
    fn version(&self) -> u32;
    fn description(&self) -> &'static str;
    fn role(&self) -> Role {
        Role::Transform
    }
    /// The ports it reads.
    fn inputs(&self) -> Vec<Port>;
    /// The ports it provides (each as the artifact `@NAME`).
    fn outputs(&self) -> Vec<Port>;
    /// Checks values beyond their types (ranges, file names).
    fn check(&self, _params: &Self::Params) -> Result<(), String> {
        Ok(())
    }
    /// Names of the parameters that are paths the stage reads (model weights, texture
    /// folders): the pool confines them like source paths.
    fn path_params(&self) -> &'static [&'static str] {
        &[]
    }
    /// Hash of the model weights the stage loads, if any (part of the cache key).
    fn model_hash(&self, _params: &Self::Params) -> Result<Option<String>, StageError> {
        Ok(None)
    }
    /// Makes one worker's stage (loads models).
    fn instantiate(&self, params: &Self::Params) -> Result<Box<dyn Stage>, StageError>;
}

/// The object-safe face of a [`Kind`]: parameters as canonical JSON.
pub trait StageKind: Send + Sync {
    fn name(&self) -> &'static str;
    fn version(&self) -> u32;
    fn description(&self) -> &'static str;
    fn role(&self) -> Role;
    fn inputs(&self) -> Vec<Port>;
    fn outputs(&self) -> Vec<Port>;
    /// Parses `params` (`null` = all defaults) into the typed struct, checks it, and returns
    /// its canonical form.
    fn canonical_params(&self, params: &serde_json::Value) -> Result<serde_json::Value, String>;
    fn path_params(&self) -> &'static [&'static str];
    /// From canonical parameters.
    fn model_hash(&self, canonical: &serde_json::Value) -> Result<Option<String>, StageError>;
    /// From canonical parameters.
    fn instantiate(&self, canonical: &serde_json::Value) -> Result<Box<dyn Stage>, StageError>;
}

fn parse<P: DeserializeOwned>(params: &serde_json::Value) -> Result<P, String> {
    let v = if params.is_null() {
        serde_json::json!({})
    } else {
        params.clone()
    };
    serde_json::from_value(v).map_err(|e| e.to_string())
}

impl<K: Kind> StageKind for K {
    fn name(&self) -> &'static str {
        Kind::name(self)
    }
    fn version(&self) -> u32 {
        Kind::version(self)
    }
    fn description(&self) -> &'static str {
        Kind::description(self)
    }
    fn role(&self) -> Role {
        Kind::role(self)
    }
    fn inputs(&self) -> Vec<Port> {
        Kind::inputs(self)
    }
    fn outputs(&self) -> Vec<Port> {
        Kind::outputs(self)
    }
    fn canonical_params(&self, params: &serde_json::Value) -> Result<serde_json::Value, String> {
        let p: K::Params = parse(params)?;
        self.check(&p)?;
        serde_json::to_value(&p).map_err(|e| e.to_string())
    }
    fn path_params(&self) -> &'static [&'static str] {
        Kind::path_params(self)
    }
    fn model_hash(&self, canonical: &serde_json::Value) -> Result<Option<String>, StageError> {
        let p: K::Params = parse(canonical).map_err(StageError::Failed)?;
        Kind::model_hash(self, &p)
    }
    fn instantiate(&self, canonical: &serde_json::Value) -> Result<Box<dyn Stage>, StageError> {
        let p: K::Params = parse(canonical).map_err(StageError::Failed)?;
        Kind::instantiate(self, &p)
    }
}

/// Checks a kind's declarations: unique port names, and ground-truth inputs only for
/// evaluation kinds.
pub fn check_declaration(kind: &dyn StageKind) -> Result<(), String> {
    let mut seen = std::collections::BTreeSet::new();
    for p in kind.inputs() {
        if !seen.insert(p.name) {
            return Err(format!("input port `{}` declared twice", p.name));
        }
        if p.is_ground_truth() && kind.role() != Role::Evaluation {
            return Err(format!(
                "input port `{}` reads ground truth (`{GT_PREFIX}*`), which only evaluation kinds may do",
                p.name
            ));
        }
    }
    let mut seen = std::collections::BTreeSet::new();
    for p in kind.outputs() {
        if !seen.insert(p.name) {
            return Err(format!("output port `{}` declared twice", p.name));
        }
        if p.is_ground_truth() && kind.role() != Role::Ingest {
            return Err(format!(
                "output port `{}`: only the synthetic source's ingest kind provides ground truth",
                p.name
            ));
        }
    }
    Ok(())
}
