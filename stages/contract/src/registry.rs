//! The [`Registry`]: the kinds a pipeline can name, each checked when registered.

use crate::kind::{check_declaration, Role, StageKind};
use std::collections::BTreeMap;
use std::sync::Arc;

/// A kind whose declaration breaks the contract.
#[derive(Debug, thiserror::Error)]
#[error("stage kind `{kind}`: {reason}")]
pub struct RegisterError {
    pub kind: String,
    pub reason: String,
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

    /// Adds a kind after checking its declaration (a non-evaluation kind reading
    /// ground truth is refused here, before any pipeline can use it).
    pub fn register(&mut self, kind: impl StageKind + 'static) -> Result<(), RegisterError> {
        check_declaration(&kind).map_err(|reason| RegisterError {
            kind: kind.name().to_string(),
            reason,
        })?;
        if self.kinds.contains_key(kind.name()) {
            return Err(RegisterError {
                kind: kind.name().to_string(),
                reason: "registered twice".into(),
            });
        }
        self.kinds.insert(kind.name(), Arc::new(kind));
        Ok(())
    }

    pub fn get(&self, name: &str) -> Option<Arc<dyn StageKind>> {
        self.kinds.get(name).cloned()
    }

    /// Names of the kinds a pipeline's `stages:` may use.
    pub fn pipeline_kinds(&self) -> Vec<&'static str> {
        self.kinds
            .values()
            .filter(|k| k.role() != Role::Ingest)
            .map(|k| k.name())
            .collect()
    }

    /// Every kind, by name.
    pub fn all(&self) -> impl Iterator<Item = &Arc<dyn StageKind>> {
        self.kinds.values()
    }
}
