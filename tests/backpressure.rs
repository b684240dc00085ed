//! Bounded memory with a slow stage: queues bound bytes as well as items, so a fast stage
//! producing large artifacts is held back by a slow consumer instead of filling memory.

mod common;

use panodecomp::artifacts::Artifacts;
use panodecomp::pipeline::QueueConfig;
use panodecomp::registry::{StageError, StageInput};
use panodecomp::runtime::{self, fair::FairShare, progress::JobProgress, RunOptions};
use panodecomp::store::Store;
use std::io::Write;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// 1 MiB per item, distinct per item.
fn big(input: &StageInput<'_>) -> Result<Artifacts, StageError> {
    let mut v = vec![0u8; 1 << 20];
    v[..input.item.id.len()].copy_from_slice(input.item.id.as_bytes());
    Ok(Artifacts::new().with("@big", v))
}

fn slow(input: &StageInput<'_>) -> Result<Artifacts, StageError> {
    std::thread::sleep(Duration::from_millis(25));
    Ok(Artifacts::new().with("@n", input.get("big")?.len().to_le_bytes().to_vec()))
}

#[test]
fn a_slow_stage_back_pressures_its_upstream_within_the_byte_bound() {
    let d = common::tmpdir("backpressure");
    let manifest = d.join("m.txt");
    let mut f = std::fs::File::create(&manifest).expect("manifest");
    for k in 0..60 {
        writeln!(f, "item{k}").expect("w");
    }
    drop(f);
    let reg = common::registry(&[
        ("big", true, big, &[], &["big"]),
        ("slow", false, slow, &["big"], &["n"]),
    ]);
    // 64 items would fit the item bound; the 4 MiB byte bound must hold it to 4.
    let queue = QueueConfig {
        capacity: 64,
        max_mib: 4,
    };
    let p = common::manifest_pipeline(
        "bp",
        &manifest,
        &d.join("out"),
        queue,
        &[("input", "big", &[]), ("slow", "slow", &[("big", "input")])],
    );
    let store = Store::open(&d.join("state")).expect("store");
    let progress = JobProgress::new();
    let done = Arc::new(AtomicBool::new(false));
    let sampler = {
        let (progress, done) = (progress.clone(), done.clone());
        std::thread::spawn(move || {
            let mut max_q = 0;
            while !done.load(Ordering::Relaxed) {
                for s in progress.snapshot().stages {
                    if s.stage == "slow" {
                        max_q = max_q.max(s.queued);
                    }
                }
                std::thread::sleep(Duration::from_millis(2));
            }
            max_q
        })
    };
    let opts = RunOptions {
        job_id: "bp".into(),
        stop: Arc::new(AtomicBool::new(false)),
        share: FairShare::new(2),
        progress: progress.clone(),
    };
    let s = runtime::run_job(&store, &reg, &p, &opts).expect("run");
    done.store(true, Ordering::Relaxed);
    let max_q = sampler.join().expect("sampler");
    assert_eq!(s.done, 60);
    // One counted message may be between the counter and the queue.
    assert!(
        max_q <= 5,
        "the slow stage's queue held {max_q} MiB-sized items with a 4 MiB bound"
    );
    let snap = progress.snapshot();
    let bp = snap
        .stages
        .iter()
        .find(|s| s.stage == "input")
        .map(|s| s.backpressure_ms)
        .unwrap_or(0.0);
    assert!(
        bp > 100.0,
        "the fast stage was held back (back-pressure {bp} ms)"
    );
}
