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
    /// Wall seconds per phase of the loop, summed over the telemetry rows' `time/<phase>_s`
    /// columns (`scalars.jsonl`), largest first; empty for a run whose rows have none.
    pub phase_seconds: Vec<(String, f64)>,
}

/// The sums of the `time/<phase>_s` columns of the telemetry rows in `dir`, largest first.
fn phase_seconds(dir: &Path) -> Result<Vec<(String, f64)>> {
    use battle::telemetry::{PHASE_TIME_PREFIX, SCALARS_JSONL};
    let path = dir.join(SCALARS_JSONL);
    let Ok(text) = std::fs::read_to_string(&path) else {
        return Ok(Vec::new());
    };
    let mut sums: Vec<(String, f64)> = Vec::new();
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        let row: serde_json::Map<String, Value> = serde_json::from_str(line)
            .with_context(|| format!("parsing a row of `{}`", path.display()))?;
        for (key, v) in &row {
            let Some(phase) = key
                .strip_prefix(PHASE_TIME_PREFIX)
                .and_then(|k| k.strip_suffix("_s"))
            else {
                continue;
            };
            let secs = v.as_f64().unwrap_or(0.0);
            match sums.iter_mut().find(|(p, _)| p == phase) {
                Some((_, s)) => *s += secs,
                None => sums.push((phase.to_owned(), secs)),
            }
        }
    }
    sums.sort_by(|a, b| b.1.total_cmp(&a.1).then_with(|| a.0.cmp(&b.0)));
    Ok(sums)
}

/// The largest phases of `phases` as shares of their sum, e.g. `sac_update 77 %, hooks_update
/// 21 %`: at most `n` of them, each at least 1 %; `—` when there are none.
pub fn phase_shares(phases: &[(String, f64)], n: usize) -> String {
    let total: f64 = phases.iter().map(|(_, s)| s).sum();
    if total <= 0.0 {
        return "—".into();
    }
    let shown: Vec<String> = phases
        .iter()
        .take(n)
        .filter(|(_, s)| *s / total >= 0.01)
        .map(|(p, s)| format!("{p} {:.0} %", 100.0 * s / total))
        .collect();
    shown.join(", ")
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
        phase_seconds: phase_seconds(dir)?,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phase_times_are_summed_over_the_rows_and_shown_as_shares() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(
            dir.path().join(battle::telemetry::SCALARS_JSONL),
            concat!(
                r#"{"step":1000,"steps_per_s":null,"sac/temp":0.1,"time/sac_update_s":6.0,"time/env_step_s":0.5}"#,
                "\n",
                r#"{"step":2000,"steps_per_s":20.0,"time/sac_update_s":6.0,"time/hooks_update_s":3.0,"time/env_step_s":0.02}"#,
                "\n"
            ),
        )
        .unwrap();
        let p = phase_seconds(dir.path()).unwrap();
        let names: Vec<&str> = p.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["sac_update", "hooks_update", "env_step"]);
        assert!((p[2].1 - 0.52).abs() < 1e-12);
        // 12 / 15.52, 3 / 15.52, 0.52 / 15.52 (3.4 %).
        assert_eq!(
            phase_shares(&p, 3),
            "sac_update 77 %, hooks_update 19 %, env_step 3 %"
        );
        assert_eq!(phase_shares(&p, 1), "sac_update 77 %");
        assert_eq!(phase_shares(&[], 3), "—");
        // A run dir without telemetry has no phases.
        assert!(phase_seconds(&dir.path().join("none")).unwrap().is_empty());
    }
}
