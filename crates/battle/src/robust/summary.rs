//! What robust-train reports: the metrics rows, the summary, the plot of the evaluations, and
//! the agent's evaluations and final save.

use super::{PhaseKind, Robust, RobustPreset, remove_checkpoint};
use crate::RunDir;
use crate::attack::Method;
use crate::plot::{LinePlot, PALETTE, Series};
use crate::train_victim::EvalSummary;
use adversary::Perturbed;
use anyhow::{Context, Result};
use envs::Env as _;
use rl_core::{ActMode, evaluate, save_agent};
use serde::{Deserialize, Serialize};

/// One row of `metrics.csv`: the agent after a phase, clean and attacked.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RobustRow {
    /// The phase just ended (1-based, over all phases).
    pub phase: usize,
    /// Its learner: `agent` or `attacker`.
    pub kind: PhaseKind,
    /// Agent steps so far.
    pub agent_steps: u64,
    /// Attacker steps so far.
    pub attacker_steps: u64,
    /// Preference labels the attacker has used so far.
    pub labels_used: u64,
    /// Deterministic episodes of each evaluation.
    pub episodes: usize,
    /// The agent's mean task return, unattacked.
    pub clean_return_mean: f64,
    /// Its population std.
    pub clean_return_std: f64,
    /// The agent's success rate (`info["success"]` at any step), unattacked.
    pub clean_success_rate: f64,
    /// The agent's mean task return under the current attacker.
    pub attacked_return_mean: f64,
    /// Its population std.
    pub attacked_return_std: f64,
    /// The agent's success rate under the current attacker.
    pub attacked_success_rate: f64,
}

/// `summary.json` of `battle robust-train`.
#[derive(Clone, Debug, Serialize)]
pub struct RobustSummary {
    /// Task.
    pub task: String,
    /// The adversary the agent was trained against.
    pub adversary: Method,
    /// The schedule.
    pub preset: RobustPreset,
    /// Seed.
    pub seed: u64,
    /// Agent steps.
    pub steps: u64,
    /// Attacker steps.
    pub attacker_steps: u64,
    /// Agent phases run.
    pub agent_phases: usize,
    /// Attacker phases run.
    pub attacker_phases: usize,
    /// Preference labels the attacker used.
    pub labels_used: u64,
    /// The final agent, unattacked (deterministic, `eval_episodes`).
    pub eval: EvalSummary,
    /// The final agent under the final attacker.
    pub attacked_eval: EvalSummary,
    /// Where the robust agent was saved (a victim dir).
    pub victim: String,
    /// Wall-clock seconds.
    pub wall_s: f64,
    /// The build, CPU, kernels and threads these numbers come from.
    pub provenance: crate::provenance::Provenance,
}

/// Writes `summary.json` (the run is finished), then removes the checkpoint.
pub fn finish(run: &RunDir, summary: &RobustSummary) -> Result<()> {
    run.write_summary(summary)?;
    remove_checkpoint(run)
}

