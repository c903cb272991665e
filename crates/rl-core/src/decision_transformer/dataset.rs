//! [`DtDataset`]: an offline dataset of whole trajectories, as D4RL's MuJoCo datasets hold them
//! (`observations`, `actions`, `rewards`, `terminals`, `timeouts`, flat over all steps), saved
//! as one safetensors file.
//!
//! File layout (`F32` tensors; N steps in all, n trajectories):
//! `observations [N, state_dim]`, `actions [N, act_dim]`, `rewards [N]`, `terminals [N]` and
//! `timeouts [N]` (0 or 1; D4RL's rule: the step at the time limit is a timeout, else an
//! episode end is a terminal), `trajectory_returns [n]`. The header's metadata holds `format`,
//! the dimensions, `trajectory_lengths` and `trajectory_returns` as JSON arrays (the returns as
//! exact f64 sums of the f32 rewards), and free-form keys of the producer (task, source, …).
//! Loading checks every one of these against the others, so a file that does not agree with
//! itself is refused.

use std::collections::BTreeMap;
use std::path::Path;

use autodiff::Tensor;

use crate::error::{Result, RlError};

/// The `format` metadata of a dataset file.
pub const DATASET_FORMAT: &str = "battle dt dataset v1";
/// Metadata keys the dataset itself writes (the rest are the producer's).
const OWN_KEYS: [&str; 5] = [
    "format",
    "state_dim",
    "act_dim",
    "trajectory_lengths",
    "trajectory_returns",
];

/// One trajectory: T steps of (s_t, a_t, r_t) and how it ended.
#[derive(Clone, Debug, PartialEq)]
pub struct DtTrajectory {
    /// s_0 … s_{T−1}, `[T, state_dim]` row-major.
    pub observations: Vec<f32>,
    /// a_0 … a_{T−1}, `[T, act_dim]`.
    pub actions: Vec<f32>,
    /// r_0 … r_{T−1}.
    pub rewards: Vec<f32>,
    /// True at the last step when the episode reached a terminal state.
    pub terminal: bool,
}

impl DtTrajectory {
    /// Steps T.
    pub fn len(&self) -> usize {
        self.rewards.len()
    }

    /// True for a trajectory of no steps (never in a valid dataset).
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }

    /// The undiscounted return Σ r_t, summed in f64.
    pub fn total_return(&self) -> f64 {
        self.rewards.iter().map(|&r| f64::from(r)).sum()
    }
}

/// Whole trajectories of one task, with the producer's metadata.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DtDataset {
    /// Observation length.
    pub state_dim: usize,
    /// Action length.
    pub act_dim: usize,
    /// The trajectories, in the order they were collected.
    pub trajectories: Vec<DtTrajectory>,
    /// Free-form metadata of the producer (task, source policy, seed, …).
    pub metadata: BTreeMap<String, String>,
}

impl DtDataset {
    /// An empty dataset of the given dimensions.
    pub fn new(state_dim: usize, act_dim: usize) -> Self {
        DtDataset {
            state_dim,
            act_dim,
            ..DtDataset::default()
        }
    }

    /// Appends `t` after checking its buffers' lengths and that every value is finite.
    pub fn push(&mut self, t: DtTrajectory) -> Result<()> {
        let n = t.len();
        if n == 0 {
            return Err(dataset_error("trajectory", "a trajectory has no steps"));
        }
        for (what, got, expected) in [
            ("observations", t.observations.len(), n * self.state_dim),
            ("actions", t.actions.len(), n * self.act_dim),
        ] {
            if got != expected {
                return Err(RlError::Dimension {
                    what,
                    expected,
                    got,
                });
            }
        }
        let finite = |v: &[f32]| v.iter().all(|x| x.is_finite());
        if !(finite(&t.observations) && finite(&t.actions) && finite(&t.rewards)) {
            return Err(dataset_error(
                "trajectory",
                format!(
                    "trajectory {} holds a non-finite value",
                    self.trajectories.len()
                ),
            ));
        }
        self.trajectories.push(t);
        Ok(())
    }

    /// Steps over all trajectories.
    pub fn num_steps(&self) -> usize {
        self.trajectories.iter().map(DtTrajectory::len).sum()
    }

    /// Each trajectory's length.
    pub fn lengths(&self) -> Vec<usize> {
        self.trajectories.iter().map(DtTrajectory::len).collect()
    }

    /// Each trajectory's return.
    pub fn returns(&self) -> Vec<f64> {
        self.trajectories
            .iter()
            .map(DtTrajectory::total_return)
            .collect()
    }

