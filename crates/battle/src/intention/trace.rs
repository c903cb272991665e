//! The paper's Figure 9 (\[RAT\] App. G, "Quality of learned reward functions"): the learned reward
//! r̂ψ (ensemble mean, ± the members' std) and the true reward along one deterministic evaluation
//! episode, written as `reward_trace.csv`, `reward_trace.png` and `reward_trace.svg`.
//!
//! The figure shows a *normalized* learned reward. A Bradley–Terry reward is identified only up to
//! an offset, and its scale is set by the logistic temperature rather than by the true reward, so
//! r̂ is aligned affinely to the true reward's scale before plotting: standardised along the
//! episode, then given the true reward's mean and std (r̃ = μ_true + σ_true·(r̂ − μ_r̂)/σ_r̂; the
//! band is scaled by the same σ_true/σ_r̂). The scale is positive, so an r̂ that ranks states the
//! wrong way shows as an inverted curve. The raw values are in the CSV.

use crate::RunDir;
use crate::plot::{LinePlot, PALETTE, Series};
use anyhow::{Context, Result};
use pbrl::RewardTracePoint;
use serde::Serialize;
use std::fmt::Write as _;

/// CSV of the trace.
pub const TRACE_CSV: &str = "reward_trace.csv";
/// PNG of the trace.
pub const TRACE_PNG: &str = "reward_trace.png";
/// SVG of the trace.
pub const TRACE_SVG: &str = "reward_trace.svg";
/// Size of the plots in pixels.
const SIZE: (u32, u32) = (900, 500);

/// The affine map r̃ = `scale`·r̂ + `offset` that puts r̂ on the true reward's scale.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Alignment {
    /// σ_true / σ_r̂ (1 when r̂ is constant along the episode).
    pub scale: f64,
    /// μ_true − scale·μ_r̂.
    pub offset: f64,
}

impl Alignment {
    /// The mean/std-matching alignment of the trace's learned reward to its true reward.
    pub fn fit(trace: &[RewardTracePoint]) -> Alignment {
        let (mu_t, sd_t) = mean_std(trace.iter().map(|p| p.true_reward));
        let (mu_l, sd_l) = mean_std(trace.iter().map(|p| p.learned_reward));
        let scale = if sd_l > 1e-12 { sd_t / sd_l } else { 1.0 };
        Alignment {
            scale,
            offset: mu_t - scale * mu_l,
        }
    }

    /// r̃ of one learned value.
    pub fn apply(&self, learned: f64) -> f64 {
        self.scale * learned + self.offset
    }
}

/// Population mean and std (0, 0 for no values).
fn mean_std(values: impl Iterator<Item = f64> + Clone) -> (f64, f64) {
    let n = values.clone().count();
    if n == 0 {
        return (0.0, 0.0);
    }
    let mean = values.clone().sum::<f64>() / n as f64;
    let var = values.map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64;
    (mean, var.sqrt())
}

/// The trace as CSV: raw and aligned learned reward, band edges, true reward.
pub fn to_csv(trace: &[RewardTracePoint], a: Alignment) -> String {
    let mut s = String::from(
        "t,true_reward,learned_reward,learned_std,learned_aligned,aligned_low,aligned_high\n",
    );
    for p in trace {
        let mid = a.apply(p.learned_reward);
        let half = a.scale * p.learned_std;
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{}",
            p.t,
            p.true_reward,
            p.learned_reward,
            p.learned_std,
            mid,
            mid - half,
            mid + half
        );
    }
    s
}