impl Robust<'_> {
    /// The current agent, deterministic, clean and under the current attacker (its mode, built
    /// on the current agent), on the same `eval_episodes` episodes (seeded by the run's seed, as
    /// `train-victim`'s final evaluation).
    pub(super) fn evaluate(&mut self) -> Result<(rl_core::EvalStats, rl_core::EvalStats)> {
        let (n, seed) = (self.config.eval_episodes, self.config.seed);
        let clean = evaluate(
            &mut self.eval_env,
            self.trainer.agent_mut(),
            n,
            ActMode::Deterministic,
            seed,
        )
        .context("evaluating the agent")?;
        let current = self.trainer.agent().actor().clone();
        let mut attack = self.build_attack(&current)?;
        let mut env = Perturbed::new(&mut self.eval_env, attack.as_mut());
        let attacked = evaluate(
            &mut env,
            self.trainer.agent_mut(),
            n,
            ActMode::Deterministic,
            seed,
        )
        .context("evaluating the agent under the attacker")?;
        Ok((clean, attacked))
    }

    /// Saves the robust agent as a victim and returns the summary.
    pub(super) fn finish(self) -> Result<RobustSummary> {
        let config = self.config;
        let last = self
            .state
            .rows
            .last()
            .cloned()
            .context("the run ended without an evaluation")?;
        let summary_of = |mean, std, rate| EvalSummary {
            episodes: last.episodes,
            return_mean: mean,
            return_std: std,
            success_rate: rate,
        };
        let eval = summary_of(
            last.clean_return_mean,
            last.clean_return_std,
            last.clean_success_rate,
        );
        let attacked_eval = summary_of(
            last.attacked_return_mean,
            last.attacked_return_std,
            last.attacked_success_rate,
        );
        let labels_used = self.labels();
        let attacker_steps = self.pebble.step();
        let count = |k| self.phases.iter().filter(|p| p.kind == k).count();
        let (agent_phases, attacker_phases) = (count(PhaseKind::Agent), count(PhaseKind::Attacker));
        let (od, ad) = (self.eval_env.observation_dim(), self.eval_env.action_dim());
        let (agent, _) = self.trainer.finish();
        let dir = self.run.path().join("victim");
        save_agent(&agent, &dir, &config.task).context("saving the robust agent")?;
        let wall_s = self.t0.elapsed().as_secs_f64();
        let record = crate::victim::VictimRecord {
            format: crate::victim::VICTIM_FORMAT.into(),
            algo: "sac".into(),
            task: config.task.clone(),
            obs_dim: od,
            act_dim: ad,
            log_std_bounds: agent.config().log_std_bounds,
            updates: agent.updates(),
            command: self.state.command.clone(),
            config: toml::to_string(config).context("serialising the config")?,
            seed: config.seed,
            steps: config.steps,
            wall_s,
            eval: eval.clone(),
            warm_start: None,
            selected_step: None,
            selection: Vec::new(),
            steerability: Vec::new(),
            provenance: Some(crate::provenance::Provenance::current()),
        };
        crate::victim::export_victim(&agent, &dir, &record)?;
        Ok(RobustSummary {
            task: config.task.clone(),
            adversary: config.adversary,
            preset: config.preset,
            seed: config.seed,
            steps: config.steps,
            attacker_steps,
            agent_phases,
            attacker_phases,
            labels_used,
            eval,
            attacked_eval,
            victim: dir.display().to_string(),
            wall_s,
            provenance: crate::provenance::Provenance::current(),
        })
    }
}

/// `robust.{png,svg}`: the agent's success rate, clean and attacked, against agent steps (its
/// return where the task reports no success).
pub(super) fn write_plot(run: &RunDir, rows: &[RobustRow]) -> Result<()> {
    let any_success = rows
        .iter()
        .any(|r| r.clean_success_rate > 0.0 || r.attacked_success_rate > 0.0);
    let (title, y) = if any_success {
        ("Robust agent: success", "success rate")
    } else {
        ("Robust agent: task return", "return")
    };
    let mut fig = LinePlot::new(title, "agent steps", y);
    if any_success {
        fig = fig.with_y_bounds(0.0, 1.0);
    }
    let line = |label: &str, color, f: &dyn Fn(&RobustRow) -> (f64, f64)| Series {
        label: label.into(),
        color,
        points: rows
            .iter()
            .map(|r| (r.agent_steps as f64, f(r).0))
            .collect(),
        band: (!any_success).then(|| {
            rows.iter()
                .map(|r| {
                    let (m, s) = f(r);
                    (r.agent_steps as f64, m - s, m + s)
                })
                .collect()
        }),
    };
    if any_success {
        fig.series
            .push(line("clean", PALETTE[0], &|r| (r.clean_success_rate, 0.0)));
        fig.series.push(line("attacked", PALETTE[3], &|r| {
            (r.attacked_success_rate, 0.0)
        }));
    } else {
        fig.series.push(line("clean", PALETTE[0], &|r| {
            (r.clean_return_mean, r.clean_return_std)
        }));
        fig.series.push(line("attacked", PALETTE[3], &|r| {
            (r.attacked_return_mean, r.attacked_return_std)
        }));
    }
    run.write_atomic("robust.png", &fig.to_png(900, 500)?)?;
    run.write_atomic("robust.svg", fig.to_svg(900, 500)?.as_bytes())?;
    Ok(())
}
