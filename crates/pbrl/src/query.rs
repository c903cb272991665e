//! Query selection of [PEBBLE] / B-Pref (`reward_model.py`: `uniform_sampling`,
//! `disagreement_sampling`, `entropy_sampling`, `kcenter_*_sampling`): sample `large_batch × M`
//! candidate pairs, score them with the reward ensemble, keep M (docs/algorithm.md §3, table of
//! `feed_type`s).

use crate::error::Result;
use crate::preference::{PreferenceBuffer, QueryBatch, SegmentStarts, TrajectoryStore};
use crate::reward_model::RewardEnsemble;
use crate::state_entropy::pairwise_sq_distances;
use rand::Rng;
use serde::{Deserialize, Serialize};

/// How the M pairs of a feedback round are chosen (B-Pref `feed_type` 0–5).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum QuerySelection {
    /// 0: M pairs uniformly.
    Uniform,
    /// 1: the M of L·M candidates with the largest ensemble std of P[σ⁰ ≻ σ¹] (RAT config).
    #[default]
    Disagreement,
    /// 2: the M of L·M with the largest mean member entropy of the 2-way preference.
    Entropy,
    /// 3: greedy k-center over L·M on the segments' observations.
    KCenter,
    /// 4: top ½·L·M by disagreement, then k-center to M.
    KCenterDisagreement,
    /// 5: top ½·L·M by entropy, then k-center to M.
    KCenterEntropy,
}

impl QuerySelection {
    /// The B-Pref `feed_type` number.
    pub fn feed_type(self) -> u8 {
        match self {
            QuerySelection::Uniform => 0,
            QuerySelection::Disagreement => 1,
            QuerySelection::Entropy => 2,
            QuerySelection::KCenter => 3,
            QuerySelection::KCenterDisagreement => 4,
            QuerySelection::KCenterEntropy => 5,
        }
    }
}

/// Disagreement score per pair: the population std over members of p_m = P_m[σ⁰ ≻ σ¹].
pub fn disagreement_scores(probs: &[Vec<f64>]) -> Vec<f64> {
    let k = probs.len() as f64;
    let n = probs.first().map_or(0, Vec::len);
    (0..n)
        .map(|i| {
            let mu = probs.iter().map(|p| p[i]).sum::<f64>() / k;
            (probs.iter().map(|p| (p[i] - mu).powi(2)).sum::<f64>() / k).sqrt()
        })
        .collect()
}

/// Entropy score per pair: mean over members of |Σ_j p_j log p_j| of the 2-way preference.
pub fn entropy_scores(probs: &[Vec<f64>]) -> Vec<f64> {
    let k = probs.len() as f64;
    let n = probs.first().map_or(0, Vec::len);
    let h = |p: f64| {
        let q = 1.0 - p;
        let t = |x: f64| if x > 0.0 { x * x.ln() } else { 0.0 };
        (t(p) + t(q)).abs()
    };
    (0..n)
        .map(|i| probs.iter().map(|p| h(p[i])).sum::<f64>() / k)
        .collect()
}

/// Indices of the `m` largest scores (ties by index, descending score order).
pub fn top_m(scores: &[f64], m: usize) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..scores.len()).collect();
    idx.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]).then(a.cmp(&b)));
    idx.truncate(m);
    idx
}

/// The k-center feature of a candidate: obs of σ⁰ then obs of σ¹ (actions excluded).
fn obs_features(batch: &QueryBatch) -> Vec<f32> {
    let per = batch.segment_len * batch.obs_dim;
    let mut f = Vec::with_capacity(batch.len() * 2 * per);
    for i in 0..batch.len() {
        f.extend_from_slice(&batch.obs[0][i * per..(i + 1) * per]);
        f.extend_from_slice(&batch.obs[1][i * per..(i + 1) * per]);
    }
    f
}

/// Greedy k-center: `m` times, pick the candidate whose minimum distance to the labelled pairs of
/// `d` and to the already picked candidates is largest. Returns candidate indices in pick order.
pub fn kcenter_greedy(candidates: &QueryBatch, d: &PreferenceBuffer, m: usize) -> Vec<usize> {
    let n = candidates.len();
    let dim = 2 * candidates.segment_len * candidates.obs_dim;
    let feats = obs_features(candidates);
    let mut min_d2 = vec![f32::INFINITY; n];
    // Distances to D in blocks, so the [n, |D|] matrix is never held at once.
    let mut lab = Vec::new();
    let mut one = Vec::new();
    const BLOCK: usize = 512;
    for start in (0..d.len()).step_by(BLOCK) {
        let end = (start + BLOCK).min(d.len());
        lab.clear();
        for i in start..end {
            d.obs_feature(i, &mut one);
            lab.extend_from_slice(&one);
        }
        let dist = pairwise_sq_distances(&feats, n, &lab, end - start, dim);
        for (i, row) in dist.chunks_exact(end - start).enumerate() {
            min_d2[i] = row.iter().copied().fold(min_d2[i], f32::min);
        }
    }
    let mut picked = Vec::with_capacity(m.min(n));
    let mut taken = vec![false; n];
    for _ in 0..m.min(n) {
        let best = (0..n)
            .filter(|&i| !taken[i])
            .max_by(|&a, &b| min_d2[a].total_cmp(&min_d2[b]).then(b.cmp(&a)))
            .expect("fewer picks than candidates");
        taken[best] = true;
        picked.push(best);
        let f = &feats[best * dim..(best + 1) * dim];
        let dist = pairwise_sq_distances(&feats, n, f, 1, dim);
        for (md, dd) in min_d2.iter_mut().zip(dist) {
            *md = md.min(dd);
        }
    }
    picked
}

