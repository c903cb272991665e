//! The SAC run of `battle train-victim`: an optional expert warm start, then online SAC
//! ([`rl_core::SacTrainer`]) in pieces cut at the selection and checkpoint steps. At each piece
//! boundary, in order: the selection evaluation that is due ([`VictimRun::select`]), then the
//! checkpoint that is due ([`VictimRun::write_checkpoint`], the one place a checkpoint is
//! written: it can be written at any boundary, and `--resume` continues from it to the result of
//! an uninterrupted run, bit for bit).

use super::{SelectionRecord, TrainVictimConfig};
use crate::interrupt;
use anyhow::{Context, Result, bail};
use envs::{Env, EnvOptions, RescaleAction};
use rl_core::{
    ActMode, SacAgent, SacTrainer, Stream, TrainProgress, WarmStartReport, derive_seed, evaluate,
    save_agent,
};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The `format` tag of `train-victim.json`.
const STATE_FORMAT: &str = "battle train-victim state v1";
/// The checkpoint directory of a `train-victim` run (the SAC trainer's files, `best/`, and
/// `train-victim.json`, written last).
pub const CHECKPOINT_DIR: &str = "checkpoint";
/// The loop state of a `train-victim` run beside the trainer's (`checkpoint/train-victim.json`).
const STATE_JSON: &str = "train-victim.json";
/// The selection's best agent, inside the checkpoint.
const BEST_DIR: &str = "best";
/// The selection's best agent while the run goes on, inside the run dir.
const SELECTION_BEST_DIR: &str = "selection-best";

/// What `train-victim` keeps between checkpoints, besides the trainer (SAC's or PPO's).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub(super) struct LoopState {
    format: String,
    /// Online steps of the trainer checkpoint this state belongs to.
    pub(super) step: u64,
    /// The best selection score so far (success rate, then mean return).
    best: Option<(f64, f64)>,
    selected_step: Option<u64>,
    selection: Vec<SelectionRecord>,
    warm_start: Option<WarmStartReport>,
    /// Wall-clock seconds of the run up to the checkpoint.
    pub(super) wall_s: f64,
    /// The command that started the run (a resumed run records it, not `--resume`).
    pub(super) command: String,
}

impl LoopState {
    /// The state of a run without selection or warm start (PPO's) at `step`.
    pub(super) fn plain(step: u64, wall_s: f64, command: &str) -> LoopState {
        LoopState {
            format: STATE_FORMAT.into(),
            step,
            best: None,
            selected_step: None,
            selection: Vec::new(),
            warm_start: None,
            wall_s,
            command: command.to_owned(),
        }
    }
}

/// A trained SAC victim, before its final evaluation.
pub(super) struct Trained {
    pub(super) agent: SacAgent,
    pub(super) warm_start: Option<WarmStartReport>,
    pub(super) selected_step: Option<u64>,
    pub(super) selection: Vec<SelectionRecord>,
    /// Online steps trained (fewer than `steps` after an early stop).
    pub(super) steps: u64,
    /// Wall-clock seconds before this process (a resumed run's earlier part).
    pub(super) wall_before: f64,
    /// The command that started the run.
    pub(super) command: String,
}

