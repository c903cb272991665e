//! [`StateDict`]: the full state of a program's stateful parts — named `f32` tensors plus named
//! JSON values — in one safetensors file, the general mechanism of resumable checkpoints.
//!
//! Each component writes its tensors (parameters, optimiser moments, buffers) and its small state
//! (counters, generator positions, `f64` statistics as exact JSON numbers) under its own prefix
//! ([`StateDict::scoped`]), and reads them back the same way. The file holds the tensors and one
//! metadata entry, `state`: the format tag, a 64-bit checksum of the tensors and the values, and
//! the values as one JSON object, a line each; so a truncated, edited or bit-flipped file is
//! refused with an error naming it, never loaded, and equal states give equal bytes. [`StateDict::save`] writes atomically (temporary file, fsync, rename): a
//! kill at any moment leaves the previous file or the new one.
//!
//! ```
//! use autodiff::{StateDict, Tensor};
//! let dir = tempfile::tempdir().unwrap();
//! let mut state = StateDict::new();
//! state.scoped("agent.", |s| {
//!     s.put_tensor("w", Tensor::from_vec(vec![1.0, 2.0], &[2]).unwrap())?;
//!     s.put_value("updates", &7u64)
//! })?;
//! state.save(dir.path().join("state.safetensors"))?;
//! let mut back = StateDict::load(dir.path().join("state.safetensors"))?;
//! assert_eq!(back.value::<u64>("agent.updates")?, 7);
//! assert_eq!(back.take_tensor("agent.w", &[2])?.data(), &[1.0, 2.0]);
//! # Ok::<(), autodiff::Error>(())
//! ```

use crate::error::{Error, Result};
use crate::nn::checkpoint::{load_safetensors, save_safetensors};
use crate::nn::optim::Adam;
use crate::nn::params::ParamStore;
use crate::tensor::Tensor;
use serde::Serialize;
use serde::de::DeserializeOwned;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The metadata key of the JSON values.
const STATE_KEY: &str = "state";
/// The format tag.
const FORMAT: &str = "autodiff state dict v1";

/// Named tensors and named JSON values (see the [module docs](self)).
#[derive(Clone, Debug, Default)]
pub struct StateDict {
    origin: Option<PathBuf>,
    prefix: String,
    tensors: BTreeMap<String, Tensor<f32>>,
    values: BTreeMap<String, Value>,
}

impl StateDict {
    /// An empty state.
    pub fn new() -> Self {
        StateDict::default()
    }

    /// Runs `f` with `prefix` appended to the current prefix of every name (scopes nest:
    /// `scoped("pebble.", |s| s.scoped("agent.", …))` names `pebble.agent.…`).
    pub fn scoped<R>(&mut self, prefix: &str, f: impl FnOnce(&mut Self) -> R) -> R {
        let outer = self.prefix.len();
        self.prefix.push_str(prefix);
        let r = f(self);
        self.prefix.truncate(outer);
        r
    }

    /// The file this state was loaded from (for messages).
    pub fn origin(&self) -> &Path {
        self.origin.as_deref().unwrap_or(Path::new("<state>"))
    }

    fn full(&self, name: &str) -> String {
        format!("{}{name}", self.prefix)
    }

    fn duplicate(&self, name: String) -> Error {
        Error::TensorName {
            path: self.origin().to_path_buf(),
            name,
            reason: "the name occurs twice in the state".into(),
        }
    }

    fn bad_value(&self, key: String, reason: impl Into<String>) -> Error {
        Error::StateValue {
            path: self.origin().to_path_buf(),
            key,
            reason: reason.into(),
        }
    }

    /// Adds the tensor `name`; a name already present is an [`Error::TensorName`].
    pub fn put_tensor(&mut self, name: &str, tensor: Tensor<f32>) -> Result<()> {
        let full = self.full(name);
        if self.tensors.contains_key(&full) {
            return Err(self.duplicate(full));
        }
        self.tensors.insert(full, tensor);
        Ok(())
    }

