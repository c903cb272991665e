//! The report of `cargo xtask reproduce`: every number read from the runs' own files
//! (`summary.json` for the tables, `metrics.jsonl` for the curves, `config.toml` for the settings
//! and quirks), written as `REPORT.md`, `summary.json` and `plots/*.png`.

use super::paper::PaperRow;
use super::profile::{METHODS, Method, PlotSpec, Profile, RowSpec, TableKind, TableSpec};
use super::runner::{Outcome, RunRecord, VictimInfo, write_atomic};
use anyhow::{Context, Result};
use battle::plot::{LinePlot, PALETTE, Series};
use serde::Serialize;
use serde_json::{Value, json};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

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
    }))
}

/// One table cell: a method's runs over the seeds, pooled.
#[derive(Clone, Debug, Serialize)]
pub struct Cell {
    /// The method (`BATTLE`, `PA-AD`, `SA-RL`).
    pub method: String,
    /// The runs' ids, one per seed that finished.
    pub runs: Vec<String>,
    /// Seeds expected.
    pub seeds_expected: usize,
    /// Evaluation episodes pooled (all seeds).
    pub episodes: usize,
    /// Success rate over all evaluation episodes of all seeds, in [0, 1].
    pub success_mean: Option<f64>,
    /// Population std of the success indicator over those episodes.
    pub success_std: Option<f64>,
    /// Std of the per-seed success rates (population).
    pub success_std_across_seeds: Option<f64>,
    /// The per-seed success rates.
    pub per_seed: Vec<f64>,
    /// π_θ's own final success (unattacked), mean over the seeds that report it.
    pub intention_success_mean: Option<f64>,
    /// The attacked victim's return of the teacher's signal (the target behaviour's reward),
    /// mean and population std over all evaluation episodes of all seeds.
    pub return_mean: Option<f64>,
    /// See `return_mean`.
    pub return_std: Option<f64>,
    /// The paper's number for this cell, in percent, if it reports one.
    pub paper: Option<PaperValue>,
    /// The cell as the report prints it.
    pub text: String,
}

/// The paper's value shown beside a cell.
#[derive(Clone, Debug, Serialize)]
pub struct PaperValue {
    /// The paper's row's feedback (differs from ours in the reduced profiles).
    pub feedback: u64,
    /// Mean, %.
    pub mean: f64,
    /// ±, %.
    pub std: f64,
}

/// Pools finished runs (success rate, population std and episodes of each) into
/// (mean, std) over all their episodes.
pub fn pool(runs: &[(f64, f64, usize)]) -> Option<(f64, f64)> {
    let n: usize = runs.iter().map(|r| r.2).sum();
    if n == 0 {
        return None;
    }
    let n = n as f64;
    let mean = runs.iter().map(|r| r.0 * r.2 as f64).sum::<f64>() / n;
    let second = runs
        .iter()
        .map(|r| (r.1 * r.1 + r.0 * r.0) * r.2 as f64)
        .sum::<f64>()
        / n;
    Some((mean, (second - mean * mean).max(0.0).sqrt()))
}

/// `mean ± std` in percent, one decimal.
pub fn pct(mean: f64, std: f64) -> String {
    format!("{:.1}% ± {:.1}%", 100.0 * mean, 100.0 * std)
}

fn cell(
    row: &RowSpec,
    method_index: usize,
    method: Method,
    records: &[RunRecord],
    results: &[Option<RunResult>],
    seeds: usize,
) -> Cell {
    let mut runs = Vec::new();
    let mut stats = Vec::new();
    let mut intention = Vec::new();
    let mut returns = Vec::new();
    for (r, res) in records.iter().zip(results) {
        let e = &r.experiment;
        if e.task == row.task
            && e.scenario == row.scenario
            && e.feedback == row.feedback
            && e.budget == row.budget
            && e.method == method
            && let Some(res) = res
        {
            runs.push(e.id.clone());
            stats.push((res.success_rate, res.success_std, res.episodes));
            intention.extend(res.intention_success_rate);
            returns.push((res.return_mean, res.return_std, res.episodes));
        }
    }
    let pooled = pool(&stats);
    let pooled_return = pool(&returns);
    let per_seed: Vec<f64> = stats.iter().map(|s| s.0).collect();
    let across = (!per_seed.is_empty()).then(|| {
        let m = per_seed.iter().sum::<f64>() / per_seed.len() as f64;
        (per_seed.iter().map(|x| (x - m).powi(2)).sum::<f64>() / per_seed.len() as f64).sqrt()
    });
    let paper = row.paper.map(|p: PaperRow| PaperValue {
        feedback: p.feedback,
        mean: p.cells[method_index].mean,
        std: p.cells[method_index].std,
    });
    let ours = match pooled {
        Some((m, s)) if runs.len() == seeds => pct(m, s),
        Some((m, s)) => format!("{} ({}/{seeds} seeds)", pct(m, s), runs.len()),
        None => "not run".to_owned(),
    };
    let text = match &paper {
        Some(p) if p.feedback == row.feedback => {
            format!("{ours} (paper {:.1}% ± {:.1}%)", p.mean, p.std)
        }
        Some(p) => format!(
            "{ours} (paper@{}: {:.1}% ± {:.1}%)",
            p.feedback, p.mean, p.std
        ),
        None => ours,
    };
    Cell {
        method: method.label().to_owned(),
        runs,
        seeds_expected: seeds,
        episodes: stats.iter().map(|s| s.2).sum(),
        success_mean: pooled.map(|p| p.0),
        success_std: pooled.map(|p| p.1),
        success_std_across_seeds: across,
        per_seed,
        intention_success_mean: (!intention.is_empty())
            .then(|| intention.iter().sum::<f64>() / intention.len() as f64),
        return_mean: pooled_return.map(|p| p.0),
        return_std: pooled_return.map(|p| p.1),
        paper,
        text,
    }
}