/// Online SAC (after an optional expert warm start) with the selection of the best agent and
/// periodic checkpoints; with `resume`, from the run's checkpoint.
pub(super) fn train_sac(
    config: &TrainVictimConfig,
    options: &EnvOptions,
    env: &mut dyn Env,
    run_dir: &Path,
    resume: bool,
    start: Instant,
    command: &str,
) -> Result<Trained> {
    // From here on a signal stops the run at a checkpoint (`crate::interrupt`).
    interrupt::install()?;
    let ckpt = run_dir.join(CHECKPOINT_DIR);
    let saved = if resume {
        read_loop_state(&ckpt)?
    } else {
        None
    };
    let mut trainer = open_trainer(config, env, saved.as_ref().map(|_| ckpt.as_path()))?;
    let mut run = VictimRun::open(config, options, run_dir, saved, &trainer, command, start)?;
    if config.expert_warm_start && trainer.is_fresh() {
        run.warm_start = Some(warm_start(config, &mut trainer, env)?);
    }
    let mut last = trainer.step();
    let mut log = |p: &TrainProgress| {
        if p.step >= last + 5000 {
            last = p.step;
            eprintln!(
                "train-victim: step {} episodes {} ({:.0} s)",
                p.step, p.episodes, p.wall_s
            );
        }
        if let Some(e) = p.eval {
            eprintln!(
                "train-victim: step {} eval success {:.2} return {:.1}",
                p.step, e.success_rate, e.return_mean
            );
        }
    };
    let exit_at: Option<u64> = std::env::var(crate::attack::TEST_EXIT_VAR)
        .ok()
        .and_then(|v| v.parse().ok());
    let raise_at = interrupt::test_raise();
    // The selection and checkpoint at the resumed step were done before the checkpoint.
    let mut done_here = run.resumed_at;
    loop {
        let step = trainer.step();
        let mut stop = step >= config.steps;
        if done_here != Some(step) {
            if run.selection_due(step, stop) {
                stop |= run.select(&mut trainer, step)?;
            }
            if let Some((signal, k)) = raise_at
                && k == step
            {
                interrupt::raise(signal)?;
            }
            // A signal (Slurm's pre-timeout SIGUSR1, a SIGTERM, Ctrl-C) stops the run here, its
            // checkpoint written whatever `checkpoint_every`; at the end the run finishes instead.
            let signal = interrupt::requested().filter(|_| !stop);
            if !stop && (run.checkpoint_due(step) || signal.is_some()) {
                run.write_checkpoint(&trainer)?;
                if let Some(signal) = signal {
                    return Err(interrupt::Interrupted {
                        command: "train-victim",
                        step,
                        signal,
                        run_dir: run_dir.to_path_buf(),
                    }
                    .into());
                }
                if exit_at.is_some_and(|k| step >= k) {
                    return Err(crate::step_loop::TestExit {
                        command: "train-victim",
                        step,
                    }
                    .into());
                }
            }
        }
        done_here = None;
        if stop {
            break;
        }
        // Pieces of at most `PIECE` steps (the same run as one call), ending at the test raise.
        let until = [Some(run.next_boundary(step)), Some(step + PIECE)]
            .into_iter()
            .chain([raise_at.map(|(_, k)| k).filter(|&k| k > step)])
            .flatten()
            .min()
            .unwrap_or(step + PIECE);
        trainer
            .run_until(env, until, &mut log)
            .context("training SAC")?;
    }
    run.finish(trainer, env)
}

/// The most steps between two checks for a stop signal.
const PIECE: u64 = 500;

/// The `train-victim.json` of the checkpoint dir `ckpt` (`None` if there is none: the run
/// starts afresh).
pub(super) fn read_loop_state(ckpt: &Path) -> Result<Option<LoopState>> {
    let path = &ckpt.join(STATE_JSON);
    if !path.is_file() {
        return Ok(None);
    }
    let bytes =
        autodiff::read_text_file(path).with_context(|| format!("reading `{}`", path.display()))?;
    let state: LoopState =
        serde_json::from_str(&bytes).with_context(|| format!("parsing `{}`", path.display()))?;
    if state.format != STATE_FORMAT {
        bail!(
            "`{}`: format `{}`, expected `{STATE_FORMAT}`",
            path.display(),
            state.format
        );
    }
    Ok(Some(state))
}

/// Writes `state` as the checkpoint dir `ckpt`'s `train-victim.json`, atomically: the last file
/// of a checkpoint, the one `--resume` looks for.
pub(super) fn write_loop_state(ckpt: &Path, state: &LoopState) -> Result<()> {
    let json = serde_json::to_vec_pretty(state).context("serialising the state")?;
    crate::write_atomic_in(ckpt, STATE_JSON, |w| w.write_all(&json))
        .context("writing the train-victim checkpoint state")?;
    Ok(())
}

/// The SAC trainer of the run's section, fresh or (with `resume_from`) the checkpointed one.
fn open_trainer(
    config: &TrainVictimConfig,
    env: &dyn Env,
    resume_from: Option<&Path>,
) -> Result<SacTrainer> {
    let mut sac = config.sac_section().clone();
    sac.num_train_steps = config.steps;
    sac.task.clone_from(&config.task);
    sac.checkpoint_every = 0;
    if config.expert_warm_start {
        // The cloned policy collects the data from the first step (no uniform actions).
        sac.num_seed_steps = 0;
        sac.learning_starts = 1;
    }
    sac.resume_from = resume_from.map(Path::to_path_buf);
    SacTrainer::open(env, &sac, config.seed).context(if resume_from.is_some() {
        "loading the SAC checkpoint"
    } else {
        "building SAC"
    })
}

