//! Checkpoints of the reward ensemble r̂ψ: every member's parameters in one safetensors file
//! (`reward_model.safetensors`, PyTorch-style names `reward.<member>.<layer>.weight`) beside a small
//! JSON description (`reward_model.json`: format, input width, config). Both are written
//! atomically (temporary file in the same directory, fsync, rename).
//!
//! The optimiser state is not saved there: a loaded ensemble predicts exactly as the saved one (for
//! relabelling, plots, later commands) and trains on with fresh Adam moments. The full state —
//! Adam moments and the permutation generator included — goes into a resumable checkpoint with
//! [`RewardEnsemble::save_state`].

use super::{RewardEnsemble, RewardModelConfig};
use crate::error::{PbrlError, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};

/// File name of the ensemble's tensors inside a checkpoint directory.
pub const REWARD_TENSORS: &str = "reward_model.safetensors";
/// File name of the ensemble's description inside a checkpoint directory.
pub const REWARD_JSON: &str = "reward_model.json";
/// The `format` tag of [`RewardModelMetadata`].
pub const REWARD_FORMAT: &str = "pbrl reward ensemble v1";

/// The content of `reward_model.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RewardModelMetadata {
    /// [`REWARD_FORMAT`].
    pub format: String,
    /// Width of an s ⊕ a input row.
    pub input_dim: usize,
    /// The ensemble's hyper-parameters (members, widths, activations).
    pub config: RewardModelConfig,
}

impl RewardEnsemble {
    /// Writes the ensemble into the directory `dir` (created if needed) as
    /// `reward_model.safetensors` + `reward_model.json`. Refuses non-finite parameters.
    pub fn save(&self, dir: impl AsRef<Path>) -> Result<()> {
        let dir = dir.as_ref();
        std::fs::create_dir_all(dir).map_err(|source| PbrlError::Io {
            path: dir.to_path_buf(),
            source,
        })?;
        let mut tensors = Vec::new();
        for m in &self.members {
            for p in m.net.params().iter() {
                if let Some(v) = p.value.data().iter().find(|v| !v.is_finite()) {
                    return Err(PbrlError::NonFinite {
                        what: "reward-model parameter",
                        value: *v as f64,
                        context: format!("saving `{}`", p.name()),
                    });
                }
                tensors.push((p.name(), &p.value));
            }
        }
        let path = dir.join(REWARD_TENSORS);
        let meta = BTreeMap::from([("format".to_string(), REWARD_FORMAT.to_string())]);
        autodiff::save_safetensors(&path, &tensors, &meta)
            .map_err(|e| PbrlError::checkpoint(&path, e.to_string()))?;
        let json = RewardModelMetadata {
            format: REWARD_FORMAT.into(),
            input_dim: self.input_dim,
            config: self.config.clone(),
        };
        let text = serde_json::to_string_pretty(&json).expect("reward metadata serialises");
        write_atomic(&dir.join(REWARD_JSON), text.as_bytes())
    }

    /// Loads the ensemble saved in `dir`; `seed` drives its future minibatch permutations.
    ///
    /// Fails with [`PbrlError::Checkpoint`] for a missing, corrupt or inconsistent file (another
    /// format, a missing tensor, a tensor of the wrong shape) and [`PbrlError::Io`] when a file
    /// cannot be read.
    pub fn load(dir: impl AsRef<Path>, seed: u64) -> Result<RewardEnsemble> {
        let dir = dir.as_ref();
        let json_path = dir.join(REWARD_JSON);
        let text = autodiff::read_text_file(&json_path).map_err(|source| PbrlError::Io {
            path: json_path.clone(),
            source,
        })?;
        let meta: RewardModelMetadata = serde_json::from_str(&text)
            .map_err(|e| PbrlError::checkpoint(&json_path, e.to_string()))?;
        if meta.format != REWARD_FORMAT {
            return Err(PbrlError::checkpoint(
                &json_path,
                format!("format `{}`, expected `{REWARD_FORMAT}`", meta.format),
            ));
        }
        let mut ensemble = RewardEnsemble::new(meta.input_dim, meta.config, seed)?;
        let path = dir.join(REWARD_TENSORS);
        for m in &mut ensemble.members {
            autodiff::load_params_into(m.net.params_mut(), &path)
                .map_err(|e| PbrlError::checkpoint(&path, e.to_string()))?;
        }
        Ok(ensemble)
    }
}

impl RewardEnsemble {
    /// Writes the ensemble's full state into `state` (under its current prefix): every member's
    /// parameters (`reward.<m>.…`) and Adam state (`optim.<m>.…`), and the position of the
    /// generator of the minibatch permutations (`rng`).
    pub fn save_state(&self, state: &mut autodiff::StateDict) -> Result<()> {
        for (m, member) in self.members.iter().enumerate() {
            state.put_params(member.net.params())?;
            state.put_adam(&format!("optim.{m}."), &member.adam)?;
        }
        state.put_value("rng", &rl_core::RngState::of(&self.rng))?;
        Ok(())
    }