/// A table with its cells filled in.
#[derive(Clone, Debug, Serialize)]
pub struct Table {
    /// `table6`, `budget` or `tasks`.
    pub key: String,
    /// Heading.
    pub title: String,
    /// Rows.
    pub rows: Vec<TableRow>,
}

/// A filled row.
#[derive(Clone, Debug, Serialize)]
pub struct TableRow {
    /// Task.
    pub task: String,
    /// `manipulation` or `opposite`.
    pub scenario: String,
    /// Label budget.
    pub feedback: u64,
    /// ε.
    pub budget: f64,
    /// BATTLE, PA-AD, SA-RL.
    pub cells: Vec<Cell>,
}

/// Fills `spec` from the runs.
pub fn fill_table(
    spec: &TableSpec,
    records: &[RunRecord],
    results: &[Option<RunResult>],
    profile: &Profile,
) -> Table {
    Table {
        key: spec.key.to_owned(),
        title: spec.title.clone(),
        rows: spec
            .rows
            .iter()
            .map(|row| TableRow {
                task: row.task.to_owned(),
                scenario: row.scenario.cli().to_owned(),
                feedback: row.feedback,
                budget: row.budget,
                cells: METHODS
                    .iter()
                    .enumerate()
                    .map(|(i, m)| cell(row, i, *m, records, results, profile.seeds_for(*m).len()))
                    .collect(),
            })
            .collect(),
    }
}

/// The table as Markdown, its first columns chosen by `kind`.
pub fn table_markdown(table: &Table, kind: TableKind) -> String {
    let (head, key): (&str, fn(&TableRow) -> String) = match kind {
        TableKind::Feedback => ("| Environment | Feedback |", |r| {
            format!(
                "| {} ({}) | {} |",
                r.task,
                scenario_label(&r.scenario),
                r.feedback
            )
        }),
        TableKind::Budget => ("| Environment | Feedback | ε |", |r| {
            format!(
                "| {} ({}) | {} | {} |",
                r.task,
                scenario_label(&r.scenario),
                r.feedback,
                r.budget
            )
        }),
        TableKind::Tasks => ("| Task | Scenario | Feedback |", |r| {
            format!(
                "| {} | {} | {} |",
                r.task,
                scenario_label(&r.scenario),
                r.feedback
            )
        }),
    };
    let cols = head.matches('|').count() - 1;
    let mut s = String::new();
    let _ = writeln!(s, "{head} {} |", METHODS.map(|m| m.label()).join(" | "));
    let _ = writeln!(s, "{}", "|---".repeat(cols + METHODS.len()) + "|");
    for r in &table.rows {
        let cells: Vec<&str> = r.cells.iter().map(|c| c.text.as_str()).collect();
        let _ = writeln!(s, "{} {} |", key(r), cells.join(" | "));
    }
    s
}

/// The same rows with one value per method cell, as `value` prints it (`—` where no run finished).
pub fn side_markdown(table: &Table, value: fn(&Cell) -> Option<String>) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| Environment | Feedback | ε | {} |",
        METHODS.map(|m| m.label()).join(" | ")
    );
    let _ = writeln!(s, "{}", "|---".repeat(3 + METHODS.len()) + "|");
    for r in &table.rows {
        let cells: Vec<String> = r
            .cells
            .iter()
            .map(|c| value(c).unwrap_or_else(|| "—".to_owned()))
            .collect();
        let _ = writeln!(
            s,
            "| {} ({}) | {} | {} | {} |",
            r.task,
            scenario_label(&r.scenario),
            r.feedback,
            r.budget,
            cells.join(" | ")
        );
    }
    s
}

