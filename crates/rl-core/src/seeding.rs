//! Seeding: one run seed fans out into independent, named ChaCha8 streams (network init, update
//! noise, exploration, replay sampling, per-episode environment seeds), and a generator's exact
//! position can be saved and restored so a resumed run continues bit for bit.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The named random streams of a run; each gets its own seed from [`derive_seed`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u64)]
pub enum Stream {
    /// Network initialisation (and re-initialisation, e.g. PEBBLE's `reset_critic`).
    Init = 1,
    /// The noise ε of the agent's updates (reparameterised samples).
    Update = 2,
    /// Exploration: uniform seed-step actions and sampled actions in the environment.
    Act = 3,
    /// Replay-buffer minibatch indices.
    Sampler = 4,
    /// Training episode `k` resets the environment with `derive_seed(seed, Episode, k)`.
    Episode = 5,
    /// Evaluation episode `k` resets with `derive_seed(seed, EvalEpisode, k)`.
    EvalEpisode = 6,
    /// The policy's noise during an evaluation (only used in `ActMode::Sample`).
    EvalPolicy = 7,
    /// Warm-start episodes (`SacTrainer::warm_start`): episode `k` resets with
    /// `derive_seed(seed, Demo, k)`; its noise and cloning minibatches use `stream_rng(seed, Demo, 0/1)`.
    Demo = 8,
}

/// SplitMix64's finaliser: a bijective mix of 64 bits.
fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// The seed of item `index` of `stream` in a run seeded with `seed` (distinct streams and indices
/// give unrelated seeds; the same arguments always give the same seed).
pub fn derive_seed(seed: u64, stream: Stream, index: u64) -> u64 {
    let s = mix64(seed ^ 0x9e37_79b9_7f4a_7c15);
    let s = mix64(s ^ (stream as u64).wrapping_mul(0xd1b5_4a32_d192_ed03));
    mix64(s ^ index.wrapping_mul(0x8cb9_2ba7_2f3d_8dd7))
}

/// A ChaCha8 generator for item `index` of `stream` of the run `seed`.
pub fn stream_rng(seed: u64, stream: Stream, index: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(derive_seed(seed, stream, index))
}

/// The exact state of a [`ChaCha8Rng`]: its 32-byte key, stream id and word position (the
/// position is a decimal string because JSON numbers cannot hold a `u128`).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RngState {
    /// The key as 64 hex digits.
    pub seed: String,
    /// The ChaCha stream id.
    pub stream: u64,
    /// The position in 32-bit words, in decimal.
    pub word_pos: String,
}

impl RngState {
    /// The state of `rng`.
    pub fn of(rng: &ChaCha8Rng) -> RngState {
        let seed = rng.get_seed();
        RngState {
            seed: seed.iter().map(|b| format!("{b:02x}")).collect(),
            stream: rng.get_stream(),
            word_pos: rng.get_word_pos().to_string(),
        }
    }

    /// A generator in exactly this state; `None` if a field does not parse.
    pub fn restore(&self) -> Option<ChaCha8Rng> {
        if self.seed.len() != 64 || !self.seed.is_ascii() {
            return None;
        }
        let mut key = [0u8; 32];
        for (i, b) in key.iter_mut().enumerate() {
            *b = u8::from_str_radix(&self.seed[2 * i..2 * i + 2], 16).ok()?;
        }
        let pos: u128 = self.word_pos.parse().ok()?;
        let mut rng = ChaCha8Rng::from_seed(key);
        rng.set_stream(self.stream);
        rng.set_word_pos(pos);
        Some(rng)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngExt;

    #[test]
    fn streams_and_indices_differ_and_repeat() {
        let a = derive_seed(0, Stream::Episode, 0);
        assert_eq!(a, derive_seed(0, Stream::Episode, 0));
        assert_ne!(a, derive_seed(0, Stream::Episode, 1));
        assert_ne!(a, derive_seed(1, Stream::Episode, 0));
        assert_ne!(a, derive_seed(0, Stream::EvalEpisode, 0));
    }

    #[test]
    fn rng_state_round_trips_mid_block() {
        let mut rng = stream_rng(7, Stream::Update, 0);
        for _ in 0..13 {
            let _: u32 = rng.random();
        }
        let state = RngState::of(&rng);
        let json = serde_json::to_string(&state).unwrap();
        let mut back = serde_json::from_str::<RngState>(&json)
            .unwrap()
            .restore()
            .unwrap();
        for _ in 0..100 {
            assert_eq!(rng.random::<u64>(), back.random::<u64>());
        }
        let bad = RngState {
            seed: "zz".repeat(32),
            ..state
        };
        assert!(bad.restore().is_none());
    }
}
