//! `battle pbrl`: learns an intention policy from preferences only with PEBBLE (\[RAT\] Alg. 1's
//! PbRL part; algorithm.md §2–3): the agent never sees the true reward, only r̂ψ fitted to a
//! teacher's labels. Evaluates the policy deterministically on the true reward, saves the agent and
//! the reward model, and plots the learned against the true reward along one evaluation episode
//! (the paper's Figure 9).
//!
//! Run dir: `config.toml`, `metrics.csv` + `metrics.jsonl` (one row per feedback round and
//! evaluation), `intention/` (SAC agent, safetensors), `reward_model/` (the ensemble,
//! safetensors), `reward_trace.{csv,png,svg}` and `summary.json` last.

mod metrics;
mod preset;
pub(crate) mod trace;

pub use metrics::{METRICS_CSV, METRICS_JSONL, MetricsLog, MetricsRow};
pub use preset::{ClassicPebble, MetaworldPebble, PebblePreset, classic_preset, metaworld_preset};
pub use trace::{Alignment, TRACE_CSV, TRACE_PNG, TRACE_SVG};

use crate::train_victim::EvalSummary;
use crate::{CommonArgs, RunDir};
use anyhow::{Context, Result, bail};
use envs::{EnvOptions, RescaleAction};
use pbrl::{LabelCounts, PebbleConfig, PebbleProgress, TeacherSpec, run_pebble};
use rl_core::{ActMode, Stream, derive_seed, evaluate, save_agent};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Directory of the trained intention agent inside the run dir.
pub const INTENTION_DIR: &str = "intention";
/// Directory of the trained reward model inside the run dir.
pub const REWARD_MODEL_DIR: &str = "reward_model";

/// Configuration of `battle pbrl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PbrlConfig {
    /// Registered task name (see `envs::task_names()`).
    pub task: String,
    /// Seed of everything random in the run.
    pub seed: u64,
    /// Environment steps (replaces the preset's `num_train_steps`).
    pub steps: u64,
    /// Label budget (replaces the preset's `max_feedback`; what it counts is the preset's
    /// `feedback_budget`: queries asked by default).
    pub feedback: u64,
    /// `scripted`, `noisy:<model>[=value][,…]` (B-Pref's noise models) or `file:PATH` (a labels
    /// file, JSONL `{"query_id", "label"}`; unanswered queries go to `PATH.pending.jsonl`).
    pub teacher: String,
    /// Deterministic evaluation episodes (every evaluation and the final one).
    pub eval_episodes: usize,
    /// Which PEBBLE section to use: `auto` (Sawyer tasks → `metaworld`, others → `classic`).
    pub preset: PebblePreset,
    /// PEBBLE settings for the classic tasks (pendulum-sized).
    pub classic: ClassicPebble,
    /// PEBBLE settings for the Sawyer tasks (the RAT intention policy's).
    pub metaworld: MetaworldPebble,
}

impl Default for PbrlConfig {
    fn default() -> Self {
        PbrlConfig {
            task: "pendulum".into(),
            seed: 0,
            steps: 30_000,
            feedback: 500,
            teacher: "scripted".into(),
            eval_episodes: 10,
            preset: PebblePreset::Auto,
            classic: ClassicPebble::default(),
            metaworld: MetaworldPebble::default(),
        }
    }
}

impl PbrlConfig {
    /// The preset in use (`auto` resolved for the task).
    pub fn resolved_preset(&self) -> PebblePreset {
        self.preset.for_task(&self.task)
    }

    /// The PEBBLE config of the run: the preset's section with `steps`, `feedback` and
    /// `eval_episodes` applied.
    pub fn pebble(&self) -> PebbleConfig {
        let mut c = match self.resolved_preset() {
            PebblePreset::Metaworld => self.metaworld.0.clone(),
            _ => self.classic.0.clone(),
        };
        c.num_train_steps = self.steps;
        c.max_feedback = self.feedback;
        c.num_eval_episodes = self.eval_episodes;
        c
    }

    /// Checks what config resolution cannot: the task exists, the teacher spec parses and its
    /// labels file (if any) reads, the budget and the schedule are valid.
    pub fn validate(&self) -> Result<()> {
        if !envs::task_names().contains(&self.task.as_str()) {
            bail!(
                "unknown task `{}` (tasks: {})",
                self.task,
                envs::task_names().join(", ")
            );
        }
        if self.feedback == 0 {
            bail!("`feedback` must be at least 1 (the label budget)");
        }
        if self.eval_episodes == 0 {
            bail!("`eval_episodes` must be at least 1");
        }
        let spec = TeacherSpec::parse(&self.teacher).context("reading `teacher`")?;
        spec.build().context("setting up the teacher")?;
        self.pebble().validate().with_context(|| {
            format!(
                "checking the `{}` PEBBLE settings",
                self.resolved_preset().name()
            )
        })?;
        Ok(())
    }
}