    /// Adds `data` as the tensor `name` of shape `dims`.
    pub fn put_slice(&mut self, name: &str, data: &[f32], dims: &[usize]) -> Result<()> {
        self.put_tensor(name, Tensor::from_slice(data, dims)?)
    }

    /// Adds the JSON value `key`. Finite numbers round-trip exactly; JSON has no NaN or ±∞, so a
    /// non-finite float is written as `null` and reading it back as a float is an error.
    pub fn put_value<T: Serialize + ?Sized>(&mut self, key: &str, value: &T) -> Result<()> {
        let full = self.full(key);
        if self.values.contains_key(&full) {
            return Err(self.duplicate(full));
        }
        let v =
            serde_json::to_value(value).map_err(|e| self.bad_value(full.clone(), e.to_string()))?;
        self.values.insert(full, v);
        Ok(())
    }

    /// Every parameter of `store` under its own name.
    pub fn put_params(&mut self, store: &ParamStore<f32>) -> Result<()> {
        for p in store.iter() {
            self.put_tensor(p.name(), p.value.clone())?;
        }
        Ok(())
    }

    /// The state of `adam` (step counter and moments) under `prefix`.
    pub fn put_adam(&mut self, prefix: &str, adam: &Adam<f32>) -> Result<()> {
        for (n, t) in adam.state() {
            self.put_tensor(&format!("{prefix}{n}"), t)?;
        }
        Ok(())
    }

    /// Removes and returns the tensor `name`, which must have shape `dims`.
    pub fn take_tensor(&mut self, name: &str, dims: &[usize]) -> Result<Tensor<f32>> {
        let full = self.full(name);
        let t = self
            .tensors
            .remove(&full)
            .ok_or_else(|| Error::MissingTensor {
                path: self.origin().to_path_buf(),
                name: full.clone(),
            })?;
        if t.dims() != dims {
            return Err(Error::TensorShape {
                path: self.origin().to_path_buf(),
                name: full,
                found: t.dims().to_vec(),
                expected: dims.to_vec(),
            });
        }
        Ok(t)
    }

    /// Overwrites every parameter of `store` with the tensor of its name (all or nothing: the
    /// store is unchanged if one is missing or of another shape).
    pub fn load_params(&mut self, store: &mut ParamStore<f32>) -> Result<()> {
        let mut found = Vec::new();
        for p in store.iter() {
            found.push(self.take_tensor(p.name(), p.value.dims())?);
        }
        for (p, t) in store.iter_mut().zip(found) {
            p.value = t;
        }
        Ok(())
    }

    /// Restores `adam` from the state written by [`StateDict::put_adam`] with `prefix`.
    pub fn load_adam(&mut self, prefix: &str, adam: &mut Adam<f32>) -> Result<()> {
        let full = self.full(prefix);
        let state: Vec<(String, Tensor<f32>)> = self
            .tensors
            .iter()
            .filter_map(|(n, t)| n.strip_prefix(&full).map(|s| (s.to_string(), t.clone())))
            .collect();
        adam.load_state(&state).map_err(|e| Error::StateValue {
            path: self.origin().to_path_buf(),
            key: full.clone(),
            reason: e.to_string(),
        })?;
        self.tensors.retain(|n, _| !n.starts_with(&full));
        Ok(())
    }

    /// The JSON value `key`, parsed as `T`.
    pub fn value<T: DeserializeOwned>(&self, key: &str) -> Result<T> {
        let full = self.full(key);
        let v = self
            .values
            .get(&full)
            .ok_or_else(|| self.bad_value(full.clone(), "missing"))?;
        T::deserialize(v).map_err(|e| self.bad_value(full, e.to_string()))
    }

    /// Whether a tensor or value named `name` (under the current prefix) is present.
    pub fn contains(&self, name: &str) -> bool {
        let full = self.full(name);
        self.tensors.contains_key(&full) || self.values.contains_key(&full)
    }

