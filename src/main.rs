//! The `panodecomp` command line: synthetic data, pipelines, the worker pool, benchmarks.
//!
//! Exit codes: 0 all items done; 3 finished with some items failed; 2 usage or validation
//! error; 1 any other error.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

mod commands;

/// mimalloc instead of glibc malloc: with many worker threads glibc's per-thread arenas keep
/// freed memory, so a long job's RSS creeps up; mimalloc returns it (measured with
/// `panodecomp bench`, see README).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[derive(Parser)]
#[command(
    name = "panodecomp",
    version,
    about = "Appearance decomposition of 360° room panoramas"
)]
struct Cli {
    /// Log format on stderr: text or json.
    #[arg(long, global = true, default_value = "text")]
    log_format: String,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a pipeline to the end in-process (resumes when run again with the same state).
    Run(commands::run::RunArgs),
    /// Check a pipeline file without running it.
    Validate(commands::run::ValidateArgs),
    /// Jobs and their failed items (from the state folder, or a pool with --server).
    Status(commands::run::StatusArgs),
    /// Cache statistics and garbage collection.
    Cache(commands::run::CacheArgs),
    /// Run the long-lived worker pool with its HTTP API.
    Serve(commands::pool::ServeArgs),
    /// Submit a pipeline to a running pool.
    Submit(commands::pool::SubmitArgs),
    /// Cancel a job of a running pool (HTTP pool, or --nats).
    Cancel(commands::nats::CancelArgs),
    /// One worker process of a NATS pool (start any number, on any machine).
    Worker(commands::nats::WorkerArgs),
    /// Render synthetic empty rooms with ground truth.
    Synth(commands::synth::SynthArgs),
    /// Evaluate coarse masks and sun direction on held-out synthetic scenes.
    EvalLighting(commands::lighting::EvalArgs),
    /// Train the learned stages (semantic teacher/student, HDR) on synthetic scenes.
    Train(commands::train::TrainArgs),
    /// Evaluate the learned stages on the held-out synthetic split (IoU, HDR log-RMSE).
    Eval(commands::train::EvalArgs),
    /// Tools for the hand-labelled real development set (annotation grid, overlays).
    RealLabels(commands::real_labels::RealLabelsArgs),
    /// A static HTML report of a job's output folder (360° viewer per panorama, job tables).
    Report(commands::report::ReportArgs),
    /// Benchmarks (synthetic rendering, ...).
    Bench(BenchArgs),
}

#[derive(clap::Args)]
struct BenchArgs {
    #[command(subcommand)]
    what: Option<BenchWhat>,
    #[command(flatten)]
    engine: commands::bench::EngineBenchArgs,
}

#[derive(Subcommand)]
enum BenchWhat {
    /// Synthetic-scene rendering throughput.
    Synth(commands::synth::SynthBenchArgs),
    /// Network forward/training-step benchmark.
    Nets(commands::nets::NetsBenchArgs),
    /// Inserting two meshes into a 1024x2048 panorama.
    Staging(commands::staging::BenchStagingArgs),
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            return if e.use_stderr() {
                ExitCode::from(2)
            } else {
                ExitCode::SUCCESS
            };
        }
    };
    init_logging(&cli.log_format);
    let result = match cli.command {
        Command::Run(args) => commands::run::run(args),
        Command::Validate(args) => commands::run::validate(args),
        Command::Status(args) => commands::run::status(args),
        Command::Cache(args) => commands::run::cache(args),
        Command::Serve(args) => commands::pool::serve(args),
        Command::Submit(args) => commands::pool::submit(args),
        Command::Cancel(args) => commands::nats::cancel_command(args),
        Command::Worker(args) => commands::nats::worker(args),
        Command::Synth(args) => commands::synth::run(args),
        Command::EvalLighting(args) => commands::lighting::eval(args),
        Command::Train(a) => commands::train::train(a),
        Command::Eval(a) => commands::train::eval(a),
        Command::RealLabels(a) => commands::real_labels::run(a),
        Command::Report(a) => commands::report::run(a),
        Command::Bench(b) => match b.what {
            None => commands::bench::run(b.engine),
            Some(BenchWhat::Synth(args)) => commands::synth::bench(args),
            Some(BenchWhat::Nets(args)) => commands::nets::bench(args),
            Some(BenchWhat::Staging(args)) => commands::staging::bench(args),
        },
    };
    match result {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(1)
        }
    }
}

/// Logs to stderr, as text or JSON lines; `RUST_LOG` filters (default `warn`). Colour
/// escapes only when stderr is a terminal (and `NO_COLOR` is unset).
fn init_logging(format: &str) {
    use std::io::IsTerminal;
    use tracing_subscriber::EnvFilter;
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("warn"));
    let ansi = std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none();
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(ansi)
        .with_writer(std::io::stderr);
    let _ = if format == "json" {
        builder.json().try_init()
    } else {
        builder.try_init()
    };
}
