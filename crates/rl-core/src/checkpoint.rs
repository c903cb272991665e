//! Agent checkpoints: every network (PyTorch `state_dict` names: `actor.trunk.0.weight`,
//! `critic.Q1.0.weight`, `critic_target.Q2.6.bias`, …), the Adam states, `log_temp`, the update
//! counter and the update generator's exact position, in one safetensors file
//! (`agent.safetensors`) beside a small JSON description (`agent.json`: algorithm, task,
//! dimensions, config). Both are written atomically (temporary file + rename).
//!
//! The layout has one owner, [`SacAgent::save_state`] / [`SacAgent::load_state`] (the state a
//! resumable loop such as PEBBLE's embeds under its own prefix); [`save_agent`] and
//! [`load_agent`] only split that state across the two files and put it back together: the
//! tensors go to `agent.safetensors` under the same names, the values `rng` and `updates` to
//! `agent.json`. The files are those of every earlier version, byte for byte.
//!
//! Loading checks the recorded dimensions against the environment's spaces and every tensor's
//! shape against what the configuration needs, and fails with a typed [`RlError`] naming the
//! mismatch; a truncated or corrupt file is an error, never a panic.

use crate::error::{Result, RlError};
use crate::sac::{SacAgent, SacConfig};
use crate::seeding::RngState;
use autodiff::{Adam, ParamStore, StateDict, Tensor, load_safetensors, save_safetensors};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// File name of an agent's tensors inside a checkpoint directory.
pub const AGENT_TENSORS: &str = "agent.safetensors";
/// File name of an agent's description inside a checkpoint directory.
pub const AGENT_JSON: &str = "agent.json";
/// The `format` tag of [`AgentMetadata`].
pub const AGENT_FORMAT: &str = "rl-core sac agent v1";

/// Prefixes of the optimiser states in `agent.safetensors` (`optim.actor.exp_avg.actor.trunk.0.weight`).
const OPTIM_PREFIXES: [&str; 4] = [
    "optim.actor.",
    "optim.critic.Q1.",
    "optim.critic.Q2.",
    "optim.temp.",
];

/// The content of `agent.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AgentMetadata {
    /// [`AGENT_FORMAT`].
    pub format: String,
    /// `"sac"`.
    pub algo: String,
    /// The task the agent was trained on (free text, e.g. `pendulum`).
    pub task: String,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension.
    pub act_dim: usize,
    /// The hyper-parameters.
    pub config: SacConfig,
    /// Updates done.
    pub updates: u64,
    /// The update generator's state.
    pub rng: RngState,
}