    /// A state holding `tensors` (no values), read from `origin` (for messages); a name that
    /// occurs twice is an [`Error::TensorName`].
    pub fn from_tensors(
        origin: impl AsRef<Path>,
        tensors: impl IntoIterator<Item = (String, Tensor<f32>)>,
    ) -> Result<Self> {
        let mut state = StateDict {
            origin: Some(origin.as_ref().to_path_buf()),
            ..StateDict::default()
        };
        for (name, t) in tensors {
            state.put_tensor(&name, t)?;
        }
        Ok(state)
    }

    /// The tensors, by name in sorted order (the values are dropped).
    pub fn into_tensors(self) -> Vec<(String, Tensor<f32>)> {
        self.tensors.into_iter().collect()
    }

    /// Tensors held.
    pub fn num_tensors(&self) -> usize {
        self.tensors.len()
    }

    /// Writes the state to `path` atomically (see the [module docs](self)).
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let state = serde_json::to_string(&self.values).map_err(|e| Error::StateValue {
            path: path.to_path_buf(),
            key: STATE_KEY.into(),
            reason: e.to_string(),
        })?;
        let named: Vec<(&str, &Tensor<f32>)> =
            self.tensors.iter().map(|(n, t)| (n.as_str(), t)).collect();
        // One metadata entry (safetensors writes its metadata map in hash order, so several
        // entries would make the bytes of equal states differ).
        let text = format!("{FORMAT}\n{:016x}\n{state}", checksum(&named, &state));
        let meta = BTreeMap::from([(STATE_KEY.to_string(), text)]);
        save_safetensors(path, &named, &meta)
    }

    /// Reads a state written by [`StateDict::save`]. Fails with [`Error::Io`] for an unreadable
    /// file, [`Error::Corrupt`] for an invalid one (another format, a checksum that does not match,
    /// unparsable values) and as [`crate::load_safetensors`] otherwise; every error names `path`.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let (tensors, meta) = load_safetensors::<f32>(path)?;
        let corrupt = |reason: String| Error::Corrupt {
            path: path.to_path_buf(),
            reason,
        };
        let text = meta
            .get(STATE_KEY)
            .ok_or_else(|| corrupt(format!("metadata `{STATE_KEY}` is missing")))?;
        let mut parts = text.splitn(3, '\n');
        let (format, sum, state) = (parts.next(), parts.next(), parts.next().unwrap_or(""));
        if format != Some(FORMAT) {
            return Err(corrupt(format!("format {format:?}, expected `{FORMAT}`")));
        }
        // In name order, as `save` hashed them: the file's order (by data offset) is ambiguous
        // where empty tensors share an offset.
        let mut named: Vec<(&str, &Tensor<f32>)> =
            tensors.iter().map(|(n, t)| (n.as_str(), t)).collect();
        named.sort_by(|a, b| a.0.cmp(b.0));
        let expected = format!("{:016x}", checksum(&named, state));
        if sum != Some(expected.as_str()) {
            return Err(corrupt(format!(
                "checksum {sum:?} does not match the content ({expected}): the file was altered"
            )));
        }
        let values: BTreeMap<String, Value> = serde_json::from_str(state)
            .map_err(|e| corrupt(format!("metadata `{STATE_KEY}`: {e}")))?;
        Ok(StateDict {
            origin: Some(path.to_path_buf()),
            prefix: String::new(),
            tensors: tensors.into_iter().collect(),
            values,
        })
    }
}