/// `summary.json` of `battle pbrl`.
#[derive(Clone, Debug, Serialize)]
pub struct PbrlSummary {
    /// Task.
    pub task: String,
    /// Seed.
    pub seed: u64,
    /// Training steps.
    pub steps: u64,
    /// The label budget.
    pub feedback: u64,
    /// The teacher spec.
    pub teacher: String,
    /// `classic` or `metaworld`.
    pub preset: &'static str,
    /// Wall-clock seconds.
    pub wall_s: f64,
    /// Labels stored (strict + equal), at most `feedback`.
    pub labels_used: u64,
    /// What the teacher was asked and answered.
    pub label_counts: LabelCounts,
    /// Feedback rounds run.
    pub feedback_rounds: usize,
    /// Final deterministic evaluation on the true reward (the last `eval` row of `metrics.csv`).
    pub eval: EvalSummary,
    /// Pearson correlation of learned and true reward along the traced episode.
    pub reward_correlation: f64,
    /// The affine map from r̂ to the true reward's scale used in the plot.
    pub reward_alignment: Alignment,
    /// Where the intention agent was saved.
    pub checkpoint: String,
    /// Where the reward model was saved.
    pub reward_model: String,
    /// The Figure-9 plot (PNG; an SVG and a CSV lie beside it).
    pub reward_plot: String,
}

/// Resolves the config, checks it ([`PbrlConfig::validate`]) and only then opens the run dir, so a
/// bad teacher spec or labels file leaves nothing on disk.
pub fn start(args: &CommonArgs) -> Result<(PbrlConfig, RunDir)> {
    let config: PbrlConfig = crate::resolve_config(args)?;
    config.validate()?;
    Ok(crate::start::<PbrlConfig>(args)?)
}

/// Trains with PEBBLE, evaluates, saves the agent and reward model and writes the metrics and
/// the reward trace into `run`.
pub fn run(config: &PbrlConfig, run: &RunDir) -> Result<PbrlSummary> {
    let t0 = Instant::now();
    let options = EnvOptions {
        seed: config.seed,
        ..EnvOptions::default()
    };
    let env = envs::make(&config.task, &options)
        .with_context(|| format!("making task `{}`", config.task))?;
    // PEBBLE's SAC acts in [-1, 1] (the official NormalizedBoxEnv), as train-victim's SAC does.
    let mut env = RescaleAction::new(env).context("rescaling the action space to [-1, 1]")?;
    let spec = TeacherSpec::parse(&config.teacher).context("reading `teacher`")?;
    let mut teacher = spec.build().context("setting up the teacher")?;
    let pebble = config.pebble();
    if config.steps <= pebble.first_feedback_step() {
        eprintln!(
            "pbrl: warning: {} steps end before the first feedback round (step {}): no labels will \
             be asked and r̂ stays untrained",
            config.steps,
            pebble.first_feedback_step()
        );
    }
    let mut log = MetricsLog::default();
    let mut on_progress = |p: &PebbleProgress| {
        match p {
            PebbleProgress::Feedback(r) => eprintln!(
                "pbrl: step {} round {}: {} labels, reward accuracy {:.3} in {} epochs ({:.0} s)",
                r.step,
                r.round,
                r.counts.stored(),
                r.train.accuracy,
                r.train.epochs,
                t0.elapsed().as_secs_f64()
            ),
            PebbleProgress::Eval { step, mean_return } => eprintln!(
                "pbrl: step {step}: eval return {mean_return:.1} ({:.0} s)",
                t0.elapsed().as_secs_f64()
            ),
            PebbleProgress::Episode { .. } => {}
        }
        log.record(p, run);
    };
    let mut report = run_pebble(
        &mut env,
        &mut *teacher,
        &pebble,
        config.seed,
        &mut on_progress,
    )
    .context("training with PEBBLE")?;
    log.finish().context("writing the metrics")?;
    let stats = &report.stats;
    // The same episodes as run_pebble's final evaluation, so `eval` equals its last metrics row.
    let eval = evaluate(
        &mut env,
        &mut report.agent,
        config.eval_episodes,
        ActMode::Deterministic,
        derive_seed(config.seed, Stream::EvalEpisode, stats.steps),
    )
    .context("evaluating the intention policy")?;
    let checkpoint = run.path().join(INTENTION_DIR);
    save_agent(&report.agent, &checkpoint, &config.task).context("saving the intention agent")?;
    let reward_dir = run.path().join(REWARD_MODEL_DIR);
    report
        .reward_model
        .save(&reward_dir)
        .context("saving the reward model")?;
    let alignment = trace::write(
        run,
        &stats.reward_trace,
        &config.task,
        stats.reward_correlation,
    )?;
    Ok(PbrlSummary {
        task: config.task.clone(),
        seed: config.seed,
        steps: stats.steps,
        feedback: config.feedback,
        teacher: config.teacher.clone(),
        preset: config.resolved_preset().name(),
        wall_s: t0.elapsed().as_secs_f64(),
        labels_used: stats.labels_used,
        label_counts: stats.label_counts,
        feedback_rounds: stats.rounds.len(),
        eval: EvalSummary {
            episodes: eval.episodes,
            return_mean: eval.return_mean,
            return_std: eval.return_std,
            success_rate: eval.success_rate,
        },
        reward_correlation: stats.reward_correlation,
        reward_alignment: alignment,
        checkpoint: checkpoint.display().to_string(),
        reward_model: reward_dir.display().to_string(),
        reward_plot: run.path().join(TRACE_PNG).display().to_string(),
    })
}
