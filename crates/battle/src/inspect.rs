//! `battle inspect FILE`: the tensors of a safetensors checkpoint (name, dtype, shape) and its
//! metadata; with `--task`, whether a SAC agent checkpoint fits the task's spaces.

use anyhow::{Context, Result};
use envs::{Env, EnvOptions};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// `battle inspect`'s arguments.
#[derive(Debug, Clone, clap::Args)]
pub struct InspectArgs {
    /// A `.safetensors` file, or a checkpoint directory (its `agent.safetensors` is listed) or a
    /// shipped victim's (its `actor.safetensors`).
    pub file: PathBuf,
    /// Check that the checkpoint's agent fits this task's observation and action spaces.
    #[arg(long)]
    pub task: Option<String>,
}

/// The file listed for `path`: itself, or for a directory its `agent.safetensors` (a checkpoint)
/// or, without one, its `actor.safetensors` (a shipped victim).
fn tensor_file(path: &Path) -> PathBuf {
    if !path.is_dir() {
        return path.to_path_buf();
    }
    let agent = path.join(rl_core::AGENT_TENSORS);
    let actor = path.join(crate::victim::ACTOR_TENSORS);
    if !agent.is_file() && actor.is_file() {
        actor
    } else {
        agent
    }
}

/// The listing (and, with `--task`, the check's verdict) as printed text.
pub fn run(args: &InspectArgs) -> Result<String> {
    let file = tensor_file(&args.file);
    let tensors = autodiff::inspect(&file)
        .with_context(|| format!("reading the checkpoint `{}`", file.display()))?;
    let (_, metadata) = autodiff::load_safetensors::<f32>(&file)
        .with_context(|| format!("reading the checkpoint `{}`", file.display()))?;
    let mut out = String::new();
    let params: usize = tensors
        .iter()
        .map(|t| t.shape.iter().product::<usize>())
        .sum();
    let _ = writeln!(
        out,
        "{}: {} tensors, {params} values",
        file.display(),
        tensors.len()
    );
    let width = tensors.iter().map(|t| t.name.len()).max().unwrap_or(0);
    for t in &tensors {
        let _ = writeln!(out, "  {:<width$}  {:<4}  {:?}", t.name, t.dtype, t.shape);
    }
    for (k, v) in &metadata {
        let short: String = v.chars().take(120).collect();
        let more = if v.chars().count() > 120 { "…" } else { "" };
        let _ = writeln!(out, "  metadata {k} = {short}{more}");
    }
    if let Some(task) = &args.task {
        let env = envs::make(task, &EnvOptions::default())
            .with_context(|| format!("making task `{task}`"))?;
        let (od, ad) = (env.observation_dim(), env.action_dim());
        let dir = file.parent().unwrap_or(Path::new("."));
        crate::victim::load_sac_victim(dir, od, ad).with_context(|| {
            format!(
                "checking `{}` against `{task}` (observation {od}, action {ad})",
                dir.display()
            )
        })?;
        let _ = writeln!(
            out,
            "fits `{task}`: a SAC agent for observations of {od} and actions of {ad}"
        );
    }
    Ok(out)
}
