//! The engine end to end through the CLI: cache hits on rerun, partial rerun on a parameter
//! change, bad inputs recorded with reasons while the rest completes, corrupt cache entries
//! recomputed, and exit codes.

mod common;
use common::*;
use std::process::Command;

struct Run {
    code: Option<i32>,
    stderr: String,
}

fn run(pipeline: &std::path::Path, state: &std::path::Path) -> Run {
    let out = Command::new(bin())
        .arg("run")
        .arg(pipeline)
        .arg("--state")
        .arg(state)
        .output()
        .expect("run");
    Run {
        code: out.status.code(),
        stderr: String::from_utf8_lossy(&out.stderr).to_string(),
    }
}

/// `panodecomp status --json` of the state (a job's when `job` is given).
fn status_json(state: &std::path::Path, job: Option<&str>) -> serde_json::Value {
    let out = Command::new(bin())
        .args(["status", "--json", "--state"])
        .arg(state)
        .args(job)
        .output()
        .expect("status");
    serde_json::from_slice(&out.stdout).expect("status json")
}

/// (done, already done, failed, cached, computed) from the run's summary line.
fn counts(r: &Run) -> (u64, u64, u64, u64, u64) {
    let line = r
        .stderr
        .lines()
        .find(|l| l.starts_with("job "))
        .unwrap_or_else(|| panic!("no summary in {}", r.stderr));
    let nums: Vec<u64> = line
        .split(|c: char| !c.is_ascii_digit() && c != '.')
        .filter(|s| !s.is_empty() && !s.contains('.'))
        .filter_map(|s| s.parse().ok())
        .collect();
    // The job id carries a hex hash; the counts are the last six numbers before the time.
    let n = nums.len();
    (
        nums[n - 5],
        nums[n - 4],
        nums[n - 3],
        nums[n - 2],
        nums[n - 1],
    )
}

#[test]
fn rerun_recomputes_nothing_and_a_parameter_change_reruns_exactly_that_stage() {
    let d = tmpdir("rerun");
    write_panoramas(&d.join("in"), 6, 32);
    let p = d.join("p.yaml");
    write_pipeline(&p, &d.join("in"), &d.join("out"), 64, 1);
    let state = d.join("state");
    let r1 = run(&p, &state);
    assert_eq!(r1.code, Some(0), "{}", r1.stderr);
    assert_eq!(counts(&r1), (6, 0, 0, 0, 18), "{}", r1.stderr);
    let outputs = tree(&d.join("out"));
    assert_eq!(
        outputs.len(),
        6 * 3,
        "rgb.png, preview.jpg and overlay.jpg per item"
    );
    let r2 = run(&p, &state);
    assert_eq!(r2.code, Some(0));
    assert_eq!(
        counts(&r2),
        (0, 6, 0, 0, 0),
        "second run touches nothing: {}",
        r2.stderr
    );
    // Change only the preview width: input and overlay come from the cache.
    write_pipeline(&p, &d.join("in"), &d.join("out"), 128, 1);
    let r3 = run(&p, &state);
    assert_eq!(r3.code, Some(0));
    assert_eq!(counts(&r3), (6, 0, 0, 12, 6), "{}", r3.stderr);
    assert_eq!(tree(&d.join("out")).len(), outputs.len());
}

#[test]
fn bad_inputs_are_recorded_with_reasons_and_everything_else_completes() {
    let d = tmpdir("bad");
    write_panoramas(&d.join("in"), 3, 32);
    write_bad_inputs(&d.join("in"));
    let p = d.join("p.yaml");
    write_pipeline(&p, &d.join("in"), &d.join("out"), 64, 2);
    let state = d.join("state");
    let r = run(&p, &state);
    assert_eq!(
        r.code,
        Some(3),
        "exit code 3 = completed with failed items: {}",
        r.stderr
    );
    assert!(
        r.stderr.contains("completed with 5 failed items"),
        "{}",
        r.stderr
    );
    // The warnings logged on stderr (not a terminal here) carry no colour escapes.
    assert!(r.stderr.contains("WARN"), "{}", r.stderr);
    assert!(
        !r.stderr.contains('\u{1b}'),
        "ANSI escapes in a log that is not a terminal"
    );
    for (item, reason) in [
        ("bad_truncated", "truncated JPEG"),
        ("bad_zero", "empty (zero bytes)"),
        ("bad_text", "looks like text"),
        ("bad_square", "not 2:1"),
        ("bad_nan", "non-finite"),
    ] {
        let line = r
            .stderr
            .lines()
            .find(|l| l.starts_with(&format!("failed: {item}:")))
            .unwrap_or_else(|| panic!("{item} not reported: {}", r.stderr));
        assert!(line.contains(reason), "{item}: {line}");
    }
    for k in 0..3 {
        assert!(d.join(format!("out/pano_{k:03}/preview.jpg")).is_file());
    }
    // `status JOB` lists the dead letters.
    let v = status_json(&state, None);
    let id = v[0]["id"].as_str().expect("job id").to_string();
    let v = status_json(&state, Some(&id));
    assert_eq!(v["failed"], 5);
    assert_eq!(v["done"], 3);
    assert_eq!(v["dead_letters"].as_array().map(|a| a.len()), Some(5));

    // Fixing one input and running again: that item is done and leaves the dead letters,
    // the others fail again, the good ones are not touched.
    pano_core::io::write_png8(&d.join("in/bad_square.png"), &panorama(7, 32)).expect("fix");
    let r = run(&p, &state);
    assert_eq!(r.code, Some(3), "{}", r.stderr);
    assert_eq!(counts(&r).0, 1, "the fixed item is done: {}", r.stderr);
    assert_eq!(
        counts(&r).1,
        3,
        "the good items are already done: {}",
        r.stderr
    );
    assert!(d.join("out/bad_square/preview.jpg").is_file());
    let v = status_json(&state, Some(&id));
    assert_eq!(v["done"], 4);
    let dead: Vec<&str> = v["dead_letters"]
        .as_array()
        .map(|a| a.iter().filter_map(|d| d["item"].as_str()).collect())
        .unwrap_or_default();
    assert_eq!(dead.len(), 4, "{dead:?}");
    assert!(!dead.contains(&"bad_square"), "{dead:?}");
}

