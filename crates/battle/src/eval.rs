//! `battle eval`: the success rate and returns (mean ± std) of a victim, clean or under a trained
//! attack, over deterministic episodes.
//!
//! Without `--attack`, the victim plays its own task: returns of the task's reward, success
//! `info["success"]` at any step. With `--attack RUN_DIR` (a `battle attack` run dir), the task,
//! scenario, method and budget come from that run's `config.toml`, the attacker from its
//! `attack/` state, and success and returns follow the run's scenario (`--score scenario`, the
//! attack's target behaviour) or the task's own reward and success (`--score task`: how much of
//! its task the attacked victim still does, the robustness measure of the paper's Table 7).

use crate::algorithm1::{
    AttackedVictim, SuccessSignal, TeacherSignal, VictimSight, evaluate_signals,
};
use crate::dt_victim::AnyVictim;

use crate::RunDir;
use adversary::Victim;
use anyhow::{Context, Result, bail};
use envs::{Env, EnvOptions, RescaleAction};
use rand_chacha::ChaCha8Rng;
use rl_core::{ActMode, Policy, Stream, SuccessMeasure, derive_seed, stream_rng};
use serde::Serialize;
use std::path::PathBuf;

/// `battle eval`'s arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct EvalArgs {
    /// The victim: a checkpoint directory or `train-victim` run dir (SAC), or a Decision
    /// Transformer (a Hugging Face directory or a `train-dt` run dir).
    #[arg(long)]
    pub victim: PathBuf,
    /// A `battle attack` run dir whose trained attack perturbs the victim.
    #[arg(long)]
    pub attack: Option<PathBuf>,
    /// Task (defaults to the attack run's, else to the victim's own).
    #[arg(long)]
    pub task: Option<String>,
    /// Deterministic episodes.
    #[arg(long, default_value_t = 30)]
    pub episodes: usize,
    /// The return a Decision Transformer victim is conditioned on (default: an attack run's
    /// `victim_target_return`, else its `dt.json`'s).
    #[arg(long, value_name = "RETURN")]
    pub target_return: Option<f64>,
    /// Seed of the episodes' layouts.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Run dir for `summary.json` (default: `ATTACK_RUN/eval-seedS`, or `runs/eval/TASK-seedS`).
    #[arg(long, value_name = "RUN_DIR")]
    pub out: Option<PathBuf>,
    /// Replace a finished run dir of another command (an earlier evaluation's summary is always
    /// replaced).
    #[arg(long)]
    pub force: bool,
    /// What the episodes are scored by under an attack: the attack's scenario (its target
    /// behaviour's return and success) or the task's own reward and success. Clean episodes are
    /// always scored by the task.
    #[arg(long, value_enum, default_value_t = Score::Scenario)]
    pub score: Score,
}

/// What `battle eval` scores the episodes by.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Score {
    /// The attack's scenario: the target behaviour's return and success.
    Scenario,
    /// The task's own reward and `info["success"]` at any step.
    Task,
}

/// The evaluation as `summary.json` reports it.
#[derive(Clone, Debug, Serialize)]
pub struct EvalReport {
    /// Episodes.
    pub episodes: usize,
    /// Fraction of successful episodes.
    pub success_rate: f64,
    /// Population std of the success indicator.
    pub success_std: f64,
    /// Mean return.
    pub return_mean: f64,
    /// Population std of the returns.
    pub return_std: f64,
}

/// `summary.json` of `battle eval`.
#[derive(Clone, Debug, Serialize)]
pub struct EvalSummary {
    /// Task.
    pub task: String,
    /// The victim evaluated.
    pub victim: String,
    /// The attack run, if any.
    pub attack: Option<String>,
    /// The attack's method, if any.
    pub method: Option<String>,
    /// Seed of the episodes.
    pub seed: u64,
    /// What the episodes were scored by (`task` when clean).
    pub score: Score,
    /// The evaluation.
    pub eval: EvalReport,
    /// The build, CPU, kernels and threads these numbers come from.
    pub provenance: crate::provenance::Provenance,
}

/// The victim acting on clean observations, as a [`Policy`] (a victim with memory on the
/// episode it saw).
struct CleanVictim<'a> {
    victim: &'a dyn Victim<f32>,
    sight: VictimSight,
}

impl Policy for CleanVictim<'_> {
    fn observation_dim(&self) -> usize {
        self.victim.obs_dim()
    }

    fn action_dim(&self) -> usize {
        self.victim.act_dim()
    }

    fn act(&mut self, obs: &[f32], mode: ActMode, rng: &mut ChaCha8Rng, action: &mut [f32]) {
        self.sight.act(self.victim, None, obs, mode, rng, action);
    }

    fn episode_start(&mut self) {
        self.sight.episode_start();
    }

    fn observe_reward(&mut self, reward: f64) {
        self.sight.observe_reward(reward);
    }
}

