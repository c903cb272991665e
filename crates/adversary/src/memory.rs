//! Victims with memory (a Decision Transformer's context): what the victim saw of its episode.
//!
//! A [`crate::Victim`] with [`crate::Victim::memory`] `= W > 0` acts on its current observation
//! and the last W steps of its episode. The mechanism is one for every such victim:
//!
//! - [`EpisodeHistory`]: the live episode, owned by whoever steps the environment (the attacked
//!   victim of `battle attack`): per step the observation the victim *saw* (perturbed where a
//!   perturbation was applied), the action taken, the return before the step (the environment's
//!   true reward, summed) and the timestep. Reset per episode, serialisable for checkpoints.
//! - [`VictimLog`]: the same per-step record beside the replay buffer, row for row, so the
//!   context of any replay sample is *reconstructed* from the preceding rows of its episode
//!   (actions are read from the replay itself): obs_dim + 2 floats a row, not K·(obs + act + 2).
//! - [`HistoryBatch`]: the histories of a batch of samples, left-padded to W steps, as the batched
//!   [`crate::Victim::gaussian_in`] takes them (the inner and outer losses, PA-AD's actor).
//!
//! Memoryless victims (SAC) have W = 0: the history is empty, never allocated and never read.

use autodiff::{Float, StateDict};
use serde::{Deserialize, Serialize};

/// The last `window` steps of the current episode as the victim saw them (see the module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpisodeHistory {
    window: usize,
    obs_dim: usize,
    act_dim: usize,
    len: usize,
    obs: Vec<f32>,
    actions: Vec<f32>,
    returns: Vec<f64>,
    timesteps: Vec<u64>,
    step: u64,
    return_so_far: f64,
}

impl EpisodeHistory {
    /// An empty history of `window` steps (0: a memoryless victim; nothing is allocated).
    pub fn new(window: usize, obs_dim: usize, act_dim: usize) -> Self {
        EpisodeHistory {
            window,
            obs_dim,
            act_dim,
            len: 0,
            obs: vec![0.0; window * obs_dim],
            actions: vec![0.0; window * act_dim],
            returns: vec![0.0; window],
            timesteps: vec![0; window],
            step: 0,
            return_so_far: 0.0,
        }
    }

    /// Steps it can hold (the victim's memory W).
    pub fn window(&self) -> usize {
        self.window
    }

    /// Steps held (≤ W).
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when no earlier step is held (an episode's first step, or W = 0).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The current step's timestep τ (steps taken in the episode).
    pub fn step(&self) -> u64 {
        self.step
    }

    /// The sum of the environment's rewards so far in the episode.
    pub fn return_so_far(&self) -> f64 {
        self.return_so_far
    }

    /// Starts a new episode.
    pub fn reset(&mut self) {
        self.len = 0;
        self.step = 0;
        self.return_so_far = 0.0;
    }

    /// Records the step just taken: the observation the victim saw, the action taken and the
    /// environment's reward; drops the oldest step once W are held.
    pub fn push(&mut self, seen: &[f32], action: &[f32], reward: f64) {
        if self.window > 0 {
            let (od, ad) = (self.obs_dim, self.act_dim);
            if self.len == self.window {
                self.obs.copy_within(od.., 0);
                self.actions.copy_within(ad.., 0);
                self.returns.copy_within(1.., 0);
                self.timesteps.copy_within(1.., 0);
                self.len -= 1;
            }
            let i = self.len;
            self.obs[i * od..(i + 1) * od].copy_from_slice(&seen[..od]);
            self.actions[i * ad..(i + 1) * ad].copy_from_slice(&action[..ad]);
            self.returns[i] = self.return_so_far;
            self.timesteps[i] = self.step;
            self.len += 1;
        }
        self.return_so_far += reward;
        self.step += 1;
    }

    /// The observation seen at held step `i` (0 = oldest).
    pub fn obs(&self, i: usize) -> &[f32] {
        &self.obs[i * self.obs_dim..(i + 1) * self.obs_dim]
    }

    /// The action taken at held step `i`.
    pub fn action(&self, i: usize) -> &[f32] {
        &self.actions[i * self.act_dim..(i + 1) * self.act_dim]
    }

    /// The return before held step `i`.
    pub fn return_before(&self, i: usize) -> f64 {
        self.returns[i]
    }

    /// The timestep of held step `i`.
    pub fn timestep(&self, i: usize) -> u64 {
        self.timesteps[i]
    }
}

/// The histories of `rows` samples, each left-padded to `window` steps, followed by the current
/// step's return-before and timestep (see the module docs). Empty (`window` 0) for memoryless
/// victims.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct HistoryBatch<T> {
    /// Samples.
    pub rows: usize,
    /// W.
    pub window: usize,
    /// Observation length.
    pub obs_dim: usize,
    /// Action length.
    pub act_dim: usize,
    /// Seen observations `[rows, W, obs_dim]` (zeros on padding).
    pub obs: Vec<T>,
    /// Actions taken `[rows, W, act_dim]` (zeros on padding).
    pub actions: Vec<T>,
    /// Return before each step `[rows, W + 1]`, the current step last (0 on padding).
    pub returns: Vec<f64>,
    /// Timesteps `[rows, W + 1]`, the current step last (0 on padding).
    pub timesteps: Vec<usize>,
    /// Held steps per row (≤ W; the last `lens[r]` of the W slots).
    pub lens: Vec<usize>,
}

