//! `battle pbrl`: learns an intention policy from preferences only with PEBBLE (\[RAT\] Alg. 1's
//! PbRL part; docs/algorithm.md §2–3): the agent never sees the true reward, only r̂ψ fitted to a
//! teacher's labels. Evaluates the policy deterministically on the true reward, saves the agent and
//! the reward model, and plots the learned against the true reward along one evaluation episode
//! (the paper's Figure 9).
//!
//! Run dir: `config.toml`, `metrics.csv` + `metrics.jsonl` (one row per feedback round and
//! evaluation), `intention/` (SAC agent, safetensors), `reward_model/` (the ensemble,
//! safetensors), `reward_trace.{csv,png,svg}` and `summary.json` last. While it runs,
//! `checkpoint.safetensors` holds the run's full state every `checkpoint.every` steps; [`resume`]
//! and [`run`] with `resume` continue from it to the result of an uninterrupted run, bit for bit.

mod metrics;
pub(crate) mod preset;
pub(crate) mod trace;

pub use metrics::{METRICS_CSV, METRICS_JSONL, MetricsLog, MetricsRow};
pub use preset::{ClassicPebble, MetaworldPebble, PebblePreset, classic_preset, metaworld_preset};
pub use trace::{Alignment, TRACE_CSV, TRACE_PNG, TRACE_SVG};

use crate::attack::CheckpointConfig;
use crate::step_loop::StepLoop;
use crate::telemetry::TelemetryConfig;
use crate::train_victim::EvalSummary;
use crate::{CommonArgs, RunDir};
use anyhow::{Context, Result, bail};
use envs::{Env, EnvOptions, RescaleAction};
use pbrl::{LabelCounts, PebbleConfig, PebbleProgress, PlainPebble, TeacherSpec};
use rl_core::{ActMode, Stream, derive_seed, evaluate, save_agent};
use serde::{Deserialize, Serialize};
use std::path::Path;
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
    /// file, JSONL `{"query_id", "label"}` with an optional `run_id`; unanswered queries go to
    /// `PATH.pending.jsonl` under the run's id: see [`pbrl::FileTeacher`]). A relative PATH is
    /// made absolute in `config.toml`, so that `--resume` works from any directory.
    pub teacher: String,
    /// With a `file:` teacher: every feedback round waits until the labels file answers all its
    /// queries (`battle label` fills it), so a person can drive the run.
    pub teacher_wait: bool,
    /// The longest wait per round in seconds (0: no limit); then the round's open queries are
    /// answered skip.
    pub teacher_wait_timeout_s: u64,
    /// Deterministic evaluation episodes (every evaluation and the final one).
    pub eval_episodes: usize,
    /// Which PEBBLE section to use: `auto` (Sawyer tasks → `metaworld`, others → `classic`).
    pub preset: PebblePreset,
    /// PEBBLE settings for the classic tasks (pendulum-sized).
    pub classic: ClassicPebble,
    /// PEBBLE settings for the Sawyer tasks (the RAT intention policy's).
    pub metaworld: MetaworldPebble,
    /// Resumable checkpoints (`battle pbrl --resume RUN_DIR`): `every` environment steps
    /// (default 10 000, 0: never).
    pub checkpoint: CheckpointConfig,
    /// Scalar rows (`scalars.jsonl`, TensorBoard events) every `telemetry.every` steps.
    pub telemetry: TelemetryConfig,
}

impl Default for PbrlConfig {
    fn default() -> Self {
        PbrlConfig {
            task: "pendulum".into(),
            seed: 0,
            steps: 30_000,
            feedback: 500,
            teacher: "scripted".into(),
            teacher_wait: false,
            teacher_wait_timeout_s: 0,
            eval_episodes: 10,
            preset: PebblePreset::Auto,
            classic: ClassicPebble::default(),
            metaworld: MetaworldPebble::default(),
            checkpoint: CheckpointConfig::default(),
            telemetry: TelemetryConfig::default(),
        }
    }
}

