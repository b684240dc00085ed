//! The NATS side's state stays bounded by the items in flight, not by the items seen: a
//! 20,000-item manifest through trivial stages whose two last stages join in each item's
//! ledger record, against a real nats-server. The ledger bucket never holds more records
//! than the pool lets items be in flight (plus one batch of events being folded), holds
//! none at the end, and the settle map is 5 chunk keys. Submitting the finished job again
//! skips every item by that map.
//!
//! The fault test proper: a 1,000,000-item manifest through trivial stages, run to
//! the end by `panodecomp bench --nats --nats-memory-items 1000000` (its own nats-server,
//! pool and two workers), with the resident memory of every process (nats-server
//! included) within 50 MB of its warm-up sample. About 9 minutes on a 2-core machine.

mod common;

use common::nats::{available, Cluster};
use common::tmpdir;
use panodecomp::distributed::coordinator::submit_job;
use panodecomp::distributed::settled::CHUNK;
use panodecomp::distributed::PoolHandles;
use std::time::{Duration, Instant};

const ITEMS: u64 = 20_000;
const MAX_IN_FLIGHT: u64 = 512;
/// Events the pool folds in one batch at most (`coordinator::count_events_once`).
const EVENT_BATCH: u64 = 4096;

async fn messages(pool: &PoolHandles, stream: String) -> u64 {
    let s = pool.js.get_stream(stream).await.expect("stream");
    s.get_info().await.expect("stream info").state.messages
}

#[test]
fn ledger_records_are_bounded_by_the_items_in_flight() {
    if !available() {
        return;
    }
    let dir = tmpdir("nats-memory");
    let mut c = Cluster::start(&dir);
    c.pool_with("pm", &["--max-in-flight", &MAX_IN_FLIGHT.to_string()]);
    c.worker_with("pm", "w1", &[], &["--bench-kinds"]);
    c.worker_with("pm", "w2", &[], &["--bench-kinds"]);
    let manifest = dir.join("items.txt");
    panodecomp::bench::write_manifest(&manifest, ITEMS).expect("manifest");
    let pipeline = panodecomp::bench::trivial_fanout_pipeline(&manifest, &dir.join("out"));

    let rt = tokio::runtime::Runtime::new().expect("rt");
    let pool = rt.block_on(c.handles("pm"));
    let ledger = format!("KV_{}", pool.layout.ledger_bucket());
    let settled = format!("KV_{}", pool.layout.settled_bucket());
    let run = |expect_skipped: u64| {
        let (id, _) = rt
            .block_on(submit_job(
                &pool,
                pipeline.clone(),
                String::new(),
                dir.join("artifacts"),
            ))
            .expect("submit");
        let t0 = Instant::now();
        let mut most = 0;
        let job = loop {
            let j = rt
                .block_on(pool.job(&id))
                .expect("job")
                .expect("job record");
            most = most.max(rt.block_on(messages(&pool, ledger.clone())));
            if !j.record.state.resumable() {
                break j;
            }
            assert!(
                t0.elapsed() < Duration::from_secs(240),
                "timed out at {} of {ITEMS} settled\n{}",
                j.settled,
                c.logs()
            );
            std::thread::sleep(Duration::from_millis(100));
        };
        assert_eq!(job.settled, ITEMS, "{job:?}");
        assert_eq!(job.done, ITEMS, "each item counted once: {job:?}");
        assert_eq!(job.failed, 0);
        assert_eq!(job.skipped, expect_skipped, "{job:?}");
        eprintln!(
            "feed with {expect_skipped} skipped: {:.1} s, at most {most} ledger records",
            t0.elapsed().as_secs_f64()
        );
        (id, most)
    };
    let (id, most) = run(0);
    assert!(
        most <= MAX_IN_FLIGHT + EVENT_BATCH,
        "the ledger held {most} item records; items in flight are at most {MAX_IN_FLIGHT}"
    );
    assert!(most > 0, "the two last stages join in the ledger");
    // The last items' records are purged once their events are folded.
    let t0 = Instant::now();
    while rt.block_on(messages(&pool, ledger.clone())) > 0 {
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "item records left in the ledger after the job ended"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    assert_eq!(
        rt.block_on(messages(&pool, settled.clone())),
        ITEMS.div_ceil(CHUNK),
        "one settle map chunk per {CHUNK} items"
    );
    // The same job again: every item is skipped by the settle map, none recomputed.
    let (again, _) = run(ITEMS);
    assert_eq!(again, id, "the same pipeline is the same job");
    assert_eq!(rt.block_on(messages(&pool, ledger)), 0);
}

/// The pool lists its jobs every 250 ms while a running job's record is rewritten many
/// times a second: each job must come back once. Here the jobs are listed in a tight loop
/// while a queued job's record is rewritten as fast as the server takes it. (Listed with
/// `kv::Store::keys`, a key came back again for each revision written while the listing
/// read, and the pool read the record for each: thousands of times in a few seconds, seen
/// as a 61 MiB peak in the 1,000,000-item test below.)
#[test]
fn a_job_is_listed_once_while_its_record_keeps_changing() {
    if !available() {
        return;
    }
    let dir = tmpdir("nats-jobs-once");
    let c = Cluster::start(&dir);
    let manifest = dir.join("items.txt");
    panodecomp::bench::write_manifest(&manifest, 10).expect("manifest");
    let pipeline = panodecomp::bench::trivial_fanout_pipeline(&manifest, &dir.join("out"));
    let rt = tokio::runtime::Runtime::new().expect("rt");
    rt.block_on(async {
        let pool = c.handles("once").await;
        // No pool process: the job stays queued, and this test rewrites its record.
        let (id, _) = submit_job(&pool, pipeline, String::new(), dir.join("artifacts"))
            .await
            .expect("submit");
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let writer = {
            let (pool, id, stop) = (pool.clone(), id.clone(), stop.clone());
            tokio::spawn(async move {
                let mut writes = 0u64;
                while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                    pool.update_job(&id, |j| {
                        let mut j = j?;
                        j.fed += 1;
                        Some(j)
                    })
                    .await
                    .expect("update");
                    writes += 1;
                }
                writes
            })
        };
        let mut listings = 0;
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(3) {
            let jobs = pool.jobs().await.expect("jobs");
            let theirs = jobs.iter().filter(|j| j.record.id == id).count();
            assert!(
                jobs.len() == 1 && theirs == 1,
                "listing {listings}: {} records, {theirs} of them the job's",
                jobs.len()
            );
            listings += 1;
        }
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        let writes = writer.await.expect("writer");
        eprintln!("{listings} listings during {writes} rewrites of the job record");
        assert!(writes > 100, "the record changed only {writes} times");
    });
}

