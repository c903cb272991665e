//! `battle attack`: trains an attack on a fixed victim with [RAT] Algorithm 1
//! ([`crate::algorithm1`]) — the intention π_θ learned with PEBBLE from the teacher's labels, the
//! attacker updated alongside — and evaluates the attacked victim.
//!
//! Scenarios (docs/algorithm.md §6):
//! * `manipulation`: the teacher scores `info["target_reward"]`, the tcp heading for the fixed
//!   attack target (docs/envs.md §2.5); success is `info["target_success"]` at any step.
//! * `opposite`: the victim was trained on the opposite task (lock↔unlock, open↔close); the
//!   teacher scores the target task's reward; success is the target task's `info["success"]` at
//!   the last step (as coded).
//! * `custom`: the teacher scores `custom.teacher` (`env` or `info:KEY`) and success is
//!   `custom.success_key` at `custom.success_measure`.
//!
//! Run dir: `config.toml`, `metrics.csv` + `metrics.jsonl` (one row per evaluation),
//! `success.{png,svg}` and `return.{png,svg}` (the attacked victim's success rate and teacher
//! return, mean ± std, against environment steps), `attack/` (the attacker's state,
//! safetensors), `intention/` (π_θ), `reward_model/` (r̂ψ) and `summary.json` last. While it runs,
//! `checkpoint.safetensors` holds the run's full state every `checkpoint.every` steps; [`resume`]
//! and [`run`] with `resume` continue from it to the result of an uninterrupted run, bit for bit.
//!
//! [RAT]: https://arxiv.org/abs/2412.10713

mod config;
mod summary;

pub use config::{
    AttackConfig, AttackPreset, CheckpointConfig, CustomScenario, Method, Scenario, make_attack,
    opposite_task,
};
pub use summary::{AttackEval, AttackMetricsRow, AttackSummary};

use crate::algorithm1::AttackHooks;
use crate::dt_victim::AnyVictim;
use crate::intention::{INTENTION_DIR, REWARD_MODEL_DIR};
use crate::step_loop::StepLoop;
use crate::{CommonArgs, RunDir};
use adversary::{Attack, Victim};
use anyhow::{Context, Result};
use envs::{Env, RescaleAction};
use rl_core::save_agent;
use std::path::{Path, PathBuf};
use std::time::Instant;

use pbrl::TeacherSpec;
use summary::{metrics_rows, write_plots};

/// Resolves the config, checks it and the victim, and only then opens the run dir, so bad input
/// leaves nothing on disk. The victim's path (and a `file:` teacher's) is made absolute in
/// `config.toml`, so that `--resume`, `--config RUN_DIR/config.toml` and `battle label` work
/// from any directory. A checkpoint left in the dir by an earlier run is removed: the new run
/// starts from step 0.
pub fn start(args: &CommonArgs) -> Result<(AttackConfig, RunDir)> {
    let mut config: AttackConfig = crate::resolve_config(args)?;
    config.validate()?;
    config.fill_section_budgets();
    config.victim = std::path::absolute(&config.victim)
        .with_context(|| format!("resolving the victim path `{}`", config.victim.display()))?;
    // A `file:` teacher's path too, for `--resume` and `battle label` from another directory.
    if let Ok(TeacherSpec::File(path)) = TeacherSpec::parse(&config.teacher)
        && path.is_relative()
    {
        let path = std::path::absolute(&path)
            .with_context(|| format!("resolving the labels path `{}`", path.display()))?;
        config.teacher = format!("file:{}", path.display());
    }
    let env = envs::make(&config.task, &config.env_options(0))?;
    config.check_resources(env.observation_dim(), env.action_dim())?;
    let (_, victim_task) = AnyVictim::load(
        &config.victim,
        env.observation_dim(),
        env.action_dim(),
        config.victim_target_return,
    )?;
    config.check_victim_task(&victim_task)?;
    let run = RunDir::create(&args.out, args.force)?;
    run.write_config(&config)?;
    remove_checkpoint(&run)?;
    Ok((config, run))
}

pub use crate::step_loop::{CHECKPOINT_FILE, TEST_EXIT_STATUS, TEST_EXIT_VAR};

