//! Resuming inside an episode: [`OpenEpisode::replay`], the one way every resumable loop of the
//! workspace ([`crate::SacTrainer`], PEBBLE's loop) brings a fresh environment back to where a
//! checkpoint left it.
//!
//! Training episode k of a run resets its environment with `derive_seed(seed, Episode, k)` and
//! every transition goes into the replay buffer, so a checkpoint needs no environment state: the
//! open episode is reset with its seed and its stored actions are stepped again, each step
//! checked against the stored observations.

use crate::error::{Result, RlError};
use crate::replay_buffer::ReplayBuffer;
use crate::seeding::{Stream, derive_seed};
use envs::{Env, Info};

/// The episode a checkpoint was written in, as [`OpenEpisode::replay`] needs it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct OpenEpisode {
    /// The run's seed.
    pub seed: u64,
    /// The episode's index k (it was reset with `derive_seed(seed, Episode, k)`).
    pub index: u64,
    /// Steps taken in it: its transitions are the last `len` rows of the replay buffer.
    pub len: usize,
}

impl OpenEpisode {
    /// Resets `env` with the episode's seed and replays its stored actions, leaving the
    /// environment's current observation in `obs` (and its info in `info`).
    ///
    /// Fails with [`RlError::Config`] for `capacity_key` (the caller's name of the buffer's
    /// capacity) if the buffer holds fewer than `len` rows, and for `env` if a replayed step
    /// gives another observation than the stored one (the environment is not deterministic in
    /// its reset seed); environment errors pass through.
    pub fn replay(
        &self,
        env: &mut dyn Env,
        replay: &ReplayBuffer,
        capacity_key: &str,
        obs: &mut [f32],
        info: &mut Info,
    ) -> Result<()> {
        let n = self.len;
        let cap = replay.capacity();
        if n > replay.len() {
            return Err(RlError::config(
                capacity_key,
                format!("{cap} is smaller than the episode to resume ({n} steps)"),
            ));
        }
        env.reset(
            Some(derive_seed(self.seed, Stream::Episode, self.index)),
            obs,
            info,
        )?;
        for k in 0..n {
            let row = (replay.position() + cap - n + k) % cap;
            let (stored_obs, action, _, stored_next_obs, _, _) = replay.row(row);
            let mismatch = stored_obs != &*obs;
            env.step(action, obs, info)?;
            if mismatch || stored_next_obs != &*obs {
                return Err(RlError::config(
                    "env",
                    format!(
                        "replaying step {k} of the open episode gave other observations: the environment is not deterministic in its reset seed"
                    ),
                ));
            }
        }
        Ok(())
    }
}
