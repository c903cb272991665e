//! On-policy rollout storage and generalised advantage estimation (\[GAE\], Schulman et al. 2016,
//! eq. (16)) for PPO, with the ATLA code's bootstrap convention as an option
//! (`huanzhang12/ATLA_robust_RL`, `src/policy_gradients/steps.py::advantage_and_return`).
//!
//! A [`RolloutBuffer`] holds one rollout of fixed length T, row-major: observations
//! `[T, obs_dim]`, actions `[T, act_dim]`, and per step the log-probability, reward, value and
//! how the step ended ([`StepEnd`]). [`RolloutBuffer::compute_gae`] fills advantages and
//! returns; a [`Minibatches`] sampler shuffles the indices with a seeded generator and gathers
//! minibatches into buffers it reuses, so an update allocates nothing after the first epoch.

use autodiff::StateDict;
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};

/// How the last step of an episode is bootstrapped in [`RolloutBuffer::compute_gae`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GaeBootstrap {
    /// Gymnasium semantics (the default): a termination is not bootstrapped, a time-limit
    /// truncation is bootstrapped from V(s_final) of the truncated observation
    /// ([`StepEnd::Truncated::final_value`]), and the end of the rollout from the value of the
    /// next observation (`last_value`). This is the unbiased estimator of \[GAE\] eq. (16).
    #[default]
    Correct,
    /// As coded in ATLA (`steps.py::advantage_and_return` and `value_loss_gae`): every done,
    /// time limit included, is treated as terminal (no bootstrap); the end of the rollout uses
    /// V(s_T) := V(s_{T−1}) (`torch.cat([values[:, 1:], values[:, -1:]])`), ignoring
    /// `last_value`; and the value loss skips done steps ("don't incur loss from last
    /// timesteps"), which [`Minibatch::value_mask`] reports.
    AtlaCode,
}

/// How a stored step ended its episode.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub enum StepEnd {
    /// The episode goes on: the next stored step continues it.
    #[default]
    Continue,
    /// A terminal state of the MDP (Gymnasium `terminated`): no bootstrap.
    Terminated,
    /// Cut short from outside the MDP (Gymnasium `truncated` and not `terminated`, e.g. a time
    /// limit): bootstrap from the truncated observation.
    Truncated {
        /// V(s_final): the critic's value of the observation the episode was cut at (the
        /// observation `step` returned, not the reset one).
        final_value: f32,
    },
}

impl StepEnd {
    /// Whether the episode is over at this step (terminated or truncated).
    pub fn is_done(&self) -> bool {
        !matches!(self, StepEnd::Continue)
    }
}

/// Fixed-length storage of one on-policy rollout.
#[derive(Clone, Debug)]
pub struct RolloutBuffer {
    capacity: usize,
    obs_dim: usize,
    act_dim: usize,
    len: usize,
    obs: Vec<f32>,
    actions: Vec<f32>,
    log_probs: Vec<f32>,
    rewards: Vec<f32>,
    values: Vec<f32>,
    ends: Vec<StepEnd>,
    advantages: Vec<f32>,
    returns: Vec<f32>,
    /// Which bootstrap the advantages were computed with (`None`: not yet computed).
    gae: Option<GaeBootstrap>,
}

impl RolloutBuffer {
    /// An empty buffer for `capacity` steps of `obs_dim`-dimensional observations and
    /// `act_dim`-dimensional actions (all storage is allocated here).
    pub fn new(capacity: usize, obs_dim: usize, act_dim: usize) -> Self {
        RolloutBuffer {
            capacity,
            obs_dim,
            act_dim,
            len: 0,
            obs: vec![0.0; capacity * obs_dim],
            actions: vec![0.0; capacity * act_dim],
            log_probs: vec![0.0; capacity],
            rewards: vec![0.0; capacity],
            values: vec![0.0; capacity],
            ends: vec![StepEnd::Continue; capacity],
            advantages: vec![0.0; capacity],
            returns: vec![0.0; capacity],
            gae: None,
        }
    }

    /// Forgets the stored steps (keeps the storage).
    pub fn clear(&mut self) {
        self.len = 0;
        self.gae = None;
    }