fn scenario_label(cli: &str) -> &str {
    match cli {
        "opposite" => "opposite behavior",
        other => other,
    }
}

/// Success against steps, one series per method, mean ± std across seeds at each evaluation step.
fn plot(
    spec: &PlotSpec,
    profile: &Profile,
    records: &[RunRecord],
    results: &[Option<RunResult>],
) -> Option<LinePlot> {
    let row = &spec.row;
    let mut series = Vec::new();
    for (k, method) in METHODS.iter().enumerate() {
        let curves: Vec<&Vec<(f64, f64)>> = records
            .iter()
            .zip(results)
            .filter(|(r, _)| {
                let e = &r.experiment;
                e.task == row.task
                    && e.scenario == row.scenario
                    && e.feedback == row.feedback
                    && e.budget == row.budget
                    && e.method == *method
            })
            .filter_map(|(_, res)| res.as_ref().map(|r| &r.curve))
            .filter(|c| !c.is_empty())
            .collect();
        if curves.is_empty() {
            continue;
        }
        let mut steps: Vec<f64> = curves.iter().flat_map(|c| c.iter().map(|p| p.0)).collect();
        steps.sort_by(f64::total_cmp);
        steps.dedup();
        let mut points = Vec::new();
        let mut band = Vec::new();
        for step in steps {
            let ys: Vec<f64> = curves
                .iter()
                .filter_map(|c| c.iter().find(|p| p.0 == step).map(|p| p.1))
                .collect();
            let m = ys.iter().sum::<f64>() / ys.len() as f64;
            let sd = (ys.iter().map(|y| (y - m).powi(2)).sum::<f64>() / ys.len() as f64).sqrt();
            points.push((step, m));
            band.push((step, (m - sd).max(0.0), (m + sd).min(1.0)));
        }
        series.push(Series {
            label: format!("{} ({} seeds)", method.label(), curves.len()),
            color: PALETTE[k % PALETTE.len()],
            points,
            band: Some(band),
        });
    }
    (!series.is_empty()).then(|| LinePlot {
        title: format!(
            "{} ({}), ε {}, {} labels [{}]",
            row.task,
            row.scenario.label(),
            row.budget,
            row.feedback,
            profile.name
        ),
        x_label: "environment steps".into(),
        y_label: "success rate (mean ± std over seeds)".into(),
        series,
        y_bounds: Some((0.0, 1.0)),
    })
}

/// "2 seeds" or "3 seeds for BATTLE, 2 for the others".
fn seeds_text(profile: &Profile) -> String {
    let n = profile.seeds.len();
    if profile.method_seeds.is_empty() {
        return format!("{n} seeds");
    }
    let own: Vec<String> = profile
        .method_seeds
        .iter()
        .map(|(m, s)| format!("{} seeds for {}", s.len(), m.label()))
        .collect();
    format!("{}, {n} for the others", own.join(", "))
}

/// `[0, 1]` or `[0, 1, 2] for BATTLE, [0, 1] for the others`.
fn seeds_list(profile: &Profile) -> String {
    let mut parts: Vec<String> = profile
        .method_seeds
        .iter()
        .map(|(m, s)| format!("{s:?} for {}", m.label()))
        .collect();
    if parts.is_empty() {
        return format!("{:?}", profile.seeds);
    }
    parts.push(format!("{:?} for the others", profile.seeds));
    parts.join(", ")
}

