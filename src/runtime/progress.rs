//! Live counters of a job (per stage: queued, active, done, cached, failed, back-pressure,
//! compute time),
//! read by the terminal progress display and the pool's status API.

use serde::Serialize;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Instant;

#[derive(Default)]
pub struct StageCounters {
    pub queued: AtomicU64,
    pub active: AtomicU64,
    pub done: AtomicU64,
    pub cached: AtomicU64,
    pub failed: AtomicU64,
    pub backpressure_us: AtomicU64,
    /// Time spent computing (cache misses), microseconds.
    pub busy_us: AtomicU64,
    /// CPU time of the thread that ran each computation (cache misses), microseconds:
    /// all of the stage's CPU time when it runs with `threads: 1`, and unlike `busy_us`
    /// not inflated by other processes competing for the cores.
    pub cpu_us: AtomicU64,
}

/// Counters of one job.
pub struct JobProgress {
    started: Instant,
    stages: Mutex<Vec<(String, Arc<StageCounters>)>>,
    discovered: AtomicU64,
    done: AtomicU64,
    failed: AtomicU64,
    skipped: AtomicU64,
    source_finished: AtomicBool,
}

/// A point-in-time copy of one stage's counters.
#[derive(Clone, Debug, Serialize, serde::Deserialize, PartialEq)]
pub struct StageSnapshot {
    pub stage: String,
    pub queued: u64,
    pub active: u64,
    pub done: u64,
    pub cached: u64,
    pub failed: u64,
    pub backpressure_ms: f64,
    /// Time spent computing (cache misses), milliseconds.
    #[serde(default)]
    pub busy_ms: f64,
    /// CPU time of the computing thread (cache misses), milliseconds.
    #[serde(default)]
    pub cpu_ms: f64,
    pub items_per_s: f64,
}

/// A point-in-time copy of a job's counters.
#[derive(Clone, Debug, Serialize, serde::Deserialize, PartialEq)]
pub struct ProgressSnapshot {
    pub discovered: u64,
    pub done: u64,
    pub failed: u64,
    pub skipped: u64,
    pub source_finished: bool,
    pub elapsed_s: f64,
    pub eta_s: Option<f64>,
    pub stages: Vec<StageSnapshot>,
}

impl Default for JobProgress {
    fn default() -> Self {
        JobProgress {
            started: Instant::now(),
            stages: Mutex::new(Vec::new()),
            discovered: AtomicU64::new(0),
            done: AtomicU64::new(0),
            failed: AtomicU64::new(0),
            skipped: AtomicU64::new(0),
            source_finished: AtomicBool::new(false),
        }
    }
}

impl JobProgress {
    pub fn new() -> Arc<JobProgress> {
        Arc::new(JobProgress::default())
    }

    /// The counters of a stage (created on first use).
    pub fn stage(&self, id: &str) -> Arc<StageCounters> {
        let mut g = self.stages.lock().unwrap_or_else(|p| p.into_inner());
        if let Some((_, c)) = g.iter().find(|(s, _)| s == id) {
            return c.clone();
        }
        let c = Arc::new(StageCounters::default());
        g.push((id.to_string(), c.clone()));
        c
    }

    pub fn add_discovered(&self, n: u64) {
        self.discovered.fetch_add(n, Ordering::Relaxed);
    }
    pub fn item_done(&self) {
        self.done.fetch_add(1, Ordering::Relaxed);
    }
    pub fn item_failed(&self) {
        self.failed.fetch_add(1, Ordering::Relaxed);
    }
    pub fn item_skipped(&self) {
        self.skipped.fetch_add(1, Ordering::Relaxed);
    }
    pub fn source_finished(&self) {
        self.source_finished.store(true, Ordering::Relaxed);
    }

    pub fn snapshot(&self) -> ProgressSnapshot {
        let elapsed = self.started.elapsed().as_secs_f64().max(1e-9);
        let stages = self
            .stages
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .iter()
            .map(|(id, c)| {
                let done = c.done.load(Ordering::Relaxed);
                StageSnapshot {
                    stage: id.clone(),
                    queued: c.queued.load(Ordering::Relaxed),
                    active: c.active.load(Ordering::Relaxed),
                    done,
                    cached: c.cached.load(Ordering::Relaxed),
                    failed: c.failed.load(Ordering::Relaxed),
                    backpressure_ms: c.backpressure_us.load(Ordering::Relaxed) as f64 / 1e3,
                    busy_ms: c.busy_us.load(Ordering::Relaxed) as f64 / 1e3,
                    cpu_ms: c.cpu_us.load(Ordering::Relaxed) as f64 / 1e3,
                    items_per_s: done as f64 / elapsed,
                }
            })
            .collect();
        let discovered = self.discovered.load(Ordering::Relaxed);
        let done = self.done.load(Ordering::Relaxed);
        let failed = self.failed.load(Ordering::Relaxed);
        let skipped = self.skipped.load(Ordering::Relaxed);
        let finished = self.source_finished.load(Ordering::Relaxed);
        let completed = done + failed + skipped;
        let eta_s = if finished && done > 0 {
            let rate = done as f64 / elapsed;
            Some(discovered.saturating_sub(completed) as f64 / rate)
        } else {
            None
        };
        ProgressSnapshot {
            discovered,
            done,
            failed,
            skipped,
            source_finished: finished,
            elapsed_s: elapsed,
            eta_s,
            stages,
        }
    }
}
