//! Victim checkpoints: where they are in a run dir, which task they were trained on, and loading
//! a SAC victim as the attacks see it (its actor as a Gaussian head) — from a `train-victim`
//! checkpoint, from a shipped victim (an actor-only export with its record, [`export_victim`]),
//! or from the official PyTorch code's actor exported to safetensors.
//!
//! A **shipped victim** directory (`assets/victims/<task>/`) holds `actor.safetensors` — the
//! actor's `state_dict` in the official code's layout (`trunk.0.weight`, …), so the same file
//! also loads as an official export — and `victim.json` ([`VictimRecord`]): the task, the
//! network's shape and log-σ bounds, the command that trained it, its wall time and its
//! deterministic evaluation. The full training checkpoint (critics, optimisers) stays in the
//! `train-victim` run dir.

use adversary::GaussianActor;
use anyhow::{Context, Result, anyhow, bail};
use rl_core::{AGENT_JSON, load_agent, read_agent_metadata};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The record of a shipped victim (`victim.json`).
pub const VICTIM_JSON: &str = "victim.json";
/// The actor of a shipped victim, in the official `state_dict` layout.
pub const ACTOR_TENSORS: &str = "actor.safetensors";
/// The `format` tag of `victim.json`.
pub const VICTIM_FORMAT: &str = "battle victim v1";

/// `victim.json`: what a shipped victim is and how it was made.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VictimRecord {
    /// [`VICTIM_FORMAT`].
    pub format: String,
    /// `sac`.
    pub algo: String,
    /// The task it was trained on.
    pub task: String,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension.
    pub act_dim: usize,
    /// The actor's log-σ bounds (`squash_log_std`).
    pub log_std_bounds: [f64; 2],
    /// SAC updates of its training.
    pub updates: u64,
    /// The command that trained it.
    pub command: String,
    /// The resolved `train-victim` config of that run (TOML), every key included.
    pub config: String,
    /// Seed of the training run.
    pub seed: u64,
    /// Online SAC steps.
    pub steps: u64,
    /// Wall-clock seconds of the training run (warm start included).
    pub wall_s: f64,
    /// Deterministic evaluation at the end of training.
    pub eval: crate::train_victim::EvalSummary,
    /// The expert warm start, if it ran.
    pub warm_start: Option<rl_core::WarmStartReport>,
    /// The online step of the agent kept by `train-victim`'s selection, if it ran.
    pub selected_step: Option<u64>,
    /// Its selection evaluations.
    pub selection: Vec<crate::train_victim::SelectionRecord>,
    /// How far observation attacks can steer it (`battle steer`), recorded after training;
    /// never used to choose a victim.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub steerability: Vec<SteerabilityRecord>,
    /// The build, CPU, kernels and threads of the training run (absent in older records).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub provenance: Option<crate::provenance::Provenance>,
}

/// One steerability diagnostic of a victim at one budget (`battle steer`, recorded in
/// `victim.json`).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SteerabilityRecord {
    /// `oracle` (white-box PGD on the alignment with the target direction) or `scripted`
    /// (BATTLE's attacker trained against a scripted intention).
    pub diagnostic: String,
    /// The scenario (`manipulation` or `opposite`).
    pub scenario: String,
    /// The ℓ∞ budget ε.
    pub budget: f64,
    /// Deterministic episodes.
    pub episodes: usize,
    /// Fraction of episodes in which the attack succeeded.
    pub success_rate: f64,
    /// Closest approach of the scenario's goal per episode (m; manipulation: tool centre to the
    /// attack target, opposite: the target task's object to its goal), sorted ascending.
    pub closest: Vec<f64>,
    /// The command that measured it.
    pub command: String,
}

/// Writes `agent`'s actor as `dir/actor.safetensors` (official names `trunk.*`) and `record` as
/// `dir/victim.json` (last, atomically), creating `dir`.
pub fn export_victim(agent: &rl_core::SacAgent, dir: &Path, record: &VictimRecord) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating `{}`", dir.display()))?;
    let names: Vec<String> = agent
        .actor()
        .params()
        .iter()
        .map(|p| {
            p.name()
                .strip_prefix("actor.")
                .unwrap_or(p.name())
                .to_string()
        })
        .collect();
    let tensors: Vec<(&str, &autodiff::Tensor<f32>)> = names
        .iter()
        .zip(agent.actor().params().iter())
        .map(|(n, p)| (n.as_str(), &p.value))
        .collect();
    let meta = [
        ("format".to_string(), VICTIM_FORMAT.to_string()),
        ("task".to_string(), record.task.clone()),
    ]
    .into();
    let path = dir.join(ACTOR_TENSORS);
    autodiff::save_safetensors(&path, &tensors, &meta)
        .with_context(|| format!("writing `{}`", path.display()))?;
    let json = serde_json::to_string_pretty(record).context("serialising victim.json")? + "\n";
    let target = dir.join(VICTIM_JSON);
    let tmp = dir.join(".victim.json.tmp");
    std::fs::write(&tmp, json).with_context(|| format!("writing `{}`", tmp.display()))?;
    std::fs::rename(&tmp, &target).with_context(|| format!("writing `{}`", target.display()))?;
    Ok(())
}