    /// The per-dimension mean and standard deviation of every observation, as kzl's
    /// `experiment.py` normalises states: the population std (numpy's default) plus 1e-6.
    /// Summed in f64.
    pub fn state_stats(&self) -> (Vec<f32>, Vec<f32>) {
        let d = self.state_dim;
        let n = self.num_steps().max(1) as f64;
        let mut sum = vec![0f64; d];
        for t in &self.trajectories {
            for row in t.observations.chunks_exact(d) {
                sum.iter_mut()
                    .zip(row)
                    .for_each(|(s, &x)| *s += f64::from(x));
            }
        }
        let mean: Vec<f64> = sum.iter().map(|s| s / n).collect();
        let mut sq = vec![0f64; d];
        for t in &self.trajectories {
            for row in t.observations.chunks_exact(d) {
                for ((q, &x), m) in sq.iter_mut().zip(row).zip(&mean) {
                    *q += (f64::from(x) - m).powi(2);
                }
            }
        }
        let std = sq.iter().map(|q| ((q / n).sqrt() + 1e-6) as f32).collect();
        (mean.iter().map(|&m| m as f32).collect(), std)
    }

    /// Writes the dataset to `path` (atomically; see the module docs for the layout).
    pub fn save(&self, path: &Path) -> Result<()> {
        if self.trajectories.is_empty() {
            return Err(dataset_error("trajectories", "the dataset is empty"));
        }
        let n = self.num_steps();
        let cat = |f: &dyn Fn(&DtTrajectory) -> Vec<f32>| -> Vec<f32> {
            self.trajectories.iter().flat_map(f).collect()
        };
        let last = |t: &DtTrajectory, flag: bool| {
            let mut v = vec![0f32; t.len()];
            v[t.len() - 1] = f32::from(u8::from(flag));
            v
        };
        let tensor = |data: Vec<f32>, dims: &[usize]| {
            Tensor::from_vec(data, dims).map_err(|e| RlError::checkpoint(path, e))
        };
        let returns = self.returns();
        let tensors = [
            (
                "observations",
                tensor(cat(&|t| t.observations.clone()), &[n, self.state_dim])?,
            ),
            (
                "actions",
                tensor(cat(&|t| t.actions.clone()), &[n, self.act_dim])?,
            ),
            ("rewards", tensor(cat(&|t| t.rewards.clone()), &[n])?),
            ("terminals", tensor(cat(&|t| last(t, t.terminal)), &[n])?),
            ("timeouts", tensor(cat(&|t| last(t, !t.terminal)), &[n])?),
            (
                "trajectory_returns",
                tensor(
                    returns.iter().map(|&r| r as f32).collect(),
                    &[returns.len()],
                )?,
            ),
        ];
        let mut meta = self.metadata.clone();
        meta.insert("format".into(), DATASET_FORMAT.into());
        meta.insert("state_dim".into(), self.state_dim.to_string());
        meta.insert("act_dim".into(), self.act_dim.to_string());
        meta.insert("trajectory_lengths".into(), json(&self.lengths()));
        meta.insert("trajectory_returns".into(), json(&returns));
        let refs: Vec<(&str, &Tensor<f32>)> = tensors.iter().map(|(k, t)| (*k, t)).collect();
        autodiff::save_safetensors(path, &refs, &meta).map_err(|e| RlError::checkpoint(path, e))
    }