/// Writes `agent` (trained on `task`) into the directory `dir` (created if needed) as
/// `agent.safetensors` + `agent.json`: the state of [`SacAgent::save_state`] (the one owner of
/// the layout), its tensors into the safetensors file and its two values (`rng`, `updates`) into
/// the JSON description beside the dimensions and the config.
pub fn save_agent(agent: &SacAgent, dir: impl AsRef<Path>, task: &str) -> Result<()> {
    let dir = dir.as_ref();
    std::fs::create_dir_all(dir).map_err(|source| RlError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let path = dir.join(AGENT_TENSORS);
    if !agent.all_finite() {
        return Err(RlError::NonFinite {
            what: "parameters",
            update: agent.updates,
            value: f64::NAN,
        });
    }
    let mut state = StateDict::new();
    agent.save_state(&mut state)?;
    let value_error = |e| RlError::checkpoint(&path, e);
    let rng: RngState = state.value("rng").map_err(value_error)?;
    let updates: u64 = state.value("updates").map_err(value_error)?;
    let tensors = state.into_tensors();
    let named: Vec<(&str, &Tensor<f32>)> = tensors.iter().map(|(n, t)| (n.as_str(), t)).collect();
    let meta: BTreeMap<String, String> = [
        ("format".to_string(), AGENT_FORMAT.to_string()),
        ("updates".to_string(), updates.to_string()),
    ]
    .into();
    save_safetensors(&path, &named, &meta).map_err(|e| RlError::checkpoint(&path, e))?;
    let json = AgentMetadata {
        format: AGENT_FORMAT.into(),
        algo: "sac".into(),
        task: task.into(),
        obs_dim: agent.obs_dim,
        act_dim: agent.act_dim,
        config: agent.config.clone(),
        updates,
        rng,
    };
    write_json_atomic(&dir.join(AGENT_JSON), &json)
}

/// Reads `agent.json` from a checkpoint directory.
pub fn read_agent_metadata(dir: impl AsRef<Path>) -> Result<AgentMetadata> {
    let path = dir.as_ref().join(AGENT_JSON);
    let meta: AgentMetadata = read_json(&path)?;
    if meta.format != AGENT_FORMAT || meta.algo != "sac" {
        return Err(RlError::CheckpointFormat {
            path,
            reason: format!(
                "format `{}`, algo `{}`: expected `{AGENT_FORMAT}`, `sac`",
                meta.format, meta.algo
            ),
        });
    }
    Ok(meta)
}

/// Loads the agent saved in `dir` for an environment with `obs_dim`-dimensional observations
/// and `act_dim`-dimensional actions (pass `env.observation_dim()`, `env.action_dim()`): the two
/// files are put back together into the state [`SacAgent::load_state`] reads.
///
/// Fails with [`RlError::TaskMismatch`] if the checkpoint records other dimensions,
/// [`RlError::CheckpointShape`] if a tensor does not have the shape the dimensions and config
/// need, [`RlError::CheckpointFormat`] for bad or inconsistent metadata and
/// [`RlError::Checkpoint`]/[`RlError::Io`] for unreadable or corrupt files.
pub fn load_agent(dir: impl AsRef<Path>, obs_dim: usize, act_dim: usize) -> Result<SacAgent> {
    let dir = dir.as_ref();
    let meta = read_agent_metadata(dir)?;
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
    let format_error = |reason: String| RlError::CheckpointFormat {
        path: json_path.clone(),
        reason,
    };
    meta.config
        .validate()
        .map_err(|e| format_error(format!("config: {e}")))?;
    let mut agent = SacAgent::new(obs_dim, act_dim, meta.config.clone(), 0)?;
    let path = dir.join(AGENT_TENSORS);
    let (tensors, file_meta) =
        load_safetensors::<f32>(&path).map_err(|e| RlError::checkpoint(&path, e))?;
    if file_meta.get("updates").map(String::as_str) != Some(meta.updates.to_string().as_str()) {
        return Err(format_error(format!(
            "{AGENT_JSON} records {} updates but {AGENT_TENSORS} {:?}: the two files come from different saves",
            meta.updates,
            file_meta.get("updates")
        )));
    }
    let checkpoint_error = |e| RlError::checkpoint(&path, e);
    let mut state = StateDict::from_tensors(&path, tensors).map_err(checkpoint_error)?;
    state
        .put_value("rng", &meta.rng)
        .map_err(checkpoint_error)?;
    state
        .put_value("updates", &meta.updates)
        .map_err(checkpoint_error)?;
    agent
        .load_state(&mut state)
        .map_err(|e| typed_tensor_error(e, &spaces))?;
    Ok(agent)
}

/// A missing or misshapen tensor reported by a `load_state` (an [`RlError::Checkpoint`] wrapping
/// the tensor library's error) as the typed error of the directory loaders:
/// [`RlError::CheckpointFormat`] naming the missing tensor, [`RlError::CheckpointShape`] with the
/// task's `spaces`. Other errors pass unchanged.
pub(crate) fn typed_tensor_error(e: RlError, spaces: &str) -> RlError {
    let RlError::Checkpoint { path, source } = e else {
        return e;
    };
    match *source {
        autodiff::Error::MissingTensor { name, .. } => RlError::CheckpointFormat {
            path,
            reason: format!("missing tensor `{name}`"),
        },
        autodiff::Error::TensorShape {
            name,
            found,
            expected,
            ..
        } => RlError::CheckpointShape {
            path,
            tensor: name,
            expected,
            found,
            spaces: spaces.to_string(),
        },
        source => RlError::Checkpoint {
            path,
            source: Box::new(source),
        },
    }
}

impl SacAgent {
    /// Writes the agent's full state into `state` (under its current prefix): every network
    /// under its `state_dict` name, the Adam states (`optim.actor.…`, …), the update generator's
    /// position (`rng`) and the update counter (`updates`) — what [`SacAgent::load_state`] needs
    /// to continue bit for bit.
    pub fn save_state(&self, state: &mut StateDict) -> Result<()> {
        let err = |e| RlError::checkpoint("<state>", e);
        for store in self.param_stores() {
            state.put_params(store).map_err(err)?;
        }
        for (o, prefix) in optimisers(self).into_iter().zip(OPTIM_PREFIXES) {
            state.put_adam(prefix, o).map_err(err)?;
        }
        state
            .put_value("rng", &RngState::of(&self.rng))
            .map_err(err)?;
        state.put_value("updates", &self.updates).map_err(err)
    }

    /// Restores a state written by [`SacAgent::save_state`] into this agent, which must have the
    /// saved dimensions and configuration (shapes are checked; a mismatch is an error).
    pub fn load_state(&mut self, state: &mut StateDict) -> Result<()> {
        let path = state.origin().to_path_buf();
        let err = |e| RlError::checkpoint(&path, e);
        for store in self.param_stores_mut() {
            state.load_params(store).map_err(err)?;
        }
        for (o, prefix) in self.optimisers_mut().into_iter().zip(OPTIM_PREFIXES) {
            state.load_adam(prefix, o).map_err(err)?;
        }
        let rng: RngState = state.value("rng").map_err(err)?;
        self.rng = rng.restore().ok_or_else(|| RlError::CheckpointFormat {
            path: path.clone(),
            reason: "unreadable generator state `rng`".into(),
        })?;
        self.updates = state.value("updates").map_err(err)?;
        if !self.all_finite() {
            return Err(RlError::CheckpointFormat {
                path,
                reason: "non-finite parameter values".into(),
            });
        }
        Ok(())
    }
}

fn optimisers(agent: &SacAgent) -> [&Adam<f32>; 4] {
    [
        &agent.actor_optim,
        &agent.critic_optim[0],
        &agent.critic_optim[1],
        &agent.temp_optim,
    ]
}

impl SacAgent {
    fn param_stores_mut(&mut self) -> [&mut ParamStore<f32>; 6] {
        let [q1, q2] = &mut self.critic;
        let [t1, t2] = &mut self.critic_target;
        [
            self.actor.params_mut(),
            q1.params_mut(),
            q2.params_mut(),
            t1.params_mut(),
            t2.params_mut(),
            &mut self.log_temp,
        ]
    }

    fn optimisers_mut(&mut self) -> [&mut Adam<f32>; 4] {
        let [o1, o2] = &mut self.critic_optim;
        [&mut self.actor_optim, o1, o2, &mut self.temp_optim]
    }
}

/// Serialises `value` as pretty JSON into `path` atomically (synced temporary file + rename).
pub(crate) fn write_json_atomic<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(value).expect("checkpoint metadata serialises");
    let mut name = path
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_default();
    name.push(format!(".tmp-{}", std::process::id()));
    let tmp: PathBuf = path.with_file_name(name);
    let io = |path: &Path| {
        let path = path.to_path_buf();
        move |source| RlError::Io { path, source }
    };
    let mut f = std::fs::File::create(&tmp).map_err(io(&tmp))?;
    f.write_all(text.as_bytes())
        .and_then(|()| f.sync_all())
        .map_err(io(&tmp))?;
    std::fs::rename(&tmp, path).map_err(io(path))
}

