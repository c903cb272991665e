//! Preference data of [PEBBLE] / B-Pref (`reward_model.py`): the trajectory store the queries are
//! drawn from (`add_data`, `:160-187`), segment-pair sampling (`get_queries`, `:315-351`) and the
//! preference buffer D of labelled pairs (`put_queries`), with every answer accounted for.

use crate::error::{PbrlError, Result};
use rand::{Rng, RngExt};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// Which start indices a segment may take inside an episode of length `H`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SegmentStarts {
    /// Every valid start, uniformly in {0, …, H − T}.
    #[default]
    All,
    /// As coded: `np.random.choice(len_traj - size_segment)`, uniformly in {0, …, H − T − 1}, so the
    /// segment ending at the last step is never drawn (`reward_model.py:333`).
    AsCoded,
}

/// One finished (or the open) episode: rows of s, a and the teacher's reward.
#[derive(Clone, Debug, Default)]
struct Episode {
    obs: Vec<f32>,
    act: Vec<f32>,
    reward: Vec<f64>,
}

impl Episode {
    fn len(&self) -> usize {
        self.reward.len()
    }
}

/// The trajectory store: the last `max_episodes` finished episodes plus the open one, each
/// transition carrying the **teacher** reward (B-Pref `add_data`: FIFO of 100 episodes).
#[derive(Clone, Debug)]
pub struct TrajectoryStore {
    obs_dim: usize,
    act_dim: usize,
    max_episodes: usize,
    finished: VecDeque<Episode>,
    open: Episode,
}

impl TrajectoryStore {
    /// An empty store for `max_episodes` finished episodes (B-Pref: `max_size = 100`).
    pub fn new(obs_dim: usize, act_dim: usize, max_episodes: usize) -> Result<TrajectoryStore> {
        if max_episodes == 0 {
            return Err(PbrlError::config("max_episodes", "must be at least 1"));
        }
        Ok(TrajectoryStore {
            obs_dim,
            act_dim,
            max_episodes,
            finished: VecDeque::new(),
            open: Episode::default(),
        })
    }

    /// Observation dimension.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Action dimension.
    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    /// Appends (s, a, r_teacher) to the open episode; `done` closes it (dropping the oldest
    /// finished episode past `max_episodes`).
    #[track_caller]
    pub fn add(&mut self, obs: &[f32], action: &[f32], teacher_reward: f64, done: bool) {
        assert_eq!(obs.len(), self.obs_dim, "TrajectoryStore::add: obs length");
        assert_eq!(
            action.len(),
            self.act_dim,
            "TrajectoryStore::add: action length"
        );
        self.open.obs.extend_from_slice(obs);
        self.open.act.extend_from_slice(action);
        self.open.reward.push(teacher_reward);
        if done {
            let ep = std::mem::take(&mut self.open);
            self.finished.push_back(ep);
            while self.finished.len() > self.max_episodes {
                self.finished.pop_front();
            }
        }
    }

    /// Finished episodes held.
    pub fn num_finished(&self) -> usize {
        self.finished.len()
    }

    /// Transitions in the finished episodes.
    pub fn num_finished_steps(&self) -> usize {
        self.finished.iter().map(Episode::len).sum()
    }