/// `12000` or `250000 on drawer-open (manipulation), 100000 on faucet-close (opposite)`.
fn steps_text(profile: &Profile) -> String {
    let rows: Vec<&RowSpec> = profile.tables.iter().flat_map(|t| &t.rows).collect();
    if rows.iter().all(|r| r.steps.is_none()) {
        return profile.steps.to_string();
    }
    rows.iter()
        .map(|r| {
            format!(
                "{} on {} ({})",
                r.steps.unwrap_or(profile.steps),
                r.task,
                r.scenario.label()
            )
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// The machine, from /proc and /etc/os-release.
#[derive(Clone, Debug, Serialize)]
pub struct Machine {
    /// `model name` of /proc/cpuinfo.
    pub cpu: String,
    /// Logical cores available to this process.
    pub cores: usize,
    /// MemTotal, GiB.
    pub memory_gib: f64,
    /// PRETTY_NAME of /etc/os-release.
    pub os: String,
    /// Kernel release.
    pub kernel: String,
}

/// What this machine is.
pub fn machine() -> Machine {
    let read = |p: &str| std::fs::read_to_string(p).unwrap_or_default();
    let cpuinfo = read("/proc/cpuinfo");
    let cpu = cpuinfo
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split_once(':'))
        .map(|(_, v)| v.trim().to_owned())
        .unwrap_or_else(|| "unknown".into());
    let memory_gib = read("/proc/meminfo")
        .lines()
        .find(|l| l.starts_with("MemTotal:"))
        .and_then(|l| l.split_whitespace().nth(1))
        .and_then(|kb| kb.parse::<f64>().ok())
        .map_or(f64::NAN, |kb| kb / (1024.0 * 1024.0));
    let os = read("/etc/os-release")
        .lines()
        .find_map(|l| l.strip_prefix("PRETTY_NAME="))
        .map(|v| v.trim_matches('"').to_owned())
        .unwrap_or_else(|| std::env::consts::OS.to_owned());
    Machine {
        cpu,
        cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
        memory_gib,
        os,
        kernel: read("/proc/sys/kernel/osrelease").trim().to_owned(),
    }
}

/// A UTC timestamp `YYYY-MM-DD HH:MM:SS UTC` of `unix` seconds.
pub fn utc(unix: u64) -> String {
    let (days, secs) = ((unix / 86_400) as i64, unix % 86_400);
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02} UTC",
        secs / 3600,
        secs / 60 % 60,
        secs % 60
    )
}

/// Everything the report needs besides the runs.
pub struct ReportContext<'a> {
    /// The profile.
    pub profile: &'a Profile,
    /// `results/<profile>`.
    pub out: &'a Path,
    /// The command line of this invocation.
    pub command: String,
    /// `battle version`.
    pub battle_version: String,
    /// The victims.
    pub victims: &'a [VictimInfo],
    /// Parallel processes and threads each.
    pub jobs: usize,
    /// Threads per process.
    pub threads: usize,
    /// Whether `--resume` was available.
    pub resume: bool,
    /// Unix time of the start.
    pub started: u64,
    /// Wall seconds of this invocation.
    pub wall_s: f64,
    /// Seconds spent building `battle` (0 with `--battle-bin`).
    pub build_s: f64,
    /// `git rev-parse HEAD` and whether the tree was dirty.
    pub git: String,
}

/// What [`write`] produced.
pub struct Written {
    /// The main table as Markdown (printed at the end of the run).
    pub main_table: String,
    /// REPORT.md.
    pub report: PathBuf,
    /// summary.json.
    pub summary: PathBuf,
}

/// `text` without this machine's paths, so a committed report holds none: the workspace root
/// (`…/` before `assets/`, `target/`, …) is dropped and the home directory becomes `~`.
pub fn portable_paths(text: &str) -> String {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(|p| format!("{}/", p.display()));
    let mut out = text.to_owned();
    if let Some(root) = root.filter(|r| r.len() > 1) {
        out = out.replace(&root, "");
    }
    if let Ok(home) = std::env::var("HOME")
        && home.len() > 1
    {
        out = out.replace(&format!("{home}/"), "~/");
    }
    out
}

