//! The replay buffer of off-policy agents, as pytorch_sac / B-Pref's `replay_buffer.py`: a ring of
//! (s, a, r, s', not_done, not_done_no_max), uniform minibatches into reusable buffers, and
//! PEBBLE's in-place relabelling of every stored reward with a learned r̂ψ ([PEBBLE] §4.2).
//!
//! Rows are stored back to back in flat `f32` arrays, so a chunk of rows is a plain slice.

use crate::error::{Result, RlError};
use autodiff::{StateDict, Tensor, load_safetensors, save_safetensors};
use rand::{Rng, RngExt};
use std::collections::BTreeMap;
use std::path::Path;

/// PEBBLE relabels the buffer in chunks of this many rows (`replay_buffer.py:70-87`).
pub const RELABEL_CHUNK: usize = 200;

/// A ring buffer of transitions (see the module docs).
#[derive(Clone, Debug)]
pub struct ReplayBuffer {
    obs_dim: usize,
    act_dim: usize,
    capacity: usize,
    /// Rows filled (≤ capacity).
    len: usize,
    /// The row the next transition goes to.
    pos: usize,
    obs: Vec<f32>,
    act: Vec<f32>,
    reward: Vec<f32>,
    next_obs: Vec<f32>,
    not_done: Vec<f32>,
    not_done_no_max: Vec<f32>,
}

/// A minibatch in reusable buffers, row-major: [`ReplayBuffer::sample_into`] overwrites it
/// without allocating.
#[derive(Clone, Debug, Default)]
pub struct ReplayBatch {
    /// Rows in the batch.
    pub batch_size: usize,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension.
    pub act_dim: usize,
    /// The sampled row indices, `[batch_size]`.
    pub indices: Vec<usize>,
    /// s, `[batch_size, obs_dim]`.
    pub obs: Vec<f32>,
    /// a, `[batch_size, act_dim]`.
    pub act: Vec<f32>,
    /// r (or a relabelled r̂), `[batch_size]`.
    pub reward: Vec<f32>,
    /// s', `[batch_size, obs_dim]`.
    pub next_obs: Vec<f32>,
    /// 1 − done (0 after any episode end), `[batch_size]`.
    pub not_done: Vec<f32>,
    /// 1 − terminated: 1 at a time-limit truncation, so the critic target bootstraps there
    /// ("allow infinite bootstrap", pytorch_sac `train.py`), `[batch_size]`.
    pub not_done_no_max: Vec<f32>,
}

impl ReplayBatch {
    /// Zeroed buffers for `batch_size` rows.
    pub fn new(batch_size: usize, obs_dim: usize, act_dim: usize) -> ReplayBatch {
        ReplayBatch {
            batch_size,
            obs_dim,
            act_dim,
            indices: vec![0; batch_size],
            obs: vec![0.0; batch_size * obs_dim],
            act: vec![0.0; batch_size * act_dim],
            reward: vec![0.0; batch_size],
            next_obs: vec![0.0; batch_size * obs_dim],
            not_done: vec![0.0; batch_size],
            not_done_no_max: vec![0.0; batch_size],
        }
    }
}

impl ReplayBuffer {
    /// Bytes a buffer of `capacity` transitions holds: (s, a, r, s', two done flags) in f32.
    pub fn bytes_for(capacity: usize, obs_dim: usize, act_dim: usize) -> u128 {
        capacity as u128 * (2 * obs_dim + act_dim + 3) as u128 * 4
    }

    /// An empty buffer for `capacity` transitions (memory is reserved lazily by the OS).
    pub fn new(capacity: usize, obs_dim: usize, act_dim: usize) -> Result<ReplayBuffer> {
        if capacity == 0 {
            return Err(RlError::config("replay_capacity", "must be at least 1"));
        }
        Ok(ReplayBuffer {
            obs_dim,
            act_dim,
            capacity,
            len: 0,
            pos: 0,
            obs: vec![0.0; capacity * obs_dim],
            act: vec![0.0; capacity * act_dim],
            reward: vec![0.0; capacity],
            next_obs: vec![0.0; capacity * obs_dim],
            not_done: vec![0.0; capacity],
            not_done_no_max: vec![0.0; capacity],
        })
    }

    /// Stored transitions.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True if nothing is stored.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The most transitions it holds; beyond that the oldest are overwritten.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// The row the next [`add`](Self::add) writes (B-Pref's `idx`).
    pub fn position(&self) -> usize {
        self.pos
    }

