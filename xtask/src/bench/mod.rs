//! `cargo xtask bench`: benchmark suites, a printed table and JSON records
//! `{"suite", "name", "threads", "median_ms", "gflop_per_s", "value", "unit"}`.
//!
//! Timings are medians over many samples after a warm-up; thread counts are set by running each
//! case inside a rayon pool of that size (faer splits products on the current pool).

mod adversary_suite;
mod autodiff_suite;
mod battle_suite;
mod envs_suite;
mod pbrl_suite;
mod rl_suite;
mod torch;

use anyhow::{Context, Result, bail};
use clap::Args;
use serde::Serialize;
use std::path::PathBuf;
use std::time::Instant;

/// Options of `cargo xtask bench`.
#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Run only this suite (autodiff, envs, rl, adversary, pbrl or battle).
    #[arg(long)]
    suite: Option<String>,
    /// Write the records as a JSON array to this file.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Thread counts to measure at.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    threads: Vec<usize>,
    /// Fewer samples (for smoke runs; numbers are noisier).
    #[arg(long)]
    quick: bool,
    /// Also time the PyTorch anchor (`xtask/tools/torch_anchor.py`) with this Python (which
    /// must have `torch`): `torch` rows, and `…_over_torch` ratios for the rows it mirrors.
    #[arg(long, value_name = "PYTHON")]
    torch: Option<PathBuf>,
}

/// One benchmark result row.
#[derive(Serialize, Debug, Clone)]
pub struct Record {
    pub suite: String,
    pub name: String,
    pub threads: usize,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub median_ms: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub gflop_per_s: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub value: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub unit: Option<String>,
    /// The CPU's model name, the dense kernels' instruction set and their mode (native or
    /// portable): numbers compare only within one machine (filled in by [`run`]).
    pub cpu: String,
    pub simd: String,
    pub kernels: String,
}

impl Record {
    /// A timing row; `flop` (per call) adds the GFLOP/s column.
    pub fn timing(
        suite: &str,
        name: &str,
        threads: usize,
        median_ms: f64,
        flop: Option<f64>,
    ) -> Record {
        Record {
            suite: suite.into(),
            name: name.into(),
            threads,
            median_ms: Some(median_ms),
            gflop_per_s: flop.map(|f| f / (median_ms * 1e-3) / 1e9),
            value: None,
            unit: None,
            cpu: String::new(),
            simd: String::new(),
            kernels: String::new(),
        }
    }

    /// A value row (counts, rates, sizes).
    pub fn value(suite: &str, name: &str, threads: usize, value: f64, unit: &str) -> Record {
        Record {
            suite: suite.into(),
            name: name.into(),
            threads,
            median_ms: None,
            gflop_per_s: None,
            value: Some(value),
            unit: Some(unit.into()),
            cpu: String::new(),
            simd: String::new(),
            kernels: String::new(),
        }
    }
}

/// Sampling settings shared by the suites.
#[derive(Clone, Copy, Debug)]
pub struct Sampling {
    pub warmup: usize,
    pub samples: usize,
}

/// The median wall time in milliseconds of `f`, each sample timing `calls_per_sample` calls.
pub fn median_ms(s: Sampling, calls_per_sample: usize, mut f: impl FnMut()) -> f64 {
    for _ in 0..s.warmup * calls_per_sample {
        f();
    }
    let mut times: Vec<f64> = (0..s.samples)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..calls_per_sample {
                f();
            }
            t.elapsed().as_secs_f64() * 1e3 / calls_per_sample as f64
        })
        .collect();
    times.sort_by(|a, b| a.total_cmp(b));
    times[times.len() / 2]
}