    /// Draws `pairs` segment pairs of `segment_len` steps: for each pair two episodes uniformly
    /// with replacement among the finished ones at least `segment_len` long (the open episode is
    /// excluded, as in `get_queries`), then two independent uniform starts. Both segments may come
    /// from the same episode. Query ids are `first_id, first_id + 1, …`.
    pub fn sample_pairs<R: Rng + ?Sized>(
        &self,
        pairs: usize,
        segment_len: usize,
        starts: SegmentStarts,
        first_id: u64,
        rng: &mut R,
    ) -> Result<QueryBatch> {
        if segment_len == 0 {
            return Err(PbrlError::config("segment", "must be at least 1"));
        }
        let min_len = match starts {
            SegmentStarts::All => segment_len,
            SegmentStarts::AsCoded => segment_len + 1,
        };
        let eligible: Vec<&Episode> = self
            .finished
            .iter()
            .filter(|e| e.len() >= min_len)
            .collect();
        if eligible.is_empty() {
            return Err(PbrlError::config(
                "segment",
                format!(
                    "no finished episode of at least {min_len} steps to draw segments of {segment_len} from"
                ),
            ));
        }
        let mut batch = QueryBatch::new(segment_len, self.obs_dim, self.act_dim);
        let pick = |rng: &mut R, batch: &mut QueryBatch, side: usize| {
            let ep = eligible[rng.random_range(0..eligible.len())];
            let n_starts = match starts {
                SegmentStarts::All => ep.len() - segment_len + 1,
                SegmentStarts::AsCoded => ep.len() - segment_len,
            };
            let s = rng.random_range(0..n_starts);
            batch.starts[side].push(s);
            let (od, ad) = (self.obs_dim, self.act_dim);
            for t in s..s + segment_len {
                batch.obs[side].extend_from_slice(&ep.obs[t * od..(t + 1) * od]);
                batch.act[side].extend_from_slice(&ep.act[t * ad..(t + 1) * ad]);
                batch.reward[side].push(ep.reward[t]);
            }
        };
        for i in 0..pairs {
            // σ⁰ and σ¹ episode/start draws interleave per pair (a fixed, documented order).
            pick(rng, &mut batch, 0);
            pick(rng, &mut batch, 1);
            batch.ids.push(first_id + i as u64);
        }
        Ok(batch)
    }
}

/// A batch of segment pairs (σ⁰, σ¹), row-major: `obs[side]` is `[pairs, T, obs_dim]`,
/// `act[side]` `[pairs, T, act_dim]`, `reward[side]` the teacher's per-step rewards `[pairs, T]`.
#[derive(Clone, Debug, PartialEq)]
pub struct QueryBatch {
    /// Segment length T.
    pub segment_len: usize,
    /// Observation dimension.
    pub obs_dim: usize,
    /// Action dimension.
    pub act_dim: usize,
    /// One id per pair (used by file-backed teachers to match answers).
    pub ids: Vec<u64>,
    /// Observations of σ⁰ and σ¹.
    pub obs: [Vec<f32>; 2],
    /// Actions of σ⁰ and σ¹.
    pub act: [Vec<f32>; 2],
    /// Teacher rewards of σ⁰ and σ¹.
    pub reward: [Vec<f64>; 2],
    /// The episode step each segment of σ⁰ and σ¹ starts at, one per pair (empty where the
    /// batch was built without them; shown to a person labelling, never learned from).
    pub starts: [Vec<usize>; 2],
}