/// Reads and checks a shipped victim's `victim.json`.
pub fn read_victim_record(dir: &Path) -> Result<VictimRecord> {
    let path = dir.join(VICTIM_JSON);
    let text = autodiff::read_text_file(&path)
        .with_context(|| format!("reading the victim record `{}`", path.display()))?;
    let record: VictimRecord = serde_json::from_str(&text)
        .with_context(|| format!("parsing the victim record `{}`", path.display()))?;
    if record.format != VICTIM_FORMAT || record.algo != "sac" {
        bail!(
            "`{}`: format `{}`, algo `{}`; expected `{VICTIM_FORMAT}`, `sac`",
            path.display(),
            record.format,
            record.algo
        );
    }
    Ok(record)
}

/// The checkpoint directory at `path`: `path` itself if it holds `agent.json` (a full SAC or
/// PPO checkpoint) or `victim.json` (a shipped victim), else `path/victim` (a `train-victim`
/// run dir).
pub fn checkpoint_dir(path: &Path) -> Result<PathBuf> {
    let holds = |d: &Path| d.join(AGENT_JSON).is_file() || d.join(VICTIM_JSON).is_file();
    if holds(path) {
        return Ok(path.to_path_buf());
    }
    let victim = path.join("victim");
    if holds(&victim) {
        return Ok(victim);
    }
    if !path.exists() {
        bail!("no checkpoint directory `{}`", path.display());
    }
    bail!(
        "no checkpoint at `{}`: expected `{AGENT_JSON}` or `{VICTIM_JSON}` there or in its `victim/` directory",
        path.display()
    )
}

/// The `algo` and `task` recorded in a checkpoint's `agent.json` (or a shipped victim's
/// `victim.json`).
pub fn checkpoint_header(dir: &Path) -> Result<(String, String)> {
    if !dir.join(AGENT_JSON).is_file() && dir.join(VICTIM_JSON).is_file() {
        let record = read_victim_record(dir)?;
        return Ok((record.algo, record.task));
    }
    let path = dir.join(AGENT_JSON);
    let text = autodiff::read_text_file(&path)
        .with_context(|| format!("reading the checkpoint description `{}`", path.display()))?;
    let json: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("parsing the checkpoint description `{}`", path.display()))?;
    let field = |key: &str| {
        json.get(key)
            .and_then(|v| v.as_str())
            .map(str::to_owned)
            .ok_or_else(|| anyhow!("`{}` has no string field `{key}`", path.display()))
    };
    Ok((field("algo")?, field("task")?))
}

/// The task reported for an official export, which records none.
pub const OFFICIAL_EXPORT_TASK: &str = "unknown (official PyTorch export)";

/// The official code's actor log-std bounds (`pytorch_sac`'s `log_std_bounds: [-5, 2]`).
pub const OFFICIAL_LOG_STD_BOUNDS: [f64; 2] = [-5.0, 2.0];

/// Loads the SAC victim at `path` for observations of `obs_dim` and actions of `act_dim`: a
/// checkpoint directory or a `train-victim` run dir, or a `.safetensors` file holding the
/// official code's actor `state_dict` ([`load_official_actor`]). Returns the actor and the task
/// it was trained on. Every weight must be finite, and a shipped victim's `victim.json` must
/// name the task its `actor.safetensors` records.
pub fn load_sac_victim(
    path: &Path,
    obs_dim: usize,
    act_dim: usize,
) -> Result<(GaussianActor<f32>, String)> {
    let (actor, task) = load_sac_victim_unchecked(path, obs_dim, act_dim)?;
    for p in actor.params().iter() {
        if let Some(i) = p.value.data().iter().position(|v| !v.is_finite()) {
            bail!(
                "the victim `{}` has a non-finite weight ({} at index {i} of `{}`): the file is damaged",
                path.display(),
                p.value.data()[i],
                p.name()
            );
        }
    }
    Ok((actor, task))
}

