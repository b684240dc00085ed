//! Path confinement, the data-root policy of pool jobs: a path is allowed when, resolved
//! (symlinks of its existing part included), it lies under one of a set of folders; item
//! ids, which name output folders, must be plain names.

use std::path::{Component, Path, PathBuf};

/// A path outside the allowed folders, or not usable as given.
#[derive(Debug, thiserror::Error)]
#[error("path `{path}` is not allowed: {reason}")]
pub struct PathNotAllowed {
    pub path: String,
    pub reason: String,
}

/// Resolves `path` and checks that it lies under one of `roots`, which must be canonical
/// (the pool canonicalises them once at start; this runs for every input file).
/// Rejects `..` components, and resolves symlinks of the part that exists, so a link
/// pointing outside the roots is refused too.
pub fn check_under_roots(path: &Path, roots: &[PathBuf]) -> Result<PathBuf, PathNotAllowed> {
    let deny = |reason: &str| PathNotAllowed {
        path: path.display().to_string(),
        reason: reason.to_string(),
    };
    if path.components().any(|c| matches!(c, Component::ParentDir)) {
        return Err(deny("`..` is not allowed in submitted paths"));
    }
    if !path.is_absolute() {
        return Err(deny(
            "not absolute (relative paths are resolved against the first data root)",
        ));
    }
    // Canonicalise the deepest existing ancestor, then append the rest.
    let mut existing = path.to_path_buf();
    let mut rest = Vec::new();
    while !existing.exists() {
        match (existing.file_name(), existing.parent()) {
            (Some(n), Some(p)) => {
                rest.push(n.to_os_string());
                existing = p.to_path_buf();
            }
            _ => return Err(deny("no existing ancestor")),
        }
    }
    let mut resolved = existing.canonicalize().map_err(|e| deny(&e.to_string()))?;
    for n in rest.into_iter().rev() {
        resolved.push(n);
    }
    if roots.iter().any(|r| resolved.starts_with(r)) {
        return Ok(resolved);
    }
    Err(deny(&format!(
        "outside the pool's data roots ({})",
        roots
            .iter()
            .map(|r| r.display().to_string())
            .collect::<Vec<_>>()
            .join(", ")
    )))
}

/// Checks that an item id can name an output folder: one plain path component.
pub fn plain_name(id: &str) -> Result<(), String> {
    let bad = id.is_empty()
        || id == "."
        || id == ".."
        || id.contains(['/', '\\', '\0'])
        || id.len() > 255;
    if bad {
        Err(format!(
            "item id `{id}` cannot name an output folder (one plain name of at most 255 bytes, without `/` or `\\`)"
        ))
    } else {
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_that_would_leave_the_output_folder_are_refused() {
        for bad in ["", ".", "..", "../x", "a/b", "a\\b", "/etc"] {
            assert!(plain_name(bad).is_err(), "{bad}");
        }
        for good in ["pano_001", "synth-1-2", "a..b", ".hidden"] {
            assert!(plain_name(good).is_ok(), "{good}");
        }
    }
}