impl PbrlConfig {
    /// The teacher keys and the seed ([`crate::teacher_wait::TeacherKeys`]).
    pub fn teacher_keys(&self) -> crate::teacher_wait::TeacherKeys<'_> {
        crate::teacher_wait::TeacherKeys {
            spec: &self.teacher,
            wait: self.teacher_wait,
            timeout_s: self.teacher_wait_timeout_s,
            seed: self.seed,
        }
    }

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
        let tasks = envs::all_task_names();
        if !tasks.contains(&self.task) {
            bail!("unknown task `{}` (tasks: {})", self.task, tasks.join(", "));
        }
        if self.feedback == 0 {
            bail!("`feedback` must be at least 1 (the label budget)");
        }
        if self.eval_episodes == 0 {
            bail!("`eval_episodes` must be at least 1");
        }
        let spec = TeacherSpec::parse(&self.teacher).context("reading `teacher`")?;
        spec.build().context("setting up the teacher")?;
        self.teacher_keys().check()?;
        self.pebble().validate().with_context(|| {
            format!(
                "checking the `{}` PEBBLE settings",
                self.resolved_preset().name()
            )
        })?;
        crate::resources::ensure_eval_episodes("eval_episodes", self.eval_episodes)?;
        let env = envs::make(&self.task, &EnvOptions::default())
            .with_context(|| format!("making task `{}`", self.task))?;
        crate::resources::ensure_fits(&[(
            "PEBBLE's replay buffer, labels and batches (`steps`, `feedback`)",
            self.pebble()
                .memory_bytes(env.observation_dim(), env.action_dim()),
        )])?;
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
    /// The build, CPU, kernels and threads these numbers come from.
    pub provenance: crate::provenance::Provenance,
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
/// bad teacher spec or labels file leaves nothing on disk. A `file:` teacher's path is made
/// absolute in `config.toml`. A checkpoint left in the dir by an earlier run is removed: the new
/// run starts from step 0.
pub fn start(args: &CommonArgs) -> Result<(PbrlConfig, RunDir)> {
    let mut config: PbrlConfig = crate::resolve_config(args)?;
    if let Ok(TeacherSpec::File(path)) = TeacherSpec::parse(&config.teacher)
        && path.is_relative()
    {
        let path = std::path::absolute(&path)
            .with_context(|| format!("resolving the labels path `{}`", path.display()))?;
        config.teacher = format!("file:{}", path.display());
    }
    config.validate()?;
    let run = RunDir::create(&args.out, args.force)?;
    run.write_config(&config)?;
    crate::attack::remove_checkpoint(&run)?;
    Ok((config, run))
}

/// The config of the `battle pbrl` run in `run` (its `config.toml`).
pub fn read_run_config(run: &Path) -> Result<PbrlConfig> {
    let path = run.join(crate::CONFIG_FILE);
    let text = autodiff::read_text_file(&path)
        .with_context(|| format!("reading the pbrl run's config `{}`", path.display()))?;
    toml::from_str(&text)
        .with_context(|| format!("parsing the pbrl run's config `{}`", path.display()))
}

/// Opens an interrupted `battle pbrl` run for [`run`] with `resume`: reads and checks its
/// `config.toml` (another command's is refused). A finished run (it has a `summary.json`) is
/// `None`: nothing to do.
pub fn resume(dir: &Path) -> Result<Option<(PbrlConfig, RunDir)>> {
    let Some(config) = crate::run::read_interrupted_run::<PbrlConfig>(dir, "pbrl")? else {
        return Ok(None);
    };
    config
        .validate()
        .with_context(|| format!("checking the config of `{}`", dir.display()))?;
    Ok(Some((config, RunDir::create(dir, false)?)))
}

/// Writes `summary.json` (the run is finished), then removes the checkpoint, no longer needed.
pub fn finish(run: &RunDir, summary: &PbrlSummary) -> Result<()> {
    run.write_summary(summary)?;
    crate::attack::remove_checkpoint(run)
}

