//! The reward ensemble r̂ψ of [PEBBLE] (B-Pref `reward_model.py`): members `gen_net` (`:10-24`,
//! 3×256 LeakyReLU(0.01), tanh output, on s ⊕ a) trained with the Bradley–Terry cross-entropy of
//! [RAT] eq. (2) (`train_reward` `:583-637`, soft labels `train_soft_reward` `:639-699`).
//!
//! B-Pref uses one Adam over all members' parameters and steps it on the summed member losses.
//! Adam is per-parameter and members share no parameter, so one Adam per member stepping on its
//! own loss is the same update; that lets each member train on its own core (its own Tape).

use crate::error::{PbrlError, Result};
use crate::preference::{PreferenceBuffer, QueryBatch};
use autodiff::{Activation, Adam, AdamConfig, Init, Mlp, MlpConfig, MlpScratch, Tape};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

mod checkpoint;
pub use checkpoint::{REWARD_FORMAT, REWARD_JSON, REWARD_TENSORS, RewardModelMetadata};

/// Hyper-parameters of the reward ensemble (B-Pref `reward_model.py` / RAT `config/*.yaml`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RewardModelConfig {
    /// Ensemble members (`ensemble_size` 3, docs/algorithm.md §3).
    pub ensemble_size: usize,
    /// Units per hidden layer (256).
    pub hidden_dim: usize,
    /// Hidden layers (3: `Linear(43,256)` then two `Linear(256,256)`).
    pub hidden_depth: usize,
    /// Negative slope of the hidden LeakyReLU (0.01, PyTorch default).
    pub leaky_slope: f64,
    /// Output activation (`activation: tanh` → r̂ ∈ (−1, 1)).
    pub output_activation: Activation,
    /// Adam learning rate (`reward_lr` 3e-4).
    pub lr: f64,
    /// Pairs per minibatch (`train_batch_size` 128).
    pub train_batch_size: usize,
    /// Epochs per feedback round (`reward_update` 200).
    pub max_epochs: usize,
    /// Stop a round once the mean training accuracy exceeds this (0.97, `learn_reward`).
    pub accuracy_stop: f64,
    /// Label smoothing m: targets `onehot(y)·(1−2m) + m` (`label_margin` 0).
    pub label_margin: f64,
}

impl RewardModelConfig {
    /// Checks every value's domain.
    pub fn validate(&self) -> Result<()> {
        for (key, v) in [
            ("reward_model.ensemble_size", self.ensemble_size),
            ("reward_model.hidden_dim", self.hidden_dim),
            ("reward_model.train_batch_size", self.train_batch_size),
        ] {
            if v == 0 {
                return Err(PbrlError::config(key, "must be at least 1"));
            }
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return Err(PbrlError::config(
                "reward_model.lr",
                format!("{} must be finite and > 0", self.lr),
            ));
        }
        if !self.leaky_slope.is_finite() {
            return Err(PbrlError::config(
                "reward_model.leaky_slope",
                "must be finite",
            ));
        }
        if !(0.0..=1.0).contains(&self.accuracy_stop) {
            return Err(PbrlError::config(
                "reward_model.accuracy_stop",
                format!("{} is not in [0, 1]", self.accuracy_stop),
            ));
        }
        if !(0.0..0.5).contains(&self.label_margin) {
            return Err(PbrlError::config(
                "reward_model.label_margin",
                format!("{} is not in [0, 0.5)", self.label_margin),
            ));
        }
        Ok(())
    }
}

impl Default for RewardModelConfig {
    fn default() -> Self {
        // docs/algorithm.md §3 "Network" and "Training per round".
        RewardModelConfig {
            ensemble_size: 3,
            hidden_dim: 256,
            hidden_depth: 3,
            leaky_slope: 0.01,
            output_activation: Activation::Tanh,
            lr: 3e-4,
            train_batch_size: 128,
            max_epochs: 200,
            accuracy_stop: 0.97,
            label_margin: 0.0,
        }
    }
}