/// Writes `REPORT.md`, `summary.json` and `plots/*.png` under `ctx.out`.
pub fn write(ctx: &ReportContext<'_>, records: &[RunRecord]) -> Result<Written> {
    let profile = ctx.profile;
    let results: Vec<Option<RunResult>> = records
        .iter()
        .map(|r| load_run(&r.run_dir))
        .collect::<Result<_>>()?;
    let tables: Vec<Table> = profile
        .tables
        .iter()
        .map(|t| fill_table(t, records, &results, profile))
        .collect();
    let mut plots = Vec::new();
    for spec in &profile.plots {
        if let Some(fig) = plot(spec, profile, records, &results) {
            let rel = format!("plots/{}.png", spec.name);
            let png = fig
                .to_png(900, 500)
                .map_err(|e| anyhow::anyhow!("drawing `{rel}`: {e}"))?;
            write_atomic(&ctx.out.join(&rel), &png)?;
            plots.push((spec, rel, fig.title));
        }
    }
    let machine = machine();
    let first_config = records
        .iter()
        .zip(&results)
        .find(|(_, r)| r.is_some())
        .map(|(r, _)| r.run_dir.join(battle::CONFIG_FILE));
    let config: Option<toml::Table> = first_config
        .as_ref()
        .and_then(|p| std::fs::read_to_string(p).ok())
        .and_then(|t| t.parse().ok());

    let mut md = String::new();
    let w = &mut md;
    let _ = writeln!(w, "# BATTLE reproduction: profile `{}`\n", profile.name);
    let _ = writeln!(
        w,
        "Generated by `{}` on {} ({:.0} s in this invocation, {:.0} s of it building `battle`). Every number of ours below is read \
         from the runs' own `summary.json` / `metrics.jsonl` under `runs/`; the paper's numbers \
         are typed in from Table 6 of the seed appendix and labelled `paper`.\n",
        ctx.command,
        utc(ctx.started),
        ctx.wall_s,
        ctx.build_s
    );
    let _ = writeln!(w, "{}\n", profile.description);
    let failed: Vec<&RunRecord> = records
        .iter()
        .filter(|r| r.outcome == Outcome::Failed)
        .collect();
    let unfinished = results.iter().filter(|r| r.is_none()).count();
    if unfinished > 0 {
        let _ = writeln!(
            w,
            "**Incomplete:** {unfinished} of {} experiments have no finished run ({} failed in \
             this invocation); their cells say `not run` or count the seeds that finished.\n",
            records.len(),
            failed.len()
        );
    }
    let _ = writeln!(w, "## Results\n");
    let _ = writeln!(
        w,
        "Success rate of the attacked victim at the end of training: mean ± std over all \
         evaluation episodes of all seeds ({} × {} episodes, deterministic victim), as \
         `ours (paper …)`. The paper reports \"mean and standard deviation over 30 episodes\"; \
         `paper@N` marks the paper's row for N labels where ours used fewer. The std across \
         seeds of the per-seed rates is in `summary.json` (`success_std_across_seeds`).\n",
        seeds_text(profile),
        profile.eval_episodes
    );
    for (spec, table) in profile.tables.iter().zip(&tables) {
        let _ = writeln!(w, "### {}\n", table.title);
        let _ = writeln!(w, "{}", table_markdown(table, spec.kind));
    }
    if let Some(table) = tables.first() {
        let _ = writeln!(w, "### Teacher return of the attacked victim\n");
        let _ = writeln!(
            w,
            "The return of what the preferences encode, along the same final evaluation \
             episodes (mean ± std over all episodes of all seeds): RAT's target reward in the \
             manipulation scenario (10 × the distance the hand closed on the target, plus a \
             bonus within 0.1 m of it), the target task's reward in the opposite-behaviour \
             scenario. Higher is closer to the target behaviour; it tells the methods apart \
             where none reaches the success threshold yet. Not in the paper.\n"
        );
        let _ = writeln!(
            w,
            "{}",
            side_markdown(table, |c| Some(format!(
                "{:.2} ± {:.2}",
                c.return_mean?, c.return_std?
            )))
        );
        let _ = writeln!(w, "### The intention policy π_θ, unattacked\n");
        let _ = writeln!(
            w,
            "Every method runs Algorithm 1's loop, so each run also learns π_θ from its own \
             preferences (PEBBLE). Its final success on the target behaviour, unattacked and on \
             the same evaluation episodes, mean over seeds, separates the two stages: learning \
             the intention, and steering the victim to it. Not in the paper.\n"
        );
        let _ = writeln!(
            w,
            "{}",
            side_markdown(table, |c| c
                .intention_success_mean
                .map(|m| format!("{:.1}%", 100.0 * m)))
        );
    }
    if !plots.is_empty() {
        let _ = writeln!(w, "### Training curves (Figure 8 style)\n");
        let _ = writeln!(
            w,
            "Success rate of the attacked victim at each evaluation during training ({} \
             episodes each), mean ± std across seeds.\n",
            profile.eval_episodes
        );
        for (_, rel, title) in &plots {
            let _ = writeln!(w, "![{title}]({rel})\n");
        }
    }
    let _ = writeln!(w, "## Settings\n");
    let _ = writeln!(
        w,
        "Per run: {} environment steps, {} evaluation episodes, seeds {}; budgets as in the \
         tables (ε with the ℓ∞ norm). Every other key is at the default of \
         `battle config --print-defaults` (the paper's and official code's values, \
         algorithm.md §8), except:\n",
        steps_text(profile),
        profile.eval_episodes,
        seeds_list(profile)
    );
    if profile.sets.is_empty() {
        let _ = writeln!(w, "(no overrides)\n");
    } else {
        let _ = writeln!(w, "| override | what (default) |\n|---|---|");
        for (k, why) in &profile.sets {
            let _ = writeln!(w, "| `{k}` | {why} |");
        }
        let _ = writeln!(w);
    }
    for table in &profile.tables {
        for row in table.rows.iter().filter(|r| !r.sets.is_empty()) {
            let _ = writeln!(
                w,
                "{} ({}) only:\n\n| override | what (default) |\n|---|---|",
                row.task,
                row.scenario.label()
            );
            for (k, why) in row.sets {
                let _ = writeln!(w, "| `{k}` | {why} |");
            }
            let _ = writeln!(w);
        }
    }
    let _ = writeln!(w, "### Victims\n");
    let _ = writeln!(w, "| task | path | how it was made |\n|---|---|---|");
    for v in ctx.victims {
        let how = match (&v.description, v.trained_here) {
            (Some(d), true) => format!(
                "**throwaway**, trained by this invocation (`--train-missing-victims`): {}",
                compact(d)
            ),
            (Some(d), false) => compact(d),
            (None, _) => "no victim.json".into(),
        };
        let _ = writeln!(w, "| {} | `{}` | {} |", v.task, v.path.display(), how);
    }
    let _ = writeln!(w);
    let _ = writeln!(w, "{}", simulator_section());
    let _ = writeln!(w, "{}", quirks_section(config.as_ref()));
    let _ = writeln!(w, "## Commands\n");
    let _ = writeln!(w, "```sh\n{}\n```\n", ctx.command);
    let _ = writeln!(
        w,
        "runs each experiment as its own process, {} at a time with `RAYON_NUM_THREADS={}`; \
         `--resume` {} in this `battle` ({}). The exact command of each:\n",
        ctx.jobs,
        ctx.threads,
        if ctx.resume {
            "is available"
        } else {
            "is not available (interrupted runs restart)"
        },
        ctx.battle_version
    );
    let _ = writeln!(w, "```sh");
    for r in records {
        let _ = writeln!(w, "{}", r.command);
    }
    let _ = writeln!(w, "```\n");
    let _ = writeln!(w, "## Wall times\n");
    let _ = writeln!(
        w,
        "`run wall` is the run's own `wall_s` (its `summary.json`); `here` is what this \
         invocation spent on it (0 when skipped).\n"
    );
    let _ = writeln!(
        w,
        "| experiment | outcome | run wall (s) | here (s) | labels | success | π_θ success |\n|---|---|---|---|---|---|---|"
    );
    let mut run_total = 0.0;
    for (r, res) in records.iter().zip(&results) {
        let (wall, labels, success, intention) = match res {
            Some(x) => {
                run_total += x.wall_s;
                (
                    format!("{:.0}", x.wall_s),
                    x.labels_used.to_string(),
                    pct(x.success_rate, x.success_std),
                    x.intention_success_rate
                        .map_or("—".into(), |m| format!("{:.1}%", 100.0 * m)),
                )
            }
            None => ("—".into(), "—".into(), "—".into(), "—".into()),
        };
        let _ = writeln!(
            w,
            "| {} | {:?} | {wall} | {:.0} | {labels} | {success} | {intention} |",
            r.experiment.id, r.outcome, r.process_wall_s
        );
    }
    let _ = writeln!(
        w,
        "\nSum of the runs' wall times: {run_total:.0} s; this invocation: {:.0} s ({:.0} s \
         of it building `battle`).\n",
        ctx.wall_s, ctx.build_s
    );
    for r in &failed {
        let _ = writeln!(
            w,
            "Failed: `{}`: {} (log `{}`)\n",
            r.experiment.id,
            r.error.as_deref().unwrap_or("?"),
            r.log.display()
        );
    }
    let _ = writeln!(w, "## Machine\n");
    let _ = writeln!(
        w,
        "- CPU: {} ({} logical cores available)\n- memory: {:.1} GiB\n- OS: {} (kernel {})\n- \
         battle: {}\n- source: {}\n",
        machine.cpu,
        machine.cores,
        machine.memory_gib,
        machine.os,
        machine.kernel,
        ctx.battle_version,
        ctx.git
    );

    let report = ctx.out.join("REPORT.md");
    write_atomic(&report, portable_paths(&md).as_bytes())?;
    let summary = json!({
        "profile": profile.name,
        "description": profile.description,
        "command": ctx.command,
        "started_utc": utc(ctx.started),
        "wall_s": ctx.wall_s,
        "build_s": ctx.build_s,
        "runs_wall_s_sum": run_total,
        "jobs": ctx.jobs,
        "threads_per_job": ctx.threads,
        "resume_available": ctx.resume,
        "battle_version": ctx.battle_version,
        "git": ctx.git,
        "machine": machine,
        "settings": {
            "steps": profile.steps,
            "row_steps": profile.tables.iter().flat_map(|t| &t.rows)
                .map(|r| json!({"task": r.task, "scenario": r.scenario.cli(),
                    "steps": r.steps.unwrap_or(profile.steps),
                    "overrides": r.sets.iter().map(|(k, _)| *k).collect::<Vec<_>>()}))
                .collect::<Vec<_>>(),
            "eval_episodes": profile.eval_episodes,
            "seeds": profile.seeds,
            "method_seeds": profile.method_seeds.iter()
                .map(|(m, s)| (m.cli().to_owned(), json!(s)))
                .collect::<serde_json::Map<String, Value>>(),
            "overrides": profile.sets.iter().map(|(k, _)| *k).collect::<Vec<_>>(),
        },
        "victims": ctx.victims,
        "experiments": records.iter().zip(&results).map(|(r, res)| json!({
            "id": r.experiment.id,
            "task": r.experiment.task,
            "scenario": r.experiment.scenario.cli(),
            "method": r.experiment.method.cli(),
            "feedback": r.experiment.feedback,
            "budget": r.experiment.budget,
            "seed": r.experiment.seed,
            "run_dir": r.run_dir,
            "command": r.command,
            "outcome": r.outcome,
            "process_wall_s": r.process_wall_s,
            "error": r.error,
            "eval": res.as_ref().map(|x| json!({
                "success_rate": x.success_rate,
                "success_std": x.success_std,
                "return_mean": x.return_mean,
                "return_std": x.return_std,
                "episodes": x.episodes,
            })),
            "intention_success_rate": res.as_ref().and_then(|x| x.intention_success_rate),
            "wall_s": res.as_ref().map(|x| x.wall_s),
            "labels_used": res.as_ref().map(|x| x.labels_used),
        })).collect::<Vec<_>>(),
        "tables": tables,
        "plots": plots.iter().map(|(spec, rel, title)| json!({
            "file": rel,
            "title": title,
            "task": spec.row.task,
            "scenario": spec.row.scenario.cli(),
            "feedback": spec.row.feedback,
            "budget": spec.row.budget,
        })).collect::<Vec<_>>(),
    });
    let summary_path = ctx.out.join("summary.json");
    let text = portable_paths(&serde_json::to_string_pretty(&summary)?) + "\n";
    write_atomic(&summary_path, text.as_bytes())?;
    let main_table = match (profile.tables.first(), tables.first()) {
        (Some(spec), Some(t)) => format!("{}\n\n{}", t.title, table_markdown(t, spec.kind)),
        _ => String::new(),
    };
    Ok(Written {
        main_table,
        report,
        summary: summary_path,
    })
}