impl<T: Float> HistoryBatch<T> {
    /// No history (a memoryless victim, or every sample at its episode's start).
    pub fn empty() -> Self {
        HistoryBatch {
            rows: 0,
            window: 0,
            obs_dim: 0,
            act_dim: 0,
            obs: Vec::new(),
            actions: Vec::new(),
            returns: Vec::new(),
            timesteps: Vec::new(),
            lens: Vec::new(),
        }
    }

    /// True when it holds no row (callers then treat every sample as an episode's first step).
    pub fn is_empty(&self) -> bool {
        self.rows == 0
    }

    /// Zeroed buffers for `rows` samples (reused when the shape is unchanged).
    pub fn resize(&mut self, rows: usize, window: usize, obs_dim: usize, act_dim: usize) {
        (self.rows, self.window, self.obs_dim, self.act_dim) = (rows, window, obs_dim, act_dim);
        self.obs.clear();
        self.obs.resize(rows * window * obs_dim, T::ZERO);
        self.actions.clear();
        self.actions.resize(rows * window * act_dim, T::ZERO);
        self.returns.clear();
        self.returns.resize(rows * (window + 1), 0.0);
        self.timesteps.clear();
        self.timesteps.resize(rows * (window + 1), 0);
        self.lens.clear();
        self.lens.resize(rows, 0);
    }

    /// A one-row batch holding `h` (its current step last).
    pub fn set_episode(&mut self, h: &EpisodeHistory) {
        let (w, od, ad) = (h.window, h.obs_dim, h.act_dim);
        if self.rows != 1 || self.window != w || self.obs_dim != od || self.act_dim != ad {
            self.resize(1, w, od, ad);
        }
        let pad = w - h.len;
        self.obs[..pad * od].fill(T::ZERO);
        self.actions[..pad * ad].fill(T::ZERO);
        self.returns[..pad].fill(0.0);
        self.timesteps[..pad].fill(0);
        for i in 0..h.len {
            let slot = pad + i;
            for (d, &s) in self.obs[slot * od..(slot + 1) * od]
                .iter_mut()
                .zip(h.obs(i))
            {
                *d = T::from_f64(s as f64);
            }
            for (d, &s) in self.actions[slot * ad..(slot + 1) * ad]
                .iter_mut()
                .zip(h.action(i))
            {
                *d = T::from_f64(s as f64);
            }
            self.returns[slot] = h.returns[i];
            self.timesteps[slot] = h.timesteps[i] as usize;
        }
        self.returns[w] = h.return_so_far;
        self.timesteps[w] = h.step as usize;
        self.lens[0] = h.len;
    }
}

/// The per-step record of a victim with memory beside the replay buffer, row for row (see the
/// module docs): seen observation, return before the step, timestep.
#[derive(Clone, Debug, PartialEq)]
pub struct VictimLog {
    capacity: usize,
    obs_dim: usize,
    len: usize,
    pos: usize,
    seen: Vec<f32>,
    returns: Vec<f32>,
    timesteps: Vec<f32>,
}