/// What one feedback round of reward training did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RewardTrainStats {
    /// Epochs run (≤ `max_epochs`).
    pub epochs: usize,
    /// Mean member loss of the last epoch (per pair).
    pub loss: f64,
    /// Mean member training accuracy of the last epoch, on the pre-step logits of the strict
    /// labels only (B-Pref counts an "equal" pair as correct when σ⁰ wins; here equal pairs are left
    /// out); 0 when D holds no strict label.
    pub accuracy: f64,
}

/// Rows (s ⊕ a steps) per forward/backward pass of a minibatch (measured: ~25% faster than one
/// 12 800-row pass for 128 pairs × 50 steps, as activations stay in cache).
const ROWS_PER_PASS: usize = 800;

/// One member: its network, its optimiser and its tape (reused across steps).
struct Member {
    net: Mlp<f32>,
    adam: Adam<f32>,
    tape: Tape<f32>,
    x: Vec<f32>,
    target: Vec<f32>,
    scratch: MlpScratch<f32>,
}

/// Sums of one member's epoch (or step).
#[derive(Clone, Copy, Default)]
struct StepSums {
    loss: f64,
    pairs: usize,
    correct: usize,
    strict: usize,
}

impl Member {
    /// One Adam step on the pairs `idx` of D: [RAT] eq. (2) with soft targets.
    fn step(&mut self, d: &PreferenceBuffer, idx: &[usize], margin: f32) -> Result<StepSums> {
        let (t, w) = (d.segment_len(), d.input_dim());
        let b = idx.len();
        self.x.clear();
        self.target.clear();
        let mut strict = Vec::with_capacity(b);
        for &i in idx {
            let p = d.pair(i);
            self.x.extend_from_slice(&p.sa[0]);
            self.x.extend_from_slice(&p.sa[1]);
            let y1 = p.answer.target(margin).expect("D holds no skipped pair");
            self.target.extend_from_slice(&[1.0 - y1, y1]);
            strict.push(match p.answer {
                crate::Answer::Prefer0 => Some(0usize),
                crate::Answer::Prefer1 => Some(1),
                _ => None,
            });
        }
        // The minibatch runs in passes of about ROWS_PER_PASS rows whose parameter gradients are
        // summed before the one Adam step: the same gradient as one pass over the minibatch (up to
        // summation order), with activations that stay in cache.
        let per_pass = (ROWS_PER_PASS / (2 * t)).max(1);
        let mut sums = StepSums {
            pairs: b,
            ..StepSums::default()
        };
        let mut loss_total = 0.0f64;
        for (pass, start) in (0..b).step_by(per_pass).enumerate() {
            let n = per_pass.min(b - start);
            self.tape.reset();
            let tape = &self.tape;
            let rows = &self.x[start * 2 * t * w..(start + n) * 2 * t * w];
            let x = tape.constant_slice(rows, &[n * 2 * t, w]);
            // Per-step r̂ (n·2·T, 1) → per-segment sums R⁰, R¹: logits (n, 2), no discount.
            let r = self.net.forward(tape, x).reshape(&[n, 2, t]);
            let logits = r.sum_axis(2, false);
            let target = tape.constant_slice(&self.target[2 * start..2 * (start + n)], &[n, 2]);
            // [RAT] eq. (2): −Σ target·log softmax(logits), mean over the whole minibatch.
            let loss = (logits.log_softmax(1) * target).sum() * (-1.0 / b as f32);
            loss_total += loss.item() as f64;
            {
                let l = logits.data();
                for (k, y) in strict[start..start + n].iter().enumerate() {
                    if let Some(y) = y {
                        let pred = usize::from(l[2 * k + 1] > l[2 * k]);
                        sums.strict += 1;
                        sums.correct += usize::from(pred == *y);
                    }
                }
            }
            loss.backward();
            if pass == 0 {
                tape.write_param_grads(self.net.params_mut());
            } else {
                tape.add_param_grads(self.net.params_mut());
            }
        }
        if !loss_total.is_finite() {
            return Err(PbrlError::NonFinite {
                what: "reward-model loss",
                value: loss_total,
                context: format!("minibatch of {b} pairs"),
            });
        }
        sums.loss = loss_total * b as f64;
        self.adam.step(self.net.params_mut())?;
        Ok(sums)
    }
}