/// One pair of a [`QueryBatch`], borrowed.
#[derive(Clone, Copy, Debug)]
pub struct Query<'a> {
    /// The query id.
    pub id: u64,
    /// Observations `[T, obs_dim]` of σ⁰ and σ¹.
    pub obs: [&'a [f32]; 2],
    /// Actions `[T, act_dim]` of σ⁰ and σ¹.
    pub act: [&'a [f32]; 2],
    /// Teacher rewards `[T]` of σ⁰ and σ¹.
    pub reward: [&'a [f64]; 2],
    /// The episode step each segment starts at, where the batch knows it.
    pub start: [Option<usize>; 2],
}

impl QueryBatch {
    /// An empty batch.
    pub fn new(segment_len: usize, obs_dim: usize, act_dim: usize) -> QueryBatch {
        QueryBatch {
            segment_len,
            obs_dim,
            act_dim,
            ids: Vec::new(),
            obs: [Vec::new(), Vec::new()],
            act: [Vec::new(), Vec::new()],
            reward: [Vec::new(), Vec::new()],
            starts: [Vec::new(), Vec::new()],
        }
    }

    /// Pairs in the batch.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// Whether the batch holds no pair.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }

    /// Pair `i`.
    #[track_caller]
    pub fn query(&self, i: usize) -> Query<'_> {
        let (t, od, ad) = (self.segment_len, self.obs_dim, self.act_dim);
        let o = |s: usize| &self.obs[s][i * t * od..(i + 1) * t * od];
        let a = |s: usize| &self.act[s][i * t * ad..(i + 1) * t * ad];
        let r = |s: usize| &self.reward[s][i * t..(i + 1) * t];
        Query {
            id: self.ids[i],
            obs: [o(0), o(1)],
            act: [a(0), a(1)],
            reward: [r(0), r(1)],
            start: [0, 1].map(|s| self.starts[s].get(i).copied()),
        }
    }

    /// The undiscounted teacher returns (R⁰, R¹) of pair `i`.
    pub fn returns(&self, i: usize) -> [f64; 2] {
        let q = self.query(i);
        [q.reward[0].iter().sum(), q.reward[1].iter().sum()]
    }

    /// The pairs at `indices`, in that order.
    pub fn select(&self, indices: &[usize]) -> QueryBatch {
        let mut out = QueryBatch::new(self.segment_len, self.obs_dim, self.act_dim);
        for &i in indices {
            out.push_query(&self.query(i));
        }
        out
    }

    /// Appends one pair (its lengths must match the batch's T and dims).
    #[track_caller]
    pub fn push_query(&mut self, q: &Query<'_>) {
        let t = self.segment_len;
        for s in 0..2 {
            assert_eq!(q.obs[s].len(), t * self.obs_dim, "push_query: obs length");
            assert_eq!(
                q.act[s].len(),
                t * self.act_dim,
                "push_query: action length"
            );
            assert_eq!(q.reward[s].len(), t, "push_query: reward length");
            self.obs[s].extend_from_slice(q.obs[s]);
            self.act[s].extend_from_slice(q.act[s]);
            self.reward[s].extend_from_slice(q.reward[s]);
            // Starts are kept only while every pair of the batch has one.
            match q.start[s] {
                Some(start) if self.starts[s].len() == self.ids.len() => self.starts[s].push(start),
                _ => self.starts[s].clear(),
            }
        }
        self.ids.push(q.id);
    }

    /// The reward-model input of side `side`: `[pairs · T, obs_dim + act_dim]` rows of s ⊕ a.
    pub fn sa_rows(&self, side: usize, out: &mut Vec<f32>) {
        let (od, ad) = (self.obs_dim, self.act_dim);
        out.clear();
        for (o, a) in self.obs[side]
            .chunks_exact(od)
            .zip(self.act[side].chunks_exact(ad))
        {
            out.extend_from_slice(o);
            out.extend_from_slice(a);
        }
    }
}

/// A teacher's answer to one query.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Answer {
    /// σ⁰ is preferred (B-Pref y = 0).
    Prefer0,
    /// σ¹ is preferred (B-Pref y = 1).
    Prefer1,
    /// Equally preferable (B-Pref y = −1, soft target (0.5, 0.5)).
    Equal,
    /// No answer: the pair is not stored.
    Skip,
}

impl Answer {
    /// The soft target P[σ¹ ≻ σ⁰] of a stored answer, with label smoothing `margin`
    /// (`onehot(y)·(1−2m) + m`, `reward_model.py:639-699`); `None` for [`Answer::Skip`].
    pub fn target(self, margin: f32) -> Option<f32> {
        match self {
            Answer::Prefer0 => Some(margin),
            Answer::Prefer1 => Some(1.0 - margin),
            Answer::Equal => Some(0.5),
            Answer::Skip => None,
        }
    }
}

/// Counts of every answer a preference buffer was given.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct LabelCounts {
    /// Queries put to a teacher.
    pub asked: u64,
    /// Answered with a strict preference.
    pub answered: u64,
    /// Of those, σ⁰ preferred.
    pub prefer0: u64,
    /// Of those, σ¹ preferred.
    pub prefer1: u64,
    /// Answered "equal".
    pub equal: u64,
    /// Skipped.
    pub skipped: u64,
}

impl LabelCounts {
    /// Labels stored (strict + equal).
    pub fn stored(&self) -> u64 {
        self.answered + self.equal
    }
}

