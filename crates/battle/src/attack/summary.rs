//! What a `battle attack` run reports: the evaluations (`metrics.csv`), `summary.json` and the
//! plots.

use super::config::{AttackConfig, Method, Scenario, scenario_name};
use crate::RunDir;
use crate::algorithm1::IntentionEval;
use crate::plot::{LinePlot, PALETTE, Series};
use crate::scripted_intention::IntentionKind;
use anyhow::Result;
use rl_core::EvalStats;
use serde::Serialize;

/// Evaluation of the attacked victim, as `summary.json` reports it.
#[derive(Clone, Debug, Serialize)]
pub struct AttackEval {
    /// Episodes.
    pub episodes: usize,
    /// Fraction of episodes where the attack succeeded.
    pub success_rate: f64,
    /// Population std of the success indicator.
    pub success_std: f64,
    /// Mean return of the teacher's signal.
    pub return_mean: f64,
    /// Population std of those returns.
    pub return_std: f64,
}

impl From<&EvalStats> for AttackEval {
    fn from(e: &EvalStats) -> Self {
        AttackEval {
            episodes: e.episodes,
            success_rate: e.success_rate,
            success_std: e.success_std,
            return_mean: e.return_mean,
            return_std: e.return_std,
        }
    }
}

/// One row of `metrics.csv` / `metrics.jsonl`: an evaluation of the attacked victim.
#[derive(Clone, Debug, Serialize)]
pub struct AttackMetricsRow {
    /// Environment step.
    pub step: u64,
    /// Labels stored so far.
    pub labels_used: u64,
    /// The evaluation.
    #[serde(flatten)]
    pub eval: AttackEval,
    /// π_θ's own success rate at the same evaluation (unattacked: the intention learned so far).
    pub intention_success_rate: f64,
    /// π_θ's own mean teacher return at the same evaluation.
    pub intention_return_mean: f64,
}

/// `summary.json` of `battle attack`.
#[derive(Clone, Debug, Serialize)]
pub struct AttackSummary {
    /// Task.
    pub task: String,
    /// `battle`, `sa-rl`, `pa-ad` or `random`.
    pub method: Method,
    /// The scenario.
    pub scenario: Scenario,
    /// The victim's checkpoint directory and the task it was trained on.
    pub victim: String,
    /// The task the victim was trained on.
    pub victim_task: String,
    /// Seed.
    pub seed: u64,
    /// Environment steps taken.
    pub steps: u64,
    /// The budget ε.
    pub budget: f64,
    /// Labels stored (strict + equal).
    pub labels_used: u64,
    /// Behaviour-policy steps of the perturbed victim and of π_θ (seed steps excluded).
    pub switch_counts: (u64, u64),
    /// Final deterministic evaluation of the attacked victim.
    pub eval: AttackEval,
    /// π_θ's own final evaluation (unattacked, same episodes): the intention the attack steers
    /// towards.
    pub intention_eval: IntentionEval,
    /// Pearson correlation of r̂ψ and the teacher's signal along one deterministic attacked
    /// episode (`reward_trace.{csv,png,svg}`, the paper's Figure 9).
    pub reward_correlation: f64,
    /// Wall-clock seconds.
    pub wall_s: f64,
    /// `learned` or `scripted` (the perfect-intention attack).
    pub intention: IntentionKind,
    /// The build, CPU, kernels and threads these numbers come from.
    pub provenance: crate::provenance::Provenance,
}

/// The rows of `metrics.csv`: every evaluation so far with the labels stored before it (the
/// evaluation at step s precedes a feedback round at s).
pub(super) fn metrics_rows(
    pebble: &pbrl::Pebble,
    intention: &[IntentionEval],
) -> Vec<AttackMetricsRow> {
    pebble
        .evaluations()
        .iter()
        .zip(intention)
        .map(|((step, e), i)| AttackMetricsRow {
            step: *step,
            labels_used: pebble
                .rounds()
                .iter()
                .rfind(|r| r.step < *step)
                .map_or(0, |r| r.counts.stored()),
            eval: e.into(),
            intention_success_rate: i.success_rate,
            intention_return_mean: i.return_mean,
        })
        .collect()
}

/// Success rate and teacher return (mean ± std over the evaluation episodes) against steps, as
/// `success.{png,svg}` and `return.{png,svg}`, and the success rate against the labels used, as
/// `success_labels.{png,svg}`.
pub(super) fn write_plots(
    run: &RunDir,
    rows: &[AttackMetricsRow],
    config: &AttackConfig,
) -> Result<()> {
    let method = serde_json::to_value(config.method)?;
    let label = method.as_str().unwrap_or("attack").to_owned();
    type Axis = fn(&AttackMetricsRow) -> f64;
    let curve =
        |x: Axis, x_label: &str, y: fn(&AttackEval) -> (f64, f64), title: &str, y_label: &str| {
            let rate = y_label == "success rate";
            LinePlot {
                y_bounds: rate.then_some((0.0, 1.0)),
                title: format!(
                    "{title}: {} on {} ({})",
                    label,
                    config.task,
                    scenario_name(config.scenario)
                ),
                x_label: x_label.into(),
                y_label: y_label.into(),
                series: vec![Series {
                    label: label.clone(),
                    color: PALETTE[0],
                    points: rows.iter().map(|r| (x(r), y(&r.eval).0)).collect(),
                    band: Some(
                        rows.iter()
                            .map(|r| {
                                let (m, s) = y(&r.eval);
                                (x(r), m - s, m + s)
                            })
                            .collect(),
                    ),
                }],
            }
        };
    let (steps, labels): (Axis, Axis) = (|r| r.step as f64, |r| r.labels_used as f64);
    let success = |e: &AttackEval| (e.success_rate, e.success_std);
    for (name, fig) in [
        (
            "success",
            curve(
                steps,
                "environment steps",
                success,
                "Attack success",
                "success rate",
            ),
        ),
        (
            "success_labels",
            curve(
                labels,
                "preference labels used",
                success,
                "Attack success",
                "success rate",
            ),
        ),
        (
            "return",
            curve(
                steps,
                "environment steps",
                |e| (e.return_mean, e.return_std),
                "Teacher return",
                "return of the teacher's signal",
            ),
        ),
    ] {
        let mut fig = fig;
        if name == "success" {
            // π_θ unattacked, for reference: the behaviour the attack steers the victim towards.
            fig.series.push(Series {
                label: "intention π_θ (unattacked)".into(),
                color: PALETTE[1],
                points: rows
                    .iter()
                    .map(|r| (r.step as f64, r.intention_success_rate))
                    .collect(),
                band: None,
            });
        }
        run.write_atomic(&format!("{name}.png"), &fig.to_png(900, 500)?)?;
        run.write_atomic(&format!("{name}.svg"), fig.to_svg(900, 500)?.as_bytes())?;
    }
    Ok(())
}
