//! Decision Transformer victims for `battle attack --victim DIR` (docs/baselines.md §5.7).
//!
//! A DT victim directory holds a Hugging Face `DecisionTransformerModel` checkpoint —
//! `config.json` (`"model_type": "decision_transformer"`) and `model.safetensors` — and, optionally,
//! the sidecar [`DT_SIDECAR`] (`dt.json`, [`DtSidecar`]). `battle train-dt` writes it (its
//! [`crate::train_dt::DtVictimRecord`] holds these fields and more, `targets` for
//! `target_return`); beside a hub checkpoint it can be written by hand:
//!
//! ```json
//! { "state_mean": [17 floats], "state_std": [17 floats], "scale": 1000.0,
//!   "target_return": 6000.0, "task": "half-cheetah", "context_len": 20 }
//! ```
//!
//! Every field is optional: no mean/std is the identity normalisation, `scale` defaults to 1000,
//! `context_len` to 20 (transformers' default `max_length`, §5.1), `task` to
//! [`DT_UNKNOWN_TASK`]. The target return comes from the attack config's `victim_target_return`
//! when set, else from the sidecar's `target_return`, else from the first of its `targets`; one
//! of them must give it. Unknown fields are ignored. A `train-dt` run dir is read through its
//! `dt/` victim directory.
//! The victim normalises internally: attacks perturb the raw observation.

use adversary::{
    ActScratch, DtVictim, DtVictimConfig, EpisodeHistory, GaussianActor, HistoryBatch, Victim,
};
use anyhow::{Context, Result, bail};
use autodiff::{Tape, Var};
use rl_core::DecisionTransformer;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The optional sidecar of a DT victim directory.
pub const DT_SIDECAR: &str = "dt.json";
/// The task reported for a DT victim whose sidecar names none.
pub const DT_UNKNOWN_TASK: &str = "unknown (Decision Transformer)";

/// `dt.json` (see the module docs).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DtSidecar {
    /// Per-dimension state mean (raw observation units).
    pub state_mean: Option<Vec<f64>>,
    /// Per-dimension divisor of the normalisation ŝ = (s − mean) / std (the DT code stores
    /// std + 1e-6), every entry > 0.
    pub state_std: Option<Vec<f64>>,
    /// Return scale (R̂ = return-to-go / scale); 1000 when absent.
    pub scale: Option<f64>,
    /// The target return the victim is conditioned on.
    pub target_return: Option<f64>,
    /// The target returns a `train-dt` export was evaluated at: the first is the default
    /// conditioning when `target_return` is absent.
    pub targets: Option<Vec<f64>>,
    /// The task it was trained on.
    pub task: Option<String>,
    /// Context length K; 20 when absent.
    pub context_len: Option<usize>,
}

/// Whether `path` is a DT checkpoint directory (its `config.json` says `decision_transformer`).
pub fn is_dt_checkpoint(path: &Path) -> bool {
    let config = path.join("config.json");
    if !path.is_dir() || !config.is_file() {
        return false;
    }
    autodiff::read_text_file(&config)
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| {
            v.get("model_type")?
                .as_str()
                .map(|s| s == "decision_transformer")
        })
        .unwrap_or(false)
}

/// The sidecar of the DT checkpoint `dir` (all fields absent when it has none).
fn read_sidecar(dir: &Path) -> Result<DtSidecar> {
    let path = dir.join(DT_SIDECAR);
    if !path.is_file() {
        return Ok(DtSidecar::default());
    }
    let text =
        autodiff::read_text_file(&path).with_context(|| format!("reading `{}`", path.display()))?;
    serde_json::from_str(&text)
        .with_context(|| format!("parsing the DT sidecar `{}`", path.display()))
}

/// The DT checkpoint dir at `path`: `path` itself or a `train-dt` run dir's victim, if either is.
pub fn dt_checkpoint_dir(path: &Path) -> Option<std::path::PathBuf> {
    let run_victim = path.join(crate::train_dt::VICTIM_DIR);
    [path, run_victim.as_path()]
        .into_iter()
        .find(|d| is_dt_checkpoint(d))
        .map(Path::to_path_buf)
}

/// The task the victim at `path` (anything [`AnyVictim::load`] reads) was trained on, read
/// without loading it.
pub fn victim_task(path: &Path) -> Result<String> {
    if let Some(dir) = dt_checkpoint_dir(path) {
        return Ok(read_sidecar(&dir)?
            .task
            .unwrap_or_else(|| DT_UNKNOWN_TASK.into()));
    }
    let dir = crate::victim::checkpoint_dir(path)?;
    Ok(crate::victim::checkpoint_header(&dir)?.1)
}