/// The preference buffer D: a ring of labelled pairs (B-Pref capacity 5·10⁵, `put_queries`)
/// holding s ⊕ a rows of both segments and the answer.
#[derive(Clone, Debug)]
pub struct PreferenceBuffer {
    capacity: usize,
    segment_len: usize,
    obs_dim: usize,
    act_dim: usize,
    pairs: Vec<StoredPair>,
    next: usize,
    counts: LabelCounts,
}

/// One labelled pair in D.
#[derive(Clone, Debug)]
pub struct StoredPair {
    /// The query id.
    pub id: u64,
    /// s ⊕ a rows `[T, obs_dim + act_dim]` of σ⁰ and σ¹.
    pub sa: [Vec<f32>; 2],
    /// The teacher's answer (never [`Answer::Skip`]).
    pub answer: Answer,
}

impl PreferenceBuffer {
    /// An empty buffer of `capacity` pairs.
    pub fn new(
        capacity: usize,
        segment_len: usize,
        obs_dim: usize,
        act_dim: usize,
    ) -> Result<PreferenceBuffer> {
        if capacity == 0 {
            return Err(PbrlError::config(
                "preference_capacity",
                "must be at least 1",
            ));
        }
        Ok(PreferenceBuffer {
            capacity,
            segment_len,
            obs_dim,
            act_dim,
            pairs: Vec::new(),
            next: 0,
            counts: LabelCounts::default(),
        })
    }

    /// Segment length T.
    pub fn segment_len(&self) -> usize {
        self.segment_len
    }

    /// Width of an s ⊕ a row.
    pub fn input_dim(&self) -> usize {
        self.obs_dim + self.act_dim
    }

    /// Observation dimension.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Pairs stored.
    pub fn len(&self) -> usize {
        self.pairs.len()
    }

    /// Whether no pair is stored.
    pub fn is_empty(&self) -> bool {
        self.pairs.is_empty()
    }

    /// Stored pair `i` (insertion order until the ring wraps).
    pub fn pair(&self, i: usize) -> &StoredPair {
        &self.pairs[i]
    }

    /// Every answer given so far.
    pub fn counts(&self) -> LabelCounts {
        self.counts
    }

    /// Records the answers to `batch` (one per pair, in order): skips are counted, the rest stored.
    #[track_caller]
    pub fn put(&mut self, batch: &QueryBatch, answers: &[Answer]) {
        assert_eq!(
            batch.len(),
            answers.len(),
            "PreferenceBuffer::put: one answer per query"
        );
        assert_eq!(
            batch.segment_len, self.segment_len,
            "PreferenceBuffer::put: segment length"
        );
        let mut rows = Vec::new();
        for (i, &answer) in answers.iter().enumerate() {
            self.counts.asked += 1;
            match answer {
                Answer::Skip => {
                    self.counts.skipped += 1;
                    continue;
                }
                Answer::Equal => self.counts.equal += 1,
                Answer::Prefer0 => {
                    self.counts.answered += 1;
                    self.counts.prefer0 += 1;
                }
                Answer::Prefer1 => {
                    self.counts.answered += 1;
                    self.counts.prefer1 += 1;
                }
            }
            let one = batch.select(&[i]);
            let mut sa = [Vec::new(), Vec::new()];
            for (s, out) in sa.iter_mut().enumerate() {
                one.sa_rows(s, &mut rows);
                out.extend_from_slice(&rows);
            }
            let pair = StoredPair {
                id: batch.ids[i],
                sa,
                answer,
            };
            if self.pairs.len() < self.capacity {
                self.pairs.push(pair);
            } else {
                self.pairs[self.next] = pair;
            }
            self.next = (self.next + 1) % self.capacity;
        }
    }

    /// The observation part of pair `i` as a k-center feature: obs of σ⁰ then obs of σ¹,
    /// `[2 · T · obs_dim]` (actions excluded, as `reward_model.py` k-center does).
    pub fn obs_feature(&self, i: usize, out: &mut Vec<f32>) {
        out.clear();
        let d = self.input_dim();
        for s in 0..2 {
            for row in self.pairs[i].sa[s].chunks_exact(d) {
                out.extend_from_slice(&row[..self.obs_dim]);
            }
        }
    }

