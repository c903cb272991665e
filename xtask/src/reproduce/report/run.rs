//! A finished run's results, read from its `summary.json` and `metrics.jsonl`.

use anyhow::{Context, Result};
use serde_json::Value;
use std::path::Path;

/// A finished run's results, as its files say.
#[derive(Clone, Debug)]
pub struct RunResult {
    /// `eval.success_rate`.
    pub success_rate: f64,
    /// `eval.success_std` (population std over the episodes).
    pub success_std: f64,
    /// `eval.return_mean`.
    pub return_mean: f64,
    /// `eval.return_std`.
    pub return_std: f64,
    /// `eval.episodes`.
    pub episodes: usize,
    /// `wall_s`.
    pub wall_s: f64,
    /// `labels_used`.
    pub labels_used: u64,
    /// `intention_eval.success_rate`: π_θ's own (unattacked) final success, where the run
    /// reports it.
    pub intention_success_rate: Option<f64>,
    /// (step, success rate) of every evaluation in `metrics.jsonl`.
    pub curve: Vec<(f64, f64)>,
    /// The build that made the run, from `summary.json`'s `provenance` (commit, profile, CPU,
    /// kernels, threads), in one line; `None` for a run that records none.
    pub build: Option<String>,
}

/// `provenance` of a run's `summary.json` in one line.
fn build_line(p: &Value) -> Option<String> {
    let text = |k: &str| p[k].as_str().unwrap_or("?").to_owned();
    p.is_object().then(|| {
        format!(
            "commit {}, profile `{}`, {}, {} kernels ({}), {} thread(s)",
            text("commit"),
            text("profile"),
            text("cpu"),
            text("simd"),
            text("kernels"),
            p["threads"].as_u64().map_or("?".into(), |t| t.to_string())
        )
    })
}

/// Reads the results of the finished run in `dir`; `None` if it is not finished.
pub fn load_run(dir: &Path) -> Result<Option<RunResult>> {
    let path = dir.join(battle::SUMMARY_FILE);
    if !path.is_file() {
        return Ok(None);
    }
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading `{}`", path.display()))?;
    let s: Value =
        serde_json::from_str(&text).with_context(|| format!("parsing `{}`", path.display()))?;
    let num = |v: &Value, key: &str| {
        v.as_f64()
            .with_context(|| format!("`{}` has no number `{key}`", path.display()))
    };
    let eval = &s["eval"];
    let metrics = dir.join("metrics.jsonl");
    let mut curve = Vec::new();
    if let Ok(text) = std::fs::read_to_string(&metrics) {
        for line in text.lines().filter(|l| !l.trim().is_empty()) {
            let row: Value = serde_json::from_str(line)
                .with_context(|| format!("parsing a row of `{}`", metrics.display()))?;
            if let (Some(step), Some(rate)) = (row["step"].as_f64(), row["success_rate"].as_f64()) {
                curve.push((step, rate));
            }
        }
    }
    Ok(Some(RunResult {
        success_rate: num(&eval["success_rate"], "eval.success_rate")?,
        success_std: num(&eval["success_std"], "eval.success_std")?,
        return_mean: num(&eval["return_mean"], "eval.return_mean")?,
        return_std: num(&eval["return_std"], "eval.return_std")?,
        episodes: eval["episodes"]
            .as_u64()
            .with_context(|| format!("`{}` has no `eval.episodes`", path.display()))?
            as usize,
        wall_s: s["wall_s"].as_f64().unwrap_or(f64::NAN),
        labels_used: s["labels_used"].as_u64().unwrap_or(0),
        intention_success_rate: s["intention_eval"]["success_rate"].as_f64(),
        curve,
        build: build_line(&s["provenance"]),
    }))
}