/// Draws and selects the `m` queries of one feedback round (`large_batch` = L).
#[allow(clippy::too_many_arguments)]
pub fn select_queries<R: Rng + ?Sized>(
    selection: QuerySelection,
    store: &TrajectoryStore,
    ensemble: &mut RewardEnsemble,
    d: &PreferenceBuffer,
    m: usize,
    large_batch: usize,
    segment_len: usize,
    starts: SegmentStarts,
    first_id: u64,
    rng: &mut R,
) -> Result<QueryBatch> {
    // K-center needs a labelled pair to measure distances from (B-Pref); fall back to uniform.
    let selection = match selection {
        QuerySelection::KCenter
        | QuerySelection::KCenterDisagreement
        | QuerySelection::KCenterEntropy
            if d.is_empty() =>
        {
            QuerySelection::Uniform
        }
        s => s,
    };
    if selection == QuerySelection::Uniform {
        return store.sample_pairs(m, segment_len, starts, first_id, rng);
    }
    let l = large_batch.max(1);
    let cand = store.sample_pairs(l * m, segment_len, starts, first_id, rng)?;
    let mut probs = || ensemble.pair_probabilities(&cand);
    let mut chosen = match selection {
        QuerySelection::Disagreement => top_m(&disagreement_scores(&probs()), m),
        QuerySelection::Entropy => top_m(&entropy_scores(&probs()), m),
        QuerySelection::KCenter => kcenter_greedy(&cand, d, m),
        QuerySelection::KCenterDisagreement | QuerySelection::KCenterEntropy => {
            let p = probs();
            let scores = if selection == QuerySelection::KCenterDisagreement {
                disagreement_scores(&p)
            } else {
                entropy_scores(&p)
            };
            let half = top_m(&scores, (l * m) / 2);
            let sub = cand.select(&half);
            kcenter_greedy(&sub, d, m)
                .into_iter()
                .map(|j| half[j])
                .collect()
        }
        QuerySelection::Uniform => unreachable!("handled above"),
    };
    chosen.truncate(m);
    let mut out = cand.select(&chosen);
    // Ids follow the order the teacher is asked in.
    for (j, id) in out.ids.iter_mut().enumerate() {
        *id = first_id + j as u64;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::preference::Answer;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn scores_and_top() {
        let probs = vec![
            vec![0.5, 0.9, 0.1],
            vec![0.5, 0.1, 0.1],
            vec![0.5, 0.5, 0.1],
        ];
        let d = disagreement_scores(&probs);
        assert_eq!(d[0], 0.0);
        assert!(d[1] > 0.3 && d[2] < 1e-12);
        let h = entropy_scores(&probs);
        assert!((h[0] - 2f64.ln()).abs() < 1e-12 && h[0] > h[1] && h[1] > h[2]);
        assert_eq!(top_m(&d, 1), vec![1]);
        assert_eq!(top_m(&h, 2), vec![0, 1]);
    }

    #[test]
    fn kcenter_spreads_picks() {
        // Candidates on a line at 0, 0.1, 5, 10; D holds a pair at 0: the first pick is 10, then 5.
        let mut cand = QueryBatch::new(1, 1, 1);
        for (i, x) in [0.0f32, 0.1, 5.0, 10.0].iter().enumerate() {
            cand.push_query(&crate::preference::Query {
                id: i as u64,
                obs: [&[*x], &[*x]],
                act: [&[0.0], &[0.0]],
                reward: [&[0.0], &[0.0]],
                start: [None, None],
            });
        }
        let mut d = PreferenceBuffer::new(10, 1, 1, 1).unwrap();
        d.put(&cand.select(&[0]), &[Answer::Prefer0]);
        assert_eq!(kcenter_greedy(&cand, &d, 2), vec![3, 2]);
    }

    #[test]
    fn select_returns_m_with_sequential_ids() {
        let mut store = TrajectoryStore::new(2, 1, 10).unwrap();
        for t in 0..400 {
            let x = t as f32 * 0.01;
            store.add(&[x, -x], &[x.sin()], x as f64, (t + 1) % 100 == 0);
        }
        let mut ens = RewardEnsemble::new(
            3,
            crate::RewardModelConfig {
                hidden_dim: 8,
                ..Default::default()
            },
            0,
        )
        .unwrap();
        let mut d = PreferenceBuffer::new(100, 10, 2, 1).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        for sel in [
            QuerySelection::Uniform,
            QuerySelection::Disagreement,
            QuerySelection::Entropy,
            QuerySelection::KCenter,
            QuerySelection::KCenterDisagreement,
            QuerySelection::KCenterEntropy,
        ] {
            let b = select_queries(
                sel,
                &store,
                &mut ens,
                &d,
                6,
                4,
                10,
                SegmentStarts::All,
                100,
                &mut rng,
            )
            .unwrap();
            assert_eq!(b.len(), 6, "{sel:?}");
            assert_eq!(b.ids, (100..106).collect::<Vec<u64>>());
            d.put(&b, &[Answer::Prefer0; 6]);
        }
    }
}
