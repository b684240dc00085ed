//! Helpers shared by the examples.
#![allow(dead_code)] // each example uses a part of these helpers

/// CPU time (ns) of all threads of this process, from /proc (robust to other load; 0
/// where /proc is absent).
pub fn cpu_ns() -> u64 {
    let Ok(dir) = std::fs::read_dir("/proc/self/task") else {
        return 0;
    };
    dir.filter_map(|e| e.ok())
        .filter_map(|e| std::fs::read_to_string(e.path().join("schedstat")).ok())
        .filter_map(|s| s.split_whitespace().next()?.parse::<u64>().ok())
        .sum()
}

/// Median of `reps` timings (ms) of `f` after one warm-up run: wall ms, or CPU ms with
/// `PANO_NN_CPU_TIME=1` (set `RAYON_NUM_THREADS=1` then); 0 when `reps` is 0 (a skipped
/// case).
pub fn median_ms(mut f: impl FnMut(), reps: usize) -> f64 {
    let cpu = std::env::var("PANO_NN_CPU_TIME").is_ok_and(|v| v == "1");
    if reps == 0 {
        return 0.0;
    }
    f();
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let (s, c) = (std::time::Instant::now(), cpu_ns());
            f();
            if cpu {
                (cpu_ns() - c) as f64 / 1e6
            } else {
                s.elapsed().as_secs_f64() * 1e3
            }
        })
        .collect();
    t.sort_by(|a, b| a.total_cmp(b));
    t[t.len() / 2]
}
