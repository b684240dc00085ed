//! `panodecomp bench nets`: forward and training-step times of the project's networks on
//! the pano-nn layer (GFLOP/s, fraction of the sgemm peak measured in the same run), and
//! with `--torch` the PyTorch reference (`benches/torch_unet.py`, fp32 and, where pano-nn
//! has a bf16 path, `--bf16` autocast) run alternately on the same threads, with the time
//! ratios. The `*_bf16` keys are the same cases with bf16 convolutions (`bf16_path`: amx,
//! avx512bf16 or fp32), printed beside the bf16 tile-GEMM peak.

use anyhow::{bail, Context};
use pano_nn::bench::{self, BenchOptions, BenchReport};
use serde_json::{json, Value};
use std::path::PathBuf;
use std::process::{Command, ExitCode};

/// The keys both benchmarks print and the comparison divides.
const KEYS: [&str; 8] = [
    "forward_ms_256x512_b1",
    "forward_ms_256x512_b4",
    "train_step_ms_128x256_b4",
    "train_step_ms_256x512_b1",
    "forward_ms_256x512_b1_bf16",
    "forward_ms_256x512_b4_bf16",
    "train_step_ms_128x256_b4_bf16",
    "train_step_ms_256x512_b1_bf16",
];

/// The lighting-effects network of `pano_nn::bench::project_networks` and its report key.
const EFFECTS_NET: &str = "learn-effects-10to6";
const EFFECTS_KEY: &str = "effects_forward_ms_256x512_b1";
/// The shipped effects ensemble (`models/effects.ensemble.json`): its members' networks
/// (the first and third share the architecture; a unit test below ties this list to the
/// file), and the key of the sum of their separately timed forward passes.
const ENSEMBLE_NETS: [&str; 3] = [EFFECTS_NET, "learn-effects-deep-10to6", EFFECTS_NET];
const ENSEMBLE_KEY: &str = "effects_ensemble_forward_ms_256x512_b1";

/// Freed tensors are large; without this mimalloc returns their pages to the OS within
/// 10 ms and every training step page-faults and zeroes ~0.6 GB anew (10% of its time).
const PURGE_ENV: &str = "MIMALLOC_PURGE_DELAY";

#[derive(clap::Args, Debug)]
pub struct NetsBenchArgs {
    /// Print one JSON object instead of the table.
    #[arg(long)]
    json: bool,
    /// Timed repetitions per case (the median is reported).
    #[arg(long, default_value_t = 5)]
    reps: usize,
    /// Only the U-Net, without the batch-4 forward pass.
    #[arg(long)]
    quick: bool,
    /// Only the networks with this name (e.g. learn-effects-10to6), without the batch-4
    /// forward pass.
    #[arg(long)]
    only: Option<String>,
    /// Also run the PyTorch reference script and report the ratios pano-nn / PyTorch.
    #[arg(long)]
    torch: bool,
    /// The PyTorch reference script.
    #[arg(long, default_value = "benches/torch_unet.py")]
    torch_script: PathBuf,
    /// PyTorch padding: `panorama` (the same network) or `zeros` (PyTorch's fastest path).
    #[arg(long, default_value = "panorama")]
    torch_padding: String,
    /// Alternating rounds of pano-nn and PyTorch; each figure is the median over rounds.
    #[arg(long, default_value_t = 1)]
    rounds: usize,
    /// Skip the bf16 cases.
    #[arg(long)]
    no_bf16: bool,
}

pub fn bench(args: NetsBenchArgs) -> anyhow::Result<ExitCode> {
    if std::env::var_os(PURGE_ENV).is_none() {
        // Allocator options are read at process start: run again with it set.
        let exe = std::env::current_exe().context("locating the panodecomp binary")?;
        let status = Command::new(exe)
            .args(std::env::args_os().skip(1))
            .env(PURGE_ENV, "-1")
            .status()
            .context("re-running the benchmark with the allocator option")?;
        return Ok(ExitCode::from(
            status.code().unwrap_or(1).clamp(0, 255) as u8
        ));
    }
    if args.rounds == 0 || args.reps == 0 {
        bail!("--rounds and --reps must be at least 1");
    }
    let mut opts = BenchOptions {
        reps: args.reps,
        ..BenchOptions::default()
    };
    if args.quick {
        opts.nets.truncate(1);
        opts.batch4 = false;
    }
    if args.no_bf16 {
        opts.bf16 = false;
    }
    if let Some(name) = &args.only {
        opts.nets.retain(|(n, _)| n == name);
        opts.batch4 = false;
        if opts.nets.is_empty() {
            bail!("no network named {name:?} (see `panodecomp bench nets`)");
        }
    }
    let mut ours: Vec<BenchReport> = Vec::new();
    let mut torch: Vec<Value> = Vec::new();
    for round in 0..args.rounds {
        if !args.json {
            eprintln!("round {}/{}: pano-nn", round + 1, args.rounds);
        }
        ours.push(bench::run(&opts).context("running the pano-nn benchmark")?);
        if args.torch {
            if !args.json {
                eprintln!("round {}/{}: PyTorch", round + 1, args.rounds);
            }
            let mut t = run_torch(&args, ours[0].threads, false)?;
            if opts.bf16 {
                let b = run_torch(&args, ours[0].threads, true)?;
                for key in KEYS.iter().filter(|k| k.ends_with("_bf16")) {
                    t[*key] = b[*key].clone();
                }
                t["framework_bf16"] = b["framework"].clone();
            }
            torch.push(t);
        }
    }
    let last = ours.last().context("no benchmark round ran")?;
    let mut report = serde_json::to_value(last).context("serialising the report")?;
    let ours_json: Vec<Value> = ours
        .iter()
        .map(serde_json::to_value)
        .collect::<Result<_, _>>()
        .context("serialising the report")?;
    for key in KEYS {
        report[key] = median_of(&ours_json, key);
    }
    // The lighting-effects network's forward pass (target: 250 ms at 256x512, 2 threads),
    // and the shipped ensemble's, the sum of its members'.
    let forward_ms = |name: &str| {
        last.networks
            .iter()
            .find(|n| n.name == name)
            .map(|n| n.forward_ms_256x512_b1)
    };
    report[EFFECTS_KEY] = forward_ms(EFFECTS_NET).map_or(Value::Null, |ms| json!(ms));
    let members: Option<Vec<f64>> = ENSEMBLE_NETS.iter().map(|m| forward_ms(m)).collect();
    report[ENSEMBLE_KEY] = members.map_or(Value::Null, |v| json!(v.iter().sum::<f64>()));
    report["rounds"] = json!(args.rounds);
    report["allocator"] = json!(format!("mimalloc, {PURGE_ENV}=-1"));
    if args.torch {
        let mut t = torch.last().cloned().unwrap_or(Value::Null);
        let mut ratio = serde_json::Map::new();
        for key in KEYS {
            t[key] = median_of(&torch, key);
            if let (Some(a), Some(b)) = (report[key].as_f64(), t[key].as_f64()) {
                ratio.insert(key.to_string(), json!(a / b));
            }
        }
        report["torch"] = t;
        report["ratio_pano_nn_over_torch"] = Value::Object(ratio);
    }
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        print!("{}", bench::table(last));
        if args.rounds > 1 {
            println!(
                "(the table shows the last round; medians over {} rounds below)",
                args.rounds
            );
        }
        print_comparison(&report, args.torch);
    }
    Ok(ExitCode::SUCCESS)
}