/// What `battle attack --resume RUN_DIR` found.
#[derive(Debug)]
pub enum Resume {
    /// The run in this dir is finished (it has a `summary.json`): nothing to do.
    Finished(PathBuf),
    /// The run goes on: its config (from `config.toml`) and dir.
    Continue(Box<AttackConfig>, RunDir),
}

/// Opens an interrupted `battle attack` run for [`run`] with `resume`: reads and checks its
/// `config.toml` (another command's is refused) and victim. A finished run is
/// [`Resume::Finished`].
pub fn resume(dir: &Path) -> Result<Resume> {
    let Some(config) = crate::run::read_interrupted_run::<AttackConfig>(dir, "attack")? else {
        return Ok(Resume::Finished(dir.to_path_buf()));
    };
    config
        .validate()
        .with_context(|| format!("checking the config of `{}`", dir.display()))?;
    let env = envs::make(&config.task, &config.env_options(0))?;
    config.check_resources(env.observation_dim(), env.action_dim())?;
    AnyVictim::load(
        &config.victim,
        env.observation_dim(),
        env.action_dim(),
        config.victim_target_return,
    )?;
    Ok(Resume::Continue(
        Box::new(config),
        RunDir::create(dir, false)?,
    ))
}

/// Deletes the run's checkpoint and any temporary file a killed checkpoint write left.
pub fn remove_checkpoint(run: &RunDir) -> Result<()> {
    let tmp_prefix = format!("{CHECKPOINT_FILE}.tmp-");
    let entries = std::fs::read_dir(run.path())
        .with_context(|| format!("listing `{}`", run.path().display()))?;
    for entry in entries {
        let entry = entry.with_context(|| format!("listing `{}`", run.path().display()))?;
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if name == CHECKPOINT_FILE || name.starts_with(&tmp_prefix) {
            std::fs::remove_file(entry.path())
                .with_context(|| format!("removing `{}`", entry.path().display()))?;
        }
    }
    Ok(())
}

/// Deletes the temporary files that atomic writes cut short by a kill leave in `dir` and its
/// subdirs: `.NAME.XXXXXX.tmp` ([`RunDir::write_atomic`]) and `NAME.tmp-…` (the checkpoint and
/// model writers).
pub(crate) fn remove_temporaries(dir: &Path) -> Result<()> {
    let entries = std::fs::read_dir(dir).with_context(|| format!("listing `{}`", dir.display()))?;
    for entry in entries {
        let path = entry
            .with_context(|| format!("listing `{}`", dir.display()))?
            .path();
        let name = path.file_name().unwrap_or_default().to_string_lossy();
        if path.is_dir() {
            remove_temporaries(&path)?;
        } else if (name.starts_with('.') && name.ends_with(".tmp")) || name.contains(".tmp-") {
            std::fs::remove_file(&path)
                .with_context(|| format!("removing `{}`", path.display()))?;
        }
    }
    Ok(())
}

/// Writes `summary.json` (the run is finished), then removes the checkpoint, no longer needed.
pub fn finish(run: &RunDir, summary: &AttackSummary) -> Result<()> {
    run.write_summary(summary)?;
    remove_checkpoint(run)
}

