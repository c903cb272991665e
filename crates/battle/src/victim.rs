//! Victim checkpoints: where they are in a run dir, which task they were trained on, and loading
//! a SAC victim as the attacks see it (its actor as a Gaussian head).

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

/// Loads the SAC victim at `path` (a checkpoint or a `train-victim` run dir) for observations of
/// `obs_dim` and actions of `act_dim`; returns its actor and the task it was trained on.
pub fn load_sac_victim(
    path: &Path,
    obs_dim: usize,
    act_dim: usize,
) -> Result<(GaussianActor<f32>, String)> {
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
