//! [`PpoAgent`]: a trained PPO policy, acting and saved/loaded in the crate's checkpoint layout.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use autodiff::{Mlp, MlpScratch, load_safetensors, save_safetensors};
use envs::{BoxSpace, RunningMeanStd, RunningMeanStdState};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use super::{NORM_EPS, PpoConfig, PpoLearner};
use crate::checkpoint::{AGENT_JSON, AGENT_TENSORS, read_json, write_json_atomic};
use crate::error::RlError;
use crate::gaussian_policy::GaussianPolicy;
use crate::policy::{ActMode, Policy};

/// A trained PPO policy: networks, frozen observation statistics, action bounds and config.
///
/// As a [`Policy`]: the raw observation is normalised with the frozen statistics,
/// [`ActMode::Deterministic`] gives μ_θ(s), [`ActMode::Sample`] μ_θ(s) + σ ⊙ ε; either is
/// clipped to the action box (the identity for unbounded dimensions). No tape, no allocation.
///
/// Checkpoints use the crate's layout ([`crate::save_agent`] for SAC): a directory holding
/// [`AGENT_TENSORS`] (CleanRL's `Agent.state_dict()` names: `actor_mean.<2j>.weight|bias`
/// `[out, in]`, `actor_logstd` `[1, act_dim]`, `critic.<2j>.weight|bias`) and [`AGENT_JSON`]
/// ([`PpoAgentMetadata`]: algorithm, task, dimensions, config, observation statistics, action
/// bounds), each written atomically.
#[derive(Clone, Debug)]
pub struct PpoAgent {
    pub(super) config: PpoConfig,
    pub(super) policy: GaussianPolicy,
    pub(super) value: Mlp<f32>,
    pub(super) obs_rms: Option<RunningMeanStd>,
    pub(super) action_space: BoxSpace,
    pub(super) updates: u64,
    pub(super) obs_buf: Vec<f32>,
    pub(super) scratch: MlpScratch<f32>,
}

/// The `format` tag of [`PpoAgentMetadata`] (and of the tensor file's header).
pub const PPO_AGENT_FORMAT: &str = "rl-core ppo agent v1";

/// The content of a PPO checkpoint's [`AGENT_JSON`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PpoAgentMetadata {
    /// [`PPO_AGENT_FORMAT`].
    pub format: String,
    /// `"ppo"`.
    pub algo: String,
    /// The task the agent was trained on (free text, e.g. `point-reach`).
    pub task: String,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension.
    pub act_dim: usize,
    /// The hyper-parameters.
    pub config: PpoConfig,
    /// PPO updates done (also in the tensor file's header, to detect files of different saves).
    pub updates: u64,
    /// The frozen observation statistics (`None`: raw observations).
    pub obs_rms: Option<RunningMeanStdState>,
    /// Lower action bounds (`None` = −∞).
    pub action_low: Vec<Option<f32>>,
    /// Upper action bounds (`None` = +∞).
    pub action_high: Vec<Option<f32>>,
}

impl PpoAgent {
    /// The configuration it was trained with.
    pub fn config(&self) -> &PpoConfig {
        &self.config
    }

    /// The policy π_θ.
    pub fn policy(&self) -> &GaussianPolicy {
        &self.policy
    }

    /// The critic V_φ.
    pub fn value_net(&self) -> &Mlp<f32> {
        &self.value
    }

    /// The frozen observation statistics (`None`: observations are used raw).
    pub fn obs_rms(&self) -> Option<&RunningMeanStd> {
        self.obs_rms.as_ref()
    }

    /// The box actions are clipped to.
    pub fn action_space(&self) -> &BoxSpace {
        &self.action_space
    }

    /// PPO updates the networks went through.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// Writes the normalised observation the networks see, `clip((o − μ)/√(σ² + ε), ±obs_clip)`
    /// (a copy without statistics).
    ///
    /// # Panics
    /// If `obs` or `out` has the wrong length.
    #[track_caller]
    pub fn normalize_observation(&self, obs: &[f32], out: &mut [f32]) {
        let od = self.policy.obs_dim();
        assert_eq!(obs.len(), od, "PpoAgent: observation length");
        assert_eq!(out.len(), od, "PpoAgent: output length");
        out.copy_from_slice(obs);
        if let Some(rms) = &self.obs_rms {
            let clip = self.config.obs_clip;
            for ((x, &m), &v) in out.iter_mut().zip(rms.mean()).zip(rms.var()) {
                *x = ((f64::from(*x) - m) / (v + NORM_EPS).sqrt()).clamp(-clip, clip) as f32;
            }
        }
    }