    /// Appends one step: the observation the policy saw, the (unclipped) action it sampled, the
    /// log-probability of that action, the reward, the critic's V(obs) and how the step ended.
    ///
    /// # Panics
    /// If the buffer is full or a slice has the wrong length (caller bugs).
    #[track_caller]
    pub fn push(
        &mut self,
        obs: &[f32],
        action: &[f32],
        log_prob: f32,
        reward: f32,
        value: f32,
        end: StepEnd,
    ) {
        assert!(
            self.len < self.capacity,
            "RolloutBuffer::push: full ({} steps)",
            self.capacity
        );
        assert_eq!(obs.len(), self.obs_dim, "RolloutBuffer::push: obs length");
        assert_eq!(
            action.len(),
            self.act_dim,
            "RolloutBuffer::push: action length"
        );
        let t = self.len;
        self.obs[t * self.obs_dim..(t + 1) * self.obs_dim].copy_from_slice(obs);
        self.actions[t * self.act_dim..(t + 1) * self.act_dim].copy_from_slice(action);
        self.log_probs[t] = log_prob;
        self.rewards[t] = reward;
        self.values[t] = value;
        self.ends[t] = end;
        self.len += 1;
        self.gae = None;
    }

    /// GAE(λ) advantages and returns `R_t = A_t + V_t` (the value target) of the stored steps,
    /// by the backward recursion of \[GAE\] eq. (16):
    ///
    /// δ_t = r_t + γ·V_next,t − V_t,  A_t = δ_t + γλ·c_t·A_{t+1},
    ///
    /// where, with [`GaeBootstrap::Correct`], `V_next,t` is V_{t+1} while the episode continues,
    /// 0 after a termination, V(s_final) after a truncation, and `last_value` = V(s_T) after the
    /// last stored step; `c_t` = 0 at any done (the next stored step starts another episode),
    /// else 1. With [`GaeBootstrap::AtlaCode`] every done gives `V_next,t = 0` and the last step
    /// uses V_{T−1} in place of V(s_T) (`last_value` is ignored). Sums run in f64.
    ///
    /// # Panics
    /// If the buffer is empty.
    #[track_caller]
    pub fn compute_gae(&mut self, last_value: f32, gamma: f64, lambda: f64, mode: GaeBootstrap) {
        assert!(self.len > 0, "RolloutBuffer::compute_gae: empty buffer");
        let n = self.len;
        let end_value = match mode {
            GaeBootstrap::Correct => f64::from(last_value),
            // as coded: steps.py, V_s_tp1 = cat([values[:, 1:], values[:, -1:]]) * not_dones
            GaeBootstrap::AtlaCode => f64::from(self.values[n - 1]),
        };
        let mut next_adv = 0.0_f64;
        for t in (0..n).rev() {
            let v_t = f64::from(self.values[t]);
            let continued = if t + 1 == n {
                end_value
            } else {
                f64::from(self.values[t + 1])
            };
            let (v_next, carry) = match (self.ends[t], mode) {
                (StepEnd::Continue, _) => (continued, 1.0),
                (StepEnd::Terminated, _) | (StepEnd::Truncated { .. }, GaeBootstrap::AtlaCode) => {
                    (0.0, 0.0)
                }
                (StepEnd::Truncated { final_value }, GaeBootstrap::Correct) => {
                    (f64::from(final_value), 0.0)
                }
            };
            // [GAE] eq. (16): δ_t = r_t + γ V(s_{t+1}) − V(s_t), A_t = δ_t + γλ A_{t+1}
            let delta = f64::from(self.rewards[t]) + gamma * v_next - v_t;
            next_adv = delta + gamma * lambda * carry * next_adv;
            self.advantages[t] = next_adv as f32;
            self.returns[t] = (next_adv + v_t) as f32;
        }
        self.gae = Some(mode);
    }