    /// Reads a dataset [`DtDataset::save`] wrote, checking that its tensors, flags, lengths and
    /// returns agree; any disagreement is an [`RlError::CheckpointFormat`] naming it.
    pub fn load(path: &Path) -> Result<DtDataset> {
        let (tensors, mut meta) =
            autodiff::load_safetensors::<f32>(path).map_err(|e| RlError::checkpoint(path, e))?;
        let bad = |reason: String| RlError::CheckpointFormat {
            path: path.to_path_buf(),
            reason,
        };
        if meta.get("format").map(String::as_str) != Some(DATASET_FORMAT) {
            return Err(bad(format!(
                "metadata `format` is {:?}, expected `{DATASET_FORMAT}`",
                meta.get("format")
            )));
        }
        let key = |k: &str| {
            meta.get(k)
                .ok_or_else(|| bad(format!("metadata has no `{k}`")))
        };
        let parse_dim = |k: &str| -> Result<usize> {
            key(k)?
                .parse::<usize>()
                .ok()
                .filter(|&d| d > 0)
                .ok_or_else(|| bad(format!("metadata `{k}` is not an integer ≥ 1")))
        };
        let (sd, ad) = (parse_dim("state_dim")?, parse_dim("act_dim")?);
        let lengths: Vec<usize> = serde_json::from_str(key("trajectory_lengths")?)
            .map_err(|e| bad(format!("metadata `trajectory_lengths`: {e}")))?;
        let returns: Vec<f64> = serde_json::from_str(key("trajectory_returns")?)
            .map_err(|e| bad(format!("metadata `trajectory_returns`: {e}")))?;
        let n: usize = lengths.iter().sum();
        if lengths.is_empty() || lengths.contains(&0) {
            return Err(bad("`trajectory_lengths` is empty or holds a 0".into()));
        }
        let map: BTreeMap<String, Tensor<f32>> = tensors.into_iter().collect();
        let get = |k: &str, dims: &[usize]| -> Result<&[f32]> {
            let t = map.get(k).ok_or_else(|| bad(format!("no tensor `{k}`")))?;
            if t.dims() != dims {
                return Err(bad(format!(
                    "tensor `{k}` has shape {:?}, expected {dims:?}",
                    t.dims()
                )));
            }
            Ok(t.data())
        };
        let obs = get("observations", &[n, sd])?;
        let act = get("actions", &[n, ad])?;
        let rew = get("rewards", &[n])?;
        let (term, tout) = (get("terminals", &[n])?, get("timeouts", &[n])?);
        get("trajectory_returns", &[lengths.len()])?;
        let mut data = DtDataset::new(sd, ad);
        let mut start = 0;
        for (i, &len) in lengths.iter().enumerate() {
            let end = start + len;
            for t in start..end {
                let (a, b) = (term[t], tout[t]);
                let ok = if t + 1 == end {
                    (a, b) == (1.0, 0.0) || (a, b) == (0.0, 1.0)
                } else {
                    (a, b) == (0.0, 0.0)
                };
                if !ok {
                    return Err(bad(format!(
                        "step {t} (trajectory {i}) has terminal {a}, timeout {b}: a trajectory \
                         ends with exactly one of them, at its last step only"
                    )));
                }
            }
            data.push(DtTrajectory {
                observations: obs[start * sd..end * sd].to_vec(),
                actions: act[start * ad..end * ad].to_vec(),
                rewards: rew[start..end].to_vec(),
                terminal: term[end - 1] == 1.0,
            })
            .map_err(|e| bad(e.to_string()))?;
            start = end;
        }
        let recomputed = data.returns();
        if recomputed.len() != returns.len() || recomputed.iter().zip(&returns).any(|(a, b)| a != b)
        {
            return Err(bad(
                "`trajectory_returns` differ from the sums of `rewards`".into(),
            ));
        }
        for k in OWN_KEYS {
            meta.remove(k);
        }
        data.metadata = meta;
        Ok(data)
    }
}

/// JSON text of a metadata array (serialising numbers cannot fail).
fn json<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_string(v).unwrap_or_default()
}

fn dataset_error(what: &'static str, reason: impl Into<String>) -> RlError {
    RlError::ModelInput {
        what,
        reason: reason.into(),
    }
}

/// Rolls `policy` out in `env` for `episodes` whole episodes, as D4RL's `collect_data.py` does:
/// each step stores (s_t, a_t, r_t); an episode cut by the time limit (`truncated`) ends in a
/// timeout, else its end is a terminal. Episode k resets with `derive_seed(seed, Episode, k)`;
/// the policy's noise (with [`ActMode::Sample`](crate::ActMode::Sample), D4RL's choice) comes from
/// `stream_rng(seed, Act, 0)`. The actions stored are the ones passed to `env`.
pub fn collect_trajectories(
    env: &mut dyn envs::Env,
    policy: &mut dyn crate::Policy,
    episodes: usize,
    mode: crate::ActMode,
    seed: u64,
) -> Result<DtDataset> {
    use crate::seeding::{Stream, derive_seed, stream_rng};
    let (sd, ad) = (env.observation_dim(), env.action_dim());
    if policy.observation_dim() != sd || policy.action_dim() != ad {
        return Err(RlError::config(
            "policy",
            format!(
                "acts on observations of {} with actions of {}; the environment has {sd} and {ad}",
                policy.observation_dim(),
                policy.action_dim()
            ),
        ));
    }
    let mut rng = stream_rng(seed, Stream::Act, 0);
    let mut data = DtDataset::new(sd, ad);
    let (mut obs, mut action) = (vec![0f32; sd], vec![0f32; ad]);
    let mut info = envs::Info::new();
    for k in 0..episodes {
        env.reset(
            Some(derive_seed(seed, Stream::Episode, k as u64)),
            &mut obs,
            &mut info,
        )?;
        let (mut o, mut a, mut r) = (Vec::new(), Vec::new(), Vec::new());
        let terminal = loop {
            policy.act(&obs, mode, &mut rng, &mut action);
            o.extend_from_slice(&obs);
            a.extend_from_slice(&action);
            let step = env.step(&action, &mut obs, &mut info)?;
            r.push(step.reward as f32);
            if step.done() {
                break !step.truncated;
            }
        };
        data.push(DtTrajectory {
            observations: o,
            actions: a,
            rewards: r,
            terminal,
        })?;
    }
    Ok(data)
}