/// Medians (ms) of `f` and `g` timed in alternation, sample by sample, and the median of their
/// per-pair ratio f/g: robust to the slow drifts of a noisy machine.
pub fn paired_median_ms(s: Sampling, mut f: impl FnMut(), mut g: impl FnMut()) -> (f64, f64, f64) {
    for _ in 0..s.warmup {
        f();
        g();
    }
    let mut tf = Vec::with_capacity(s.samples);
    let mut tg = Vec::with_capacity(s.samples);
    let mut ratio = Vec::with_capacity(s.samples);
    for _ in 0..s.samples {
        let t = Instant::now();
        f();
        let a = t.elapsed().as_secs_f64() * 1e3;
        let t = Instant::now();
        g();
        let b = t.elapsed().as_secs_f64() * 1e3;
        tf.push(a);
        tg.push(b);
        ratio.push(a / b);
    }
    let med = |mut v: Vec<f64>| {
        v.sort_by(|a, b| a.total_cmp(b));
        v[v.len() / 2]
    };
    (med(tf), med(tg), med(ratio))
}

/// Runs `f` inside a rayon pool of `threads` threads.
pub fn with_threads<R: Send>(threads: usize, f: impl FnOnce() -> R + Send) -> Result<R> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .context("building the rayon pool")?;
    Ok(pool.install(f))
}

const SUITES: &[&str] = &["autodiff", "rl", "adversary", "pbrl", "envs", "battle"];

pub fn run(args: &BenchArgs) -> Result<()> {
    if let Some(s) = &args.suite
        && !SUITES.contains(&s.as_str())
    {
        bail!("unknown suite `{s}` (known: {})", SUITES.join(", "));
    }
    if args.threads.contains(&0) {
        bail!("--threads: thread counts must be ≥ 1");
    }
    let sampling = if args.quick {
        Sampling {
            warmup: 2,
            samples: 5,
        }
    } else {
        Sampling {
            warmup: 10,
            samples: 31,
        }
    };
    let wanted = |name: &str| args.suite.as_deref().is_none_or(|s| s == name);
    let mut records = Vec::new();
    if wanted("autodiff") {
        records.extend(autodiff_suite::run(&args.threads, sampling)?);
    }
    if wanted("envs") {
        records.extend(envs_suite::run(sampling)?);
    }
    if wanted("rl") {
        records.extend(rl_suite::run(&args.threads, sampling)?);
    }
    if wanted("adversary") {
        records.extend(adversary_suite::run(&args.threads, sampling)?);
    }
    if wanted("pbrl") {
        records.extend(pbrl_suite::run(&args.threads, sampling)?);
    }
    if wanted("battle") {
        records.extend(battle_suite::run(&args.threads, sampling)?);
    }
    let machine = battle::provenance::Provenance::current();
    for r in &mut records {
        r.cpu.clone_from(&machine.cpu);
        r.simd.clone_from(&machine.simd);
        r.kernels.clone_from(&machine.kernels);
    }
    if let Some(python) = &args.torch {
        let anchor = torch::run(python, &args.threads, sampling, &machine.cpu)?;
        let ratios = torch::ratios(&records, &anchor);
        records.extend(anchor);
        records.extend(ratios);
    }
    println!(
        "machine: {} ({} kernels, {}), {} cores",
        machine.cpu,
        machine.simd,
        machine.kernels,
        std::thread::available_parallelism().map_or(0, |n| n.get())
    );
    print_table(&records);
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&records)?;
        let tmp = path.with_extension("json.tmp");
        std::fs::write(&tmp, text).with_context(|| format!("writing {}", tmp.display()))?;
        std::fs::rename(&tmp, path).with_context(|| format!("renaming to {}", path.display()))?;
        println!("wrote {} records to {}", records.len(), path.display());
    }
    Ok(())
}

fn print_table(records: &[Record]) {
    println!(
        "{:<10} {:<40} {:>7} {:>12} {:>10} {:>14}",
        "suite", "name", "threads", "median_ms", "GFLOP/s", "value"
    );
    for r in records {
        let f =
            |v: Option<f64>, prec: usize| v.map_or(String::from("-"), |v| format!("{v:.prec$}"));
        let value = match (&r.value, &r.unit) {
            (Some(v), Some(u)) => format!("{v:.3} {u}"),
            _ => "-".into(),
        };
        println!(
            "{:<10} {:<40} {:>7} {:>12} {:>10} {:>14}",
            r.suite,
            r.name,
            r.threads,
            f(r.median_ms, 4),
            f(r.gflop_per_s, 1),
            value
        );
    }
}