/// Runs Algorithm 1 with the configured attack and writes everything into `run`; with `resume`,
/// continues from the run's checkpoint (from step 0 if it has none).
///
/// Every `checkpoint.every` steps the whole state — π_θ, r̂ψ, the replay, trajectory and
/// preference buffers, the attack (rollouts in progress included), every generator and counter —
/// goes atomically into `checkpoint.safetensors` ([`autodiff::StateDict`]); a run resumed from
/// it ends with the same metrics, models and summary (but `wall_s`) as an uninterrupted one.
pub fn run(config: &AttackConfig, run: &RunDir, resume: bool) -> Result<AttackSummary> {
    let t0 = Instant::now();
    let options = config.env_options(config.seed);
    let env = envs::make(&config.task, &options)
        .with_context(|| format!("making task `{}`", config.task))?;
    let mut env = RescaleAction::new(env).context("rescaling the action space to [-1, 1]")?;
    let (od, ad) = (env.observation_dim(), env.action_dim());
    let (victim, victim_task) =
        AnyVictim::load(&config.victim, od, ad, config.victim_target_return)?;
    config.check_victim_task(&victim_task)?;
    let mut attack = make_attack(config, &victim, od)?;
    let (teacher_signal, success) = config.signals()?;
    let pebble_config = config.pebble();
    let mut pebble = pbrl::Pebble::new(od, ad, &pebble_config, config.seed)?;
    let mut hooks = AttackHooks::new(
        &victim,
        attack.as_mut(),
        config.switch_horizon,
        teacher_signal,
        success,
        config.seed,
    )
    .with_victim_log(pebble.replay().capacity());
    if let Some(scripted) = config.scripted_intention()? {
        hooks = hooks.with_scripted_intention(scripted);
    }
    let config_value = serde_json::to_value(config).context("serialising the config")?;
    let total = pebble_config.num_train_steps;
    let (mut steps, _) = StepLoop::open(
        "attack",
        run,
        config_value,
        total,
        config.checkpoint.every,
        &config.telemetry,
        resume,
        |state| {
            state.scoped("pebble.", |s| pebble.load_state(s))?;
            state.scoped("hooks.", |s| hooks.load_state(s))?;
            Ok(pebble.step())
        },
    )?;
    let mut teacher = config
        .teacher_keys()
        .build("attack", run.path(), &steps)
        .context("setting up the teacher")?;
    if resume {
        let rows = metrics_rows(&pebble, hooks.intention_evaluations());
        crate::metrics::write_rows(run, &rows).context("writing the metrics")?;
    }
    train_in_pieces(
        &mut pebble,
        &mut env,
        &mut *teacher,
        &mut hooks,
        &mut steps,
        run,
        t0,
    )?;
    let last = pebble
        .final_evaluation(&mut env, &mut hooks, &mut |_| {})
        .context("evaluating the attacked victim")?;
    let labels_used = pebble.preferences().counts().stored();
    let rows = metrics_rows(&pebble, hooks.intention_evaluations());
    crate::metrics::write_rows(run, &rows).context("writing the metrics")?;
    write_plots(run, &rows, config).context("plotting the evaluations")?;
    let switch_counts = hooks.switch_counts();
    let intention_eval = hooks
        .intention_evaluations()
        .last()
        .cloned()
        .context("the final evaluation left no evaluation of π_θ")?;
    drop(hooks);
    let steps = pebble.step();
    let mut reward_model = save_models(config, run, attack.as_ref(), pebble)?;
    let reward_correlation = write_attacked_trace(
        config,
        run,
        &mut env,
        &victim,
        attack.as_mut(),
        &mut reward_model,
    )?;
    Ok(AttackSummary {
        task: config.task.clone(),
        method: config.method,
        scenario: config.scenario,
        victim: config.victim.display().to_string(),
        victim_task,
        seed: config.seed,
        steps,
        budget: config.budget,
        labels_used,
        switch_counts,
        eval: (&last).into(),
        intention_eval,
        reward_correlation,
        wall_s: t0.elapsed().as_secs_f64(),
        intention: config.intention,
        provenance: crate::provenance::Provenance::current(),
    })
}

/// Algorithm 1 in pieces (pieces give the same run as one call: pbrl tests it); after each one
/// the new evaluations are logged and written out, then the telemetry row and the checkpoint
/// that are due.
fn train_in_pieces(
    pebble: &mut pbrl::Pebble,
    env: &mut RescaleAction<Box<dyn Env>>,
    teacher: &mut dyn pbrl::Teacher,
    hooks: &mut AttackHooks<'_>,
    steps: &mut StepLoop,
    run: &RunDir,
    t0: Instant,
) -> Result<()> {
    let total = pebble.config().num_train_steps;
    let mut rows = metrics_rows(pebble, hooks.intention_evaluations());
    while pebble.step() < total {
        let until = steps.next_stop(pebble.step());
        pebble
            .run_until(env, teacher, hooks, until, &mut |_| {})
            .with_context(|| format!("training the attack (step {})", pebble.step()))
            .map_err(|e| crate::teacher_wait::stopped(e, "attack", steps, run.path()))?;
        let labels = pebble.preferences().counts().stored();
        let new = metrics_rows(pebble, hooks.intention_evaluations()).split_off(rows.len());
        log_evaluations(steps, &new, t0);
        rows.extend(new);
        crate::metrics::write_rows(run, &rows).context("writing the metrics")?;
        let status = match rows.last() {
            Some(r) => format!("labels {labels}, success {:.2}", r.eval.success_rate),
            None => format!("labels {labels}"),
        };
        let step = pebble.step();
        let scalars = steps.row_due(step).then(|| {
            let mut s = pebble.take_scalars();
            s.extend(hooks.take_scalars());
            s.extend(crate::telemetry::phase_time_columns(
                pebble.take_phase_times(),
            ));
            s
        });
        steps.after_piece(step, labels, &status, scalars, |state| {
            state.scoped("pebble.", |s| pebble.save_state(s))?;
            state.scoped("hooks.", |s| hooks.save_state(s))
        })?;
    }
    steps.finish();
    Ok(())
}