fn load_sac_victim_unchecked(
    path: &Path,
    obs_dim: usize,
    act_dim: usize,
) -> Result<(GaussianActor<f32>, String)> {
    if path.is_file() && path.extension().is_some_and(|e| e == "safetensors") {
        let actor = load_official_actor(path, obs_dim, act_dim)?;
        return Ok((actor, OFFICIAL_EXPORT_TASK.to_owned()));
    }
    let dir = checkpoint_dir(path).context("finding the victim")?;
    if !dir.join(AGENT_JSON).is_file() {
        let record = read_victim_record(&dir)?;
        if (record.obs_dim, record.act_dim) != (obs_dim, act_dim) {
            bail!(
                "the victim `{}` was trained on `{}` with observations of {} and actions of {}; \
                 this task has {obs_dim} and {act_dim}",
                dir.display(),
                record.task,
                record.obs_dim,
                record.act_dim
            );
        }
        let tensors = dir.join(ACTOR_TENSORS);
        let actor = load_exported_actor(&tensors, obs_dim, act_dim, record.log_std_bounds)?;
        let (_, meta) = autodiff::load_safetensors::<f32>(&tensors)
            .with_context(|| format!("reading `{}`", tensors.display()))?;
        if let Some(recorded) = meta.get("task")
            && *recorded != record.task
        {
            bail!(
                "the victim `{}` says in `{VICTIM_JSON}` it was trained on `{}`, but its `{ACTOR_TENSORS}` records `{recorded}`: the two files do not belong together",
                dir.display(),
                record.task
            );
        }
        return Ok((actor, record.task));
    }
    let (algo, task) = checkpoint_header(&dir)?;
    if algo != "sac" {
        bail!(
            "the victim `{}` is a `{algo}` agent; attacks need a SAC victim (a tanh-Gaussian actor)",
            dir.display()
        );
    }
    let context = || format!("loading the victim `{}`", dir.display());
    read_agent_metadata(&dir).with_context(context)?;
    let agent = load_agent(&dir, obs_dim, act_dim).with_context(context)?;
    Ok((agent.actor().clone(), task))
}

/// Loads the actor of the official PyTorch code (pytorch_sac's `DiagGaussianActor`) from its
/// `state_dict` saved as safetensors (`safetensors.torch.save_file(actor.state_dict(), path)`):
/// `trunk.{0,2,4,…}.{weight,bias}`, a ReLU MLP from the observation to [μ | raw log σ], with the
/// official log-std bounds. The widths and depth are read from the shapes; they must chain from
/// `obs_dim` to `2·act_dim` with equal hidden widths.
pub fn load_official_actor(
    path: &Path,
    obs_dim: usize,
    act_dim: usize,
) -> Result<GaussianActor<f32>> {
    load_exported_actor(path, obs_dim, act_dim, OFFICIAL_LOG_STD_BOUNDS)
}

/// [`load_official_actor`] with the given log-σ bounds.
fn load_exported_actor(
    path: &Path,
    obs_dim: usize,
    act_dim: usize,
    log_std_bounds: [f64; 2],
) -> Result<GaussianActor<f32>> {
    let infos = autodiff::inspect(path)
        .with_context(|| format!("reading the exported actor `{}`", path.display()))?;
    let shape = |name: &str| {
        infos
            .iter()
            .find(|t| t.name == name)
            .map(|t| t.shape.clone())
    };
    let mut widths = vec![obs_dim];
    for layer in 0.. {
        let Some(w) = shape(&format!("trunk.{}.weight", 2 * layer)) else {
            break;
        };
        let fan_in = *widths.last().expect("starts with obs_dim");
        if w.len() != 2 || w[1] != fan_in {
            bail!(
                "`{}`: `trunk.{}.weight` has shape {w:?}, expected [_, {fan_in}]",
                path.display(),
                2 * layer
            );
        }
        widths.push(w[0]);
    }
    let layers = widths.len() - 1;
    if layers < 2 {
        bail!(
            "`{}` is not an official actor export: expected `trunk.0.weight`, `trunk.2.weight`, … \
             (found {}; for a `battle` checkpoint pass its directory)",
            path.display(),
            infos
                .iter()
                .map(|t| t.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    let hidden = widths[1];
    if widths[1..layers].iter().any(|&w| w != hidden) || widths[layers] != 2 * act_dim {
        bail!(
            "`{}`: layer widths {widths:?} do not fit an actor from {obs_dim} observations to \
             2·{act_dim} outputs with equal hidden widths",
            path.display()
        );
    }
    let config = autodiff::MlpConfig::relu(obs_dim, hidden, layers - 1, 2 * act_dim);
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
    let mut mlp = autodiff::Mlp::<f32>::new("trunk", config, &mut rng);
    autodiff::load_params_into(mlp.params_mut(), path)
        .with_context(|| format!("loading the exported actor `{}`", path.display()))?;
    Ok(GaussianActor::from_mlp(mlp, log_std_bounds))
}
