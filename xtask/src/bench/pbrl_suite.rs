//! Suite `pbrl`: one reward-ensemble update (B-Pref `train_reward`, docs/perf-anchors.md §5 (b): 3
//! members of 43 → 3×256 LeakyReLU → 1 tanh, 128 segment pairs × 50 steps, one optimiser step) and
//! the k-NN state-entropy reward of PEBBLE's pre-training (batch 512 against 10 000 stored 39-d
//! states, k = 5).

use super::{Record, Sampling, median_ms, with_threads};
use anyhow::Result;
use pbrl::{
    Answer, IntrinsicRewardStats, PreferenceBuffer, QueryBatch, RewardEnsemble, RewardModelConfig,
    RunningStatUpdate, state_entropy_reward,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

const SUITE: &str = "pbrl";
const OBS: usize = 39;
const ACT: usize = 4;
const PAIRS: usize = 128;
const SEG: usize = 50;

/// FLOPs of one ensemble update: forward + backward (2× forward, weight and input grads) of every
/// member on 2·PAIRS·SEG rows.
fn update_flop(config: &RewardModelConfig) -> f64 {
    let (i, h) = ((OBS + ACT) as f64, config.hidden_dim as f64);
    let macs = i * h + (config.hidden_depth as f64 - 1.0) * h * h + h;
    let rows = (2 * PAIRS * SEG) as f64;
    3.0 * 2.0 * macs * rows * config.ensemble_size as f64
}

/// D with PAIRS random pairs, and the ensemble.
fn setup() -> Result<(PreferenceBuffer, RewardEnsemble, Vec<Vec<usize>>)> {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut batch = QueryBatch::new(SEG, OBS, ACT);
    for i in 0..PAIRS {
        for s in 0..2 {
            batch.obs[s].extend((0..SEG * OBS).map(|_| rng.random_range(-1.0f32..1.0)));
            batch.act[s].extend((0..SEG * ACT).map(|_| rng.random_range(-1.0f32..1.0)));
            batch.reward[s].extend((0..SEG).map(|_| rng.random_range(-1.0f64..1.0)));
        }
        batch.ids.push(i as u64);
    }
    let answers: Vec<Answer> = (0..PAIRS)
        .map(|i| {
            let [a, b] = batch.returns(i);
            if a < b {
                Answer::Prefer1
            } else {
                Answer::Prefer0
            }
        })
        .collect();
    let mut d = PreferenceBuffer::new(PAIRS, SEG, OBS, ACT)?;
    d.put(&batch, &answers);
    let ens = RewardEnsemble::new(OBS + ACT, RewardModelConfig::default(), 0)?;
    let idx = vec![(0..PAIRS).collect::<Vec<usize>>(); ens.len()];
    Ok((d, ens, idx))
}

pub fn run(threads: &[usize], s: Sampling) -> Result<Vec<Record>> {
    let mut out = Vec::new();
    let flop = update_flop(&RewardModelConfig::default());
    // Few, long samples: one update is ~0.1–0.3 s.
    let long = Sampling {
        warmup: s.warmup.min(3),
        samples: s.samples.min(15),
    };
    for &t in threads {
        let ms = with_threads(t, || -> Result<f64> {
            let (d, mut ens, idx) = setup()?;
            let mut err = None;
            let ms = median_ms(long, 1, || {
                if let Err(e) = ens.step(&d, &idx) {
                    err = Some(e);
                }
            });
            match err {
                Some(e) => Err(e.into()),
                None => Ok(ms),
            }
        })??;
        out.push(Record::timing(
            SUITE,
            "reward_ensemble_update",
            t,
            ms,
            Some(flop),
        ));

        let knn_ms = with_threads(t, || {
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            let (nb, ns) = (512, 10_000);
            let store: Vec<f32> = (0..ns * OBS)
                .map(|_| rng.random_range(-1.0f32..1.0))
                .collect();
            let batch: Vec<f32> = store[..nb * OBS].to_vec();
            let mut stats = IntrinsicRewardStats::new(RunningStatUpdate::Fixed);
            median_ms(s, 1, || {
                let r = state_entropy_reward(&batch, nb, &store, ns, OBS, 5, &mut stats);
                std::hint::black_box(r);
            })
        })?;
        out.push(Record::timing(
            SUITE,
            "knn_entropy_b512_n10000",
            t,
            knn_ms,
            Some(2.0 * 512.0 * 10_000.0 * OBS as f64),
        ));
    }
    Ok(out)
}