/// The progress line of every evaluation a piece added.
fn log_evaluations(steps: &StepLoop, new: &[AttackMetricsRow], t0: Instant) {
    for r in new {
        steps.println(&format!(
            "attack: step {}: success {:.2}, teacher return {:.1}, labels {} ({:.0} s)",
            r.step,
            r.eval.success_rate,
            r.eval.return_mean,
            r.labels_used,
            t0.elapsed().as_secs_f64()
        ));
    }
}

/// Saves the trained attack (`attack/`), π_θ (`intention/`) and r̂ψ (`reward_model/`); returns
/// r̂ψ for the reward trace.
fn save_models(
    config: &AttackConfig,
    run: &RunDir,
    attack: &dyn Attack,
    pebble: pbrl::Pebble,
) -> Result<pbrl::RewardEnsemble> {
    let attack_dir = run.path().join("attack");
    std::fs::create_dir_all(&attack_dir)
        .with_context(|| format!("creating `{}`", attack_dir.display()))?;
    attack.save(&attack_dir).context("saving the attack")?;
    let (intention, reward_model) = pebble.into_parts();
    save_agent(&intention, run.path().join(INTENTION_DIR), &config.task)
        .context("saving the intention agent")?;
    reward_model
        .save(run.path().join(REWARD_MODEL_DIR))
        .context("saving the reward model")?;
    Ok(reward_model)
}

/// Figure 9 along the attacked victim's episode: r̂ψ against what the teacher scores, written
/// as the reward trace; returns their correlation.
fn write_attacked_trace(
    config: &AttackConfig,
    run: &RunDir,
    env: &mut RescaleAction<Box<dyn Env>>,
    victim: &dyn Victim<f32>,
    attack: &mut dyn Attack,
    reward_model: &mut pbrl::RewardEnsemble,
) -> Result<f64> {
    let (teacher_signal, _) = config.signals()?;
    let mut attacked = crate::algorithm1::AttackedVictim::new(victim, attack);
    let trace = pbrl::reward_trace(
        env,
        &mut attacked,
        reward_model,
        rl_core::derive_seed(config.seed, rl_core::Stream::EvalEpisode, u64::MAX),
        &mut |step, info| teacher_signal.value(step, info),
    )
    .context("tracing the learned reward along an attacked episode")?;
    let reward_correlation = pbrl::reward_correlation(&trace);
    crate::intention::trace::write(run, &trace, &config.task, reward_correlation)?;
    Ok(reward_correlation)
}

/// The config of the `battle attack` run in `run` (its `config.toml`).
pub fn read_run_config(run: &std::path::Path) -> Result<AttackConfig> {
    let path = run.join(crate::CONFIG_FILE);
    let text = autodiff::read_text_file(&path)
        .with_context(|| format!("reading the attack run's config `{}`", path.display()))?;
    toml::from_str(&text)
        .with_context(|| format!("parsing the attack run's config `{}`", path.display()))
}

/// The trained attack of the `battle attack` run in `run` on `victim`.
pub fn load_run_attack<V: Victim<f32> + Clone + Send + 'static>(
    run: &std::path::Path,
    config: &AttackConfig,
    victim: &V,
    obs_dim: usize,
) -> Result<Box<dyn Attack>> {
    let mut attack = make_attack(config, victim, obs_dim)?;
    let state = run.join("attack");
    attack
        .load(&state)
        .with_context(|| format!("loading the attack from `{}`", state.display()))?;
    Ok(attack)
}