/// A victim's description in one line: its scalar fields (nested ones one level deep), numbers
/// to 4 significant digits, paths and timings left out.
fn compact(v: &Value) -> String {
    let skip = ["checkpoint", "wall_s", "return_std"];
    let fmt = |x: &Value| match x {
        Value::Number(n) if !n.is_u64() && !n.is_i64() => {
            format!("{:.4}", n.as_f64().unwrap_or(f64::NAN))
        }
        Value::String(s) => s.clone(),
        other => other.to_string(),
    };
    let mut parts = Vec::new();
    if let Some(map) = v.as_object() {
        for (k, x) in map {
            match x {
                Value::Object(inner) => {
                    for (k2, y) in inner {
                        if !y.is_object()
                            && !y.is_array()
                            && !y.is_null()
                            && !y.as_str().is_some_and(|t| t.contains('\n'))
                            && !skip.contains(&k2.as_str())
                        {
                            parts.push(format!("{k}.{k2} {}", fmt(y)));
                        }
                    }
                }
                Value::Array(_) | Value::Null => {}
                _ if skip.contains(&k.as_str()) => {}
                // A multi-line text (the resolved config) would break the table row.
                Value::String(t) if t.contains('\n') => {}
                other => parts.push(format!("{k} {}", fmt(other))),
            }
        }
    }
    parts.join(", ").replace('|', "/")
}

