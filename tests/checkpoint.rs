//! The committer buffers ledger changes of unfinished items, but only for a bounded time: a
//! long stage's `running` entry (and the finished stages before it) reach sled while the
//! stage is still computing, and the finished item's ledger is complete.

mod common;

use panodecomp::artifacts::Artifacts;
use panodecomp::pipeline::QueueConfig;
use panodecomp::registry::{StageError, StageInput};
use panodecomp::runtime::{self, fair::FairShare, progress::JobProgress, RunOptions};
use panodecomp::store::{StageState, Store};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

fn fast(input: &StageInput<'_>) -> Result<Artifacts, StageError> {
    Ok(Artifacts::new().with("@id", input.item.id.as_bytes().to_vec()))
}

fn slow(input: &StageInput<'_>) -> Result<Artifacts, StageError> {
    std::thread::sleep(Duration::from_secs(2));
    fast(input)
}

#[test]
fn a_long_stage_is_recorded_running_while_it_computes() {
    let d = std::env::temp_dir().join(format!("pd-ckpt-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("dir");
    let manifest = d.join("m.txt");
    std::fs::write(&manifest, "only-item\n").expect("manifest");
    let reg = common::registry(&[
        ("fast", true, fast, &[], &["id"]),
        ("slow", false, slow, &[], &["id"]),
    ]);
    let queue = QueueConfig {
        capacity: 4,
        max_mib: 4,
    };
    let p = common::manifest_pipeline(
        "ckpt",
        &manifest,
        &d.join("out"),
        queue,
        &[("input", "fast", &[]), ("slow", "slow", &[])],
    );
    let store = Store::open(&d.join("state")).expect("store");
    let opts = RunOptions {
        job_id: "ckpt".into(),
        stop: Arc::new(AtomicBool::new(false)),
        share: FairShare::new(2),
        progress: JobProgress::new(),
    };
    let runner = {
        let store = store.clone();
        std::thread::spawn(move || runtime::run_job(&store, &reg, &p, &opts))
    };
    // Well within the slow stage's 2 s and well past the committer's checkpoint.
    let t0 = Instant::now();
    let mut seen = None;
    while t0.elapsed() < Duration::from_millis(1500) {
        let l = store.load_ledger("ckpt", "only-item").expect("ledger");
        if l.stages.get("slow").map(|e| e.state) == Some(StageState::Running) {
            seen = Some(l);
            break;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let during = seen.expect("the running entry of the slow stage reached the ledger within 1.5 s");
    assert_eq!(during.stages["input"].state, StageState::Done);
    assert_eq!(during.stages["slow"].attempts, 1);
    assert!(during.record.is_none(), "not finished yet");

    let s = runner.join().expect("runner").expect("run");
    assert_eq!(s.done, 1);
    let after = store.load_ledger("ckpt", "only-item").expect("ledger");
    assert_eq!(after.stages["slow"].state, StageState::Done);
    assert!(after.stages["slow"].duration_ms >= 2000.0);
    assert!(after.record.as_ref().is_some_and(|r| r.done));
    let _ = std::fs::remove_dir_all(&d);
}
