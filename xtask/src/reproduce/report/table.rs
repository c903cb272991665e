//! The tables: each cell pools a method's runs over the seeds; printed as Markdown.

use super::RunResult;
use crate::reproduce::paper::PaperRow;
use crate::reproduce::profile::{METHODS, Method, Profile, RowSpec, TableKind, TableSpec, Zoo};
use crate::reproduce::runner::RunRecord;
use battle::scripted_intention::IntentionKind;
use serde::Serialize;
use std::fmt::Write as _;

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
    /// Our number as the report prints it (`not run`, or the seeds that finished).
    pub ours: String,
    /// The cell as the report prints it: `ours` and the paper's number.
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
    (method, kind): (Method, IntentionKind),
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
            && e.intention == kind
            && e.zoo == row.zoo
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
    let paper = row.paper.filter(|_| kind == IntentionKind::Learned);
    let paper = paper.map(|p: PaperRow| PaperValue {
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
        None => ours.clone(),
    };
    Cell {
        method: match kind {
            IntentionKind::Learned => method.label().to_owned(),
            IntentionKind::Scripted => format!("{}, scripted intention", method.label()),
        },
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
        ours,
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
    /// The victims attacked (`trained`, `cloned` or `dt` in `summary.json`).
    pub victims: Zoo,
    /// BATTLE, PA-AD, SA-RL.
    pub cells: Vec<Cell>,
    /// BATTLE's perfect-intention attack of the same setting (the main table of a profile with
    /// `ceiling_seeds`).
    pub ceiling: Option<Cell>,
}

/// Fills `spec` from the runs; `main` also fills each row's perfect-intention cell.
pub fn fill_table(
    spec: &TableSpec,
    records: &[RunRecord],
    results: &[Option<RunResult>],
    profile: &Profile,
    main: bool,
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
                victims: row.zoo,
                cells: METHODS
                    .iter()
                    .enumerate()
                    .map(|(i, &m)| {
                        let seeds = profile.seeds_for(row, m).len();
                        cell(row, i, (m, IntentionKind::Learned), records, results, seeds)
                    })
                    .collect(),
                ceiling: (main && row.zoo == Zoo::Trained && !profile.ceiling_seeds.is_empty())
                    .then(|| {
                        let scripted = (Method::Battle, IntentionKind::Scripted);
                        let seeds = profile.ceiling_seeds.len();
                        cell(row, 0, scripted, records, results, seeds)
                    }),
            })
            .collect(),
    }
}

/// The table as Markdown, its first columns chosen by `kind`.
pub fn table_markdown(table: &Table, kind: TableKind) -> String {
    let (head, key): (&str, fn(&TableRow) -> String) = match kind {
        TableKind::Feedback => ("| Environment | Feedback |", |r| {
            format!("| {} | {} |", environment_label(r), r.feedback)
        }),
        TableKind::Budget => ("| Environment | Feedback | ε |", |r| {
            format!(
                "| {} | {} | {} |",
                environment_label(r),
                r.feedback,
                r.budget
            )
        }),
        TableKind::Tasks => ("| Task | Scenario | Feedback |", |r| {
            format!(
                "| {}{} | {} | {} |",
                r.task,
                r.victims.label(),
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
            "| {} | {} | {} | {} |",
            environment_label(r),
            r.feedback,
            r.budget,
            cells.join(" | ")
        );
    }
    s
}

/// The paper's name of a scenario (`opposite behavior`).
pub fn scenario_label(cli: &str) -> &str {
    match cli {
        "opposite" => "opposite behavior",
        other => other,
    }
}

/// A row's environment as every table names it: `task (scenario)`, and `, cloned victim` for a
/// robustness row.
pub fn environment_label(r: &TableRow) -> String {
    format!(
        "{} ({}){}",
        r.task,
        scenario_label(&r.scenario),
        r.victims.label()
    )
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
    fn table6_has_a_robustness_row_per_cell_against_the_cloned_victims() {
        let p = crate::reproduce::profile::profile("table6").unwrap();
        let t = fill_table(&p.tables[0], &[], &[], &p, true);
        let md = table_markdown(&t, TableKind::Feedback);
        let line = |start: &str| {
            md.lines()
                .find(|l| l.starts_with(start))
                .unwrap()
                .to_owned()
        };
        let trained = line("| drawer-open (manipulation) | 3000 |");
        assert!(trained.contains("not run (paper 65.7%"), "{trained}");
        let cloned = line("| drawer-open (manipulation), cloned victim | 3000 |");
        assert!(
            cloned.contains("not run") && !cloned.contains("paper"),
            "{cloned}"
        );
        let faucet = line("| faucet-close (opposite behavior), cloned victim | 1000 |");
        assert!(!faucet.contains("paper"), "{faucet}");
        assert_eq!(
            t.rows.iter().filter(|r| r.victims == Zoo::Cloned).count(),
            2
        );
        // No perfect-intention cell in the robustness rows.
        assert!(
            t.rows
                .iter()
                .all(|r| r.ceiling.is_some() == (r.victims == Zoo::Trained))
        );
    }
}
