//! `panodecomp bench` (engine throughput; `bench synth` and others are subcommands).

use std::process::ExitCode;

#[derive(clap::Args)]
pub struct EngineBenchArgs {
    /// Items through the trivial pipeline.
    #[arg(long, default_value_t = 20_000)]
    pub items: u64,
    /// Items of the memory run (1,000,000 for the full check; 0 skips it).
    #[arg(long, default_value_t = 200_000)]
    pub memory_items: u64,
    /// Synthetic scenes per real-stage run (0 skips it).
    #[arg(long, default_value_t = 4)]
    pub real_items: u64,
    /// The main pipeline timed on synthetic scenes.
    #[arg(long, default_value = "pipelines/decompose.yaml")]
    pub pipeline: std::path::PathBuf,
    /// One JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Benchmark the NATS backend instead (starts its own nats-server, pool and workers).
    #[arg(long)]
    pub nats: bool,
    /// With --nats: worker process counts.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4,8")]
    pub nats_workers: Vec<usize>,
    /// With --nats: items through the trivial pipeline per worker count.
    #[arg(long, default_value_t = 2000)]
    pub nats_items: u64,
    /// With --nats: synthetic scenes through the main pipeline per worker count (0 skips).
    #[arg(long, default_value_t = 8)]
    pub nats_real_items: u64,
    /// With --nats: the main pipeline.
    #[arg(long, default_value = "pipelines/decompose.yaml")]
    pub nats_pipeline: std::path::PathBuf,
    /// With --nats: items of the memory run's manifest (1,000,000 for the full check; 0
    /// skips it).
    #[arg(long, default_value_t = 0)]
    pub nats_memory_items: u64,
    /// With --nats: worker processes of the memory run.
    #[arg(long, default_value_t = 2)]
    pub nats_memory_workers: usize,
    /// With --nats: slots of each worker of the memory run.
    #[arg(long, default_value_t = 2)]
    pub nats_memory_slots: usize,
    /// With --nats: stop the memory run after this many seconds when its manifest has not
    /// gone through by then (0: no limit); the report says how far it got.
    #[arg(long, default_value_t = 0)]
    pub nats_memory_seconds: u64,
    /// With --nats: items settled before the memory run's reference (warm) sample.
    #[arg(long, default_value_t = 20_000)]
    pub nats_memory_warmup: u64,
    /// With --nats: seconds between memory samples.
    #[arg(long, default_value_t = 5.0)]
    pub nats_memory_every_s: f64,
}

pub fn run(args: EngineBenchArgs) -> anyhow::Result<ExitCode> {
    if args.nats {
        return nats(&args);
    }
    let scratch = std::env::temp_dir().join(format!("panodecomp-bench-{}", std::process::id()));
    let report = panodecomp::bench::run_bench(
        &scratch,
        args.items,
        args.memory_items,
        args.real_items,
        &args.pipeline,
    )
    .map_err(|e| anyhow::anyhow!("{e}"));
    let _ = std::fs::remove_dir_all(&scratch);
    let report = report?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(ExitCode::SUCCESS);
    }
    let t = &report.trivial;
    println!("engine benchmark ({} cores)", report.threads);
    println!("| case | items | stages | s | items/s | engine ms/item/stage |");
    println!("|---|---|---|---|---|---|");
    println!(
        "| trivial stages, cache on | {} | {} | {:.2} | {:.0} | {:.4} |",
        t.items, t.stages, t.seconds, t.items_per_s, t.overhead_ms_per_item_per_stage
    );
    if let Some(m) = &report.memory {
        println!(
            "memory over {} items in {:.1}s: RSS start {:.1} MiB, at 10% {:.1} MiB, max {:.1} MiB, end {:.1} MiB; growth after warm-up {:.1} MiB",
            m.items, m.seconds, m.rss_start_mib, m.rss_warm_mib, m.rss_max_mib, m.rss_end_mib, m.rss_growth_after_warmup_mib
        );
        let curve: Vec<String> = m
            .samples
            .iter()
            .map(|(f, r)| format!("{:.0}%:{:.0}", f * 100.0, r))
            .collect();
        println!("  RSS (MiB) by share of items done: {}", curve.join(" "));
    }
    for r in &report.real {
        println!(
            "real: {} with {} worker(s) per stage: {} items in {:.2}s = {:.3} items/s",
            r.pipeline, r.workers, r.items, r.seconds, r.items_per_s
        );
        for sh in &r.stage_share {
            println!(
                "  stage {:<12} {:>8.1} ms/item  {:>5.1}% of compute  {:>8.1} CPU ms/item  {:>5.1}% of CPU",
                sh.stage,
                sh.ms_per_item,
                sh.share * 100.0,
                sh.cpu_ms_per_item,
                sh.cpu_share * 100.0
            );
        }
        let past_ingest: f64 = r
            .stage_share
            .iter()
            .filter(|s| s.stage != panodecomp::pipeline::INPUT_STAGE)
            .map(|s| s.cpu_ms_per_item)
            .sum();
        println!("  every stage past the ingest: {past_ingest:.0} CPU ms per panorama");
    }
    Ok(ExitCode::SUCCESS)
}