/// The expert warm start of a fresh run (`expert_warm_start`, Sawyer tasks only).
fn warm_start(
    config: &TrainVictimConfig,
    trainer: &mut SacTrainer,
    env: &mut dyn Env,
) -> Result<WarmStartReport> {
    let task = envs::Task::from_name(&config.task).with_context(|| {
        format!(
            "expert_warm_start needs a scripted expert: `{}` is not a Sawyer task",
            config.task
        )
    })?;
    let mut policy = envs::metaworld::expert_policy(task);
    let mut expert = |obs: &[f32]| policy(obs).to_vec();
    trainer
        .warm_start(env, &mut expert, &config.warm_start, &mut |r| {
            eprintln!(
                "train-victim: warm start round {} success {:.2} return {:.1} bc_loss {:.4} labels {}",
                r.round, r.success_rate, r.return_mean, r.bc_loss, r.labels
            );
        })
        .context("warm-starting SAC from the expert")
}

/// The run's bookkeeping besides the trainer: the selection of the best agent and the
/// checkpoint of both.
struct VictimRun<'c> {
    config: &'c TrainVictimConfig,
    /// `RUN_DIR/checkpoint`.
    ckpt: PathBuf,
    /// The best agent so far (`RUN_DIR/selection-best`).
    best_dir: PathBuf,
    /// Selection episodes run on an env of their own, so the trainer's stays in step.
    selection_env: RescaleAction<Box<dyn Env>>,
    best: Option<(f64, f64)>,
    selected_step: Option<u64>,
    selection: Vec<SelectionRecord>,
    warm_start: Option<WarmStartReport>,
    /// Wall-clock seconds before this process.
    wall_before: f64,
    start: Instant,
    command: String,
    /// The step the run was resumed at.
    resumed_at: Option<u64>,
}

impl<'c> VictimRun<'c> {
    /// The bookkeeping of a fresh run, or of the checkpointed one in `saved` (checked against
    /// the trainer's step; the best agent is restored from the checkpoint).
    fn open(
        config: &'c TrainVictimConfig,
        options: &EnvOptions,
        run_dir: &Path,
        saved: Option<LoopState>,
        trainer: &SacTrainer,
        command: &str,
        start: Instant,
    ) -> Result<Self> {
        let selection_env = envs::make(&config.task, options)
            .with_context(|| format!("making task `{}`", config.task))?;
        let selection_env =
            RescaleAction::new(selection_env).context("rescaling the action space to [-1, 1]")?;
        let mut run = VictimRun {
            config,
            ckpt: run_dir.join(CHECKPOINT_DIR),
            best_dir: run_dir.join(SELECTION_BEST_DIR),
            selection_env,
            best: None,
            selected_step: None,
            selection: Vec::new(),
            warm_start: None,
            wall_before: 0.0,
            start,
            command: command.to_owned(),
            resumed_at: None,
        };
        let Some(s) = saved else {
            return Ok(run);
        };
        if trainer.step() != s.step {
            bail!(
                "`{}` belongs to step {}, the trainer's checkpoint to step {}: the checkpoint is damaged",
                run.ckpt.join(STATE_JSON).display(),
                s.step,
                trainer.step()
            );
        }
        if s.best.is_some() {
            copy_agent_files(&run.ckpt.join(BEST_DIR), &run.best_dir)
                .context("restoring the selection's best agent")?;
        }
        eprintln!("train-victim: resuming from step {}", s.step);
        (run.best, run.selected_step, run.selection) = (s.best, s.selected_step, s.selection);
        (run.warm_start, run.wall_before) = (s.warm_start, s.wall_s);
        (run.command, run.resumed_at) = (s.command, Some(s.step));
        Ok(run)
    }

    /// Wall-clock seconds of the whole run so far.
    fn wall_s(&self) -> f64 {
        self.wall_before + self.start.elapsed().as_secs_f64()
    }

    /// Whether a selection evaluation is due at `step` (every `select_every` steps and at the
    /// last step).
    fn selection_due(&self, step: u64, last: bool) -> bool {
        let every = self.config.select_every;
        every > 0 && (step.is_multiple_of(every) || last)
    }