    /// Whether any stored answer is [`Answer::Equal`] (B-Pref then trains on soft labels).
    pub fn has_equal(&self) -> bool {
        self.counts.equal > 0
    }
}

impl TrajectoryStore {
    /// Writes the store's full state into `state` (under its current prefix): the finished
    /// episodes and the open one as `obs` `[steps, obs_dim]` and `act` `[steps, act_dim]`
    /// tensors, their lengths and the (exact, `f64`) teacher rewards.
    pub fn save_state(&self, state: &mut autodiff::StateDict) -> Result<()> {
        let episodes = self.finished.iter().chain(std::iter::once(&self.open));
        let (mut obs, mut act, mut reward, mut lens) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for e in episodes {
            obs.extend_from_slice(&e.obs);
            act.extend_from_slice(&e.act);
            reward.extend_from_slice(&e.reward);
            lens.push(e.len());
        }
        let n = reward.len();
        state.put_slice("obs", &obs, &[n, self.obs_dim])?;
        state.put_slice("act", &act, &[n, self.act_dim])?;
        state.put_value("reward", &reward)?;
        state.put_value("lens", &lens)?;
        Ok(())
    }

    /// Restores a state written by [`TrajectoryStore::save_state`] into this (same-sized) store.
    pub fn load_state(&mut self, state: &mut autodiff::StateDict) -> Result<()> {
        let lens: Vec<usize> = state.value("lens")?;
        let reward: Vec<f64> = state.value("reward")?;
        let n = reward.len();
        if lens.is_empty() || lens.iter().sum::<usize>() != n || lens.len() > self.max_episodes + 1
        {
            return Err(PbrlError::checkpoint(
                state.origin(),
                format!("trajectory store: episode lengths {lens:?} do not add up to {n} rewards"),
            ));
        }
        let (od, ad) = (self.obs_dim, self.act_dim);
        let obs = state.take_tensor("obs", &[n, od])?;
        let act = state.take_tensor("act", &[n, ad])?;
        let mut episodes = VecDeque::new();
        let mut start = 0;
        for len in lens {
            let end = start + len;
            episodes.push_back(Episode {
                obs: obs.data()[start * od..end * od].to_vec(),
                act: act.data()[start * ad..end * ad].to_vec(),
                reward: reward[start..end].to_vec(),
            });
            start = end;
        }
        self.open = episodes.pop_back().expect("at least one");
        self.finished = episodes;
        Ok(())
    }
}

impl PreferenceBuffer {
    /// Writes the buffer's full state into `state` (under its current prefix): the stored pairs'
    /// segments as `sa` `[pairs, 2, T·(obs_dim + act_dim)]`, their ids and answers, the ring
    /// position and the label counts.
    pub fn save_state(&self, state: &mut autodiff::StateDict) -> Result<()> {
        let width = self.segment_len * self.input_dim();
        let mut sa = Vec::with_capacity(self.pairs.len() * 2 * width);
        for p in &self.pairs {
            sa.extend_from_slice(&p.sa[0]);
            sa.extend_from_slice(&p.sa[1]);
        }
        state.put_slice("sa", &sa, &[self.pairs.len(), 2, width])?;
        let ids: Vec<u64> = self.pairs.iter().map(|p| p.id).collect();
        let answers: Vec<Answer> = self.pairs.iter().map(|p| p.answer).collect();
        state.put_value("ids", &ids)?;
        state.put_value("answers", &answers)?;
        state.put_value("next", &self.next)?;
        state.put_value("counts", &self.counts)?;
        Ok(())
    }