    /// Writes the buffer's full state into `state` (under its current prefix): every array at
    /// full capacity (`obs`, `actions`, `log_probs`, `rewards`, `values`, `advantages`,
    /// `returns`, the step ends as `end_kind` 0/1/2 = continue/terminated/truncated with
    /// `end_value`), the length and the advantages' bootstrap mode.
    pub fn save_state(&self, state: &mut StateDict) -> autodiff::Result<()> {
        let (c, od, ad) = (self.capacity, self.obs_dim, self.act_dim);
        state.put_slice("obs", &self.obs, &[c, od])?;
        state.put_slice("actions", &self.actions, &[c, ad])?;
        for (name, v) in [
            ("log_probs", &self.log_probs),
            ("rewards", &self.rewards),
            ("values", &self.values),
            ("advantages", &self.advantages),
            ("returns", &self.returns),
        ] {
            state.put_slice(name, v, &[c])?;
        }
        let (kind, value): (Vec<f32>, Vec<f32>) = self
            .ends
            .iter()
            .map(|e| match e {
                StepEnd::Continue => (0.0, 0.0),
                StepEnd::Terminated => (1.0, 0.0),
                StepEnd::Truncated { final_value } => (2.0, *final_value),
            })
            .unzip();
        state.put_slice("end_kind", &kind, &[c])?;
        state.put_slice("end_value", &value, &[c])?;
        state.put_value("len", &self.len)?;
        state.put_value("gae", &self.gae)
    }

    /// Restores a state written by [`RolloutBuffer::save_state`] into this buffer, which must
    /// have the saved capacity and dimensions.
    pub fn load_state(&mut self, state: &mut StateDict) -> autodiff::Result<()> {
        let (c, od, ad) = (self.capacity, self.obs_dim, self.act_dim);
        let len: usize = state.value("len")?;
        let gae: Option<GaeBootstrap> = state.value("gae")?;
        if len > c {
            return Err(autodiff::Error::StateValue {
                path: state.origin().to_path_buf(),
                key: "len".into(),
                reason: format!("{len} steps in a rollout of capacity {c}"),
            });
        }
        let obs = state.take_tensor("obs", &[c, od])?;
        let actions = state.take_tensor("actions", &[c, ad])?;
        let mut columns = Vec::new();
        for name in ["log_probs", "rewards", "values", "advantages", "returns"] {
            columns.push(state.take_tensor(name, &[c])?.into_vec());
        }
        let kind = state.take_tensor("end_kind", &[c])?;
        let value = state.take_tensor("end_value", &[c])?;
        let mut ends = Vec::with_capacity(c);
        for (&k, &v) in kind.data().iter().zip(value.data()) {
            ends.push(match k {
                0.0 => StepEnd::Continue,
                1.0 => StepEnd::Terminated,
                2.0 => StepEnd::Truncated { final_value: v },
                _ => {
                    return Err(autodiff::Error::StateValue {
                        path: state.origin().to_path_buf(),
                        key: "end_kind".into(),
                        reason: format!("{k} is not 0, 1 or 2"),
                    });
                }
            });
        }
        let mut columns = columns.into_iter();
        let mut next = || columns.next().expect("five columns");
        (self.log_probs, self.rewards, self.values) = (next(), next(), next());
        (self.advantages, self.returns) = (next(), next());
        self.obs = obs.into_vec();
        self.actions = actions.into_vec();
        self.ends = ends;
        (self.len, self.gae) = (len, gae);
        Ok(())
    }

    /// Maximum number of steps.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Number of stored steps.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True if no step is stored.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// True if every slot is used.
    pub fn is_full(&self) -> bool {
        self.len == self.capacity
    }

    /// Observation dimension.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Action dimension.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// The bootstrap mode of the last [`compute_gae`](Self::compute_gae), `None` if advantages
    /// are stale (not computed since the last push).
    pub fn gae_mode(&self) -> Option<GaeBootstrap> {
        self.gae
    }

    /// Stored observations `[len, obs_dim]`.
    pub fn observations(&self) -> &[f32] {
        &self.obs[..self.len * self.obs_dim]
    }

    /// Stored actions `[len, act_dim]`.
    pub fn actions(&self) -> &[f32] {
        &self.actions[..self.len * self.act_dim]
    }

    /// Stored log-probabilities `[len]`.
    pub fn log_probs(&self) -> &[f32] {
        &self.log_probs[..self.len]
    }

    /// Stored rewards `[len]`.
    pub fn rewards(&self) -> &[f32] {
        &self.rewards[..self.len]
    }