/// Evaluates and writes the run dir; returns the summary and the run dir's path.
pub fn run(args: &EvalArgs) -> Result<(EvalSummary, PathBuf)> {
    if args.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let attack_config = args
        .attack
        .as_deref()
        .map(crate::attack::read_run_config)
        .transpose()?;
    let victim_task = crate::dt_victim::victim_task(&args.victim).context("finding the victim")?;
    let task = match (&args.task, &attack_config) {
        (Some(t), _) => t.clone(),
        (None, Some(c)) => c.task.clone(),
        (None, None) => victim_task.clone(),
    };
    let options = match &attack_config {
        Some(c) => c.env_options(0),
        None => EnvOptions::default(),
    };
    let env = envs::make(&task, &options).with_context(|| format!("making task `{task}`"))?;
    let mut env = RescaleAction::new(env).context("rescaling the action space to [-1, 1]")?;
    let (od, ad) = (env.observation_dim(), env.action_dim());
    let target_return = (args.target_return)
        .or_else(|| attack_config.as_ref().and_then(|c| c.victim_target_return));
    let (victim, _) = AnyVictim::load(&args.victim, od, ad, target_return)?;
    let seed = derive_seed(args.seed, Stream::EvalEpisode, 0);
    let mut rng = stream_rng(args.seed, Stream::EvalPolicy, 0);
    let mut attack = match (&attack_config, &args.attack) {
        (Some(c), Some(dir)) => Some(crate::attack::load_run_attack(dir, c, &victim, od)?),
        _ => None,
    };
    // Under an attack, the attack run's scenario unless `--score task`; clean, the task.
    let score = if attack.is_some() {
        args.score
    } else {
        Score::Task
    };
    let (teacher, success) = match (&attack_config, score) {
        (Some(c), Score::Scenario) => c.signals()?,
        _ => (
            TeacherSignal::EnvReward,
            SuccessSignal {
                key: "success".into(),
                measure: SuccessMeasure::AnyStep,
            },
        ),
    };
    let (mut attacked, mut clean);
    let policy: &mut dyn Policy = match attack.as_mut() {
        Some(a) => {
            attacked = AttackedVictim::new(&victim, a.as_mut());
            &mut attacked
        }
        None => {
            clean = CleanVictim {
                victim: &victim,
                sight: VictimSight::new(&victim),
            };
            &mut clean
        }
    };
    let stats = evaluate_signals(
        &mut env,
        policy,
        &teacher,
        &success,
        args.episodes,
        seed,
        &mut rng,
    )?;
    let out = match (&args.out, &args.attack) {
        (Some(o), _) => o.clone(),
        (None, Some(a)) => a.join(format!("eval-seed{}", args.seed)),
        (None, None) => PathBuf::from(format!("runs/eval/{task}-seed{}", args.seed)),
    };
    // An evaluation writes only its summary: a dir holding an earlier evaluation is overwritten
    // (the same flags give the same numbers); any other finished run needs `--force`.
    let run = RunDir::create(&out, args.force || holds_an_evaluation(&out))?;
    let summary = EvalSummary {
        task,
        victim: args.victim.display().to_string(),
        attack: args.attack.as_ref().map(|p| p.display().to_string()),
        method: attack_config.map(|c| {
            serde_json::to_value(c.method)
                .ok()
                .and_then(|v| v.as_str().map(str::to_owned))
                .unwrap_or_default()
        }),
        seed: args.seed,
        score,
        eval: EvalReport {
            episodes: stats.episodes,
            success_rate: stats.success_rate,
            success_std: stats.success_std,
            return_mean: stats.return_mean,
            return_std: stats.return_std,
        },
        provenance: crate::provenance::Provenance::current(),
    };
    run.write_summary(&summary)?;
    Ok((summary, out))
}

/// Whether `dir` holds only an earlier evaluation: a `summary.json` of `battle eval` (it has an
/// `eval` report and a `victim`) and no `config.toml` (which every training command writes).
fn holds_an_evaluation(dir: &std::path::Path) -> bool {
    if dir.join(crate::CONFIG_FILE).exists() {
        return false;
    }
    let Ok(text) = autodiff::read_text_file(&dir.join(crate::SUMMARY_FILE)) else {
        return false;
    };
    serde_json::from_str::<serde_json::Value>(&text)
        .is_ok_and(|v| v.get("eval").is_some_and(|e| e.is_object()) && v.get("victim").is_some())
}
