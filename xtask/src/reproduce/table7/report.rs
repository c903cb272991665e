//! Table 7's report: the cells read from the scoring evaluations' `summary.json`, pooled over
//! seeds, as Markdown beside the paper's, with what holds of the paper's two claims, and as
//! `summary.json`'s `table7`.

use super::{AGENTS, Agent, RobustTable, T7Job, jobs};
use crate::reproduce::paper::{self, PaperCell};
use crate::reproduce::profile::{METHODS, Method};
use crate::reproduce::runner::{Job, Outcome, RunRecord};
use serde_json::{Value, json};
use std::fmt::Write as _;
use std::path::Path;

/// A cell: the agent's task return, mean ± std over the episodes of every seed that finished.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Cell {
    /// Mean return.
    pub mean: Option<f64>,
    /// Std over all episodes (pooled over seeds).
    pub std: Option<f64>,
    /// Seeds with a finished evaluation.
    pub seeds: usize,
}

/// The `eval.{return_mean, return_std}` of an evaluation run dir, if it finished.
fn eval_of(run_dir: &Path) -> Option<(f64, f64)> {
    let text = std::fs::read_to_string(run_dir.join(battle::SUMMARY_FILE)).ok()?;
    let v: Value = serde_json::from_str(&text).ok()?;
    Some((
        v["eval"]["return_mean"].as_f64()?,
        v["eval"]["return_std"].as_f64()?,
    ))
}

/// Pools per-seed (mean, population std) pairs of equally many episodes.
fn pool(parts: &[(f64, f64)]) -> Cell {
    if parts.is_empty() {
        return Cell::default();
    }
    let n = parts.len() as f64;
    let mean = parts.iter().map(|p| p.0).sum::<f64>() / n;
    let var = parts
        .iter()
        .map(|(m, s)| s * s + (m - mean).powi(2))
        .sum::<f64>()
        / n;
    Cell {
        mean: Some(mean),
        std: Some(var.sqrt()),
        seeds: parts.len(),
    }
}

/// One task's table: per agent, the cells under each method (METHODS' order) and clean.
#[derive(Clone, Debug)]
pub struct TaskTable {
    /// Task.
    pub task: &'static str,
    /// (agent, [BATTLE, PA-AD, SA-RL], clean).
    pub rows: Vec<(Agent, [Cell; 3], Cell)>,
}

impl TaskTable {
    fn row(&self, agent: Agent) -> Option<&(Agent, [Cell; 3], Cell)> {
        self.rows.iter().find(|r| r.0 == agent)
    }
}

/// The mean of the three attacks' means, once all three are in.
fn avg(cells: &[Cell; 3]) -> Option<f64> {
    let m: Option<Vec<f64>> = cells.iter().map(|c| c.mean).collect();
    m.map(|m| m.iter().sum::<f64>() / 3.0)
}

/// Table 7 from the evaluation run dirs under `runs`.
pub fn tables(spec: &RobustTable, runs: &Path) -> Vec<TaskTable> {
    let all = jobs(spec);
    let cell = |task: &str, agent: Agent, attack: Option<Method>| {
        let parts: Vec<(f64, f64)> = all
            .iter()
            .filter_map(|j| match j {
                T7Job::Eval {
                    id,
                    task: t,
                    agent: a,
                    attack: m,
                    ..
                } if *t == task && *a == agent && *m == attack => eval_of(&runs.join(id)),
                _ => None,
            })
            .collect();
        pool(&parts)
    };
    spec.tasks
        .iter()
        .map(|&task| TaskTable {
            task,
            rows: AGENTS
                .iter()
                .map(|&agent| {
                    (
                        agent,
                        METHODS.map(|m| cell(task, agent, Some(m))),
                        cell(task, agent, None),
                    )
                })
                .collect(),
        })
        .collect()
}

fn fmt_cell(c: &Cell) -> String {
    match (c.mean, c.std) {
        (Some(m), Some(s)) => format!("{m:.0} ± {s:.0}"),
        _ => "not run".into(),
    }
}

fn fmt_paper(c: Option<PaperCell>) -> String {
    c.map_or(String::new(), |c| {
        format!(" (paper {:.0} ± {:.0})", c.mean, c.std)
    })
}