/// FNV-1a (64-bit) over every tensor's name, dims and bits, then the JSON text.
fn checksum(tensors: &[(&str, &Tensor<f32>)], state: &str) -> u64 {
    const PRIME: u64 = 0x0000_0100_0000_01b3;
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |bytes: &[u8]| {
        for &b in bytes {
            h = (h ^ u64::from(b)).wrapping_mul(PRIME);
        }
    };
    for (name, t) in tensors {
        eat(name.as_bytes());
        for d in t.dims() {
            eat(&(*d as u64).to_le_bytes());
        }
        for v in t.data() {
            eat(&v.to_bits().to_le_bytes());
        }
    }
    eat(state.as_bytes());
    h
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::optim::AdamConfig;
    use crate::{Mlp, MlpConfig};
    use rand::SeedableRng;

    #[test]
    fn empty_tensors_round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("e.safetensors");
        let mut s = StateDict::new();
        for name in ["b.obs", "b.act", "a", "b.reward", "c"] {
            let dims: &[usize] = if name.len() == 1 { &[2] } else { &[0, 3] };
            let n = dims.iter().product();
            s.put_slice(name, &vec![1.5; n], dims).unwrap();
        }
        s.save(&path).unwrap();
        let mut back = StateDict::load(&path).unwrap();
        assert_eq!(
            back.take_tensor("b.act", &[0, 3]).unwrap().data(),
            &[] as &[f32]
        );
        assert_eq!(back.take_tensor("c", &[2]).unwrap().data(), &[1.5, 1.5]);
    }

    #[test]
    fn round_trip_scopes_params_adam_and_exact_floats() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.safetensors");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let net = Mlp::<f32>::new("net", MlpConfig::relu(3, 4, 1, 1), &mut rng);
        let adam = Adam::new(net.params(), AdamConfig::with_lr(1e-3));
        let mut s = StateDict::new();
        s.scoped("a.", |s| {
            s.put_params(net.params())?;
            s.put_adam("optim.", &adam)?;
            s.put_value("x", &(0.1f64 + 0.2))
        })
        .unwrap();
        // Duplicates are refused.
        assert!(s.scoped("a.", |s| s.put_value("x", &1)).is_err());
        s.save(&path).unwrap();
        let mut back = StateDict::load(&path).unwrap();
        assert_eq!(back.value::<f64>("a.x").unwrap(), 0.1 + 0.2);
        let mut other = Mlp::<f32>::new("net", MlpConfig::relu(3, 4, 1, 1), &mut rng);
        let mut adam2 = Adam::new(other.params(), AdamConfig::with_lr(1e-3));
        back.scoped("a.", |s| {
            s.load_params(other.params_mut())?;
            s.load_adam("optim.", &mut adam2)
        })
        .unwrap();
        for (p, q) in net.params().iter().zip(other.params().iter()) {
            assert_eq!(p.value.data(), q.value.data());
        }
        assert_eq!(back.num_tensors(), 0, "everything was taken");
        // A missing value and a wrong shape name the key and the file.
        let mut back = StateDict::load(&path).unwrap();
        let e = back.value::<u64>("a.y").unwrap_err().to_string();
        assert!(e.contains("a.y") && e.contains("s.safetensors"), "{e}");
        let e = back
            .take_tensor("a.net.0.bias", &[5])
            .unwrap_err()
            .to_string();
        assert!(e.contains("a.net.0.bias") && e.contains("[4]"), "{e}");
    }

    #[test]
    fn altered_or_truncated_files_are_refused_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("s.safetensors");
        let mut s = StateDict::new();
        s.put_slice("t", &[1.0, 2.0, 3.0], &[3]).unwrap();
        s.put_value("n", &5u64).unwrap();
        s.save(&path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        // One flipped bit in the data.
        let mut flipped = bytes.clone();
        *flipped.last_mut().unwrap() ^= 1;
        std::fs::write(&path, &flipped).unwrap();
        let e = StateDict::load(&path).unwrap_err();
        assert!(matches!(e, Error::Corrupt { .. }), "{e}");
        assert!(e.to_string().contains("s.safetensors"), "{e}");
        // Truncated.
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
        assert!(StateDict::load(&path).is_err());
        // Intact again.
        std::fs::write(&path, &bytes).unwrap();
        assert_eq!(
            StateDict::load(&path).unwrap().value::<u64>("n").unwrap(),
            5
        );
    }
}
