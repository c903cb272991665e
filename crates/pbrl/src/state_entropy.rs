//! The state-entropy intrinsic reward of [PEBBLE] §4.1 (unsupervised pre-training, after
//! APT / Liu & Abbeel 2021): r_int(s) = ‖s − s^k‖ / std_run, the distance to the k-th nearest
//! stored state, normalised by a running std (RAT `agent/sac_aua.py:15-28, 145-192`).
//!
//! Distances come from GEMM-based squared distances ‖a‖² + ‖b‖² − 2a·b over chunks of the stored
//! states (a no-grad Tape `matmul_t`, i.e. the autodiff GEMM), keeping the k smallest per row by
//! partial selection.

use autodiff::Tape;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Stored states per distance chunk.
pub const KNN_CHUNK: usize = 2048;

/// Which running-statistics update the normaliser uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RunningStatUpdate {
    /// The correct parallel update: mean ← mean + δ·n_b / n.
    #[default]
    Fixed,
    /// As coded (B-Pref `utils.py:274`, docs/algorithm.md §9.8): mean ← mean + δ + n_b / n.
    AsCoded,
}

/// The running mean and variance of the state-entropy intrinsic reward, B-Pref's
/// `TorchRunningMeanStd` (init mean 0, var 1, count 1e-4), updated with batch moments (unbiased
/// batch variance, as `torch.var`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct IntrinsicRewardStats {
    /// Running mean.
    pub mean: f64,
    /// Running variance.
    pub var: f64,
    /// Samples seen (starts at 1e-4).
    pub count: f64,
    /// The update rule.
    pub update_rule: RunningStatUpdate,
}

impl IntrinsicRewardStats {
    /// The initial statistics.
    pub fn new(update_rule: RunningStatUpdate) -> Self {
        IntrinsicRewardStats {
            mean: 0.0,
            var: 1.0,
            count: 1e-4,
            update_rule,
        }
    }

    /// Folds in a batch.
    pub fn update(&mut self, xs: &[f64]) {
        let n = xs.len();
        if n == 0 {
            return;
        }
        let bm = xs.iter().sum::<f64>() / n as f64;
        let bv = if n > 1 {
            xs.iter().map(|x| (x - bm).powi(2)).sum::<f64>() / (n - 1) as f64
        } else {
            0.0
        };
        let bc = n as f64;
        let delta = bm - self.mean;
        let tot = self.count + bc;
        let new_mean = match self.update_rule {
            RunningStatUpdate::Fixed => self.mean + delta * bc / tot,
            // as coded: utils.py:274
            RunningStatUpdate::AsCoded => self.mean + delta + bc / tot,
        };
        let m2 = self.var * self.count + bv * bc + delta * delta * self.count * bc / tot;
        self.mean = new_mean;
        self.var = m2 / tot;
        self.count = tot;
    }

    /// sqrt(var).
    pub fn std(&self) -> f64 {
        self.var.sqrt()
    }
}

/// For each of the `nq` query rows, the `k`-th smallest Euclidean distance (1-based) to the `ns`
/// stored rows (all `dim` wide, row-major). With queries drawn from the store, `k = topK + 1`
/// skips the query itself at distance 0, as `kthvalue(k+1)` does.
#[track_caller]
pub fn kth_nearest_distances(
    queries: &[f32],
    nq: usize,
    store: &[f32],
    ns: usize,
    dim: usize,
    k: usize,
) -> Vec<f32> {
    assert_eq!(
        queries.len(),
        nq * dim,
        "kth_nearest_distances: query length"
    );
    assert_eq!(store.len(), ns * dim, "kth_nearest_distances: store length");
    assert!(
        k >= 1 && k <= ns,
        "kth_nearest_distances: k = {k} with {ns} stored rows"
    );
    let sq = |rows: &[f32]| -> Vec<f32> {
        rows.chunks_exact(dim)
            .map(|r| r.iter().map(|v| v * v).sum())
            .collect()
    };
    let qn = sq(queries);
    let sn = sq(store);
    // best[i] holds row i's k smallest squared distances so far, ascending.
    let mut best = vec![f32::INFINITY; nq * k];
    let mut tape = Tape::<f32>::new();
    for start in (0..ns).step_by(KNN_CHUNK) {
        let end = (start + KNN_CHUNK).min(ns);
        let c = end - start;
        tape.reset();
        // dots = Q · S_chunkᵀ, [nq, c].
        let q = tape.constant_slice(queries, &[nq, dim]);
        let s = tape.constant_slice(&store[start * dim..end * dim], &[c, dim]);
        let prod = tape.no_grad(|| q.matmul_t(s, false, true));
        let dots = prod.data();
        let sn = &sn[start..end];
        best.par_chunks_mut(k)
            .zip(dots.par_chunks(c))
            .zip(qn.par_iter())
            .for_each(|((top, drow), &q2)| {
                for (j, &dot) in drow.iter().enumerate() {
                    let d2 = (q2 + sn[j] - 2.0 * dot).max(0.0);
                    if d2 < top[k - 1] {
                        // Insertion into the sorted top-k (partial selection).
                        let mut p = k - 1;
                        while p > 0 && top[p - 1] > d2 {
                            top[p] = top[p - 1];
                            p -= 1;
                        }
                        top[p] = d2;
                    }
                }
            });
        drop(dots);
    }
    best.chunks_exact(k).map(|top| top[k - 1].sqrt()).collect()
}