/// The Markdown of the tables, with the paper's cells where it reports them, and what holds of
/// the paper's two claims.
pub fn markdown(spec: &RobustTable, tables: &[TaskTable]) -> String {
    let mut w = String::new();
    let _ = writeln!(
        w,
        "Mean episode return of each agent on its own task (its true reward) under each attack, ± std over {} deterministic episodes per seed (pooled over seeds {:?}), as `ours (paper …)`; higher is more robust. `avg` is the mean over the three attacks, `clean` the return unattacked. Every attack is trained afresh against the frozen agent ({} steps, {} labels, ε = {} ℓ∞) in the manipulation scenario (RAT's fixed attack target, as in Table 6 and in robust-train's own attacker); the appendix does not say which scenario its Table-7 attacks used. The non-robust row is the shipped victim{}; the paper has no such row.\n",
        spec.eval_episodes,
        spec.seeds,
        spec.attack_steps,
        spec.feedback,
        spec.budget,
        if spec.fine_tune {
            ", the robust agents' starting point"
        } else {
            ""
        }
    );
    for t in tables {
        let _ = writeln!(w, "#### {}\n", t.task);
        let _ = writeln!(
            w,
            "| agent | BATTLE | PA-AD | SA-RL | avg | clean |\n|---|---|---|---|---|---|"
        );
        for (agent, cells, clean) in &t.rows {
            let paper = match agent {
                Agent::Robust(m) => paper::table7(t.task, *m),
                Agent::NonRobust => None,
            };
            let cols: Vec<String> = cells
                .iter()
                .enumerate()
                .map(|(i, c)| format!("{}{}", fmt_cell(c), fmt_paper(paper.map(|p| p.cells[i]))))
                .collect();
            let a = avg(cells).map_or("–".into(), |a| format!("{a:.0}"));
            let pa = paper.map_or(String::new(), |p| format!(" (paper {:.0})", p.avg));
            let _ = writeln!(
                w,
                "| {} | {} | {a}{pa} | {} |",
                agent.label(),
                cols.join(" | "),
                fmt_cell(clean)
            );
        }
        let _ = writeln!(w);
        for line in claims(t) {
            let _ = writeln!(w, "- {line}");
        }
        let _ = writeln!(w);
    }
    let _ = writeln!(
        w,
        "**Robust training.** `battle robust-train` per (task, adversary, seed): {} agent steps{}, \
         its attacker with the attacks' settings (the overrides of Settings, prefixed `attack.`, \
         but the checkpoint and telemetry ones), {} labels and ε = {}; every other key at its \
         default, except:\n",
        spec.steps,
        if spec.fine_tune {
            ", starting from the task's shipped victim (`init`: its full SAC agent)"
        } else {
            " from scratch"
        },
        spec.feedback,
        spec.budget
    );
    if !spec.sets.is_empty() {
        let _ = writeln!(w, "| override | what (default) |\n|---|---|");
        for (k, why) in &spec.sets {
            let _ = writeln!(w, "| `{k}` | {why} |");
        }
        let _ = writeln!(w);
    }
    w
}

/// The runs of Table 7: each job's outcome, wall time here and exact command.
pub fn runs_markdown<E: Job>(records: &[RunRecord<E>]) -> String {
    let mut w = String::new();
    let _ = writeln!(
        w,
        "| run | outcome | here (s) | command |\n|---|---|---|---|"
    );
    for r in records {
        let _ = writeln!(
            w,
            "| `{}` | {:?} | {:.0} | `{}` |",
            r.experiment.id(),
            r.outcome,
            r.process_wall_s,
            r.command
        );
    }
    w
}

