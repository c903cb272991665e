//! `battle train-dt`: trains a Decision Transformer victim on an offline dataset
//! (`battle dt-dataset`) with kzl's `gym/experiment.py` recipe ([`rl_core::DtTrainer`], the
//! `[dt]` section; docs/baselines.md §5.4), evaluates it conditioned on each target return
//! through [`rl_core::DtContext`], and ships it in the Hugging Face layout.
//!
//! Every `log_every` updates a row of the mean loss and the learning rate goes to
//! `metrics.csv`/`metrics.jsonl`; every `eval_every` updates (and at the end) one row per target
//! with the evaluation's returns. Every `checkpoint_every` updates (and on SIGTERM, SIGUSR1 or
//! Ctrl-C) `RUN_DIR/checkpoint/train-dt.safetensors` is written atomically: the trainer's state
//! and the loop's; `--resume RUN_DIR` continues from it to the result of an uninterrupted run,
//! bit for bit.
//!
//! The victim goes to `RUN_DIR/dt/`: `config.json` + `model.safetensors` (`from_pretrained`
//! loads them, ours and transformers') and `dt.json` ([`DtVictimRecord`]: what a hub
//! checkpoint does not hold — the state normalisation, the scale, the targets, the task, the
//! dataset's statistics and the training curve).

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use autodiff::StateDict;
use envs::{Env as _, EnvOptions, RescaleAction};
use rl_core::{
    DecisionTransformer, DtDataset, DtNormalization, DtTrainConfig, DtTrainer, evaluate_dt,
};
use serde::{Deserialize, Serialize};

use crate::interrupt;

/// The checkpoint directory of a `train-dt` run.
pub const CHECKPOINT_DIR: &str = "checkpoint";
/// The checkpoint file inside it.
pub const CHECKPOINT_FILE: &str = "train-dt.safetensors";
/// The shipped victim inside a run dir.
pub const VICTIM_DIR: &str = "dt";
/// The `format` tag of `dt.json` (the record beside the Hugging Face files).
pub const DT_FORMAT: &str = "battle dt victim v1";

/// Configuration of `battle train-dt`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainDtConfig {
    /// The dataset: a `dt-dataset` run dir or its `dataset.safetensors`.
    pub dataset: String,
    /// The task the victim is evaluated on (empty: the dataset's `task`; must agree with it).
    pub task: String,
    /// Seed of the initialisation, the batches, dropout and the evaluation episodes.
    pub seed: u64,
    /// Model and optimisation (the recipe's defaults).
    pub dt: DtTrainConfig,
    /// Target returns the evaluation conditions on; empty: kzl's (half-cheetah 12000 and 6000,
    /// walker2d 5000 and 2500), for another task the dataset's best return.
    pub targets: Vec<f64>,
    /// Evaluate every this many updates and at the end (0: at the end only; kzl: 10 000).
    pub eval_every: u64,
    /// Episodes per target and evaluation (kzl: 100).
    pub eval_episodes: usize,
    /// A metrics row of the mean loss every this many updates.
    pub log_every: u64,
    /// Write a resumable checkpoint every this many updates (0: only on a signal).
    pub checkpoint_every: u64,
}

impl Default for TrainDtConfig {
    fn default() -> Self {
        TrainDtConfig {
            dataset: String::new(),
            task: String::new(),
            seed: 0,
            dt: DtTrainConfig::default(),
            targets: Vec::new(),
            eval_every: 10_000,
            eval_episodes: 100,
            log_every: 100,
            checkpoint_every: 10_000,
        }
    }
}

/// kzl's conditioning targets of a task (`experiment.py`: `env_targets`).
pub fn recipe_targets(task: &str) -> Option<Vec<f64>> {
    match task {
        "half-cheetah" => Some(vec![12_000.0, 6_000.0]),
        "walker2d" => Some(vec![5_000.0, 2_500.0]),
        _ => None,
    }
}

/// A checked config with its dataset loaded.
struct Opened {
    data: DtDataset,
    task: String,
    targets: Vec<f64>,
    file: String,
}