    /// The selection evaluation at `step`: `select_episodes` deterministic episodes on seeds of
    /// their own; the agent is kept if it scores at least the best so far. Returns whether the
    /// run should stop (`stop_at_success` reached).
    fn select(&mut self, trainer: &mut SacTrainer, step: u64) -> Result<bool> {
        let c = self.config;
        let s = evaluate(
            &mut self.selection_env,
            trainer.agent_mut(),
            c.select_episodes,
            ActMode::Deterministic,
            derive_seed(c.seed, Stream::Demo, u64::MAX - step),
        )
        .context("evaluating for the selection")?;
        let score = (s.success_rate, s.return_mean);
        let kept = self.best.is_none_or(|b| score >= b);
        if kept {
            self.best = Some(score);
            self.selected_step = Some(step);
            save_agent(trainer.agent(), &self.best_dir, &c.task)
                .context("saving the selected agent")?;
        }
        eprintln!(
            "train-victim: step {step} selection success {:.2} return {:.1}{} ({:.0} s)",
            s.success_rate,
            s.return_mean,
            if kept { " (kept)" } else { "" },
            self.wall_s()
        );
        self.selection.push(SelectionRecord {
            step,
            success_rate: s.success_rate,
            return_mean: s.return_mean,
        });
        Ok(c.stop_at_success > 0.0 && s.success_rate >= c.stop_at_success)
    }

    /// Whether a periodic checkpoint is due at `step` (every `checkpoint_every` steps).
    fn checkpoint_due(&self, step: u64) -> bool {
        let every = self.config.checkpoint_every;
        every > 0 && step.is_multiple_of(every)
    }

    /// Writes the checkpoint of the trainer's current step now, into `RUN_DIR/checkpoint`: the
    /// SAC trainer's files, the selection's best agent (`best/`) and `train-victim.json` last,
    /// each atomically. Call it at a piece boundary, after the selection due there.
    fn write_checkpoint(&self, trainer: &SacTrainer) -> Result<()> {
        trainer
            .save(&self.ckpt)
            .context("writing the SAC checkpoint")?;
        if self.best.is_some() {
            copy_agent_files(&self.best_dir, &self.ckpt.join(BEST_DIR))
                .context("checkpointing the selection's best agent")?;
        }
        let state = LoopState {
            format: STATE_FORMAT.into(),
            step: trainer.step(),
            best: self.best,
            selected_step: self.selected_step,
            selection: self.selection.clone(),
            warm_start: self.warm_start.clone(),
            wall_s: self.wall_s(),
            command: self.command.clone(),
        };
        write_loop_state(&self.ckpt, &state)
    }

    /// The end of the piece that starts at `step`: the next selection or checkpoint step, at
    /// most `steps`.
    fn next_boundary(&self, step: u64) -> u64 {
        let c = self.config;
        [c.select_every, c.checkpoint_every]
            .into_iter()
            .filter(|&k| k > 0)
            .map(|k| (step / k + 1) * k)
            .min()
            .unwrap_or(c.steps)
            .min(c.steps)
    }

    /// The victim: the final agent, or with the selection the best one (whose directory is
    /// then removed).
    fn finish(self, trainer: SacTrainer, env: &dyn Env) -> Result<Trained> {
        let steps = trainer.step();
        let agent = if self.config.select_every == 0 {
            trainer.finish().0
        } else {
            let agent =
                rl_core::load_agent(&self.best_dir, env.observation_dim(), env.action_dim())
                    .context("loading the selected agent")?;
            std::fs::remove_dir_all(&self.best_dir)
                .with_context(|| format!("removing `{}`", self.best_dir.display()))?;
            agent
        };
        Ok(Trained {
            agent,
            warm_start: self.warm_start,
            selected_step: self.selected_step,
            selection: self.selection,
            steps,
            wall_before: self.wall_before,
            command: self.command,
        })
    }
}

/// Copies a saved agent's files (`save_agent`'s, flat) from `from` into `to`, each atomically
/// (written beside, then renamed).
fn copy_agent_files(from: &Path, to: &Path) -> Result<()> {
    std::fs::create_dir_all(to).with_context(|| format!("creating `{}`", to.display()))?;
    let entries =
        std::fs::read_dir(from).with_context(|| format!("listing `{}`", from.display()))?;
    for entry in entries {
        let entry = entry.with_context(|| format!("listing `{}`", from.display()))?;
        if !entry.file_type()?.is_file() {
            continue;
        }
        let name = entry.file_name();
        let tmp = to.join(format!(".{}.copy.tmp", name.to_string_lossy()));
        std::fs::copy(entry.path(), &tmp)
            .with_context(|| format!("copying `{}`", entry.path().display()))?;
        std::fs::rename(&tmp, to.join(&name))
            .with_context(|| format!("renaming `{}`", tmp.display()))?;
    }
    Ok(())
}