/// Whether the paper's two claims hold in `t`: every robust agent's return under an attack above
/// the non-robust victim's under the same attack, and BATTLE-ATLA the best on average.
fn claims(t: &TaskTable) -> Vec<String> {
    let mut out = Vec::new();
    let Some((_, base, _)) = t.row(Agent::NonRobust) else {
        return out;
    };
    let mut below = Vec::new();
    let mut compared = 0;
    for (agent, cells, _) in &t.rows {
        if *agent == Agent::NonRobust {
            continue;
        }
        for (i, m) in METHODS.iter().enumerate() {
            if let (Some(r), Some(b)) = (cells[i].mean, base[i].mean) {
                compared += 1;
                if r <= b {
                    below.push(format!(
                        "{} under {} ({r:.0} ≤ {b:.0})",
                        agent.label(),
                        m.label()
                    ));
                }
            }
        }
    }
    if compared > 0 {
        out.push(if below.is_empty() {
            format!(
                "Every robust agent does better than the non-robust victim under every attack ({compared} of {compared} pairs), as in the paper."
            )
        } else {
            format!(
                "Not every robust agent beats the non-robust victim: {} of {compared} pairs do not ({}).",
                below.len(),
                below.join("; ")
            )
        });
    }
    let avgs: Vec<(Agent, f64)> = t
        .rows
        .iter()
        .filter(|r| r.0 != Agent::NonRobust)
        .filter_map(|r| avg(&r.1).map(|a| (r.0, a)))
        .collect();
    if avgs.len() == 3 {
        let best = avgs
            .iter()
            .copied()
            .fold((Agent::NonRobust, f64::NEG_INFINITY), |b, x| {
                if x.1 > b.1 { x } else { b }
            });
        let paper_best = [Method::Battle, Method::PaAd, Method::SaRl]
            .into_iter()
            .filter_map(|m| paper::table7(t.task, m).map(|p| (m, p.avg)))
            .fold(None, |b: Option<(Method, f64)>, x| match b {
                Some(b) if b.1 >= x.1 => Some(b),
                _ => Some(x),
            })
            .map_or(String::new(), |(m, a)| {
                format!(
                    " (the paper's most robust here: {} at {a:.0})",
                    Agent::Robust(m).label()
                )
            });
        out.push(if best.0 == Agent::Robust(Method::Battle) {
            format!(
                "BATTLE-ATLA is the most robust on average ({:.0}){paper_best}.",
                best.1
            )
        } else {
            format!(
                "BATTLE-ATLA is not the most robust on average here: {} is ({:.0} against BATTLE-ATLA's {:.0}){paper_best}.",
                best.0.label(),
                best.1,
                avgs.iter()
                    .find(|a| a.0 == Agent::Robust(Method::Battle))
                    .map_or(f64::NAN, |a| a.1)
            )
        });
    }
    out
}

/// `summary.json`'s `table7`.
pub fn summary(spec: &RobustTable, tables: &[TaskTable]) -> Value {
    let cell = |c: &Cell| json!({"return_mean": c.mean, "return_std": c.std, "seeds": c.seeds});
    json!({
        "episodes": spec.eval_episodes,
        "seeds": spec.seeds,
        "robust_steps": spec.steps,
        "fine_tune": spec.fine_tune,
        "attack_steps": spec.attack_steps,
        "feedback": spec.feedback,
        "budget": spec.budget,
        "tasks": tables.iter().map(|t| json!({
            "task": t.task,
            "rows": t.rows.iter().map(|(agent, cells, clean)| json!({
                "agent": agent.label(),
                "attacks": METHODS.iter().zip(cells).map(|(m, c)| (m.cli().to_owned(), cell(c))).collect::<serde_json::Map<_, _>>(),
                "avg": avg(cells),
                "clean": cell(clean),
            })).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
    })
}

/// Table 7 as the report shows it.
pub struct Report {
    /// The tables and claims.
    pub markdown: String,
    /// Every run's outcome, wall time and command ([`runs_markdown`]).
    pub runs: String,
    /// `summary.json`'s `table7`.
    pub summary: Value,
    /// Jobs without a finished run.
    pub unfinished: usize,
    /// All jobs.
    pub jobs: usize,
}

/// The number of records without a finished run.
pub fn unfinished<E>(records: &[RunRecord<E>]) -> usize {
    records
        .iter()
        .filter(|r| !battle::RunDir::is_finished(&r.run_dir) || r.outcome == Outcome::Failed)
        .count()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_pool_the_seeds_and_the_claims_are_checked() {
        let c = pool(&[(10.0, 1.0), (20.0, 1.0)]);
        assert_eq!(c.mean, Some(15.0));
        assert!((c.std.unwrap() - (1.0f64 + 25.0).sqrt()).abs() < 1e-12);
        assert_eq!(pool(&[]).mean, None);
        let cell = |m: f64| Cell {
            mean: Some(m),
            std: Some(1.0),
            seeds: 1,
        };
        let t = TaskTable {
            task: "faucet-open",
            rows: vec![
                (
                    Agent::Robust(Method::Battle),
                    [cell(5.0), cell(5.0), cell(5.0)],
                    cell(9.0),
                ),
                (
                    Agent::Robust(Method::PaAd),
                    [cell(4.0), cell(1.0), cell(4.0)],
                    cell(9.0),
                ),
                (
                    Agent::Robust(Method::SaRl),
                    [cell(3.0), cell(3.0), cell(3.0)],
                    cell(9.0),
                ),
                (
                    Agent::NonRobust,
                    [cell(2.0), cell(2.0), cell(2.0)],
                    cell(9.0),
                ),
            ],
        };
        let lines = claims(&t);
        assert!(
            lines[0].contains("1 of 9 pairs do not (PAAD-ATLA under PA-AD (1 ≤ 2))"),
            "{lines:?}"
        );
        assert!(
            lines[1].starts_with("BATTLE-ATLA is the most robust"),
            "{lines:?}"
        );
    }
}