    /// Observation dimension.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Action dimension.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// Stores one transition, overwriting the oldest when full. `terminated` ends the MDP (no
    /// bootstrap); `truncated` is a time limit (bootstrap from s'): `not_done = !(terminated ||
    /// truncated)`, `not_done_no_max = !terminated`.
    pub fn add(
        &mut self,
        obs: &[f32],
        action: &[f32],
        reward: f32,
        next_obs: &[f32],
        terminated: bool,
        truncated: bool,
    ) -> Result<()> {
        check_len("replay add: obs", self.obs_dim, obs.len())?;
        check_len("replay add: action", self.act_dim, action.len())?;
        check_len("replay add: next_obs", self.obs_dim, next_obs.len())?;
        let (i, od, ad) = (self.pos, self.obs_dim, self.act_dim);
        self.obs[i * od..(i + 1) * od].copy_from_slice(obs);
        self.act[i * ad..(i + 1) * ad].copy_from_slice(action);
        self.next_obs[i * od..(i + 1) * od].copy_from_slice(next_obs);
        self.reward[i] = reward;
        self.not_done[i] = if terminated || truncated { 0.0 } else { 1.0 };
        self.not_done_no_max[i] = if terminated { 0.0 } else { 1.0 };
        self.pos = (self.pos + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
        Ok(())
    }

    /// Draws `batch.batch_size` rows uniformly with replacement (B-Pref's `np.random.randint(0,
    /// len)`) and gathers them into `batch`; no allocation.
    pub fn sample_into<R: Rng + ?Sized>(&self, rng: &mut R, batch: &mut ReplayBatch) -> Result<()> {
        if self.len == 0 {
            return Err(RlError::config(
                "replay buffer",
                "cannot sample from an empty buffer",
            ));
        }
        check_len("replay batch: obs_dim", self.obs_dim, batch.obs_dim)?;
        check_len("replay batch: act_dim", self.act_dim, batch.act_dim)?;
        let n = batch.batch_size;
        check_len(
            "replay batch: obs buffer",
            n * self.obs_dim,
            batch.obs.len(),
        )?;
        check_len(
            "replay batch: next_obs buffer",
            n * self.obs_dim,
            batch.next_obs.len(),
        )?;
        check_len(
            "replay batch: action buffer",
            n * self.act_dim,
            batch.act.len(),
        )?;
        for (what, got) in [
            ("replay batch: reward buffer", batch.reward.len()),
            ("replay batch: not_done buffer", batch.not_done.len()),
            (
                "replay batch: not_done_no_max buffer",
                batch.not_done_no_max.len(),
            ),
        ] {
            check_len(what, n, got)?;
        }
        check_len("replay batch: indices", n, batch.indices.len())?;
        for idx in batch.indices.iter_mut() {
            *idx = rng.random_range(0..self.len);
        }
        self.gather(batch);
        Ok(())
    }

    /// Fills `batch` with the rows in `batch.indices` (each `< len`).
    #[track_caller]
    pub fn gather(&self, batch: &mut ReplayBatch) {
        let (od, ad) = (self.obs_dim, self.act_dim);
        for (k, &i) in batch.indices.iter().enumerate() {
            assert!(i < self.len, "gather: row {i} of {} stored", self.len);
            batch.obs[k * od..(k + 1) * od].copy_from_slice(&self.obs[i * od..(i + 1) * od]);
            batch.next_obs[k * od..(k + 1) * od]
                .copy_from_slice(&self.next_obs[i * od..(i + 1) * od]);
            batch.act[k * ad..(k + 1) * ad].copy_from_slice(&self.act[i * ad..(i + 1) * ad]);
            batch.reward[k] = self.reward[i];
            batch.not_done[k] = self.not_done[i];
            batch.not_done_no_max[k] = self.not_done_no_max[i];
        }
    }

    /// The stored observations, `[len, obs_dim]` row-major (row order is storage order).
    pub fn observations(&self) -> &[f32] {
        &self.obs[..self.len * self.obs_dim]
    }

    /// The stored actions, `[len, act_dim]`.
    pub fn actions(&self) -> &[f32] {
        &self.act[..self.len * self.act_dim]
    }

    /// The stored rewards, `[len]`.
    pub fn rewards(&self) -> &[f32] {
        &self.reward[..self.len]
    }

    /// Stored row `i` as (s, a, r, s', not_done, not_done_no_max).
    #[track_caller]
    pub fn row(&self, i: usize) -> (&[f32], &[f32], f32, &[f32], f32, f32) {
        assert!(i < self.len, "row {i} of {} stored", self.len);
        let (od, ad) = (self.obs_dim, self.act_dim);
        (
            &self.obs[i * od..(i + 1) * od],
            &self.act[i * ad..(i + 1) * ad],
            self.reward[i],
            &self.next_obs[i * od..(i + 1) * od],
            self.not_done[i],
            self.not_done_no_max[i],
        )
    }

    /// Replaces every stored reward with `relabel(obs_chunk, act_chunk, out_rewards)`, called on
    /// consecutive chunks of at most `chunk` rows ([`RELABEL_CHUNK`] in PEBBLE): `obs_chunk` is
    /// `[n, obs_dim]`, `act_chunk` `[n, act_dim]`, `out_rewards` `[n]` (holding the old rewards).
    /// The first error stops the pass (earlier chunks keep their new rewards).
    pub fn relabel<E>(
        &mut self,
        chunk: usize,
        mut relabel: impl FnMut(&[f32], &[f32], &mut [f32]) -> std::result::Result<(), E>,
    ) -> std::result::Result<(), E> {
        let chunk = chunk.max(1);
        let (od, ad) = (self.obs_dim, self.act_dim);
        let mut start = 0;
        while start < self.len {
            let end = (start + chunk).min(self.len);
            relabel(
                &self.obs[start * od..end * od],
                &self.act[start * ad..end * ad],
                &mut self.reward[start..end],
            )?;
            start = end;
        }
        Ok(())
    }

    /// Writes the buffer's full state into `state` (under its current prefix): the stored rows
    /// (`obs`, `action`, `reward`, `next_obs`, `not_done`, `not_done_no_max`) and
    /// `len`/`position`/`capacity`.
    pub fn save_state(&self, state: &mut StateDict) -> Result<()> {
        let err = |e| RlError::checkpoint("<state>", e);
        let (n, od, ad) = (self.len, self.obs_dim, self.act_dim);
        state
            .put_slice("obs", &self.obs[..n * od], &[n, od])
            .map_err(err)?;
        state
            .put_slice("action", &self.act[..n * ad], &[n, ad])
            .map_err(err)?;
        state
            .put_slice("reward", &self.reward[..n], &[n])
            .map_err(err)?;
        state
            .put_slice("next_obs", &self.next_obs[..n * od], &[n, od])
            .map_err(err)?;
        state
            .put_slice("not_done", &self.not_done[..n], &[n])
            .map_err(err)?;
        state
            .put_slice("not_done_no_max", &self.not_done_no_max[..n], &[n])
            .map_err(err)?;
        state
            .put_value("rows", &[self.len, self.pos, self.capacity])
            .map_err(err)
    }

    /// Restores a state written by [`ReplayBuffer::save_state`] into this buffer, which must have
    /// the saved capacity and dimensions.
    pub fn load_state(&mut self, state: &mut StateDict) -> Result<()> {
        let path = state.origin().to_path_buf();
        let err = |e| RlError::checkpoint(&path, e);
        let [len, pos, capacity]: [usize; 3] = state.value("rows").map_err(err)?;
        if capacity != self.capacity
            || len > capacity
            || pos >= capacity.max(1)
            || (len < capacity && pos != len)
        {
            return Err(RlError::CheckpointFormat {
                path,
                reason: format!(
                    "replay buffer: len {len}, position {pos}, capacity {capacity} (this run's capacity: {})",
                    self.capacity
                ),
            });
        }
        let (od, ad) = (self.obs_dim, self.act_dim);
        let obs = state.take_tensor("obs", &[len, od]).map_err(err)?;
        let act = state.take_tensor("action", &[len, ad]).map_err(err)?;
        let reward = state.take_tensor("reward", &[len]).map_err(err)?;
        let next_obs = state.take_tensor("next_obs", &[len, od]).map_err(err)?;
        let not_done = state.take_tensor("not_done", &[len]).map_err(err)?;
        let nd_max = state.take_tensor("not_done_no_max", &[len]).map_err(err)?;
        self.obs[..len * od].copy_from_slice(obs.data());
        self.act[..len * ad].copy_from_slice(act.data());
        self.reward[..len].copy_from_slice(reward.data());
        self.next_obs[..len * od].copy_from_slice(next_obs.data());
        self.not_done[..len].copy_from_slice(not_done.data());
        self.not_done_no_max[..len].copy_from_slice(nd_max.data());
        (self.len, self.pos) = (len, pos);
        Ok(())
    }

    /// Writes the stored rows and (len, position, capacity, dims) to a safetensors file,
    /// atomically: the state of [`ReplayBuffer::save_state`], its tensors under the same names and
    /// its `rows` value as the header's metadata.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let mut state = StateDict::new();
        self.save_state(&mut state)?;
        let meta: BTreeMap<String, String> = [
            ("format", "rl-core replay buffer v1".to_string()),
            ("len", self.len.to_string()),
            ("position", self.pos.to_string()),
            ("capacity", self.capacity.to_string()),
            ("obs_dim", self.obs_dim.to_string()),
            ("act_dim", self.act_dim.to_string()),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect();
        let tensors = state.into_tensors();
        let named: Vec<(&str, &Tensor<f32>)> =
            tensors.iter().map(|(n, t)| (n.as_str(), t)).collect();
        save_safetensors(path, &named, &meta).map_err(|e| RlError::checkpoint(path, e))
    }

    /// Reads a buffer written by [`save`](Self::save), checking it holds `obs_dim`/`act_dim`
    /// transitions; a wrong dimension, an inconsistent header or a corrupt file is an error. The
    /// file is read back into the state [`ReplayBuffer::load_state`] restores.
    pub fn load(path: impl AsRef<Path>, obs_dim: usize, act_dim: usize) -> Result<ReplayBuffer> {
        let path = path.as_ref();
        let (tensors, meta) =
            load_safetensors::<f32>(path).map_err(|e| RlError::checkpoint(path, e))?;
        let format = |reason: String| RlError::CheckpointFormat {
            path: path.to_path_buf(),
            reason,
        };
        let num = |key: &str| -> Result<usize> {
            meta.get(key)
                .and_then(|v| v.parse().ok())
                .ok_or_else(|| format(format!("metadata `{key}` is missing or not an integer")))
        };
        let (len, pos, capacity) = (num("len")?, num("position")?, num("capacity")?);
        let (fod, fad) = (num("obs_dim")?, num("act_dim")?);
        let spaces = format!("observation dim {obs_dim}, action dim {act_dim}");
        for (what, found, expected) in [("obs", fod, obs_dim), ("action", fad, act_dim)] {
            if found != expected {
                return Err(RlError::CheckpointShape {
                    path: path.to_path_buf(),
                    tensor: what.to_string(),
                    expected: vec![len, expected],
                    found: vec![len, found],
                    spaces: spaces.clone(),
                });
            }
        }
        if capacity == 0 || len > capacity || pos >= capacity || (len < capacity && pos != len) {
            return Err(format(format!(
                "inconsistent len {len}, position {pos}, capacity {capacity}"
            )));
        }
        let mut buf = ReplayBuffer::new(capacity, obs_dim, act_dim)?;
        let checkpoint_error = |e| RlError::checkpoint(path, e);
        let mut state = StateDict::from_tensors(path, tensors).map_err(checkpoint_error)?;
        state
            .put_value("rows", &[len, pos, capacity])
            .map_err(checkpoint_error)?;
        buf.load_state(&mut state)
            .map_err(|e| crate::checkpoint::typed_tensor_error(e, &spaces))?;
        Ok(buf)
    }
}

fn check_len(what: &'static str, expected: usize, got: usize) -> Result<()> {
    if expected == got {
        Ok(())
    } else {
        Err(RlError::Dimension {
            what,
            expected,
            got,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Transition `k` of a test stream: obs = [k, −k], action = [k/10], reward k.
    fn add_k(buf: &mut ReplayBuffer, k: usize, terminated: bool, truncated: bool) {
        let o = [k as f32, -(k as f32)];
        let n = [k as f32 + 1.0, -(k as f32) - 1.0];
        buf.add(&o, &[k as f32 / 10.0], k as f32, &n, terminated, truncated)
            .unwrap();
    }

    #[test]
    fn ring_overwrites_the_oldest() {
        let mut buf = ReplayBuffer::new(3, 2, 1).unwrap();
        assert!(buf.is_empty());
        for k in 0..5 {
            add_k(&mut buf, k, false, false);
        }
        assert_eq!((buf.len(), buf.capacity(), buf.position()), (3, 3, 2));
        // Rows 0 and 1 hold transitions 3 and 4; row 2 still holds 2.
        assert_eq!(buf.rewards(), &[3.0, 4.0, 2.0]);
        assert_eq!(buf.row(0).0, &[3.0, -3.0]);
        assert!(matches!(
            buf.add(&[0.0], &[0.0], 0.0, &[0.0, 0.0], false, false),
            Err(RlError::Dimension {
                what: "replay add: obs",
                expected: 2,
                got: 1
            })
        ));
    }

    #[test]
    fn done_flags_separate_termination_from_truncation() {
        let mut buf = ReplayBuffer::new(4, 2, 1).unwrap();
        add_k(&mut buf, 0, false, false);
        add_k(&mut buf, 1, true, false);
        add_k(&mut buf, 2, false, true);
        add_k(&mut buf, 3, true, true);
        let flags: Vec<(f32, f32)> = (0..4).map(|i| (buf.row(i).4, buf.row(i).5)).collect();
        assert_eq!(flags, [(1.0, 1.0), (0.0, 0.0), (0.0, 1.0), (0.0, 0.0)]);
    }

    #[test]
    fn sampling_is_uniform_and_rows_stay_consistent() {
        let mut buf = ReplayBuffer::new(10, 2, 1).unwrap();
        for k in 0..10 {
            add_k(&mut buf, k, false, false);
        }
        let mut batch = ReplayBatch::new(64, 2, 1);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut counts = [0usize; 10];
        for _ in 0..500 {
            buf.sample_into(&mut rng, &mut batch).unwrap();
            for (j, &i) in batch.indices.iter().enumerate() {
                counts[i] += 1;
                let k = batch.reward[j];
                assert_eq!(batch.obs[2 * j], k);
                assert_eq!(batch.next_obs[2 * j + 1], -k - 1.0);
                assert_eq!(batch.act[j], k / 10.0);
            }
        }
        // 32 000 draws over 10 rows: each count is Binomial(32000, 0.1), sd ≈ 53.7; 4 sd bands.
        for c in counts {
            assert!((c as f64 - 3200.0).abs() < 4.0 * 53.7, "{counts:?}");
        }
        // Same seed, same indices.
        let mut again = ReplayBatch::new(64, 2, 1);
        let (mut r1, mut r2) = (ChaCha8Rng::seed_from_u64(9), ChaCha8Rng::seed_from_u64(9));
        buf.sample_into(&mut r1, &mut batch).unwrap();
        buf.sample_into(&mut r2, &mut again).unwrap();
        assert_eq!(batch.indices, again.indices);
        let empty = ReplayBuffer::new(4, 2, 1).unwrap();
        assert!(empty.sample_into(&mut rng, &mut batch).is_err());
    }

    #[test]
    fn relabel_rewrites_every_reward_in_chunks() {
        let mut buf = ReplayBuffer::new(1000, 2, 1).unwrap();
        for k in 0..450 {
            add_k(&mut buf, k, false, false);
        }
        let mut chunks = Vec::new();
        buf.relabel(RELABEL_CHUNK, |obs, act, out| {
            chunks.push(out.len());
            for (j, r) in out.iter_mut().enumerate() {
                *r = obs[2 * j] * 2.0 + act[j];
            }
            Ok::<(), RlError>(())
        })
        .unwrap();
        assert_eq!(chunks, [200, 200, 50]);
        for i in 0..450 {
            let k = i as f32;
            assert_eq!(buf.rewards()[i], 2.0 * k + k / 10.0);
        }
        // An error stops the pass.
        let r = buf.relabel(100, |_, _, _| Err("stop"));
        assert_eq!(r, Err("stop"));
    }

    #[test]
    fn save_load_round_trip_and_refusals() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("replay.safetensors");
        let mut buf = ReplayBuffer::new(5, 2, 1).unwrap();
        for k in 0..7 {
            add_k(&mut buf, k, k == 3, k == 5);
        }
        buf.save(&path).unwrap();
        let back = ReplayBuffer::load(&path, 2, 1).unwrap();
        assert_eq!((back.len(), back.position(), back.capacity()), (5, 2, 5));
        for i in 0..5 {
            assert_eq!(format!("{:?}", back.row(i)), format!("{:?}", buf.row(i)));
        }
        // A partly filled buffer keeps its position and appends where it left off.
        let mut part = ReplayBuffer::new(8, 2, 1).unwrap();
        add_k(&mut part, 0, false, false);
        part.save(&path).unwrap();
        let mut back = ReplayBuffer::load(&path, 2, 1).unwrap();
        add_k(&mut back, 1, false, false);
        assert_eq!(back.rewards(), &[0.0, 1.0]);
        // Wrong dimensions, then a corrupt file.
        match ReplayBuffer::load(&path, 3, 1) {
            Err(RlError::CheckpointShape { tensor, .. }) => assert_eq!(tensor, "obs"),
            other => panic!("{other:?}"),
        }
        std::fs::write(&path, b"\x10\x00\x00\x00\x00\x00\x00\x00{not json").unwrap();
        assert!(matches!(
            ReplayBuffer::load(&path, 2, 1),
            Err(RlError::Checkpoint { .. })
        ));
    }
}
