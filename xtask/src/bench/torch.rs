//! `--torch PYTHON`: the PyTorch anchor. Runs `xtask/tools/torch_anchor.py` (the `rl` and `pbrl`
//! rows' work written as the official PyTorch code writes it) with that Python, as rows of suite
//! `torch` named as the Rust rows they mirror, and adds `<row>_over_torch` ratios (Rust time over
//! PyTorch's, same machine, same thread count) for the Rust rows of this run that have a twin.

use super::{Record, Sampling};
use anyhow::{Context, Result, bail};
use serde::Deserialize;
use std::path::Path;
use std::process::Command;

/// The anchor script, relative to the workspace root.
const SCRIPT: &str = "xtask/tools/torch_anchor.py";

/// One record as the script prints it.
#[derive(Deserialize)]
struct TorchRecord {
    name: String,
    threads: usize,
    median_ms: f64,
    gflop_per_s: Option<f64>,
    /// `torch.__version__ (cpu capability)`.
    torch: String,
}

/// The anchor's rows, timed with `python` at `threads` (the script's own warm-up and samples
/// follow `sampling`); `cpu` is this machine's model name.
pub fn run(python: &Path, threads: &[usize], sampling: Sampling, cpu: &str) -> Result<Vec<Record>> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let script = root.join(SCRIPT);
    let mut cmd = Command::new(python);
    cmd.arg(&script)
        .arg("--threads")
        .args(threads.iter().map(usize::to_string))
        .args(["--warmup", &sampling.warmup.to_string()])
        .args(["--samples", &sampling.samples.to_string()]);
    let out = cmd
        .output()
        .with_context(|| format!("--torch: running `{}`", python.display()))?;
    if !out.status.success() {
        bail!(
            "--torch: `{} {}` failed ({}): {}",
            python.display(),
            script.display(),
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    let rows: Vec<TorchRecord> = serde_json::from_slice(&out.stdout)
        .with_context(|| format!("--torch: reading the records `{SCRIPT}` printed"))?;
    Ok(rows
        .into_iter()
        .map(|r| {
            let mut rec = Record::timing("torch", &r.name, r.threads, r.median_ms, None);
            rec.gflop_per_s = r.gflop_per_s;
            rec.cpu = cpu.to_owned();
            rec.simd = r
                .torch
                .split_once('(')
                .map_or("", |(_, c)| c.trim_end_matches(')'))
                .to_lowercase();
            rec.kernels = format!("torch {}", r.torch.split(' ').next().unwrap_or(""));
            rec
        })
        .collect())
}

/// `<row>_over_torch` for every Rust timing row of `records` with a torch twin of the same name
/// and thread count.
pub fn ratios(records: &[Record], anchor: &[Record]) -> Vec<Record> {
    let mut out = Vec::new();
    for r in records.iter().filter(|r| r.suite != "torch") {
        let twin = anchor
            .iter()
            .find(|a| a.name == r.name && a.threads == r.threads);
        if let (Some(ours), Some(theirs)) = (r.median_ms, twin.and_then(|a| a.median_ms)) {
            let mut rec = Record::value(
                &r.suite,
                &format!("{}_over_torch", r.name),
                r.threads,
                ours / theirs,
                "ratio",
            );
            rec.cpu.clone_from(&r.cpu);
            rec.simd.clone_from(&r.simd);
            rec.kernels.clone_from(&r.kernels);
            out.push(rec);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ratios_pair_rows_by_name_and_threads() {
        let ours = vec![
            Record::timing("rl", "sac_update_b1024", 1, 40.0, None),
            Record::timing("rl", "sac_update_b1024", 2, 20.0, None),
            Record::timing("rl", "sac_update_b512", 1, 20.0, None),
            Record::value("rl", "allocs_per_sac_update", 1, 0.0, "allocs"),
        ];
        let torch = vec![
            Record::timing("torch", "sac_update_b1024", 1, 50.0, None),
            Record::timing("torch", "sac_update_b1024", 2, 40.0, None),
        ];
        let r = ratios(&ours, &torch);
        let got: Vec<(&str, usize, f64)> = r
            .iter()
            .map(|r| (r.name.as_str(), r.threads, r.value.unwrap()))
            .collect();
        assert_eq!(
            got,
            [
                ("sac_update_b1024_over_torch", 1, 0.8),
                ("sac_update_b1024_over_torch", 2, 0.5)
            ]
        );
        assert!(
            r.iter()
                .all(|r| r.suite == "rl" && r.unit.as_deref() == Some("ratio"))
        );
    }
}