/// The progress events a run with this state has reported (but episode ends), in order: an
/// evaluation at step s comes before a feedback round at s (it runs at the episode boundary,
/// the round in the step's learning).
fn past_events(pebble: &pbrl::Pebble) -> Vec<PebbleProgress> {
    let mut events: Vec<(u64, u8, PebbleProgress)> = pebble
        .evaluations()
        .iter()
        .map(|(step, e)| {
            let p = PebbleProgress::Eval {
                step: *step,
                mean_return: e.return_mean,
            };
            (*step, 0, p)
        })
        .chain(
            pebble
                .rounds()
                .iter()
                .map(|r| (r.step, 1, PebbleProgress::Feedback(*r))),
        )
        .collect();
    events.sort_by_key(|e| (e.0, e.1));
    events.into_iter().map(|e| e.2).collect()
}

/// Trains with PEBBLE, evaluates, saves the agent and reward model and writes the metrics and
/// the reward trace into `run`; with `resume`, continues from the run's checkpoint (from step 0
/// if it has none).
///
/// Every `checkpoint.every` steps the loop's whole state ([`pbrl::Pebble::save_state`]: π_θ, r̂ψ,
/// the replay, trajectory and preference buffers, every generator and counter, the rounds and
/// evaluations so far) goes atomically into `checkpoint.safetensors`; a run resumed from it
/// rewrites the metrics files to the checkpointed rows, replays the open episode and ends with
/// the same metrics, models, reward trace and summary (but `wall_s` and the paths) as an
/// uninterrupted one. A `file:` teacher is re-read as it is at resume time, and its pending
/// lines carry the run's id ([`pbrl::run_id`] of the run dir and the seed), the same across
/// resumes.
pub fn run(config: &PbrlConfig, run: &RunDir, resume: bool) -> Result<PbrlSummary> {
    let t0 = Instant::now();
    let options = EnvOptions {
        seed: config.seed,
        ..EnvOptions::default()
    };
    let env = envs::make(&config.task, &options)
        .with_context(|| format!("making task `{}`", config.task))?;
    // PEBBLE's SAC acts in [-1, 1] (the official NormalizedBoxEnv), as train-victim's SAC does.
    let mut env = RescaleAction::new(env).context("rescaling the action space to [-1, 1]")?;
    let pebble_config = config.pebble();
    if config.steps <= pebble_config.first_feedback_step() {
        eprintln!(
            "pbrl: warning: {} steps end before the first feedback round (step {}): no labels will \
             be asked and r̂ stays untrained",
            config.steps,
            pebble_config.first_feedback_step()
        );
    }
    let mut pebble = pbrl::Pebble::new(
        env.observation_dim(),
        env.action_dim(),
        &pebble_config,
        config.seed,
    )?;
    let config_value = serde_json::to_value(config).context("serialising the config")?;
    let (mut steps, _) = StepLoop::open(
        "pbrl",
        run,
        config_value,
        pebble_config.num_train_steps,
        config.checkpoint.every,
        &config.telemetry,
        resume,
        |state| {
            state.scoped("pebble.", |s| pebble.load_state(s))?;
            Ok(pebble.step())
        },
    )?;
    let mut teacher = config
        .teacher_keys()
        .build("pbrl", run.path(), &steps)
        .context("setting up the teacher")?;
    let mut log = MetricsLog::default();
    if resume {
        restore_metrics(&mut log, &pebble, run)?;
    }
    let mut on_progress = |p: &PebbleProgress| {
        print_progress(p, t0);
        log.record(p, run);
    };
    train_in_pieces(
        &mut pebble,
        &mut env,
        &mut *teacher,
        &mut steps,
        &mut on_progress,
        run.path(),
    )?;
    pebble
        .final_evaluation(&mut env, &mut PlainPebble, &mut on_progress)
        .context("training with PEBBLE (the final evaluation)")?;
    log.finish().context("writing the metrics")?;
    write_outputs(config, run, pebble, &mut env, t0)
}

/// The metrics files as the checkpointed run left them (a killed run may have written more).
fn restore_metrics(log: &mut MetricsLog, pebble: &pbrl::Pebble, run: &RunDir) -> Result<()> {
    let past = past_events(pebble);
    for p in &past {
        log.record(p, run);
    }
    if past.is_empty() {
        run.write_atomic(METRICS_CSV, metrics::to_csv(&[]).as_bytes())?;
        run.write_atomic(METRICS_JSONL, b"")?;
    }
    Ok(())
}

