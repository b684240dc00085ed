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
    /// With --nats: items of the memory run with 2 workers (0 skips it).
    #[arg(long, default_value_t = 0)]
    pub nats_memory_items: u64,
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
    use panodecomp::distributed::bench::{run_nats_bench, NatsBenchOptions};
    let scratch =
        std::env::temp_dir().join(format!("panodecomp-bench-nats-{}", std::process::id()));
    let o = NatsBenchOptions {
        bin: std::env::current_exe()?,
        scratch: scratch.clone(),
        items: args.nats_items,
        real_items: args.nats_real_items,
        real_pipeline: args.nats_pipeline.clone(),
        workers: args.nats_workers.clone(),
        memory_items: args.nats_memory_items,
    };
    let report = run_nats_bench(&o).map_err(|e| anyhow::anyhow!("{e}"));
    let _ = std::fs::remove_dir_all(&scratch);
    let report = report?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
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
            "memory over {} items ({:.0} s), RSS MiB at 10% / max / growth:",
            m.items, m.seconds
        );
        for p in &m.processes {
            println!(
                "  {:<12} {:>7.1} {:>7.1} {:>6.1}",
                p.process, p.warm_mib, p.max_mib, p.growth_after_warmup_mib
            );
        }
    }
    Ok(ExitCode::SUCCESS)
}