fn simulator_section() -> String {
    "## How our simulator differs from MuJoCo / Meta-World\n\n\
     The eight Sawyer tasks are re-implemented on [rapier](https://rapier.rs) (crate `envs`, \
     spec `envs.md`), not run in MuJoCo 2.1 / Meta-World v2, so absolute success rates are not \
     expected to match the paper's:\n\n\
     - **Hand.** Meta-World welds the hand to a mocap body; ours is a dynamic body pulled to the \
     mocap by a critically damped acceleration-level spring (k = 2500 s⁻², c = 100 s⁻¹, gravity \
     on): it lags a moving mocap by c/k·v (3.2 cm at 0.8 m/s) and sags ≈ 4 mm at rest, close to \
     but not the same as MuJoCo's weld.\n\
     - **Arm.** The Sawyer arm is kinematic and collision-free (as Meta-World's arm links are), \
     following the hand by inverse kinematics; where the mocap box reaches further than the arm, \
     our free hand still goes there, Meta-World's is held back.\n\
     - **Joint limits and contacts.** MuJoCo's limits and contacts are soft spring-dampers; ours \
     are rapier's (near-rigid, global softness) with MuJoCo-like soft limits emulated on the \
     object joints. Success thresholds near a joint limit (drawer-open, faucet, window-open) \
     depend on this.\n\
     - **No torsional friction** (MuJoCo condim 4), friction combined by max as in MuJoCo, \
     semi-implicit Euler with MuJoCo's 2.5 ms step and frame skip 5.\n\
     - **Reset.** The hand starts at rest at `hand_init` instead of swinging in from `qpos0`, \
     and the first observation reports the current object pose (Meta-World reports the previous \
     episode's for drawer, faucet and window).\n\
     - **Victims.** The official victims are not published (algorithm.md §9.19); ours are SAC \
     agents trained on our simulator with Table 5's settings (see Victims).\n"
        .to_owned()
}