impl VictimLog {
    /// A log of `capacity` rows (the replay buffer's) for `obs_dim`-dimensional observations;
    /// rows are allocated as they are written.
    pub fn new(capacity: usize, obs_dim: usize) -> Self {
        VictimLog {
            capacity,
            obs_dim,
            len: 0,
            pos: 0,
            seen: Vec::new(),
            returns: Vec::new(),
            timesteps: Vec::new(),
        }
    }

    /// Rows written (≤ capacity).
    pub fn len(&self) -> usize {
        self.len
    }

    /// True before the first row.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The row the next step goes to (the replay buffer's position, when in step with it).
    pub fn position(&self) -> usize {
        self.pos
    }

    /// Records the step that goes into the replay buffer's next row.
    pub fn record(&mut self, seen: &[f32], return_before: f64, timestep: u64) {
        if self.capacity == 0 {
            return;
        }
        let od = self.obs_dim;
        if self.pos == self.seen.len() / od.max(1) && self.len < self.capacity {
            self.seen.extend_from_slice(&seen[..od]);
            self.returns.push(return_before as f32);
            self.timesteps.push(timestep as f32);
        } else {
            self.seen[self.pos * od..(self.pos + 1) * od].copy_from_slice(&seen[..od]);
            self.returns[self.pos] = return_before as f32;
            self.timesteps[self.pos] = timestep as f32;
        }
        self.pos = (self.pos + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }

    /// How many rows ago row `i` was written (0 = the newest).
    fn age(&self, i: usize) -> usize {
        (self.pos + self.capacity - 1 - i) % self.capacity
    }

    /// The histories (W = `window` steps) of the replay rows `indices`: the preceding rows of
    /// the same episode, with their actions from `actions` (the replay's, `[capacity, act_dim]`).
    pub fn gather<T: Float>(
        &self,
        indices: &[usize],
        actions: &[f32],
        act_dim: usize,
        window: usize,
        out: &mut HistoryBatch<T>,
    ) {
        let od = self.obs_dim;
        out.resize(indices.len(), window, od, act_dim);
        for (r, &i) in indices.iter().enumerate() {
            let tau = self.timesteps[i] as usize;
            let mut held = 0;
            while held < window.min(tau) {
                let m = held + 1;
                let j = (i + self.capacity - m) % self.capacity;
                let same_episode = self.age(j) == self.age(i) + m
                    && self.age(j) < self.len
                    && self.timesteps[j] as usize + m == tau;
                if !same_episode {
                    break;
                }
                let slot = r * window + window - m;
                for (d, &s) in out.obs[slot * od..(slot + 1) * od]
                    .iter_mut()
                    .zip(&self.seen[j * od..(j + 1) * od])
                {
                    *d = T::from_f64(s as f64);
                }
                for (d, &s) in out.actions[slot * act_dim..(slot + 1) * act_dim]
                    .iter_mut()
                    .zip(&actions[j * act_dim..(j + 1) * act_dim])
                {
                    *d = T::from_f64(s as f64);
                }
                let slot = r * (window + 1) + window - m;
                out.returns[slot] = self.returns[j] as f64;
                out.timesteps[slot] = self.timesteps[j] as usize;
                held = m;
            }
            out.lens[r] = held;
            let cur = r * (window + 1) + window;
            out.returns[cur] = self.returns[i] as f64;
            out.timesteps[cur] = tau;
        }
    }

    /// Writes the log into `state` (under its current prefix).
    pub fn save_state(&self, state: &mut StateDict) -> autodiff::Result<()> {
        state.put_value("log", &[self.capacity, self.obs_dim, self.len, self.pos])?;
        if self.len > 0 {
            state.put_slice("seen", &self.seen, &[self.seen.len()])?;
            state.put_slice("returns", &self.returns, &[self.len])?;
            state.put_slice("timesteps", &self.timesteps, &[self.len])?;
        }
        Ok(())
    }

    /// Restores a log written by [`VictimLog::save_state`] for the same capacity and dimension.
    pub fn load_state(&mut self, state: &mut StateDict) -> autodiff::Result<()> {
        let [capacity, obs_dim, len, pos]: [usize; 4] = state.value("log")?;
        if (capacity, obs_dim) != (self.capacity, self.obs_dim)
            || len > capacity
            || pos >= capacity.max(1)
        {
            return Err(autodiff::Error::StateValue {
                path: state.origin().to_path_buf(),
                key: "log".into(),
                reason: format!(
                    "a victim log of {capacity} rows × {obs_dim} (length {len}, position {pos}); \
                     this run's is {} × {}",
                    self.capacity, self.obs_dim
                ),
            });
        }
        let (mut seen, mut returns, mut timesteps) = (Vec::new(), Vec::new(), Vec::new());
        if len > 0 {
            seen = state.take_tensor("seen", &[len * obs_dim])?.into_vec();
            returns = state.take_tensor("returns", &[len])?.into_vec();
            timesteps = state.take_tensor("timesteps", &[len])?.into_vec();
        }
        (self.len, self.pos) = (len, pos);
        (self.seen, self.returns, self.timesteps) = (seen, returns, timesteps);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_history_keeps_the_last_window_steps_and_the_running_return() {
        let mut h = EpisodeHistory::new(2, 1, 1);
        for t in 0..4 {
            h.push(&[t as f32], &[-(t as f32)], 1.5);
        }
        assert_eq!((h.len(), h.step(), h.return_so_far()), (2, 4, 6.0));
        assert_eq!((h.obs(0), h.obs(1)), (&[2.0][..], &[3.0][..]));
        assert_eq!((h.return_before(0), h.timestep(1)), (3.0, 3));
        h.reset();
        assert!(h.is_empty() && h.step() == 0);
        // W = 0 allocates nothing and only counts.
        let mut m = EpisodeHistory::new(0, 3, 2);
        m.push(&[1.0; 3], &[0.0; 2], 2.0);
        assert_eq!((m.len(), m.step(), m.return_so_far()), (0, 1, 2.0));
        assert!(m.obs.capacity() == 0);
    }

    #[test]
    fn the_log_reconstructs_what_the_live_history_held() {
        // Two episodes (lengths 5 and 4) into a ring of 6 rows: the second overwrites the first's
        // oldest rows, and no history reaches across an episode boundary or the ring's seam.
        let (cap, w) = (6, 3);
        let mut log = VictimLog::new(cap, 1);
        let mut actions = vec![0.0f32; cap];
        let mut lives = Vec::new();
        let mut rows = Vec::new();
        for len in [5, 4] {
            let mut h = EpisodeHistory::new(w, 1, 1);
            for t in 0..len {
                let (seen, a) = ([10.0 * len as f32 + t as f32], [t as f32 - 0.5]);
                let row = log.position();
                log.record(&seen, h.return_so_far(), h.step());
                actions[row] = a[0];
                let mut b = HistoryBatch::<f64>::empty();
                b.set_episode(&h);
                lives.push((row, b));
                rows.push(row);
                h.push(&seen, &a, 0.25 * t as f64);
            }
        }
        // Rows 3, 4 (episode 1, t = 3, 4) and 5, 0, 1, 2 (episode 2) are in the ring: a history
        // stops at an episode start or at a row already overwritten (episode 1's rows 0–2).
        let expected = [0, 1, 0, 1, 2, 3];
        for ((row, live), want) in lives[lives.len() - cap..].iter().zip(expected) {
            let mut b = HistoryBatch::<f64>::empty();
            log.gather(&[*row], &actions, 1, w, &mut b);
            assert_eq!(b.lens[0], want, "row {row}");
            assert_eq!(
                (b.timesteps[w], b.returns[w]),
                (live.timesteps[w], live.returns[w])
            );
            assert_eq!(b.obs[w - want..], live.obs[w - want..]);
            assert_eq!(b.actions[w - want..], live.actions[w - want..]);
            assert_eq!(b.returns[w - want..], live.returns[w - want..]);
            assert!(b.obs[..w - want].iter().all(|&v| v == 0.0));
        }
        assert_eq!(rows.len(), 9);
        let mut state = StateDict::new();
        log.save_state(&mut state).unwrap();
        let mut back = VictimLog::new(cap, 1);
        back.load_state(&mut state).unwrap();
        assert_eq!(back, log);
    }
}