/// The Figure-9 plot of the trace.
pub fn plot(trace: &[RewardTracePoint], a: Alignment, task: &str, correlation: f64) -> LinePlot {
    let t = |p: &RewardTracePoint| p.t as f64;
    LinePlot {
        title: format!("{task}: learned vs true reward (Pearson r = {correlation:.2})"),
        x_label: "step of the evaluation episode".into(),
        y_label: "reward (true scale)".into(),
        y_bounds: None,
        series: vec![
            Series {
                // No combining accent (r̂) here: the plot's text layout does not compose it.
                label: "learned reward (ensemble mean ± std, aligned)".into(),
                color: PALETTE[0],
                points: trace
                    .iter()
                    .map(|p| (t(p), a.apply(p.learned_reward)))
                    .collect(),
                band: Some(
                    trace
                        .iter()
                        .map(|p| {
                            let (mid, half) = (a.apply(p.learned_reward), a.scale * p.learned_std);
                            (t(p), mid - half, mid + half)
                        })
                        .collect(),
                ),
            },
            Series {
                label: "true reward".into(),
                color: PALETTE[1],
                points: trace.iter().map(|p| (t(p), p.true_reward)).collect(),
                band: None,
            },
        ],
    }
}

/// Writes the CSV, PNG and SVG of the trace into the run dir, atomically; returns the alignment.
pub fn write(
    run: &RunDir,
    trace: &[RewardTracePoint],
    task: &str,
    correlation: f64,
) -> Result<Alignment> {
    let a = Alignment::fit(trace);
    run.write_atomic(TRACE_CSV, to_csv(trace, a).as_bytes())?;
    let fig = plot(trace, a, task, correlation);
    let png = fig
        .to_png(SIZE.0, SIZE.1)
        .context("drawing the reward trace")?;
    run.write_atomic(TRACE_PNG, &png)?;
    let svg = fig
        .to_svg(SIZE.0, SIZE.1)
        .context("drawing the reward trace")?;
    run.write_atomic(TRACE_SVG, svg.as_bytes())?;
    Ok(a)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(t: usize, true_reward: f64, learned_reward: f64) -> RewardTracePoint {
        RewardTracePoint {
            t,
            true_reward,
            learned_reward,
            learned_std: 0.1,
        }
    }

    #[test]
    fn alignment_matches_mean_and_std_and_keeps_the_sign() {
        // learned = (true + 7) / 4: aligning must give the true reward back exactly.
        let trace: Vec<_> = (0..20)
            .map(|t| {
                let y = (t as f64 * 0.7).sin() * 3.0 - 1.0;
                point(t, y, (y + 7.0) / 4.0)
            })
            .collect();
        let a = Alignment::fit(&trace);
        assert!((a.scale - 4.0).abs() < 1e-9, "{a:?}");
        for p in &trace {
            assert!((a.apply(p.learned_reward) - p.true_reward).abs() < 1e-9);
        }
        // An inverted r̂ stays inverted (positive scale).
        let flipped: Vec<_> = trace
            .iter()
            .map(|p| point(p.t, p.true_reward, -p.learned_reward))
            .collect();
        let b = Alignment::fit(&flipped);
        assert!(b.scale > 0.0);
        assert!((b.apply(flipped[3].learned_reward) - trace[3].true_reward).abs() > 1e-3);
        // A constant r̂ is only shifted onto the true mean.
        let flat: Vec<_> = trace
            .iter()
            .map(|p| point(p.t, p.true_reward, 0.5))
            .collect();
        let c = Alignment::fit(&flat);
        assert_eq!(c.scale, 1.0);
        let mean = trace.iter().map(|p| p.true_reward).sum::<f64>() / 20.0;
        assert!((c.apply(0.5) - mean).abs() < 1e-9);
    }

    #[test]
    fn csv_has_a_row_per_step_with_the_band() {
        let trace = vec![point(0, -1.0, 0.2), point(1, -3.0, 0.1)];
        let a = Alignment {
            scale: 2.0,
            offset: -1.0,
        };
        let csv = to_csv(&trace, a);
        let lines: Vec<_> = csv.lines().collect();
        assert_eq!(lines.len(), 3);
        assert_eq!(lines[2], "1,-3,0.1,0.1,-0.8,-1,-0.6000000000000001");
    }
}
