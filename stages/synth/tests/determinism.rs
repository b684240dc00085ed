//! Determinism: the files of a scene hash the same when rendered twice, alone or in a
//! batch, and on thread pools of different sizes; another seed or index gives other files.

mod common;

use common::*;
use pano_synth::{scene_id, with_threads, Scene, Synth};
use sha2::{Digest, Sha256};
use std::sync::Mutex;

/// SHA-256 over the names, lengths and bytes of every file of a scene.
fn files_digest(scene: &Scene) -> String {
    let mut h = Sha256::new();
    for (name, bytes) in scene.encode_files().expect("encode") {
        h.update(name.as_bytes());
        h.update((bytes.len() as u64).to_le_bytes());
        h.update(&bytes);
    }
    format!("{:x}", h.finalize())
}

fn digest(s: &Synth, seed: u64, index: u64) -> String {
    files_digest(&s.render(seed, index).expect("render"))
}

#[test]
fn same_seed_same_bytes_whatever_the_threads_or_batch() {
    let s = synth(small_config());
    let (one, n1) = with_threads(1, || digest(&s, 3, 5)).expect("pool");
    let (three, n3) = with_threads(3, || digest(&s, 3, 5)).expect("pool");
    assert_eq!((n1, n3), (1, 3));
    assert_eq!(one, three, "1 thread vs 3 threads");
    assert_eq!(one, digest(&s, 3, 5), "second render");
    // Scene 5 rendered inside a batch of scenes 4..6 gives the same files.
    let batch = Mutex::new(Vec::new());
    s.render_many(3, &[4, 5, 6], |k, r| {
        let scene = r.expect("render");
        if k == 5 {
            batch.lock().expect("lock").push(files_digest(&scene));
        }
    });
    assert_eq!(batch.into_inner().expect("lock"), vec![one.clone()]);
    assert_ne!(one, digest(&s, 3, 6), "another index");
    assert_ne!(one, digest(&s, 4, 5), "another seed");
    assert_eq!(scene_id(3, 5), "synth_s3_000005");
}

/// SHA-256 of every file of scene (1, 0) at 32x64 with the test configuration, as rendered
/// on the development machine. The renderer uses only portable arithmetic (libm, integer
/// hashes, SIMD-free JPEG decoding), so every machine must reproduce it. An intentional
/// change to the renderer changes it: print the new value with
/// `cargo test -p pano-synth --release --test determinism -- --nocapture` and update it.
// Session 14: `scene.json` gained `hall` (the images are unchanged).
const GOLDEN_1_0_32X64: &str = "93a1b605231dd41f2a7d6ae7c8dcef496168390aa75621c499c028770b3b8cc5";

#[test]
fn files_match_the_golden_hash_of_the_development_machine() {
    let mut cfg = small_config();
    cfg.height = 32;
    cfg.width = 64;
    let d = digest(&synth(cfg), 1, 0);
    eprintln!("scene (1, 0) at 32x64: {d}");
    assert_eq!(
        d, GOLDEN_1_0_32X64,
        "the files of scene (1, 0) changed (see the comment above)"
    );
}