    /// Restores a state written by [`RewardEnsemble::save_state`] into this ensemble, which must
    /// have the saved configuration (shapes are checked).
    pub fn load_state(&mut self, state: &mut autodiff::StateDict) -> Result<()> {
        for (m, member) in self.members.iter_mut().enumerate() {
            state.load_params(member.net.params_mut())?;
            state.load_adam(&format!("optim.{m}."), &mut member.adam)?;
        }
        let rng: rl_core::RngState = state.value("rng")?;
        self.rng = rng.restore().ok_or_else(|| {
            PbrlError::checkpoint(state.origin(), "unreadable generator state `rng`")
        })?;
        Ok(())
    }
}

/// Writes `bytes` to `path` atomically: a temporary file beside it, fsynced, renamed over it.
fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut name = path
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_default();
    name.push(format!(".tmp-{}", std::process::id()));
    let tmp: PathBuf = path.with_file_name(name);
    let io = |p: &Path| {
        let path = p.to_path_buf();
        move |source| PbrlError::Io { path, source }
    };
    let written = std::fs::File::create(&tmp)
        .and_then(|mut f| f.write_all(bytes).and_then(|()| f.sync_all()))
        .map_err(io(&tmp));
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::rename(&tmp, path).map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        io(path)(e)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn inputs(rows: usize, width: usize) -> Vec<f32> {
        (0..rows * width)
            .map(|i| ((i * 37 % 101) as f32 / 50.0) - 1.0)
            .collect()
    }

    #[test]
    fn save_load_round_trip_predicts_bit_for_bit() {
        let dir = tempfile::tempdir().unwrap();
        let config = RewardModelConfig {
            hidden_dim: 16,
            ensemble_size: 3,
            ..RewardModelConfig::default()
        };
        let mut saved = RewardEnsemble::new(4, config.clone(), 11).unwrap();
        saved.save(dir.path()).unwrap();
        let mut loaded = RewardEnsemble::load(dir.path(), 0).unwrap();
        assert_eq!(loaded.config(), &config);
        assert_eq!((loaded.input_dim(), loaded.len()), (4, 3));
        let x = inputs(25, 4);
        let (mut a, mut b) = (vec![0.0f32; 75], vec![0.0f32; 75]);
        saved.predict_members_into(&x, 25, &mut a);
        loaded.predict_members_into(&x, 25, &mut b);
        assert_eq!(
            a.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            b.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
        // A fresh ensemble of another seed predicts differently: the load really restored weights.
        let mut other = RewardEnsemble::new(4, config, 12).unwrap();
        let mut c = vec![0.0f32; 75];
        other.predict_members_into(&x, 25, &mut c);
        assert_ne!(a, c);
        let leftovers: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.contains(".tmp"))
            .collect();
        assert!(leftovers.is_empty(), "{leftovers:?}");
    }

    #[test]
    fn corrupt_or_mismatched_checkpoints_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let config = RewardModelConfig {
            hidden_dim: 8,
            ..RewardModelConfig::default()
        };
        RewardEnsemble::new(3, config, 1)
            .unwrap()
            .save(dir.path())
            .unwrap();
        // Truncated tensors.
        let tensors = dir.path().join(REWARD_TENSORS);
        let bytes = std::fs::read(&tensors).unwrap();
        std::fs::write(&tensors, &bytes[..bytes.len() / 2]).unwrap();
        let err = RewardEnsemble::load(dir.path(), 0).unwrap_err();
        assert!(matches!(err, PbrlError::Checkpoint { .. }), "{err}");
        std::fs::write(&tensors, &bytes).unwrap();
        // Metadata claiming another width: every first-layer weight has the wrong shape.
        let json = dir.path().join(REWARD_JSON);
        let text = std::fs::read_to_string(&json).unwrap();
        std::fs::write(&json, text.replace("\"input_dim\": 3", "\"input_dim\": 5")).unwrap();
        let err = RewardEnsemble::load(dir.path(), 0).unwrap_err();
        assert!(err.to_string().contains("reward.0.0.weight"), "{err}");
        // Another format tag.
        std::fs::write(&json, text.replace(REWARD_FORMAT, "something else")).unwrap();
        let err = RewardEnsemble::load(dir.path(), 0).unwrap_err();
        assert!(err.to_string().contains("something else"), "{err}");
        // A missing directory is an I/O error naming the file.
        let err = RewardEnsemble::load(dir.path().join("nope"), 0).unwrap_err();
        assert!(matches!(err, PbrlError::Io { .. }), "{err}");
    }
}