/// Median of `key` over the reports that have it (null when none has).
fn median_of(reports: &[Value], key: &str) -> Value {
    let mut v: Vec<f64> = reports.iter().filter_map(|r| r[key].as_f64()).collect();
    if v.is_empty() {
        return Value::Null;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    json!(v[v.len() / 2])
}

fn run_torch(args: &NetsBenchArgs, threads: usize, bf16: bool) -> anyhow::Result<Value> {
    let mut cmd = Command::new("python3");
    if bf16 {
        cmd.arg(&args.torch_script).arg("--bf16");
    } else {
        cmd.arg(&args.torch_script);
    }
    cmd.arg("--json")
        .args(["--reps", &args.reps.to_string()])
        .args(["--threads", &threads.to_string()])
        .args(["--padding", &args.torch_padding]);
    if args.quick {
        cmd.arg("--quick");
    }
    let out = cmd
        .output()
        .with_context(|| format!("running python3 {}", args.torch_script.display()))?;
    if !out.status.success() {
        bail!(
            "{} failed ({}): {}",
            args.torch_script.display(),
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text
        .lines()
        .rev()
        .find(|l| l.trim_start().starts_with('{'))
        .context("no JSON line from the PyTorch script")?;
    serde_json::from_str(line).context("parsing the PyTorch script's JSON")
}

fn print_comparison(report: &Value, torch: bool) {
    println!();
    println!(
        "{:<30} {:>12} {:>12} {:>8}",
        "case (median ms)",
        "pano-nn",
        if torch { "PyTorch" } else { "" },
        if torch { "ratio" } else { "" }
    );
    for key in KEYS {
        let ours = report[key].as_f64();
        let theirs = report["torch"][key].as_f64();
        let fmt = |v: Option<f64>| v.map(|v| format!("{v:.1}")).unwrap_or_else(|| "-".into());
        let ratio = match (ours, theirs) {
            (Some(a), Some(b)) => format!("{:.2}", a / b),
            _ => String::new(),
        };
        println!(
            "{:<30} {:>12} {:>12} {:>8}",
            key,
            fmt(ours),
            if torch { fmt(theirs) } else { String::new() },
            ratio
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pano_learn::effects_model::EnsembleFile;
    use pano_learn::net::NetSpec;
    use std::path::Path;

    /// `ENSEMBLE_NETS` names, in order, a benchmark network of each member of the shipped
    /// ensemble with that member's architecture.
    #[test]
    fn the_ensemble_bench_follows_the_shipped_ensemble() {
        let models = Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
        let read = |p: &Path| std::fs::read_to_string(p).expect("committed model file");
        let f: EnsembleFile =
            serde_json::from_str(&read(&models.join("effects.ensemble.json"))).expect("ensemble");
        assert_eq!(f.members.len(), ENSEMBLE_NETS.len());
        let nets = pano_nn::bench::project_networks();
        for (m, name) in f.members.iter().zip(ENSEMBLE_NETS) {
            let spec: NetSpec =
                serde_json::from_str(&read(&models.join(&m.model).with_extension("json")))
                    .expect("member spec");
            let (_, bench) = nets
                .iter()
                .find(|(n, _)| n == name)
                .expect("benchmark network");
            assert_eq!(
                (
                    &spec.unet.channels,
                    spec.unet.bottleneck,
                    spec.unet.in_channels
                ),
                (&bench.channels, bench.bottleneck, bench.in_channels),
                "{} against {name}",
                m.model.display()
            );
        }
    }
}