/// Loads the DT victim in `dir` for observations of `obs_dim` and actions of `act_dim`, with
/// `target_return` overriding the sidecar's; returns it and its task.
pub fn load_dt_victim(
    dir: &Path,
    obs_dim: usize,
    act_dim: usize,
    target_return: Option<f64>,
) -> Result<(DtVictim<f32>, String)> {
    let sidecar = read_sidecar(dir)?;
    let model = DecisionTransformer::<f32>::from_pretrained(dir)
        .with_context(|| format!("loading the Decision Transformer `{}`", dir.display()))?;
    let c = model.config();
    if (c.state_dim, c.act_dim) != (obs_dim, act_dim) {
        bail!(
            "the Decision Transformer `{}` has state_dim {} and act_dim {}; this task has \
             observations of {obs_dim} and actions of {act_dim}",
            dir.display(),
            c.state_dim,
            c.act_dim
        );
    }
    let first_target = sidecar.targets.as_ref().and_then(|t| t.first().copied());
    let Some(target_return) = target_return.or(sidecar.target_return).or(first_target) else {
        bail!(
            "the Decision Transformer `{}` needs a target return: set `victim_target_return` \
             (`battle attack --set victim_target_return=6000`; `--target-return 6000` of \
             `battle eval` and `battle render`) or `target_return` in its `{DT_SIDECAR}`",
            dir.display()
        );
    };
    let config = DtVictimConfig {
        state_mean: sidecar.state_mean,
        state_std: sidecar.state_std,
        scale: sidecar.scale.unwrap_or(1000.0),
        target_return,
        context_len: sidecar.context_len.unwrap_or(rl_core::DEFAULT_CONTEXT_LEN),
    };
    let victim = DtVictim::new(model, &config)
        .with_context(|| format!("the DT victim `{}`", dir.display()))?;
    Ok((
        victim,
        sidecar.task.unwrap_or_else(|| DT_UNKNOWN_TASK.into()),
    ))
}

/// The victim of an attack: a SAC actor or a Decision Transformer.
#[derive(Clone, Debug)]
pub enum AnyVictim {
    /// A SAC victim (Markov).
    Sac(GaussianActor<f32>),
    /// A Decision Transformer victim (with memory).
    Dt(Box<DtVictim<f32>>),
}

impl AnyVictim {
    /// Loads the victim at `path`: a DT checkpoint directory ([`is_dt_checkpoint`]) or anything
    /// [`crate::victim::load_sac_victim`] reads. Returns it and its task.
    pub fn load(
        path: &Path,
        obs_dim: usize,
        act_dim: usize,
        target_return: Option<f64>,
    ) -> Result<(AnyVictim, String)> {
        if let Some(dir) = dt_checkpoint_dir(path) {
            let (v, task) = load_dt_victim(&dir, obs_dim, act_dim, target_return)?;
            return Ok((AnyVictim::Dt(Box::new(v)), task));
        }
        let (v, task) = crate::victim::load_sac_victim(path, obs_dim, act_dim)?;
        Ok((AnyVictim::Sac(v), task))
    }

    fn inner(&self) -> &dyn Victim<f32> {
        match self {
            AnyVictim::Sac(v) => v,
            AnyVictim::Dt(v) => &**v,
        }
    }
}

impl Victim<f32> for AnyVictim {
    fn obs_dim(&self) -> usize {
        self.inner().obs_dim()
    }

    fn act_dim(&self) -> usize {
        self.inner().act_dim()
    }

    fn gaussian<'t>(&self, tape: &'t Tape<f32>, obs: Var<'t, f32>) -> (Var<'t, f32>, Var<'t, f32>) {
        self.inner().gaussian(tape, obs)
    }

    fn act(&self, obs: &[f32], action: &mut [f32], scratch: &mut ActScratch<f32>) {
        self.inner().act(obs, action, scratch)
    }

    fn memory(&self) -> usize {
        self.inner().memory()
    }

    fn gaussian_in<'t>(
        &self,
        tape: &'t Tape<f32>,
        obs: Var<'t, f32>,
        history: &HistoryBatch<f32>,
    ) -> (Var<'t, f32>, Var<'t, f32>) {
        self.inner().gaussian_in(tape, obs, history)
    }

    fn act_in(
        &self,
        history: &EpisodeHistory,
        obs: &[f32],
        action: &mut [f32],
        scratch: &mut ActScratch<f32>,
    ) {
        self.inner().act_in(history, obs, action, scratch)
    }
}