/// Reads and parses a JSON file: I/O errors are [`RlError::Io`], parse errors
/// [`RlError::CheckpointFormat`].
pub(crate) fn read_json<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T> {
    let text = autodiff::read_text_file(path).map_err(|source| RlError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    serde_json::from_str(&text).map_err(|e| RlError::CheckpointFormat {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::replay_buffer::{ReplayBatch, ReplayBuffer};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn trained_agent(od: usize, ad: usize) -> SacAgent {
        let config = SacConfig {
            hidden_dim: 8,
            hidden_depth: 2,
            batch_size: 16,
            ..SacConfig::default()
        };
        let mut agent = SacAgent::new(od, ad, config, 4).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut buf = ReplayBuffer::new(64, od, ad).unwrap();
        for _ in 0..64 {
            let o = Tensor::<f32>::randn(&[od], &mut rng);
            let a = Tensor::<f32>::uniform(&[ad], -1.0, 1.0, &mut rng);
            buf.add(o.data(), a.data(), 0.5, o.data(), false, false)
                .unwrap();
        }
        let mut batch = ReplayBatch::new(16, od, ad);
        for step in 0..5 {
            buf.sample_into(&mut rng, &mut batch).unwrap();
            agent.update(&batch, step).unwrap();
        }
        agent
    }

    fn bits(agent: &SacAgent) -> Vec<u32> {
        let mut v: Vec<u32> = agent
            .param_stores()
            .iter()
            .flat_map(|s| {
                s.iter().flat_map(|p| {
                    p.value
                        .data()
                        .iter()
                        .map(|x| x.to_bits())
                        .collect::<Vec<_>>()
                })
            })
            .collect();
        for o in optimisers(agent) {
            for (_, t) in o.state() {
                v.extend(t.data().iter().map(|x| x.to_bits()));
            }
        }
        v
    }

    #[test]
    fn round_trip_restores_everything_and_continues_identically() {
        let dir = tempfile::tempdir().unwrap();
        let mut agent = trained_agent(3, 1);
        save_agent(&agent, dir.path(), "pendulum").unwrap();
        let mut back = load_agent(dir.path(), 3, 1).unwrap();
        assert_eq!(bits(&agent), bits(&back));
        assert_eq!(back.updates(), 5);
        let meta = read_agent_metadata(dir.path()).unwrap();
        assert_eq!(
            (meta.task.as_str(), meta.obs_dim, meta.act_dim),
            ("pendulum", 3, 1)
        );
        // The next update is the same on both (same noise, same optimiser moments).
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut buf = ReplayBuffer::new(8, 3, 1).unwrap();
        for k in 0..8 {
            buf.add(
                &[k as f32, 0.0, 1.0],
                &[0.1],
                1.0,
                &[0.0, 1.0, k as f32],
                false,
                false,
            )
            .unwrap();
        }
        let mut batch = ReplayBatch::new(16, 3, 1);
        buf.sample_into(&mut rng, &mut batch).unwrap();
        let (a, b) = (
            agent.update(&batch, 6).unwrap(),
            back.update(&batch, 6).unwrap(),
        );
        assert_eq!(a, b);
        assert_eq!(bits(&agent), bits(&back));
        let names: Vec<String> = autodiff::inspect(dir.path().join(AGENT_TENSORS))
            .unwrap()
            .into_iter()
            .map(|i| i.name)
            .collect();
        for n in [
            "actor.trunk.0.weight",
            "critic.Q1.0.weight",
            "critic_target.Q2.4.bias",
            "log_temp",
            "optim.critic.Q2.exp_avg.critic.Q2.0.weight",
            "optim.temp.step",
        ] {
            assert!(names.iter().any(|m| m == n), "{n}");
        }
    }

    #[test]
    fn state_dict_round_trip_restores_everything() {
        let agent = trained_agent(3, 1);
        let mut state = StateDict::new();
        state.scoped("a.", |s| agent.save_state(s)).unwrap();
        let config = agent.config().clone();
        let mut back = SacAgent::new(3, 1, config.clone(), 99).unwrap();
        assert_ne!(bits(&agent), bits(&back));
        state.scoped("a.", |s| back.load_state(s)).unwrap();
        assert_eq!(bits(&agent), bits(&back));
        assert_eq!(back.updates(), agent.updates());
        assert_eq!(RngState::of(&back.rng), RngState::of(&agent.rng));
        // Another architecture is refused by its shapes.
        let mut state = StateDict::new();
        agent.save_state(&mut state).unwrap();
        let wide = SacConfig {
            hidden_dim: 9,
            ..config
        };
        let e = SacAgent::new(3, 1, wide, 0)
            .unwrap()
            .load_state(&mut state)
            .unwrap_err();
        assert!(e.to_string().contains("actor.trunk.0.weight"), "{e}");
    }

    #[test]
    fn wrong_task_and_corrupt_files_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let agent = trained_agent(3, 1);
        save_agent(&agent, dir.path(), "pendulum").unwrap();
        // Another task's spaces (point-reach: 6 → 2).
        match load_agent(dir.path(), 6, 2) {
            Err(RlError::TaskMismatch {
                what: "obs_dim",
                expected: 6,
                found: 3,
                task,
                spaces,
                ..
            }) => {
                assert_eq!(task, "pendulum");
                assert!(spaces.contains("observation dim 6"));
            }
            other => panic!("{other:?}"),
        }
        // A description edited to claim other dimensions: the tensors give it away.
        let json = dir.path().join(AGENT_JSON);
        let text = std::fs::read_to_string(&json).unwrap();
        std::fs::write(&json, text.replace("\"obs_dim\": 3", "\"obs_dim\": 6")).unwrap();
        match load_agent(dir.path(), 6, 1) {
            Err(RlError::CheckpointShape {
                tensor,
                expected,
                found,
                ..
            }) => {
                assert_eq!(tensor, "actor.trunk.0.weight");
                assert_eq!((expected, found), (vec![8, 6], vec![8, 3]));
            }
            other => panic!("{other:?}"),
        }
        std::fs::write(&json, &text).unwrap();
        // Corrupt tensors: truncated, garbage, missing.
        let st = dir.path().join(AGENT_TENSORS);
        let bytes = std::fs::read(&st).unwrap();
        for broken in [&bytes[..bytes.len() / 2], &b"garbage"[..], &bytes[..0]] {
            std::fs::write(&st, broken).unwrap();
            assert!(matches!(
                load_agent(dir.path(), 3, 1),
                Err(RlError::Checkpoint { .. })
            ));
        }
        std::fs::write(&st, &bytes).unwrap();
        // Corrupt or foreign JSON.
        std::fs::write(&json, "{").unwrap();
        assert!(matches!(
            load_agent(dir.path(), 3, 1),
            Err(RlError::CheckpointFormat { .. })
        ));
        std::fs::write(
            &json,
            text.replace("\"algo\": \"sac\"", "\"algo\": \"ppo\""),
        )
        .unwrap();
        assert!(matches!(
            load_agent(dir.path(), 3, 1),
            Err(RlError::CheckpointFormat { .. })
        ));
        std::fs::write(&json, text.replace("\"updates\": 5", "\"updates\": 4")).unwrap();
        assert!(matches!(
            load_agent(dir.path(), 3, 1),
            Err(RlError::CheckpointFormat { .. })
        ));
        std::fs::remove_file(&json).unwrap();
        assert!(matches!(
            load_agent(dir.path(), 3, 1),
            Err(RlError::Io { .. })
        ));
    }
}
