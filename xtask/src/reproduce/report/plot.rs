//! The training-curve plots (success rate against steps), drawn to `plots/*.png`.

use super::RunResult;
use crate::reproduce::profile::{METHODS, Method, PlotSpec, Profile};
use crate::reproduce::runner::{RunRecord, write_atomic};
use anyhow::Result;
use battle::plot::{LinePlot, PALETTE, Series};
use battle::scripted_intention::IntentionKind;
use std::path::Path;

/// Success against steps, one series per method, mean ± std across seeds at each evaluation step.
fn plot(
    spec: &PlotSpec,
    profile: &Profile,
    records: &[RunRecord],
    results: &[Option<RunResult>],
) -> Option<LinePlot> {
    let row = &spec.row;
    let mut series = Vec::new();
    let learned = METHODS.map(|m| (m, IntentionKind::Learned));
    let ceiling = (Method::Battle, IntentionKind::Scripted);
    for (k, &(method, intention)) in learned.iter().chain([&ceiling]).enumerate() {
        let curves: Vec<&Vec<(f64, f64)>> = records
            .iter()
            .zip(results)
            .filter(|(r, _)| {
                let e = &r.experiment;
                e.task == row.task
                    && e.scenario == row.scenario
                    && e.feedback == row.feedback
                    && e.budget == row.budget
                    && e.method == method
                    && e.intention == intention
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
            label: match intention {
                IntentionKind::Learned => format!("{} ({} seeds)", method.label(), curves.len()),
                IntentionKind::Scripted => {
                    format!(
                        "{}, scripted intention ({} seeds)",
                        method.label(),
                        curves.len()
                    )
                }
            },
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

/// Draws every plot of `profile` that has runs to `out/plots/<name>.png`: (spec, the file relative
/// to `out`, the plot's title) of each.
pub(super) fn write_plots<'a>(
    profile: &'a Profile,
    out: &Path,
    records: &[RunRecord],
    results: &[Option<RunResult>],
) -> Result<Vec<(&'a PlotSpec, String, String)>> {
    let mut plots = Vec::new();
    for spec in &profile.plots {
        if let Some(fig) = plot(spec, profile, records, results) {
            let rel = format!("plots/{}.png", spec.name);
            let png = fig
                .to_png(900, 500)
                .map_err(|e| anyhow::anyhow!("drawing `{rel}`: {e}"))?;
            write_atomic(&out.join(&rel), &png)?;
            plots.push((spec, rel, fig.title));
        }
    }
    Ok(plots)
}