/// `bench --nats`: the scaling table of the NATS backend.
fn nats(args: &EngineBenchArgs) -> anyhow::Result<ExitCode> {
    use panodecomp::distributed::bench::{run_nats_bench, MemoryRun, NatsBenchOptions};
    let scratch =
        std::env::temp_dir().join(format!("panodecomp-bench-nats-{}", std::process::id()));
    let o = NatsBenchOptions {
        bin: std::env::current_exe()?,
        scratch: scratch.clone(),
        items: args.nats_items,
        real_items: args.nats_real_items,
        real_pipeline: args.nats_pipeline.clone(),
        workers: args.nats_workers.clone(),
        memory: (args.nats_memory_items > 0).then(|| MemoryRun {
            items: args.nats_memory_items,
            workers: args.nats_memory_workers.max(1),
            slots: args.nats_memory_slots.max(1),
            limit: (args.nats_memory_seconds > 0)
                .then(|| std::time::Duration::from_secs(args.nats_memory_seconds)),
            warmup_items: args.nats_memory_warmup.min(args.nats_memory_items / 2),
            every: std::time::Duration::from_secs_f64(args.nats_memory_every_s.max(0.1)),
        }),
    };
    let report = run_nats_bench(&o).map_err(|e| anyhow::anyhow!("{e}"));
    let report = match report {
        Ok(r) => r,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&scratch);
            return Err(e);
        }
    };
    // The report is printed before the scratch folder (a memory run leaves an artifact
    // file per item and stage there) is removed, which can take minutes.
    let printed = print_nats(args, &report);
    let _ = std::fs::remove_dir_all(&scratch);
    printed
}

fn print_nats(
    args: &EngineBenchArgs,
    report: &panodecomp::distributed::bench::NatsBenchReport,
) -> anyhow::Result<ExitCode> {
    if args.json {
        println!("{}", serde_json::to_string_pretty(report)?);
        return Ok(ExitCode::SUCCESS);
    }
    println!(
        "NATS backend benchmark ({} cores); in-process engine on the same trivial pipeline: {:.0} items/s, {:.4} ms/item/stage",
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
        report.in_process_items_per_s,
        report.in_process_ms_per_item_per_stage
    );
    println!("| case | worker processes | items | stages | s | items/s | ms/item/stage |");
    println!("|---|---|---|---|---|---|---|");
    for r in &report.rows {
        println!(
            "| {} | {} | {} | {} | {:.2} | {:.2} | {:.3} |",
            r.case, r.workers, r.items, r.stages, r.seconds, r.items_per_s, r.ms_per_item_per_stage
        );
    }
    if let Some(m) = &report.memory {
        println!(
            "memory run: {} of a {}-item manifest settled in {:.0} s ({:.1} items/s, {} worker(s) x {} slot(s)){}; warm-up sample at {} items",
            m.settled,
            m.items,
            m.seconds,
            m.items_per_s,
            m.workers,
            m.slots,
            if m.finished { "" } else { ", stopped by the time limit" },
            m.warmup_items
        );
        println!("| process | RSS at warm-up MiB | max after MiB | end MiB | growth MiB | MiB per 100k items |");
        println!("|---|---|---|---|---|---|");
        for p in &m.processes {
            println!(
                "| {} | {:.1} | {:.1} | {:.1} | {:.1} | {:.2} |",
                p.process,
                p.warm_mib,
                p.max_mib,
                p.end_mib,
                p.growth_after_warmup_mib,
                p.mib_per_100k_items
            );
        }
        let curve: Vec<String> = m
            .samples
            .iter()
            .step_by((m.samples.len() / 12).max(1))
            .map(|s| {
                let rss: Vec<String> = s.rss_mib.iter().map(|r| format!("{r:.0}")).collect();
                format!("{}:{}", s.settled, rss.join("/"))
            })
            .collect();
        println!(
            "  samples (items settled: RSS MiB of each process, in the table's order): {}",
            curve.join(" ")
        );
        println!(
            "  server records: ledger item records at most {} at a sample, {} at the end; settle map chunks {}",
            m.max_ledger_keys, m.end_ledger_keys, m.settled_keys
        );
    }
    Ok(ExitCode::SUCCESS)
}