impl TrainDtConfig {
    /// Checks the values and loads the dataset (before anything is written).
    fn open(&self) -> Result<Opened> {
        if self.dataset.is_empty() {
            bail!("`dataset` is required: a `dt-dataset` run dir or dataset file");
        }
        self.dt.validate().context("checking the `dt` section")?;
        if self.log_every == 0 {
            bail!("`log_every` must be at least 1");
        }
        if self.eval_episodes == 0 {
            bail!("`eval_episodes` must be at least 1");
        }
        crate::resources::ensure_eval_episodes("eval_episodes", self.eval_episodes)?;
        if let Some(t) = self.targets.iter().find(|t| !t.is_finite()) {
            bail!("`targets`: {t} is not finite");
        }
        let file = crate::dt_dataset::dataset_file(Path::new(&self.dataset))?;
        let data = DtDataset::load(&file)
            .with_context(|| format!("reading the dataset `{}`", file.display()))?;
        let recorded = data.metadata.get("task").cloned().unwrap_or_default();
        let task = if self.task.is_empty() {
            recorded.clone()
        } else {
            self.task.clone()
        };
        if task.is_empty() {
            bail!("the dataset records no task: set `task`");
        }
        if !recorded.is_empty() && recorded != task {
            bail!("the dataset was collected on `{recorded}`, not `{task}`");
        }
        let env = envs::make(&task, &EnvOptions::default())
            .with_context(|| format!("making task `{task}`"))?;
        let dims = (env.observation_dim(), env.action_dim());
        if dims != (data.state_dim, data.act_dim) {
            bail!(
                "the dataset has states of {} and actions of {}; `{task}` has {} and {}",
                data.state_dim,
                data.act_dim,
                dims.0,
                dims.1
            );
        }
        let targets = if !self.targets.is_empty() {
            self.targets.clone()
        } else if let Some(t) = recipe_targets(&task) {
            t
        } else {
            vec![data.returns().into_iter().fold(f64::NEG_INFINITY, f64::max)]
        };
        Ok(Opened {
            data,
            task,
            targets,
            file: file.display().to_string(),
        })
    }
}

/// Resolves and checks the config (its dataset read and fitted to the task), and only then
/// opens the run dir: bad input leaves nothing on disk.
pub fn start(args: &crate::CommonArgs) -> Result<(TrainDtConfig, crate::RunDir)> {
    let config: TrainDtConfig = crate::resolve_config(args)?;
    config.open()?;
    Ok(crate::start::<TrainDtConfig>(args)?)
}

/// Opens an interrupted `train-dt` run for [`run`] with `resume`. `None`: it is finished.
pub fn resume(dir: &Path) -> Result<Option<(TrainDtConfig, crate::RunDir)>> {
    let Some(config) = crate::run::read_interrupted_run::<TrainDtConfig>(dir, "train-dt")? else {
        return Ok(None);
    };
    config
        .open()
        .with_context(|| format!("checking the config of `{}`", dir.display()))?;
    Ok(Some((config, crate::RunDir::create(dir, false)?)))
}

/// One row of `metrics.csv`: a loss row (`loss`, `lr`) or an evaluation row (`target`, …).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DtMetricsRow {
    /// Updates done.
    pub step: u64,
    /// Mean loss over the updates since the previous loss row.
    pub loss: Option<f64>,
    /// The learning rate of the row's last update.
    pub lr: Option<f64>,
    /// The target return of an evaluation row.
    pub target: Option<f64>,
    /// Its mean return.
    pub return_mean: Option<f64>,
    /// Population std of its returns.
    pub return_std: Option<f64>,
    /// Its mean episode length.
    pub length_mean: Option<f64>,
}

/// One evaluation at one target.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DtEvalRecord {
    /// Updates done.
    pub step: u64,
    /// The target return conditioned on.
    pub target: f64,
    /// Episodes.
    pub episodes: usize,
    /// Mean return.
    pub return_mean: f64,
    /// Population std of the returns.
    pub return_std: f64,
    /// Mean episode length.
    pub length_mean: f64,
    /// Fraction of episodes with `info["success"]` at some step.
    pub success_rate: f64,
}

/// The dataset's statistics in `dt.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DtDatasetStats {
    /// The dataset file trained on.
    pub file: String,
    /// Trajectories.
    pub trajectories: usize,
    /// Steps.
    pub steps: usize,
    /// Mean trajectory return.
    pub return_mean: f64,
    /// Population std of the returns.
    pub return_std: f64,
    /// Lowest return.
    pub return_min: f64,
    /// Highest return.
    pub return_max: f64,
    /// The dataset's own metadata (task, victim, action mode, seed, command).
    pub metadata: BTreeMap<String, String>,
}