    /// Stored values V(s_t) `[len]`.
    pub fn values(&self) -> &[f32] {
        &self.values[..self.len]
    }

    /// How each stored step ended `[len]`.
    pub fn ends(&self) -> &[StepEnd] {
        &self.ends[..self.len]
    }

    /// Advantages A_t `[len]` (valid after [`compute_gae`](Self::compute_gae)).
    pub fn advantages(&self) -> &[f32] {
        &self.advantages[..self.len]
    }

    /// Returns R_t = A_t + V_t `[len]` (valid after [`compute_gae`](Self::compute_gae)).
    pub fn returns(&self) -> &[f32] {
        &self.returns[..self.len]
    }
}

/// One minibatch gathered by [`Minibatches::gather`]; row i is step `indices[i]` of the buffer.
#[derive(Debug)]
pub struct Minibatch<'a> {
    /// Buffer indices of the rows `[n]`.
    pub indices: &'a [usize],
    /// Observations `[n, obs_dim]`.
    pub obs: &'a [f32],
    /// Actions `[n, act_dim]`.
    pub actions: &'a [f32],
    /// Log-probabilities under the rollout policy `[n]`.
    pub log_probs: &'a [f32],
    /// Advantages `[n]` (as computed, not normalised).
    pub advantages: &'a [f32],
    /// Value targets R_t `[n]`.
    pub returns: &'a [f32],
    /// Values under the rollout critic `[n]`.
    pub values: &'a [f32],
    /// 1 where the step enters the value loss, 0 where it does not ([`GaeBootstrap::AtlaCode`]
    /// masks done steps; [`GaeBootstrap::Correct`] uses every step) `[n]`.
    pub value_mask: &'a [f32],
}

impl Minibatch<'_> {
    /// Number of rows.
    pub fn len(&self) -> usize {
        self.indices.len()
    }

    /// True if the minibatch has no rows.
    pub fn is_empty(&self) -> bool {
        self.indices.is_empty()
    }
}

/// Shuffled minibatch indices over a rollout and reusable gather buffers.
///
/// Each epoch: [`shuffle`](Self::shuffle) draws a fresh permutation (Fisher–Yates with the given
/// generator), then [`gather`](Self::gather)`(buffer, k, n)` copies the k-th run of `n` shuffled
/// indices into the internal buffers. No allocation once the buffers have grown to size.
#[derive(Clone, Debug, Default)]
pub struct Minibatches {
    perm: Vec<usize>,
    obs: Vec<f32>,
    actions: Vec<f32>,
    log_probs: Vec<f32>,
    advantages: Vec<f32>,
    returns: Vec<f32>,
    values: Vec<f32>,
    value_mask: Vec<f32>,
}

impl Minibatches {
    /// An empty sampler (buffers grow on first use).
    pub fn new() -> Self {
        Self::default()
    }

    /// Sets the permutation to a uniformly random one of `0..len` (Fisher–Yates, drawing
    /// `j ~ U{0..=i}` for i = len−1 down to 1 from `rng`).
    pub fn shuffle<R: Rng + ?Sized>(&mut self, len: usize, rng: &mut R) {
        self.perm.clear();
        self.perm.extend(0..len);
        for i in (1..len).rev() {
            let j = rng.random_range(0..=i);
            self.perm.swap(i, j);
        }
    }

    /// The current permutation.
    pub fn permutation(&self) -> &[usize] {
        &self.perm
    }