#[test]
fn a_corrupt_cached_artifact_is_detected_and_recomputed() {
    let d = tmpdir("corrupt");
    write_panoramas(&d.join("in"), 2, 128);
    let p = d.join("p.yaml");
    write_pipeline(&p, &d.join("in"), &d.join("out"), 64, 1);
    let state = d.join("state");
    assert_eq!(run(&p, &state).code, Some(0));
    let reference = tree(&d.join("out"));
    // The working images (64x128 floats, > 64 KiB) are file blobs: truncate one, flip a
    // byte of another.
    let store_blobs: Vec<_> = walk(&state.join("blobs"));
    assert!(store_blobs.len() >= 2, "{store_blobs:?}");
    let b0 = std::fs::read(&store_blobs[0]).expect("blob");
    std::fs::write(&store_blobs[0], &b0[..b0.len() / 2]).expect("truncate");
    let mut b1 = std::fs::read(&store_blobs[1]).expect("blob");
    b1[100] ^= 0x55;
    std::fs::write(&store_blobs[1], &b1).expect("flip");
    std::fs::remove_dir_all(d.join("out")).expect("rm out");
    // A new job (other preview width) must read the input stage's artifacts from the cache.
    write_pipeline(&p, &d.join("in"), &d.join("out"), 128, 1);
    let r = run(&p, &state);
    assert_eq!(r.code, Some(0), "{}", r.stderr);
    let (done, _, _, cached, computed) = counts(&r);
    assert_eq!(done, 2);
    assert!(
        computed >= 4,
        "corrupt artifacts were recomputed, not served: cached {cached} computed {computed}"
    );
    // Same inputs, same rgb.png as before the corruption.
    let now = tree(&d.join("out"));
    for (name, bytes) in &reference {
        if name.ends_with("rgb.png") {
            assert_eq!(
                now.iter().find(|(n, _)| n == name).map(|(_, b)| b),
                Some(bytes),
                "{name}"
            );
        }
    }
}

fn walk(dir: &std::path::Path) -> Vec<std::path::PathBuf> {
    let mut v = Vec::new();
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let p = e.path();
        if p.is_dir() {
            v.extend(walk(&p));
        } else {
            v.push(p);
        }
    }
    v.sort();
    v
}

fn ingest_ok(
    input: &panodecomp::registry::StageInput<'_>,
) -> Result<panodecomp::artifacts::Artifacts, panodecomp::registry::StageError> {
    Ok(panodecomp::artifacts::Artifacts::new()
        .with("@id", input.item.id.as_bytes().to_vec())
        .with("a.txt", b"ingested\n".to_vec()))
}

fn boom(
    input: &panodecomp::registry::StageInput<'_>,
) -> Result<panodecomp::artifacts::Artifacts, panodecomp::registry::StageError> {
    Err(panodecomp::registry::StageError::BadInput(format!(
        "{} has no floor",
        String::from_utf8_lossy(input.get("id")?)
    )))
}

#[test]
fn an_item_failing_at_a_later_stage_keeps_the_files_of_its_finished_stages() {
    use panodecomp::runtime::{self, fair::FairShare, progress::JobProgress, RunOptions};
    use std::sync::atomic::AtomicBool;
    use std::sync::Arc;
    let d = tmpdir("partial");
    let manifest = d.join("m.txt");
    std::fs::write(&manifest, "one\ntwo\n").expect("manifest");
    let reg = registry(&[
        ("ok", true, ingest_ok, &[], &["id"]),
        ("boom", false, boom, &["id"], &[]),
    ]);
    let mut p = manifest_pipeline(
        "partial",
        &manifest,
        &d.join("out"),
        panodecomp::pipeline::QueueConfig::default(),
        &[("input", "ok", &[]), ("later", "boom", &[("id", "input")])],
    );
    p.sink.stages = None;
    let store = panodecomp::store::Store::open(&d.join("state")).expect("store");
    let s = runtime::run_job(
        &store,
        &reg,
        &p,
        &RunOptions {
            job_id: "partial".into(),
            stop: Arc::new(AtomicBool::new(false)),
            share: FairShare::new(1),
            progress: JobProgress::new(),
        },
    )
    .expect("run");
    assert_eq!((s.done, s.failed), (0, 2));
    let dead = store.dead_letters("partial").expect("dead letters");
    assert_eq!(dead.len(), 2);
    assert!(
        dead.iter()
            .all(|l| l.stage == "later" && l.error.contains("has no floor")),
        "{dead:?}"
    );
    for id in ["one", "two"] {
        assert_eq!(
            std::fs::read(d.join("out").join(id).join("a.txt")).expect("kept"),
            b"ingested\n"
        );
    }
}