/// `dt.json`: what a shipped DT victim needs beside its Hugging Face files.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DtVictimRecord {
    /// [`DT_FORMAT`].
    pub format: String,
    /// The task.
    pub task: String,
    /// State length.
    pub state_dim: usize,
    /// Action length.
    pub act_dim: usize,
    /// The actions' space: the task's, rescaled to [-1, 1] (`RescaleAction`).
    pub action_space: String,
    /// Context K (also `config.json`'s `max_length` when it is not 20).
    pub context_len: usize,
    /// ŝ = (s − state_mean)/state_std.
    pub state_mean: Vec<f32>,
    /// The dataset's state std + 1e-6.
    pub state_std: Vec<f32>,
    /// Returns and rewards are divided by this.
    pub scale: f64,
    /// The target returns evaluated (the first is the default conditioning).
    pub targets: Vec<f64>,
    /// The dataset's statistics.
    pub dataset: DtDatasetStats,
    /// The resolved `train-dt` config (TOML).
    pub config: String,
    /// The command that started the training.
    pub command: String,
    /// Seed.
    pub seed: u64,
    /// Updates.
    pub steps: u64,
    /// Wall-clock seconds of the training (evaluations included).
    pub wall_s: f64,
    /// Every evaluation, in order (the last `targets.len()` are the final ones).
    pub evaluations: Vec<DtEvalRecord>,
    /// The training curve: (update, mean loss) of every loss row.
    pub curve: Vec<(u64, f64)>,
    /// The build and machine.
    pub provenance: crate::provenance::Provenance,
}

/// `summary.json` of `battle train-dt`.
#[derive(Clone, Debug, Serialize)]
pub struct TrainDtSummary {
    /// Task.
    pub task: String,
    /// Seed.
    pub seed: u64,
    /// Updates.
    pub steps: u64,
    /// The last loss row's mean loss.
    pub final_loss: f64,
    /// Mean return of the dataset's trajectories.
    pub dataset_return_mean: f64,
    /// The final evaluation, one record per target.
    pub eval: Vec<DtEvalRecord>,
    /// Where the victim was saved.
    pub victim: String,
    /// Wall-clock seconds.
    pub wall_s: f64,
    /// The build and machine.
    pub provenance: crate::provenance::Provenance,
}

/// The loop's state besides the trainer's (in the checkpoint as the JSON value `loop`).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct LoopState {
    rows: Vec<DtMetricsRow>,
    evaluations: Vec<DtEvalRecord>,
    /// Σ loss and count since the last loss row.
    loss_sum: f64,
    loss_count: u64,
    wall_s: f64,
    command: String,
}

