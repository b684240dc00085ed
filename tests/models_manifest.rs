//! `models/manifest.json` is the record of every committed network: each entry names a
//! weights file that is in `models/` with the sha256 it records, and every committed
//! `models/*.safetensors` (and `models/*.ensemble.json`, an ensemble of them) has an
//! entry. A manifest that outlives its weights (or weights
//! retrained without their entry) would give a figure or a command for a file that is not
//! the one shipped.

use pano_learn::effects_model::ENSEMBLE_SUFFIX;
use pano_learn::manifest;
use pano_learn::net::sha256_file;
use std::collections::BTreeSet;
use std::path::Path;

#[test]
fn every_entry_matches_a_committed_file_and_every_file_has_an_entry() {
    let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
    let m = manifest::read(&models.join("manifest.json")).expect("models/manifest.json");
    let mut named = BTreeSet::new();
    let mut problems = Vec::new();
    for (name, entry) in &m {
        let Some(file) = entry.get("file").and_then(|f| f.as_str()) else {
            problems.push(format!("{name}: no \"file\""));
            continue;
        };
        let path = models.join(file);
        let Some(sha) = entry.get("sha256").and_then(|s| s.as_str()) else {
            problems.push(format!("{name}: no \"sha256\""));
            continue;
        };
        if !path.is_file() {
            problems.push(format!("{name}: {file} is not in models/"));
            continue;
        }
        let actual = sha256_file(&path).expect("hashing a committed model");
        if actual != sha {
            problems.push(format!(
                "{name}: {file} has sha256 {actual}, the entry {sha}"
            ));
        }
        named.insert(file.to_string());
        // An ensemble's entry records its members' shas: they must be those committed.
        if let Some(members) = entry.get("members").and_then(|m| m.as_object()) {
            for (member, sha) in members {
                let recorded = m
                    .get(member)
                    .and_then(|e| e.get("sha256"))
                    .and_then(|s| s.as_str());
                if recorded != sha.as_str() {
                    problems.push(format!(
                        "{name}: member {member} has sha {sha}, its own entry {recorded:?}"
                    ));
                }
            }
        }
    }
    for e in std::fs::read_dir(&models).expect("models/") {
        let f = e
            .expect("models/ entry")
            .file_name()
            .to_string_lossy()
            .to_string();
        if (f.ends_with(".safetensors") || f.ends_with(ENSEMBLE_SUFFIX)) && !named.contains(&f) {
            problems.push(format!("{f} has no entry in models/manifest.json"));
        }
    }
    assert!(problems.is_empty(), "models/manifest.json: {problems:#?}");
}