    /// V_φ of a raw observation (normalised as in [`Policy::act`]).
    pub fn value(&mut self, obs: &[f32]) -> f32 {
        let mut buf = std::mem::take(&mut self.obs_buf);
        self.normalize_observation(obs, &mut buf);
        let mut v = [0.0_f32];
        self.value.predict_into(&buf, 1, &mut v, &mut self.scratch);
        self.obs_buf = buf;
        v[0]
    }

    /// Writes the agent (trained on `task`) into the directory `dir` (created if needed) as
    /// [`AGENT_TENSORS`] + [`AGENT_JSON`] (see the [type docs](Self)).
    pub fn save(&self, dir: impl AsRef<Path>, task: &str) -> Result<(), RlError> {
        let dir = dir.as_ref();
        std::fs::create_dir_all(dir).map_err(|source| RlError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        let path = dir.join(AGENT_TENSORS);
        let tensors: Vec<(&str, &autodiff::Tensor<f32>)> = self
            .policy
            .mean_net()
            .params()
            .iter()
            .chain(self.policy.log_std().iter())
            .chain(self.value.params().iter())
            .map(|p| (p.name(), &p.value))
            .collect();
        let header: BTreeMap<String, String> = [
            ("format".to_string(), PPO_AGENT_FORMAT.to_string()),
            ("updates".to_string(), self.updates.to_string()),
        ]
        .into();
        save_safetensors(&path, &tensors, &header).map_err(|e| RlError::checkpoint(&path, e))?;
        let bounds = |b: &[f32]| b.iter().map(|&x| x.is_finite().then_some(x)).collect();
        let meta = PpoAgentMetadata {
            format: PPO_AGENT_FORMAT.into(),
            algo: "ppo".into(),
            task: task.into(),
            obs_dim: self.policy.obs_dim(),
            act_dim: self.policy.act_dim(),
            config: self.config.clone(),
            updates: self.updates,
            obs_rms: self.obs_rms.as_ref().map(RunningMeanStd::state),
            action_low: bounds(self.action_space.low()),
            action_high: bounds(self.action_space.high()),
        };
        write_json_atomic(&dir.join(AGENT_JSON), &meta)
    }

    /// Reads and checks the [`AGENT_JSON`] of a PPO checkpoint directory: fails with
    /// [`RlError::CheckpointFormat`] for another algorithm or format, unknown fields or a config
    /// out of range, and [`RlError::Io`] if it cannot be read.
    pub fn read_metadata(dir: impl AsRef<Path>) -> Result<PpoAgentMetadata, RlError> {
        let path = dir.as_ref().join(AGENT_JSON);
        let bad = |reason: String| RlError::CheckpointFormat {
            path: path.clone(),
            reason,
        };
        // Check the tag first, so that another algorithm's checkpoint is named as such.
        let value: serde_json::Value = read_json(&path)?;
        let tag = |k: &str| {
            value
                .get(k)
                .and_then(|v| v.as_str())
                .unwrap_or("?")
                .to_string()
        };
        if tag("format") != PPO_AGENT_FORMAT || tag("algo") != "ppo" {
            return Err(bad(format!(
                "format `{}`, algo `{}`: expected `{PPO_AGENT_FORMAT}`, `ppo`",
                tag("format"),
                tag("algo")
            )));
        }
        let meta: PpoAgentMetadata =
            serde_json::from_value(value).map_err(|e| bad(e.to_string()))?;
        meta.config
            .validate()
            .map_err(|e| bad(format!("config: {e}")))?;
        Ok(meta)
    }

    /// Loads the agent saved in `dir` for an environment with `obs_dim`-dimensional observations
    /// and `act_dim`-dimensional actions (pass `env.observation_dim()`, `env.action_dim()`).
    ///
    /// Fails with [`RlError::TaskMismatch`] if the checkpoint records other dimensions (before
    /// reading any tensor), [`RlError::CheckpointShape`] if a tensor does not have the shape the
    /// dimensions and config need, [`RlError::CheckpointFormat`] for bad or inconsistent
    /// metadata and [`RlError::Checkpoint`]/[`RlError::Io`] for unreadable or corrupt files.
    pub fn load(
        dir: impl AsRef<Path>,
        obs_dim: usize,
        act_dim: usize,
    ) -> Result<PpoAgent, RlError> {
        let dir = dir.as_ref();
        let meta = Self::read_metadata(dir)?;
        let json_path = dir.join(AGENT_JSON);
        let spaces = format!("observation dim {obs_dim}, action dim {act_dim}");
        for (what, expected, found) in [
            ("obs_dim", obs_dim, meta.obs_dim),
            ("act_dim", act_dim, meta.act_dim),
        ] {
            if expected != found {
                return Err(RlError::TaskMismatch {
                    path: json_path,
                    what,
                    task: meta.task.clone(),
                    expected,
                    found,
                    spaces,
                });
            }
        }
        let bad = |reason: String| RlError::CheckpointFormat {
            path: json_path.clone(),
            reason,
        };
        let side = |v: &[Option<f32>], inf: f32| v.iter().map(|x| x.unwrap_or(inf)).collect();
        let action_space = BoxSpace::new(
            side(&meta.action_low, f32::NEG_INFINITY),
            side(&meta.action_high, f32::INFINITY),
        )
        .map_err(|e| bad(format!("action bounds: {e}")))?;
        let obs_rms = meta
            .obs_rms
            .clone()
            .map(RunningMeanStd::from_state)
            .transpose()
            .map_err(|e| bad(format!("observation statistics: {e}")))?;
        let rms_dim = obs_rms.as_ref().map(RunningMeanStd::dim);
        if action_space.dim() != act_dim || rms_dim.is_some_and(|d| d != obs_dim) {
            return Err(bad(format!(
                "action bounds of dim {}, statistics of dim {rms_dim:?} for {spaces}",
                action_space.dim()
            )));
        }

        let mut learner = PpoLearner::new(obs_dim, act_dim, &meta.config, 0)?;
        let path = dir.join(AGENT_TENSORS);
        let (tensors, header) =
            load_safetensors::<f32>(&path).map_err(|e| RlError::checkpoint(&path, e))?;
        if header.get("updates").map(String::as_str) != Some(meta.updates.to_string().as_str()) {
            return Err(bad(format!(
                "{AGENT_JSON} records {} updates but {AGENT_TENSORS} {:?}: the two files come from different saves",
                meta.updates,
                header.get("updates")
            )));
        }
        let by_name: HashMap<&str, &autodiff::Tensor<f32>> =
            tensors.iter().map(|(n, t)| (n.as_str(), t)).collect();
        let (mean_net, log_std) = learner.policy.nets_mut();
        let mut stores = [mean_net, log_std, learner.value.params_mut()];
        // Every shape first (all-or-nothing), then the values.
        for p in stores.iter().flat_map(|s| s.iter()) {
            let t = by_name
                .get(p.name())
                .ok_or_else(|| RlError::CheckpointFormat {
                    path: path.clone(),
                    reason: format!("missing tensor `{}`", p.name()),
                })?;
            if t.dims() != p.value.dims() {
                return Err(RlError::CheckpointShape {
                    path: path.clone(),
                    tensor: p.name().to_string(),
                    expected: p.value.dims().to_vec(),
                    found: t.dims().to_vec(),
                    spaces: spaces.clone(),
                });
            }
        }
        for p in stores.iter_mut().flat_map(|s| s.iter_mut()) {
            let t = by_name[p.name()];
            p.value.data_mut().copy_from_slice(t.data());
        }
        if !(learner.policy.all_finite() && learner.value.params().all_finite()) {
            return Err(RlError::CheckpointFormat {
                path,
                reason: "non-finite parameter values".into(),
            });
        }
        learner.updates = meta.updates as usize;
        Ok(learner.to_agent(obs_rms, &action_space))
    }
}

impl Policy for PpoAgent {
    fn observation_dim(&self) -> usize {
        self.policy.obs_dim()
    }

    fn action_dim(&self) -> usize {
        self.policy.act_dim()
    }

    fn act(&mut self, obs: &[f32], mode: ActMode, rng: &mut ChaCha8Rng, action: &mut [f32]) {
        let mut buf = std::mem::take(&mut self.obs_buf);
        self.normalize_observation(obs, &mut buf);
        self.policy.mean_into(&buf, action, &mut self.scratch);
        self.obs_buf = buf;
        if mode == ActMode::Sample {
            for (a, &ls) in action.iter_mut().zip(self.policy.log_std_values()) {
                let eps: f32 = StandardNormal.sample(rng);
                *a += ls.exp() * eps;
            }
        }
        let bounds = self.action_space.low().iter().zip(self.action_space.high());
        for (a, (&lo, &hi)) in action.iter_mut().zip(bounds) {
            *a = a.clamp(lo, hi);
        }
    }
}