/// Trains, evaluates and ships the victim into `RUN_DIR/dt`; with `resume`, from the run's
/// checkpoint (when it has one).
pub fn run(
    config: &TrainDtConfig,
    run: &crate::RunDir,
    command: &str,
    resume: bool,
) -> Result<TrainDtSummary> {
    let start = Instant::now();
    interrupt::install()?;
    let opened = config.open()?;
    let data = &opened.data;
    let mut trainer = DtTrainer::new(&config.dt, data, config.seed).context("building the DT")?;
    let ckpt = run.path().join(CHECKPOINT_DIR).join(CHECKPOINT_FILE);
    let mut state = LoopState {
        command: command.to_owned(),
        ..LoopState::default()
    };
    let mut resumed_at = None;
    if resume && ckpt.is_file() {
        let mut sd = StateDict::load(&ckpt)
            .with_context(|| format!("reading the checkpoint `{}`", ckpt.display()))?;
        trainer
            .load_state(&mut sd, "dt.")
            .with_context(|| format!("restoring the trainer from `{}`", ckpt.display()))?;
        state = sd.value("loop").context("reading the loop state")?;
        resumed_at = Some(trainer.step());
        eprintln!("train-dt: resuming from update {}", trainer.step());
    }
    let wall_before = state.wall_s;
    let wall = || wall_before + start.elapsed().as_secs_f64();
    let mut env = RescaleAction::new(
        envs::make(&opened.task, &EnvOptions::default())
            .with_context(|| format!("making task `{}`", opened.task))?,
    )
    .context("rescaling the action space to [-1, 1]")?;
    let exit_at: Option<u64> = std::env::var(crate::step_loop::TEST_EXIT_VAR)
        .ok()
        .and_then(|v| v.parse().ok());
    let total = config.dt.steps;
    loop {
        let step = trainer.step();
        let last = step >= total;
        if resumed_at != Some(step) {
            let due = |every: u64| every > 0 && step > 0 && step.is_multiple_of(every);
            if due(config.eval_every) || last {
                evaluate(config, &opened, &trainer, &mut env, &mut state)?;
            }
            let signal = interrupt::requested().filter(|_| !last);
            if !last && (due(config.checkpoint_every) || signal.is_some()) {
                state.wall_s = wall();
                write_checkpoint(&trainer, &state, &ckpt)?;
                crate::metrics::write_rows(run, &state.rows)?;
                if let Some(signal) = signal {
                    return Err(interrupt::Interrupted {
                        command: "train-dt",
                        step,
                        signal,
                        run_dir: run.path().to_path_buf(),
                    }
                    .into());
                }
                if exit_at.is_some_and(|k| step >= k) {
                    return Err(crate::step_loop::TestExit {
                        command: "train-dt",
                        step,
                    }
                    .into());
                }
            }
        }
        resumed_at = None;
        if last {
            break;
        }
        let loss = trainer.train_step(data).context("training the DT")?;
        state.loss_sum += f64::from(loss);
        state.loss_count += 1;
        if (step + 1).is_multiple_of(config.log_every) || step + 1 == total {
            let mean = state.loss_sum / state.loss_count as f64;
            state.rows.push(DtMetricsRow {
                step: step + 1,
                loss: Some(mean),
                lr: Some(config.dt.lr * config.dt.warmup_factor(step)),
                target: None,
                return_mean: None,
                return_std: None,
                length_mean: None,
            });
            (state.loss_sum, state.loss_count) = (0.0, 0);
            if (step + 1).is_multiple_of(config.log_every * 10) {
                eprintln!(
                    "train-dt: update {} loss {mean:.5} ({:.0} s)",
                    step + 1,
                    wall()
                );
            }
        }
    }
    crate::metrics::write_rows(run, &state.rows)?;
    state.wall_s = wall();
    finish(config, &opened, &trainer, run.path(), state)
}

/// One evaluation per target at the trainer's step, into the state's rows and records.
fn evaluate(
    config: &TrainDtConfig,
    opened: &Opened,
    trainer: &DtTrainer,
    env: &mut dyn envs::Env,
    state: &mut LoopState,
) -> Result<()> {
    let norm = normalization(trainer, config);
    for &target in &opened.targets {
        let s = evaluate_dt(
            trainer.model(),
            env,
            &norm,
            target,
            config.eval_episodes,
            config.seed,
        )
        .with_context(|| format!("evaluating the DT at target {target}"))?;
        eprintln!(
            "train-dt: update {} target {target} return {:.1} ± {:.1}",
            trainer.step(),
            s.return_mean,
            s.return_std
        );
        state.rows.push(DtMetricsRow {
            step: trainer.step(),
            loss: None,
            lr: None,
            target: Some(target),
            return_mean: Some(s.return_mean),
            return_std: Some(s.return_std),
            length_mean: Some(s.length_mean),
        });
        state.evaluations.push(DtEvalRecord {
            step: trainer.step(),
            target,
            episodes: s.episodes,
            return_mean: s.return_mean,
            return_std: s.return_std,
            length_mean: s.length_mean,
            success_rate: s.success_rate,
        });
    }
    Ok(())
}

fn normalization(trainer: &DtTrainer, config: &TrainDtConfig) -> DtNormalization {
    DtNormalization {
        state_mean: trainer.batcher().state_mean.clone(),
        state_std: trainer.batcher().state_std.clone(),
        scale: config.dt.scale,
    }
}

/// Writes the checkpoint (trainer under `dt.`, the loop state as `loop`) atomically.
fn write_checkpoint(trainer: &DtTrainer, state: &LoopState, path: &Path) -> Result<()> {
    let dir = path.parent().expect("the checkpoint file is inside a dir");
    std::fs::create_dir_all(dir).with_context(|| format!("creating `{}`", dir.display()))?;
    let mut sd = StateDict::new();
    trainer
        .save_state(&mut sd, "dt.")
        .context("serialising the trainer")?;
    sd.put_value("loop", state)
        .context("serialising the loop state")?;
    sd.save(path)
        .with_context(|| format!("writing the checkpoint `{}`", path.display()))
}

