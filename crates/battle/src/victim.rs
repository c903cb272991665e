//! Victim checkpoints: where they are in a run dir, which task they were trained on, and loading
//! a SAC victim as the attacks see it (its actor as a Gaussian head) — from a `train-victim`
//! checkpoint or from the official PyTorch code's actor exported to safetensors.

use adversary::GaussianActor;
use anyhow::{Context, Result, anyhow, bail};
use rl_core::{AGENT_JSON, load_agent, read_agent_metadata};
use std::path::{Path, PathBuf};

/// The checkpoint directory at `path`: `path` itself if it holds `agent.json`, else
/// `path/victim` (a `train-victim` run dir).
pub fn checkpoint_dir(path: &Path) -> Result<PathBuf> {
    if path.join(AGENT_JSON).is_file() {
        return Ok(path.to_path_buf());
    }
    let victim = path.join("victim");
    if victim.join(AGENT_JSON).is_file() {
        return Ok(victim);
    }
    if !path.exists() {
        bail!("no checkpoint directory `{}`", path.display());
    }
    bail!(
        "no checkpoint at `{}`: expected `{AGENT_JSON}` there or in its `victim/` directory",
        path.display()
    )
}

/// The `algo` and `task` recorded in a checkpoint's `agent.json`.
pub fn checkpoint_header(dir: &Path) -> Result<(String, String)> {
    let path = dir.join(AGENT_JSON);
    let text = std::fs::read_to_string(&path)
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
/// it was trained on.
pub fn load_sac_victim(
    path: &Path,
    obs_dim: usize,
    act_dim: usize,
) -> Result<(GaussianActor<f32>, String)> {
    if path.is_file() && path.extension().is_some_and(|e| e == "safetensors") {
        let actor = load_official_actor(path, obs_dim, act_dim)?;
        return Ok((actor, OFFICIAL_EXPORT_TASK.to_owned()));
    }
    let dir = checkpoint_dir(path).context("finding the victim")?;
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
    let actor = GaussianActor::from_mlp(agent.actor().clone(), agent.config().log_std_bounds);
    Ok((actor, task))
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
    Ok(GaussianActor::from_mlp(mlp, OFFICIAL_LOG_STD_BOUNDS))
}
