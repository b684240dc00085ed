//! Sources: where a job's items come from, streamed one at a time (a million-line manifest
//! is never held in memory). Every item's id must be a plain name (it names the item's
//! output folder), and a pool job's input files must lie under its data roots.

use crate::confine::{check_under_roots, plain_name};
use crate::pipeline::SourceSpec;
use crate::registry::{Item, Locator};
use std::io::BufRead;
use std::path::{Path, PathBuf};

/// File extensions a directory or glob source picks up.
pub const IMAGE_EXTENSIONS: &[&str] = &["jpg", "jpeg", "png", "exr", "hdr"];

#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    #[error("source {path}: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("source {path}: {reason}")]
    Invalid { path: String, reason: String },
}

impl SourceError {
    /// The source entry concerned (a path, `manifest:line`, or an item id).
    pub fn entry(&self) -> &str {
        match self {
            SourceError::Io { path, .. } | SourceError::Invalid { path, .. } => path,
        }
    }
}

impl SourceSpec {
    /// The ingest kind that reads this source's items into the pipeline, as stage `input`.
    pub fn ingest_kind(&self) -> &'static str {
        match self {
            SourceSpec::Synth(_) => "synth",
            SourceSpec::Dir(_) | SourceSpec::Glob(_) | SourceSpec::Manifest(_) => "decode",
        }
    }
}

/// Compiles the file-name pattern of a glob source (`*`, `?`, `[abc]`, `{a,b}`; `*` does not
/// cross `/`), with the maintained `globset` crate.
pub fn file_pattern(pattern: &str) -> Result<globset::GlobMatcher, String> {
    globset::GlobBuilder::new(pattern)
        .literal_separator(true)
        .build()
        .map(|g| g.compile_matcher())
        .map_err(|e| format!("bad glob pattern `{pattern}`: {e}"))
}

/// The id of synthetic scene `index` of `seed` (also its output folder name).
pub fn synth_id(seed: u64, index: u64) -> String {
    pano_synth::scene_id(seed, index)
}

/// A manifest line that is not a file path but a synthetic-scene id `synth/SEED/INDEX`.
fn parse_synth_ref(s: &str) -> Option<(u64, u64)> {
    let rest = s.strip_prefix("synth/")?;
    let (a, b) = rest.split_once('/')?;
    Some((a.parse().ok()?, b.parse().ok()?))
}

fn stem(p: &Path) -> String {
    p.file_stem()
        .map(|s| s.to_string_lossy().to_string())
        .unwrap_or_else(|| p.display().to_string())
}

fn is_image(p: &Path) -> bool {
    p.extension()
        .map(|e| e.to_string_lossy().to_lowercase())
        .is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.as_str()))
}

/// The items of a source, or per-entry errors.
pub type Items = Box<dyn Iterator<Item = Result<Item, SourceError>> + Send>;

/// Opens a source as an iterator of items (or per-entry errors: unusable manifest lines,
/// ids that cannot name a folder, files outside `input_roots` when it is not empty).
pub fn open(spec: &SourceSpec, input_roots: &[PathBuf]) -> Result<Items, SourceError> {
    let roots = input_roots.to_vec();
    Ok(Box::new(
        open_unchecked(spec)?.map(move |r| r.and_then(|item| check_item(item, &roots))),
    ))
}

/// Refuses an item whose id cannot name an output folder, or whose file lies outside
/// `roots` (when not empty); a file's path is replaced by its resolved form.
fn check_item(item: Item, roots: &[PathBuf]) -> Result<Item, SourceError> {
    plain_name(&item.id).map_err(|reason| SourceError::Invalid {
        path: item.id.clone(),
        reason,
    })?;
    match &item.locator {
        Locator::File(p) if !roots.is_empty() => {
            let resolved = check_under_roots(p, roots).map_err(|e| SourceError::Invalid {
                path: p.display().to_string(),
                reason: e.reason,
            })?;
            Ok(Item {
                locator: Locator::File(resolved),
                ..item
            })
        }
        _ => Ok(item),
    }
}

fn open_unchecked(spec: &SourceSpec) -> Result<Items, SourceError> {
    match spec {
        SourceSpec::Synth(s) => {
            let (seed, first, count) = (s.seed, s.first, s.count);
            Ok(Box::new((first..first + count).map(move |index| {
                Ok(Item {
                    id: synth_id(seed, index),
                    locator: Locator::Synth { seed, index },
                })
            })))
        }
        SourceSpec::Dir(dir) => {
            let files = list_dir(dir, |_| true)?;
            Ok(Box::new(files.into_iter().map(|p| Ok(file_item(p)))))
        }
        SourceSpec::Glob(pattern) => {
            let dir = pattern
                .parent()
                .map(Path::to_path_buf)
                .unwrap_or_else(|| PathBuf::from("."));
            let pat = pattern
                .file_name()
                .map(|s| s.to_string_lossy().to_string())
                .unwrap_or_default();
            let matcher = file_pattern(&pat).map_err(|reason| SourceError::Invalid {
                path: pattern.display().to_string(),
                reason,
            })?;
            let files = list_dir(&dir, |name| matcher.is_match(name))?;
            Ok(Box::new(files.into_iter().map(|p| Ok(file_item(p)))))
        }
        SourceSpec::Manifest(path) => {
            let f = std::fs::File::open(path).map_err(|source| SourceError::Io {
                path: path.display().to_string(),
                source,
            })?;
            let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
            let mpath = path.display().to_string();
            let reader = std::io::BufReader::new(f);
            Ok(Box::new(reader.lines().enumerate().filter_map(
                move |(n, line)| {
                    let line = match line {
                        Ok(l) => l,
                        Err(source) => {
                            return Some(Err(SourceError::Io {
                                path: format!("{mpath}:{}", n + 1),
                                source,
                            }))
                        }
                    };
                    let t = line.trim();
                    if t.is_empty() || t.starts_with('#') {
                        return None;
                    }
                    if let Some((seed, index)) = parse_synth_ref(t) {
                        return Some(Ok(Item {
                            id: synth_id(seed, index),
                            locator: Locator::Synth { seed, index },
                        }));
                    }
                    let p = PathBuf::from(t);
                    if is_image(&p) {
                        let p = if p.is_absolute() { p } else { base.join(p) };
                        Some(Ok(file_item(p)))
                    } else {
                        Some(Ok(Item {
                            id: t.to_string(),
                            locator: Locator::Id(t.to_string()),
                        }))
                    }
                },
            )))
        }
    }
}

fn file_item(p: PathBuf) -> Item {
    Item {
        id: stem(&p),
        locator: Locator::File(p),
    }
}

fn list_dir(dir: &Path, keep: impl Fn(&str) -> bool) -> Result<Vec<PathBuf>, SourceError> {
    let rd = std::fs::read_dir(dir).map_err(|source| SourceError::Io {
        path: dir.display().to_string(),
        source,
    })?;
    let mut files: Vec<PathBuf> = rd
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.is_file() && is_image(p))
        .filter(|p| p.file_name().is_some_and(|n| keep(&n.to_string_lossy())))
        .collect();
    files.sort();
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn glob() {
        let m = |p: &str, n: &str| file_pattern(p).expect("pattern").is_match(n);
        assert!(m("*.jpg", "a.jpg"));
        assert!(m("room_??.png", "room_01.png"));
        assert!(m("room_{a,b}.png", "room_b.png"));
        assert!(!m("*.jpg", "a.png"));
        assert!(file_pattern("room_[.png").is_err());
    }
}