/// Ships the victim into `run_dir/dt` and builds the summary.
fn finish(
    config: &TrainDtConfig,
    opened: &Opened,
    trainer: &DtTrainer,
    run_dir: &Path,
    state: LoopState,
) -> Result<TrainDtSummary> {
    let data = &opened.data;
    let returns = data.returns();
    let n = returns.len() as f64;
    let mean = returns.iter().sum::<f64>() / n;
    let std = (returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n).sqrt();
    let norm = normalization(trainer, config);
    let finals = state.evaluations[state.evaluations.len() - opened.targets.len()..].to_vec();
    let record = DtVictimRecord {
        format: DT_FORMAT.into(),
        task: opened.task.clone(),
        state_dim: data.state_dim,
        act_dim: data.act_dim,
        action_space: "rescaled to [-1, 1]".into(),
        context_len: config.dt.context_len,
        state_mean: norm.state_mean,
        state_std: norm.state_std,
        scale: config.dt.scale,
        targets: opened.targets.clone(),
        dataset: DtDatasetStats {
            file: opened.file.clone(),
            trajectories: returns.len(),
            steps: data.num_steps(),
            return_mean: mean,
            return_std: std,
            return_min: returns.iter().copied().fold(f64::INFINITY, f64::min),
            return_max: returns.iter().copied().fold(f64::NEG_INFINITY, f64::max),
            metadata: data.metadata.clone(),
        },
        config: toml::to_string(config).context("serialising the config")?,
        command: state.command.clone(),
        seed: config.seed,
        steps: trainer.step(),
        wall_s: state.wall_s,
        evaluations: state.evaluations.clone(),
        curve: state
            .rows
            .iter()
            .filter_map(|r| r.loss.map(|l| (r.step, l)))
            .collect(),
        provenance: crate::provenance::Provenance::current(),
    };
    let dir = run_dir.join(VICTIM_DIR);
    let pdrop = [config.dt.embd_dropout, config.dt.dropout, config.dt.dropout];
    trainer
        .model()
        .save_pretrained(&dir, pdrop)
        .with_context(|| format!("writing the victim into `{}`", dir.display()))?;
    let json = serde_json::to_vec_pretty(&record).context("serialising dt.json")?;
    crate::write_atomic_in(&dir, crate::dt_victim::DT_SIDECAR, |w| w.write_all(&json))
        .context("writing dt.json")?;
    Ok(TrainDtSummary {
        task: opened.task.clone(),
        seed: config.seed,
        steps: trainer.step(),
        final_loss: record.curve.last().map_or(f64::NAN, |c| c.1),
        dataset_return_mean: mean,
        eval: finals,
        victim: dir.display().to_string(),
        wall_s: state.wall_s,
        provenance: record.provenance,
    })
}

/// Reads a shipped DT victim for inspection: the model (`from_pretrained`) and its full training
/// record (`dt.json`), checked against each other. `path` is the victim directory or a `train-dt`
/// run dir. (`battle attack` loads it as a victim through [`crate::dt_victim::load_dt_victim`].)
pub fn read_dt_victim(path: &Path) -> Result<(DecisionTransformer<f32>, DtVictimRecord)> {
    let dir = if path.join(crate::dt_victim::DT_SIDECAR).is_file() {
        path.to_path_buf()
    } else {
        path.join(VICTIM_DIR)
    };
    let json = dir.join(crate::dt_victim::DT_SIDECAR);
    let text = autodiff::read_text_file(&json)
        .with_context(|| format!("reading the DT record `{}`", json.display()))?;
    let record: DtVictimRecord = serde_json::from_str(&text)
        .with_context(|| format!("parsing the DT record `{}`", json.display()))?;
    if record.format != DT_FORMAT {
        bail!(
            "`{}`: format `{}`, expected `{DT_FORMAT}`",
            json.display(),
            record.format
        );
    }
    let model = DecisionTransformer::<f32>::from_pretrained(&dir)
        .with_context(|| format!("loading the DT in `{}`", dir.display()))?;
    let c = model.config();
    if (c.state_dim, c.act_dim) != (record.state_dim, record.act_dim)
        || record.state_mean.len() != c.state_dim
        || record.state_std.len() != c.state_dim
    {
        bail!(
            "`{}` does not fit the model in `{}` (dimensions or normalisation)",
            json.display(),
            dir.display()
        );
    }
    Ok((model, record))
}