    /// Copies minibatch `k` (rows `perm[k·size .. min((k+1)·size, len)]`) of `buffer`.
    ///
    /// # Panics
    /// If the permutation was drawn for another length or the range is empty (caller bugs).
    #[track_caller]
    pub fn gather<'a>(
        &'a mut self,
        buffer: &RolloutBuffer,
        k: usize,
        size: usize,
    ) -> Minibatch<'a> {
        assert_eq!(
            self.perm.len(),
            buffer.len(),
            "Minibatches::gather: permutation of another length"
        );
        let start = k * size;
        let stop = (start + size).min(buffer.len());
        assert!(start < stop, "Minibatches::gather: minibatch {k} is empty");
        let n = stop - start;
        let (od, ad) = (buffer.obs_dim, buffer.act_dim);
        let mask_dones = buffer.gae == Some(GaeBootstrap::AtlaCode);
        for v in [
            &mut self.log_probs,
            &mut self.advantages,
            &mut self.returns,
            &mut self.values,
            &mut self.value_mask,
        ] {
            v.resize(n, 0.0);
        }
        self.obs.resize(n * od, 0.0);
        self.actions.resize(n * ad, 0.0);
        let idx = &self.perm[start..stop];
        for (i, &t) in idx.iter().enumerate() {
            self.obs[i * od..(i + 1) * od].copy_from_slice(&buffer.obs[t * od..(t + 1) * od]);
            self.actions[i * ad..(i + 1) * ad]
                .copy_from_slice(&buffer.actions[t * ad..(t + 1) * ad]);
            self.log_probs[i] = buffer.log_probs[t];
            self.advantages[i] = buffer.advantages[t];
            self.returns[i] = buffer.returns[t];
            self.values[i] = buffer.values[t];
            // as coded: steps.py::value_loss_gae, sel = not_dones
            self.value_mask[i] = if mask_dones && buffer.ends[t].is_done() {
                0.0
            } else {
                1.0
            };
        }
        Minibatch {
            indices: idx,
            obs: &self.obs,
            actions: &self.actions,
            log_probs: &self.log_probs,
            advantages: &self.advantages,
            returns: &self.returns,
            values: &self.values,
            value_mask: &self.value_mask,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Five steps: a termination at t = 1 and a truncation at t = 3 (V(s_final) = 2), γ = 0.9,
    /// λ = 0.5 (γλ = 0.45), V(s_T) = 4.
    fn example() -> RolloutBuffer {
        let rewards = [1.0, 2.0, 0.0, 1.0, 3.0];
        let values = [0.5, 1.0, 2.0, 1.5, 1.0];
        let ends = [
            StepEnd::Continue,
            StepEnd::Terminated,
            StepEnd::Continue,
            StepEnd::Truncated { final_value: 2.0 },
            StepEnd::Continue,
        ];
        let mut b = RolloutBuffer::new(5, 1, 1);
        for t in 0..5 {
            b.push(&[t as f32], &[0.0], 0.0, rewards[t], values[t], ends[t]);
        }
        b
    }

    fn assert_close(got: &[f32], want: &[f64]) {
        assert_eq!(got.len(), want.len());
        for (i, (&g, &w)) in got.iter().zip(want).enumerate() {
            assert!((f64::from(g) - w).abs() < 1e-6, "[{i}]: {g} vs {w}");
        }
    }

    #[test]
    fn gae_correct_matches_hand_computation() {
        let mut b = example();
        b.compute_gae(4.0, 0.9, 0.5, GaeBootstrap::Correct);
        // t=4 continue, bootstrap V(s_T)=4: δ4 = 3 + 0.9·4 − 1 = 5.6,             A4 = 5.6
        // t=3 truncated, V(s_final)=2:      δ3 = 1 + 0.9·2 − 1.5 = 1.3,           A3 = 1.3
        // t=2 continue:                     δ2 = 0 + 0.9·1.5 − 2 = −0.65,  A2 = −0.65 + 0.45·1.3 = −0.065
        // t=1 terminated:                   δ1 = 2 − 1 = 1,                        A1 = 1
        // t=0 continue:                     δ0 = 1 + 0.9·1 − 0.5 = 1.4,    A0 = 1.4 + 0.45·1 = 1.85
        assert_close(b.advantages(), &[1.85, 1.0, -0.065, 1.3, 5.6]);
        // R = A + V
        assert_close(b.returns(), &[2.35, 2.0, 1.935, 2.8, 6.6]);
        assert_eq!(b.gae_mode(), Some(GaeBootstrap::Correct));
    }

    #[test]
    fn gae_atla_code_matches_hand_computation() {
        let mut b = example();
        // last_value is ignored: V(s_T) := V(s_4) = 1; the truncation is not bootstrapped.
        b.compute_gae(123.0, 0.9, 0.5, GaeBootstrap::AtlaCode);
        // t=4: δ4 = 3 + 0.9·1 − 1 = 2.9,   A4 = 2.9
        // t=3: δ3 = 1 − 1.5 = −0.5,        A3 = −0.5
        // t=2: δ2 = −0.65,                 A2 = −0.65 + 0.45·(−0.5) = −0.875
        // t=1: A1 = 1;  t=0: A0 = 1.85
        assert_close(b.advantages(), &[1.85, 1.0, -0.875, -0.5, 2.9]);
        assert_close(b.returns(), &[2.35, 2.0, 1.125, 1.0, 3.9]);
    }

    #[test]
    fn gae_without_dones_is_discounted_sum_of_deltas() {
        // λ = 1, V = 0: A_t is the discounted reward-to-go plus γ^{T−t} V(s_T).
        let mut b = RolloutBuffer::new(3, 1, 1);
        for _ in 0..3 {
            b.push(&[0.0], &[0.0], 0.0, 1.0, 0.0, StepEnd::Continue);
        }
        b.compute_gae(10.0, 0.5, 1.0, GaeBootstrap::Correct);
        // A2 = 1 + 0.5·10 = 6, A1 = 1 + 0.5·6 = 4, A0 = 1 + 0.5·4 = 3
        assert_close(b.advantages(), &[3.0, 4.0, 6.0]);
    }

    #[test]
    fn push_invalidates_advantages_and_clear_resets() {
        let mut b = example();
        b.compute_gae(0.0, 0.9, 0.5, GaeBootstrap::Correct);
        assert!(b.is_full());
        b.clear();
        assert!(b.is_empty() && b.gae_mode().is_none());
        b.push(&[0.0], &[0.0], 0.0, 0.0, 0.0, StepEnd::Continue);
        assert_eq!(b.len(), 1);
        assert!(b.gae_mode().is_none());
    }

    #[test]
    #[should_panic(expected = "full")]
    fn push_past_capacity_panics() {
        let mut b = example();
        b.push(&[0.0], &[0.0], 0.0, 0.0, 0.0, StepEnd::Continue);
    }

    #[test]
    fn shuffle_is_a_seeded_permutation() {
        let mut m = Minibatches::new();
        m.shuffle(100, &mut ChaCha8Rng::seed_from_u64(7));
        let first = m.permutation().to_vec();
        let mut sorted = first.clone();
        sorted.sort_unstable();
        assert_eq!(sorted, (0..100).collect::<Vec<_>>());
        assert_ne!(first, sorted, "a shuffle of 100 should move something");
        m.shuffle(100, &mut ChaCha8Rng::seed_from_u64(7));
        assert_eq!(m.permutation(), first.as_slice());
        m.shuffle(100, &mut ChaCha8Rng::seed_from_u64(8));
        assert_ne!(m.permutation(), first.as_slice());
    }

    #[test]
    fn gather_copies_rows_and_masks_dones_only_for_atla_code() {
        let mut b = example();
        b.compute_gae(4.0, 0.9, 0.5, GaeBootstrap::Correct);
        let mut m = Minibatches::new();
        m.shuffle(b.len(), &mut ChaCha8Rng::seed_from_u64(1));
        let perm = m.permutation().to_vec();
        let mut seen = Vec::new();
        for k in 0..3 {
            let mb = m.gather(&b, k, 2);
            assert_eq!(mb.len(), if k < 2 { 2 } else { 1 });
            for (i, &t) in mb.indices.iter().enumerate() {
                assert_eq!(mb.obs[i], t as f32);
                assert_eq!(mb.advantages[i], b.advantages()[t]);
                assert_eq!(mb.returns[i], b.returns()[t]);
                assert_eq!(mb.values[i], b.values()[t]);
                assert_eq!(mb.value_mask[i], 1.0);
                seen.push(t);
            }
        }
        assert_eq!(seen, perm);
        b.compute_gae(4.0, 0.9, 0.5, GaeBootstrap::AtlaCode);
        let mb = m.gather(&b, 0, 5);
        for (i, &t) in mb.indices.iter().enumerate() {
            let want = if t == 1 || t == 3 { 0.0 } else { 1.0 };
            assert_eq!(mb.value_mask[i], want, "step {t}");
        }
    }
}