    /// Restores a state written by [`PreferenceBuffer::save_state`] into this (same-sized) buffer.
    pub fn load_state(&mut self, state: &mut autodiff::StateDict) -> Result<()> {
        let ids: Vec<u64> = state.value("ids")?;
        let answers: Vec<Answer> = state.value("answers")?;
        let next: usize = state.value("next")?;
        let counts: LabelCounts = state.value("counts")?;
        let n = ids.len();
        if answers.len() != n || n > self.capacity || next >= self.capacity {
            return Err(PbrlError::checkpoint(
                state.origin(),
                format!(
                    "preference buffer: {n} ids, {} answers, position {next}, capacity {}",
                    answers.len(),
                    self.capacity
                ),
            ));
        }
        let width = self.segment_len * self.input_dim();
        let sa = state.take_tensor("sa", &[n, 2, width])?;
        self.pairs = sa
            .data()
            .chunks_exact(2 * width.max(1))
            .take(n)
            .zip(ids.iter().zip(&answers))
            .map(|(rows, (&id, &answer))| StoredPair {
                id,
                sa: [rows[..width].to_vec(), rows[width..].to_vec()],
                answer,
            })
            .collect();
        (self.next, self.counts) = (next, counts);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn store_with(episodes: usize, len: usize) -> TrajectoryStore {
        let mut s = TrajectoryStore::new(1, 1, 3).unwrap();
        for e in 0..episodes {
            for t in 0..len {
                let v = (e * 1000 + t) as f32;
                s.add(&[v], &[-v], v as f64, t + 1 == len);
            }
        }
        s
    }

    #[test]
    fn fifo_and_open_episode_excluded() {
        let mut s = store_with(5, 10);
        assert_eq!(s.num_finished(), 3);
        s.add(&[9.0], &[0.0], 0.0, false);
        let b = s
            .sample_pairs(
                200,
                4,
                SegmentStarts::All,
                7,
                &mut ChaCha8Rng::seed_from_u64(0),
            )
            .unwrap();
        assert_eq!(b.len(), 200);
        assert_eq!(b.ids[0], 7);
        let mut starts = std::collections::BTreeSet::new();
        for i in 0..b.len() {
            let q = b.query(i);
            for side in 0..2 {
                let first = q.obs[side][0] as usize;
                // Only episodes 2..4 survive the FIFO of 3; segments are consecutive steps.
                assert!(first / 1000 >= 2, "{first}");
                starts.insert(first % 1000);
                for t in 0..4 {
                    assert_eq!(q.obs[side][t] as usize, first + t);
                    assert_eq!(q.act[side][t], -q.obs[side][t]);
                }
            }
        }
        assert_eq!(
            starts.into_iter().collect::<Vec<_>>(),
            vec![0, 1, 2, 3, 4, 5, 6]
        );
        let b = s
            .sample_pairs(
                200,
                4,
                SegmentStarts::AsCoded,
                0,
                &mut ChaCha8Rng::seed_from_u64(0),
            )
            .unwrap();
        assert!((0..b.len()).all(|i| (b.query(i).obs[0][0] as usize % 1000) < 6));
    }

    #[test]
    fn no_long_enough_episode_is_an_error() {
        let s = store_with(2, 3);
        assert!(
            s.sample_pairs(
                1,
                4,
                SegmentStarts::All,
                0,
                &mut ChaCha8Rng::seed_from_u64(0)
            )
            .is_err()
        );
    }

    #[test]
    fn buffer_counts_every_answer_and_wraps() {
        let s = store_with(3, 10);
        let b = s
            .sample_pairs(
                4,
                2,
                SegmentStarts::All,
                0,
                &mut ChaCha8Rng::seed_from_u64(1),
            )
            .unwrap();
        let mut d = PreferenceBuffer::new(2, 2, 1, 1).unwrap();
        d.put(
            &b,
            &[
                Answer::Prefer0,
                Answer::Skip,
                Answer::Equal,
                Answer::Prefer1,
            ],
        );
        let c = d.counts();
        assert_eq!(
            (
                c.asked, c.answered, c.prefer0, c.prefer1, c.equal, c.skipped
            ),
            (4, 2, 1, 1, 1, 1)
        );
        assert_eq!(c.stored(), 3);
        assert_eq!(d.len(), 2);
        // The ring overwrote the oldest stored pair (id 0) with the third stored one (id 3).
        assert_eq!(d.pair(0).id, 3);
        assert_eq!(d.pair(1).id, 2);
        assert_eq!(d.pair(0).sa[0].len(), 2 * 2);
        assert!(d.has_equal());
    }
}