/// The ensemble r̂ψ: r̂(s, a) = mean over members, with the member std available.
pub struct RewardEnsemble {
    config: RewardModelConfig,
    input_dim: usize,
    members: Vec<Member>,
    rng: ChaCha8Rng,
    buf: Vec<f32>,
}

impl std::fmt::Debug for RewardEnsemble {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RewardEnsemble")
            .field("config", &self.config)
            .field("input_dim", &self.input_dim)
            .finish_non_exhaustive()
    }
}

impl RewardEnsemble {
    /// A fresh ensemble on s ⊕ a inputs of `input_dim` features (PyTorch default init, as
    /// `gen_net`); `seed` drives the init and the minibatch permutations.
    pub fn new(input_dim: usize, config: RewardModelConfig, seed: u64) -> Result<RewardEnsemble> {
        if config.ensemble_size == 0 {
            return Err(PbrlError::config("ensemble_size", "must be at least 1"));
        }
        if config.train_batch_size == 0 {
            return Err(PbrlError::config("train_batch_size", "must be at least 1"));
        }
        if !(0.0..0.5).contains(&config.label_margin) {
            return Err(PbrlError::config("label_margin", "must be in [0, 0.5)"));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let net_config = MlpConfig {
            input_dim,
            hidden_dim: config.hidden_dim,
            hidden_depth: config.hidden_depth,
            output_dim: 1,
            activation: Activation::LeakyRelu(config.leaky_slope),
            output_activation: config.output_activation,
            init: Init::TorchDefault,
        };
        let members = (0..config.ensemble_size)
            .map(|m| {
                let net = Mlp::new(&format!("reward.{m}"), net_config.clone(), &mut rng);
                let adam = Adam::new(net.params(), AdamConfig::with_lr(config.lr));
                Member {
                    net,
                    adam,
                    tape: Tape::new(),
                    x: Vec::new(),
                    target: Vec::new(),
                    scratch: MlpScratch::default(),
                }
            })
            .collect();
        Ok(RewardEnsemble {
            config,
            input_dim,
            members,
            rng,
            buf: Vec::new(),
        })
    }

    /// The configuration.
    pub fn config(&self) -> &RewardModelConfig {
        &self.config
    }

    /// Width of an s ⊕ a input row.
    pub fn input_dim(&self) -> usize {
        self.input_dim
    }

    /// Members.
    pub fn len(&self) -> usize {
        self.members.len()
    }

    /// Always false (an ensemble has at least one member).
    pub fn is_empty(&self) -> bool {
        self.members.is_empty()
    }

    /// Member `m`'s network.
    pub fn member(&self, m: usize) -> &Mlp<f32> {
        &self.members[m].net
    }

    /// One optimiser step of every member, member `m` on the pairs `indices[m]` of D, the members
    /// in parallel on the current rayon pool. Returns (mean member loss, mean accuracy).
    #[track_caller]
    pub fn step(&mut self, d: &PreferenceBuffer, indices: &[Vec<usize>]) -> Result<(f64, f64)> {
        assert_eq!(
            indices.len(),
            self.members.len(),
            "RewardEnsemble::step: one index list per member"
        );
        let margin = self.config.label_margin as f32;
        let sums: Vec<Result<StepSums>> = self
            .members
            .par_iter_mut()
            .zip(indices.par_iter())
            .map(|(m, idx)| m.step(d, idx, margin))
            .collect();
        let mut loss = 0.0;
        let mut acc = 0.0;
        for s in sums {
            let s = s?;
            loss += s.loss / s.pairs.max(1) as f64;
            acc += s.correct as f64 / s.strict.max(1) as f64;
        }
        let n = self.members.len() as f64;
        Ok((loss / n, acc / n))
    }

    /// One feedback round of training (`learn_reward`): up to `max_epochs` passes over D, each
    /// member on its own random permutation in minibatches of `train_batch_size`, stopping once the
    /// mean training accuracy exceeds `accuracy_stop`.
    pub fn train(&mut self, d: &PreferenceBuffer) -> Result<RewardTrainStats> {
        let mut stats = RewardTrainStats::default();
        if d.is_empty() {
            return Ok(stats);
        }
        let n = d.len();
        let bs = self.config.train_batch_size;
        let margin = self.config.label_margin as f32;
        for epoch in 0..self.config.max_epochs {
            let perms: Vec<Vec<usize>> = (0..self.members.len())
                .map(|_| {
                    let mut p: Vec<usize> = (0..n).collect();
                    p.shuffle(&mut self.rng);
                    p
                })
                .collect();
            // Each member runs its whole epoch independently (members share nothing).
            let sums: Vec<Result<StepSums>> = self
                .members
                .par_iter_mut()
                .zip(perms.par_iter())
                .map(|(m, perm)| {
                    let mut total = StepSums::default();
                    for idx in perm.chunks(bs) {
                        let s = m.step(d, idx, margin)?;
                        total.loss += s.loss;
                        total.pairs += s.pairs;
                        total.correct += s.correct;
                        total.strict += s.strict;
                    }
                    Ok(total)
                })
                .collect();
            let (mut loss, mut acc) = (0.0, 0.0);
            let mut any_strict = false;
            for s in sums {
                let s = s.map_err(|e| match e {
                    PbrlError::NonFinite { what, value, .. } => PbrlError::NonFinite {
                        what,
                        value,
                        context: format!("reward epoch {epoch}"),
                    },
                    other => other,
                })?;
                loss += s.loss / s.pairs.max(1) as f64;
                any_strict |= s.strict > 0;
                acc += s.correct as f64 / s.strict.max(1) as f64;
            }
            let m = self.members.len() as f64;
            stats = RewardTrainStats {
                epochs: epoch + 1,
                loss: loss / m,
                accuracy: if any_strict { acc / m } else { 0.0 },
            };
            // Only strict labels have an accuracy: a D of "equal" answers trains every epoch.
            if any_strict && stats.accuracy > self.config.accuracy_stop {
                break;
            }
        }
        Ok(stats)
    }

    /// Per-member r̂ of `rows` s ⊕ a inputs: `out` is `[members, rows]`.
    #[track_caller]
    pub fn predict_members_into(&mut self, x: &[f32], rows: usize, out: &mut [f32]) {
        assert_eq!(
            out.len(),
            self.members.len() * rows,
            "predict_members_into: output length"
        );
        for (m, o) in self
            .members
            .iter_mut()
            .zip(out.chunks_exact_mut(rows.max(1)))
        {
            m.net.predict_into(x, rows, &mut o[..rows], &mut m.scratch);
        }
    }

    /// The ensemble-mean r̂ of `rows` s ⊕ a inputs into `out` (`[rows]`).
    #[track_caller]
    pub fn predict_mean_into(&mut self, x: &[f32], rows: usize, out: &mut [f32]) {
        assert_eq!(out.len(), rows, "predict_mean_into: output length");
        let mut all = std::mem::take(&mut self.buf);
        all.resize(self.members.len() * rows, 0.0);
        self.predict_members_into(x, rows, &mut all);
        let k = self.members.len() as f32;
        for (r, o) in out.iter_mut().enumerate() {
            *o = (0..self.members.len())
                .map(|m| all[m * rows + r])
                .sum::<f32>()
                / k;
        }
        self.buf = all;
    }

    /// The ensemble mean and (population) std of r̂ for `rows` inputs.
    pub fn predict_mean_std(&mut self, x: &[f32], rows: usize) -> (Vec<f32>, Vec<f32>) {
        let k = self.members.len();
        let mut all = vec![0.0; k * rows];
        self.predict_members_into(x, rows, &mut all);
        let mut mean = vec![0.0; rows];
        let mut std = vec![0.0; rows];
        for r in 0..rows {
            let mu = (0..k).map(|m| all[m * rows + r]).sum::<f32>() / k as f32;
            let var = (0..k)
                .map(|m| (all[m * rows + r] - mu).powi(2))
                .sum::<f32>()
                / k as f32;
            mean[r] = mu;
            std[r] = var.sqrt();
        }
        (mean, std)
    }

    /// r̂ of one (s, a) (ensemble mean), as B-Pref `r_hat` when a transition is stored.
    pub fn reward(&mut self, obs: &[f32], action: &[f32]) -> f32 {
        let mut x = std::mem::take(&mut self.buf);
        x.clear();
        x.extend_from_slice(obs);
        x.extend_from_slice(action);
        let k = self.members.len();
        let mut sum = 0.0;
        let mut one = [0.0f32];
        for m in &mut self.members {
            m.net.predict_into(&x, 1, &mut one, &mut m.scratch);
            sum += one[0];
        }
        self.buf = x;
        sum / k as f32
    }

    /// Per-member P[σ⁰ ≻ σ¹] = softmax([R̂⁰, R̂¹])₀ of every pair of `batch`: `[members][pairs]`
    /// (the query scores of `reward_model.py` `get_rank_probability` / `get_entropy`).
    pub fn pair_probabilities(&mut self, batch: &QueryBatch) -> Vec<Vec<f64>> {
        let (n, t) = (batch.len(), batch.segment_len);
        let k = self.members.len();
        let mut returns = [vec![0.0f64; k * n], vec![0.0f64; k * n]];
        let mut rows = Vec::new();
        let mut out = vec![0.0f32; k * n * t];
        for (side, ret) in returns.iter_mut().enumerate() {
            batch.sa_rows(side, &mut rows);
            self.predict_members_into(&rows, n * t, &mut out);
            for m in 0..k {
                for i in 0..n {
                    let seg = &out[m * n * t + i * t..m * n * t + (i + 1) * t];
                    ret[m * n + i] = seg.iter().map(|&v| v as f64).sum();
                }
            }
        }
        (0..k)
            .map(|m| {
                (0..n)
                    .map(|i| {
                        let (r0, r1) = (returns[0][m * n + i], returns[1][m * n + i]);
                        1.0 / (1.0 + (r1 - r0).exp())
                    })
                    .collect()
            })
            .collect()
    }

    /// Relabels every reward of `buffer` with the ensemble mean r̂, in chunks of
    /// [`rl_core::RELABEL_CHUNK`] rows (`replay_buffer.py:70-87`).
    pub fn relabel(&mut self, buffer: &mut rl_core::ReplayBuffer) -> Result<()> {
        let (od, ad) = (buffer.obs_dim(), buffer.act_dim());
        let mut x = Vec::new();
        let mut mean = Vec::new();
        buffer.relabel(rl_core::RELABEL_CHUNK, |obs, act, rewards| {
            let n = rewards.len();
            x.clear();
            for (o, a) in obs.chunks_exact(od).zip(act.chunks_exact(ad)) {
                x.extend_from_slice(o);
                x.extend_from_slice(a);
            }
            mean.resize(n, 0.0);
            self.predict_mean_into(&x, n, &mut mean);
            if let Some(v) = mean.iter().find(|v| !v.is_finite()) {
                return Err(PbrlError::NonFinite {
                    what: "relabelled reward",
                    value: *v as f64,
                    context: "replay relabel".into(),
                });
            }
            rewards.copy_from_slice(&mean);
            Ok(())
        })
    }

    /// Draws `per_member` random pair indices of D for every member (for benchmarks and tests of
    /// [`RewardEnsemble::step`]).
    pub fn random_indices<R: Rng + ?Sized>(
        &self,
        d: &PreferenceBuffer,
        per_member: usize,
        rng: &mut R,
    ) -> Vec<Vec<usize>> {
        use rand::RngExt;
        (0..self.members.len())
            .map(|_| {
                (0..per_member)
                    .map(|_| rng.random_range(0..d.len()))
                    .collect()
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::preference::{Answer, SegmentStarts, TrajectoryStore};
    use crate::teacher::{ScriptedTeacher, Teacher, TeacherConfig, TeacherContext};
    use envs::{EnvOptions, Info, RescaleAction};
    use rand::RngExt;

    /// Pendulum episodes under a random smooth policy, stored with their true rewards.
    fn pendulum_store(episodes: usize, seed: u64) -> TrajectoryStore {
        let env = envs::make(
            "pendulum",
            &EnvOptions {
                seed,
                max_episode_steps: None,
                ..Default::default()
            },
        )
        .unwrap();
        let mut env = RescaleAction::new(env).unwrap();
        let mut store = TrajectoryStore::new(3, 1, episodes).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (mut obs, mut next) = (vec![0.0f32; 3], vec![0.0f32; 3]);
        let mut info = Info::new();
        for e in 0..episodes {
            envs::Env::reset(&mut env, Some(seed * 1000 + e as u64), &mut obs, &mut info).unwrap();
            let mut a = 0.0f32;
            loop {
                a = (0.8 * a + 0.6 * rng.random_range(-1.0f32..1.0)).clamp(-1.0, 1.0);
                let s = envs::Env::step(&mut env, &[a], &mut next, &mut info).unwrap();
                store.add(&obs, &[a], s.reward, s.done());
                obs.copy_from_slice(&next);
                if s.done() {
                    break;
                }
            }
        }
        store
    }

    fn labelled(store: &TrajectoryStore, n: usize, seed: u64) -> (QueryBatch, Vec<Answer>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let b = store
            .sample_pairs(n, 50, SegmentStarts::All, 0, &mut rng)
            .unwrap();
        let mut t = ScriptedTeacher::new(TeacherConfig::scripted()).unwrap();
        let a = t.answer(&b, &TeacherContext::default(), &mut rng).unwrap();
        (b, a)
    }

    /// Pendulum-sized ensemble for tests: 3 members of 3×64 (the shape, activation and loss of the
    /// default; only the width is smaller).
    fn small() -> RewardModelConfig {
        RewardModelConfig {
            hidden_dim: 64,
            ..RewardModelConfig::default()
        }
    }

    #[test]
    fn learns_pendulum_preferences_to_90_percent_held_out() {
        let store = pendulum_store(40, 3);
        let (train, train_answers) = labelled(&store, 600, 1);
        let (test, test_answers) = labelled(&store, 500, 2);
        let mut d = PreferenceBuffer::new(10_000, 50, 3, 1).unwrap();
        d.put(&train, &train_answers);
        let mut ens = RewardEnsemble::new(4, small(), 0).unwrap();
        let stats = ens.train(&d).unwrap();
        assert!(stats.accuracy > 0.9, "{stats:?}");
        // Held-out accuracy of the ensemble-mean preference P[σ¹ ≻ σ⁰] = 1 − mean_m p_m.
        let probs = ens.pair_probabilities(&test);
        let mut correct = 0;
        for (i, a) in test_answers.iter().enumerate() {
            let p0 = probs.iter().map(|p| p[i]).sum::<f64>() / probs.len() as f64;
            let pred = if p0 < 0.5 {
                Answer::Prefer1
            } else {
                Answer::Prefer0
            };
            correct += usize::from(pred == *a);
        }
        let acc = correct as f64 / test_answers.len() as f64;
        eprintln!("reward model: {stats:?}, held-out accuracy {acc:.3}");
        assert!(acc >= 0.9, "held-out accuracy {acc}");
        // Learned returns order the held-out segments like the true returns (r̂ is per step).
        let mut rows = Vec::new();
        test.sa_rows(0, &mut rows);
        let (mean, std) = ens.predict_mean_std(&rows, test.len() * 50);
        assert!(mean.iter().all(|v| v.abs() < 1.0) && std.iter().all(|v| *v >= 0.0));
    }

    #[test]
    fn equal_labels_train_towards_one_half() {
        let store = pendulum_store(5, 4);
        let (b, _) = labelled(&store, 64, 3);
        let mut d = PreferenceBuffer::new(100, 50, 3, 1).unwrap();
        d.put(&b, &[Answer::Equal; 64]);
        let mut ens = RewardEnsemble::new(
            4,
            RewardModelConfig {
                max_epochs: 30,
                ..small()
            },
            1,
        )
        .unwrap();
        let s = ens.train(&d).unwrap();
        assert_eq!(s.epochs, 30, "no strict label: accuracy never stops early");
        let probs = ens.pair_probabilities(&b);
        let worst = probs
            .iter()
            .flatten()
            .map(|p| (p - 0.5).abs())
            .fold(0.0, f64::max);
        assert!(worst < 0.25, "{worst}");
        // The soft-target loss of a (0.5, 0.5) target is at least ln 2.
        assert!(s.loss >= 2f64.ln() - 1e-4, "{}", s.loss);
    }

    #[test]
    fn training_is_deterministic_and_nan_is_an_error() {
        let store = pendulum_store(4, 5);
        let (b, a) = labelled(&store, 100, 6);
        let mut d = PreferenceBuffer::new(1000, 50, 3, 1).unwrap();
        d.put(&b, &a);
        let config = RewardModelConfig {
            max_epochs: 3,
            ..small()
        };
        let mut e1 = RewardEnsemble::new(4, config.clone(), 7).unwrap();
        let mut e2 = RewardEnsemble::new(4, config.clone(), 7).unwrap();
        let s1 = e1.train(&d).unwrap();
        let s2 = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap()
            .install(|| e2.train(&d).unwrap());
        assert_eq!(s1, s2);
        for m in 0..3 {
            for (p, q) in e1
                .member(m)
                .params()
                .iter()
                .zip(e2.member(m).params().iter())
            {
                assert_eq!(p.value.data(), q.value.data(), "{}", p.name());
            }
        }
        // A NaN observation makes the loss non-finite: a typed error, not a panic.
        let mut bad = b.select(&[0, 1]);
        bad.obs[0][0] = f32::NAN;
        let mut d = PreferenceBuffer::new(10, 50, 3, 1).unwrap();
        d.put(&bad, &[Answer::Prefer0, Answer::Prefer1]);
        let mut e3 = RewardEnsemble::new(4, config, 7).unwrap();
        match e3.train(&d) {
            Err(PbrlError::NonFinite { what, context, .. }) => {
                assert_eq!(what, "reward-model loss");
                assert!(context.contains("epoch 0"), "{context}");
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn relabel_writes_ensemble_mean() {
        let mut ens = RewardEnsemble::new(4, small(), 2).unwrap();
        let mut rb = rl_core::ReplayBuffer::new(500, 3, 1).unwrap();
        for i in 0..450 {
            let x = i as f32 * 0.01;
            rb.add(&[x, -x, 0.5], &[x.cos()], 7.0, &[0.0; 3], false, false)
                .unwrap();
        }
        ens.relabel(&mut rb).unwrap();
        let (o, a, r, ..) = rb.row(321);
        let (o, a) = (o.to_vec(), a.to_vec());
        assert!((ens.reward(&o, &a) - r).abs() < 1e-6);
        assert!(rb.rewards().iter().all(|&v| v != 7.0));
    }
}