/// The normalised state-entropy reward of a batch: d_i / std_run, where d_i is the distance of
/// obs_i to its (top_k + 1)-th nearest stored obs (itself included), and `stats` is updated with
/// the batch first (as `update_state_ent` does). Returns r_int `[nq]`.
pub fn state_entropy_reward(
    batch_obs: &[f32],
    nq: usize,
    stored_obs: &[f32],
    ns: usize,
    dim: usize,
    top_k: usize,
    stats: &mut IntrinsicRewardStats,
) -> Vec<f32> {
    let d = kth_nearest_distances(batch_obs, nq, stored_obs, ns, dim, (top_k + 1).min(ns));
    let d64: Vec<f64> = d.iter().map(|&v| v as f64).collect();
    stats.update(&d64);
    let std = stats.std();
    d64.iter().map(|v| (v / std) as f32).collect()
}

/// Pairwise squared Euclidean distances `[na, nb]` between row sets (GEMM-based).
#[track_caller]
pub fn pairwise_sq_distances(a: &[f32], na: usize, b: &[f32], nb: usize, dim: usize) -> Vec<f32> {
    assert_eq!(a.len(), na * dim, "pairwise_sq_distances: a length");
    assert_eq!(b.len(), nb * dim, "pairwise_sq_distances: b length");
    if na == 0 || nb == 0 {
        return vec![0.0; na * nb];
    }
    let tape = Tape::<f32>::new();
    let (av, bv) = (
        tape.constant_slice(a, &[na, dim]),
        tape.constant_slice(b, &[nb, dim]),
    );
    let mut out = tape
        .no_grad(|| av.matmul_t(bv, false, true))
        .value()
        .data()
        .to_vec();
    let an: Vec<f32> = a
        .chunks_exact(dim.max(1))
        .map(|r| r.iter().map(|v| v * v).sum())
        .collect();
    let bn: Vec<f32> = b
        .chunks_exact(dim.max(1))
        .map(|r| r.iter().map(|v| v * v).sum())
        .collect();
    for (i, row) in out.chunks_exact_mut(nb).enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (an[i] + bn[j] - 2.0 * *v).max(0.0);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn brute(q: &[f32], s: &[f32], dim: usize, k: usize) -> Vec<f32> {
        q.chunks(dim)
            .map(|a| {
                let mut d: Vec<f64> = s
                    .chunks(dim)
                    .map(|b| {
                        a.iter()
                            .zip(b)
                            .map(|(x, y)| ((x - y) as f64).powi(2))
                            .sum::<f64>()
                            .sqrt()
                    })
                    .collect();
                d.sort_by(f64::total_cmp);
                d[k - 1] as f32
            })
            .collect()
    }

    #[test]
    fn knn_matches_brute_force() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let (dim, ns, nq) = (7, 5000, 64);
        let store: Vec<f32> = (0..ns * dim).map(|_| rng.random_range(-2.0..2.0)).collect();
        // Queries taken from the store (distance 0 to themselves) plus fresh points.
        let mut q: Vec<f32> = store[..(nq / 2) * dim].to_vec();
        q.extend((0..(nq / 2) * dim).map(|_| rng.random_range(-2.0f32..2.0)));
        for k in [1, 6] {
            let fast = kth_nearest_distances(&q, nq, &store, ns, dim, k);
            let slow = brute(&q, &store, dim, k);
            for (i, (f, s)) in fast.iter().zip(&slow).enumerate() {
                assert!(
                    (f - s).abs() < 2e-3 * (1.0 + s),
                    "row {i} k {k}: {f} vs {s}"
                );
            }
        }
        // k = 1 on a stored query is itself.
        assert!(kth_nearest_distances(&q, nq, &store, ns, dim, 1)[0] < 1e-3);
        let d = pairwise_sq_distances(&q[..dim], 1, &store[..3 * dim], 3, dim);
        assert!(
            d[0] < 1e-5
                && (d[1].sqrt() - brute(&q[..dim], &store[dim..2 * dim], dim, 1)[0]).abs() < 1e-3
        );
    }

    #[test]
    fn running_std_fixed_and_as_coded() {
        let xs: Vec<f64> = (0..100).map(|i| i as f64 * 0.1).collect();
        let mut fixed = IntrinsicRewardStats::new(RunningStatUpdate::Fixed);
        fixed.update(&xs);
        fixed.update(&xs);
        let mean = xs.iter().sum::<f64>() / 100.0;
        // Two identical batches: mean ≈ batch mean (prior count 1e-4 is negligible).
        assert!((fixed.mean - mean).abs() < 1e-4, "{}", fixed.mean);
        let var_b = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / 99.0;
        assert!((fixed.var - var_b).abs() < 1e-3, "{} vs {var_b}", fixed.var);
        let mut coded = IntrinsicRewardStats::new(RunningStatUpdate::AsCoded);
        coded.update(&xs);
        // mean + δ + n_b/n = 0 + 4.95 + ~1.
        assert!((coded.mean - (mean + 1.0)).abs() < 1e-4, "{}", coded.mean);
    }

    #[test]
    fn reward_is_distance_over_std() {
        let store: Vec<f32> = (0..20).map(|i| i as f32).collect();
        let mut stats = IntrinsicRewardStats::new(RunningStatUpdate::Fixed);
        let r = state_entropy_reward(&store[..4], 4, &store, 20, 1, 2, &mut stats);
        // 3rd-nearest including self: for 0 it is 2, for 1, 2, 3 it is 1.
        let d = [2.0, 1.0, 1.0, 1.0];
        let std = stats.std();
        for (ri, di) in r.iter().zip(d) {
            assert!((*ri as f64 - di / std).abs() < 1e-5);
        }
    }
}
