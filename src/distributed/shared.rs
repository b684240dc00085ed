//! The shared artifact folder of a NATS pool: one file per cache key,
//! `DIR/KK/KEY` (`KK` the key's first two hex digits), holding the stage's artifacts as one
//! verified record ([`crate::store::encode_artifacts`]). Writes go to a temporary name, are
//! fsynced and renamed, then the folder is fsynced: once [`SharedArtifacts::put`] returns,
//! the artifact is durable and a worker may ack its message. A truncated or corrupt file
//! reads as missing (and is removed) so the stage is recomputed, never served.

use crate::artifacts::Artifacts;
use crate::store::{decode_artifacts, encode_artifacts, hex};
use std::io::Write;
use std::path::{Path, PathBuf};

/// A content-addressed artifact folder on storage every worker mounts.
#[derive(Clone, Debug)]
pub struct SharedArtifacts {
    dir: PathBuf,
}

impl SharedArtifacts {
    pub fn new(dir: &Path) -> SharedArtifacts {
        SharedArtifacts {
            dir: dir.to_path_buf(),
        }
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    fn path(&self, key: &[u8; 32]) -> PathBuf {
        let h = hex(key);
        self.dir.join(&h[..2]).join(h)
    }

    /// The artifacts stored under a cache key, if present and intact.
    pub fn get(&self, key: &[u8; 32]) -> Option<Artifacts> {
        let path = self.path(key);
        let bytes = std::fs::read(&path).ok()?;
        match decode_artifacts(&bytes) {
            Some(a) => Some(a),
            None => {
                tracing::warn!(path = %path.display(), "corrupt shared artifact; recomputing");
                let _ = std::fs::remove_file(&path);
                None
            }
        }
    }

    /// Stores artifacts durably under their cache key (a no-op when already there).
    pub fn put(&self, key: &[u8; 32], a: &Artifacts) -> std::io::Result<()> {
        let path = self.path(key);
        let bytes = encode_artifacts(a);
        if std::fs::metadata(&path).is_ok_and(|m| m.len() == bytes.len() as u64) {
            return Ok(());
        }
        let dir = path.parent().unwrap_or(&self.dir).to_path_buf();
        std::fs::create_dir_all(&dir)?;
        let tmp = dir.join(format!(
            ".{}.{}.{}.tmp",
            hex(key),
            std::process::id(),
            rand::random::<u32>()
        ));
        {
            let mut f = std::fs::File::create(&tmp)?;
            f.write_all(&bytes)?;
            f.sync_all()?;
        }
        std::fs::rename(&tmp, &path)?;
        std::fs::File::open(&dir)?.sync_all()?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_corruption_reads_as_missing() {
        let dir = std::env::temp_dir().join(format!("pd-shared-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let s = SharedArtifacts::new(&dir);
        let a = Artifacts::new()
            .with("x.png", vec![1, 2, 3])
            .with("@big", vec![7; 100_000]);
        let key = [9u8; 32];
        assert!(s.get(&key).is_none());
        s.put(&key, &a).expect("put");
        assert_eq!(s.get(&key), Some(a.clone()));
        // Flip one byte of the stored record: it must not be served.
        let p = s.path(&key);
        let mut bytes = std::fs::read(&p).expect("read");
        let n = bytes.len();
        bytes[n - 10] ^= 0xff;
        std::fs::write(&p, &bytes).expect("write");
        assert!(s.get(&key).is_none());
        assert!(!p.exists(), "a corrupt record is removed");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