/// The stderr line of a feedback round or an evaluation.
fn print_progress(p: &PebbleProgress, t0: Instant) {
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
}

/// `pbrl::run_pebble` in pieces (the pieces give the same run as one call), with the telemetry
/// rows and checkpoints due after each.
fn train_in_pieces(
    pebble: &mut pbrl::Pebble,
    env: &mut RescaleAction<Box<dyn Env>>,
    teacher: &mut dyn pbrl::Teacher,
    steps: &mut StepLoop,
    on_progress: &mut dyn FnMut(&PebbleProgress),
    run_dir: &Path,
) -> Result<()> {
    let total = pebble.config().num_train_steps;
    while pebble.step() < total {
        let until = steps.next_stop(pebble.step());
        pebble
            .run_until(env, teacher, &mut PlainPebble, until, on_progress)
            .with_context(|| format!("training with PEBBLE (step {})", pebble.step()))
            .map_err(|e| crate::teacher_wait::stopped(e, "pbrl", steps, run_dir))?;
        let (step, labels) = (pebble.step(), pebble.preferences().counts().stored());
        let scalars = steps.row_due(step).then(|| {
            let mut s = pebble.take_scalars();
            s.extend(crate::telemetry::phase_time_columns(
                pebble.take_phase_times(),
            ));
            s
        });
        steps.after_piece(
            step,
            labels,
            &format!("labels {labels}"),
            scalars,
            |state| Ok(state.scoped("pebble.", |s| pebble.save_state(s))?),
        )?;
    }
    steps.finish();
    Ok(())
}

/// After training: the reward trace along one evaluation episode, the final evaluation's
/// episodes again (so `eval` equals the last metrics row), the agent and the reward model saved,
/// the trace plotted; returns the summary.
fn write_outputs(
    config: &PbrlConfig,
    run: &RunDir,
    pebble: pbrl::Pebble,
    env: &mut RescaleAction<Box<dyn Env>>,
    t0: Instant,
) -> Result<PbrlSummary> {
    let steps = pebble.step();
    let label_counts = pebble.preferences().counts();
    let feedback_rounds = pebble.rounds().len();
    let (mut agent, mut reward_model) = pebble.into_parts();
    let reward_trace = pbrl::reward_trace(
        env,
        &mut agent,
        &mut reward_model,
        derive_seed(config.seed, Stream::EvalEpisode, u64::MAX),
        &mut |step, _| step.reward,
    )
    .context("tracing the learned reward")?;
    let reward_correlation = pbrl::reward_correlation(&reward_trace);
    // The same episodes as the final evaluation, so `eval` equals its last metrics row.
    let eval = evaluate(
        env,
        &mut agent,
        config.eval_episodes,
        ActMode::Deterministic,
        derive_seed(config.seed, Stream::EvalEpisode, steps),
    )
    .context("evaluating the intention policy")?;
    let agent_dir = run.path().join(INTENTION_DIR);
    save_agent(&agent, &agent_dir, &config.task).context("saving the intention agent")?;
    let reward_dir = run.path().join(REWARD_MODEL_DIR);
    reward_model
        .save(&reward_dir)
        .context("saving the reward model")?;
    let alignment = trace::write(run, &reward_trace, &config.task, reward_correlation)?;
    Ok(PbrlSummary {
        task: config.task.clone(),
        seed: config.seed,
        steps,
        feedback: config.feedback,
        teacher: config.teacher.clone(),
        preset: config.resolved_preset().name(),
        wall_s: t0.elapsed().as_secs_f64(),
        provenance: crate::provenance::Provenance::current(),
        labels_used: label_counts.stored(),
        label_counts,
        feedback_rounds,
        eval: EvalSummary::of(&eval),
        reward_correlation,
        reward_alignment: alignment,
        checkpoint: agent_dir.display().to_string(),
        reward_model: reward_dir.display().to_string(),
        reward_plot: run.path().join(TRACE_PNG).display().to_string(),
    })
}