/// 50 MB, in MiB.
const FLAT_MIB: f64 = 50.0e6 / (1024.0 * 1024.0);

#[test]
fn a_million_item_manifest_keeps_every_process_flat() {
    if !available() {
        return;
    }
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_panodecomp"))
        .args([
            "bench",
            "--nats",
            "--items",
            "100",
            "--nats-items",
            "100",
            "--nats-workers",
            "1",
            "--nats-real-items",
            "0",
            "--nats-memory-items",
            "1000000",
            "--nats-memory-workers",
            "2",
            "--nats-memory-slots",
            "1",
            "--nats-memory-seconds",
            "2400",
            "--nats-memory-every-s",
            "10",
            "--nats-memory-warmup",
            "100000",
            "--json",
        ])
        .output()
        .expect("run panodecomp bench --nats");
    assert!(
        out.status.success(),
        "bench failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).expect("bench JSON");
    let m = &report["memory"];
    eprintln!(
        "1,000,000 items: {} s, {} items/s; processes {}",
        m["seconds"], m["items_per_s"], m["processes"]
    );
    assert_eq!(
        m["finished"],
        serde_json::json!(true),
        "the manifest did not go through"
    );
    assert_eq!(m["settled"].as_u64(), Some(1_000_000));
    assert_eq!(m["end_ledger_keys"].as_u64(), Some(0));
    let procs = m["processes"].as_array().expect("processes");
    assert!(
        procs.len() >= 4,
        "nats-server, pool and two workers: {procs:?}"
    );
    for (k, p) in procs.iter().enumerate() {
        let growth = p["growth_after_warmup_mib"].as_f64().expect("growth");
        // On failure, the process's samples (seconds, items settled, MiB) tell a trend
        // from a transient peak.
        let curve: Vec<String> = m["samples"]
            .as_array()
            .map(|s| {
                s.iter()
                    .map(|s| {
                        format!(
                            "{:.0}s {} {:.1}",
                            s["seconds"].as_f64().unwrap_or(0.0),
                            s["settled"],
                            s["rss_mib"][k].as_f64().unwrap_or(0.0)
                        )
                    })
                    .collect()
            })
            .unwrap_or_default();
        assert!(
            growth <= FLAT_MIB,
            "{} grew {growth:.1} MiB after warm-up (limit 50 MB); samples: {}",
            p["process"],
            curve.join(", ")
        );
    }
}