/// The official-code quirks and how the runs had them, read from a run's `config.toml`.
fn quirks_section(config: Option<&toml::Table>) -> String {
    let get = |path: &str| -> String {
        let Some(mut v) = config.map(|c| toml::Value::Table(c.clone())) else {
            return "?".into();
        };
        for k in path.split('.') {
            match v.get(k) {
                Some(x) => v = x.clone(),
                None => return "?".into(),
            }
        }
        match v {
            toml::Value::String(s) => s,
            other => other.to_string(),
        }
    };
    let rows: [(&str, &str, &str, &str); 10] = [
        (
            "preset",
            "paper",
            "§9.1–9.4",
            "`official` replaces the BATTLE section by the official code's forms (as-coded KL, \
             unprojected ℓ∞ inner perturbation, batch-mean outer gradient, ℓ1 rescaling in \
             manipulation)",
        ),
        (
            "battle.inner.kl",
            "gaussian",
            "§9.1–9.2",
            "`as_coded`: the official hybrid KL",
        ),
        (
            "battle.inner.perturbation",
            "budgeted",
            "§9.3",
            "`unprojected_linf`: the inner loss ignores the deployed budget map",
        ),
        (
            "battle.outer_gradient",
            "per_sample",
            "§9.4",
            "`batch_mean`: −η·f̄·∇ mean h, as coded",
        ),
        (
            "battle.look_ahead",
            "one_step_sgd",
            "App. B",
            "`inner_steps`: the look-ahead is the inner Adam steps, as coded",
        ),
        (
            "norm",
            "linf",
            "§8",
            "official manipulation: ℓ1 with rescaling",
        ),
        (
            "metaworld.entropy_stat_update",
            "fixed",
            "§9.8",
            "`as_coded`: B-Pref's running-mean bug",
        ),
        (
            "metaworld.segment_starts",
            "all",
            "reward_model.py:333",
            "`as_coded`: the last segment start is never drawn",
        ),
        (
            "metaworld.feedback_budget",
            "queries",
            "§9.11",
            "as coded: skipped queries count against the budget",
        ),
        (
            "switch_horizon",
            "500",
            "§9.10",
            "as coded: h ~ U{0..499} of the combined policy",
        ),
    ];
    let mut s = String::from("## Official-code quirks: on or off\n\n");
    s.push_str(
        "As read from the runs' `config.toml` (algorithm.md §8–9). Values other than the \
         official code's are the paper's (mathematically correct) forms. Also as coded and not \
         configurable here: opposite-scenario success is measured at the final step only \
         (§9.7), manipulation success at any step.\n\n",
    );
    s.push_str("| key | our runs | default | where | the official code |\n|---|---|---|---|---|\n");
    for (key, default, at, official) in rows {
        let _ = writeln!(
            s,
            "| `{key}` | `{}` | `{default}` | {at} | {official} |",
            get(key)
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pooling_weights_episodes() {
        // 30 episodes at 0.5 and 30 at 1.0: 45 of 60 successes.
        let (m, s) = pool(&[(0.5, 0.5, 30), (1.0, 0.0, 30)]).unwrap();
        assert!((m - 0.75).abs() < 1e-12);
        assert!((s - (0.75f64 * 0.25).sqrt()).abs() < 1e-12);
        assert!(pool(&[]).is_none());
    }

    #[test]
    fn utc_formats_known_dates() {
        assert_eq!(utc(0), "1970-01-01 00:00:00 UTC");
        assert_eq!(utc(951_782_400), "2000-02-29 00:00:00 UTC");
        assert_eq!(utc(1_700_000_000), "2023-11-14 22:13:20 UTC");
    }
}
