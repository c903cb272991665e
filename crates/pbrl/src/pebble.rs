//! The PEBBLE loop ([PEBBLE] Alg. 1; B-Pref `train_PEBBLE.py`, RAT `train_RAT_mani.py:426-605`
//! without the attack): seed steps, unsupervised pre-training on the state-entropy reward, a
//! feedback round every `num_interact` steps until the label budget is spent, relabelling of the
//! whole replay buffer after each reward update, a critic reset after pre-training, and SAC on r̂.

use crate::error::{PbrlError, Result};
use crate::pebble_hooks::PlainPebble;
use crate::pebble_loop::Pebble;
use crate::preference::{LabelCounts, SegmentStarts};
use crate::query::QuerySelection;
use crate::reward_model::{RewardEnsemble, RewardModelConfig, RewardTrainStats};
use crate::state_entropy::RunningStatUpdate;
use crate::teacher::Teacher;
use envs::{Env, Info};
use rl_core::{ActMode, Policy, SacAgent, SacConfig, Stream, derive_seed, stream_rng};
use serde::{Deserialize, Serialize};

/// What the label budget `max_feedback` counts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FeedbackBudget {
    /// Every query put to the teacher, skipped ones included (as coded: `total_feedback +=
    /// mb_size`, docs/algorithm.md §9.11): the teacher's effort.
    #[default]
    Queries,
    /// Only stored labels (strict + equal): skipped queries cost nothing.
    Labels,
}

/// PEBBLE hyper-parameters. Defaults are the RAT intention policy's (`config/*.yaml`,
/// docs/algorithm.md §2–3 and §8); B-Pref's own PEBBLE defaults differ where noted.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PebbleConfig {
    /// Environment steps (`num_train_steps` 1e6).
    pub num_train_steps: u64,
    /// Uniform-random steps first (`num_seed_steps` 1000).
    pub num_seed_steps: u64,
    /// Unsupervised pre-training steps after the seed steps (`num_unsup_steps` 9000; PEBBLE 5000).
    pub num_unsup_steps: u64,
    /// Steps between feedback rounds (`num_interact` 5000).
    pub num_interact: u64,
    /// Label budget (`max_feedback` 7000; PEBBLE 1400).
    pub max_feedback: u64,
    /// What the budget counts.
    pub feedback_budget: FeedbackBudget,
    /// Queries per round M (`reward_batch` 128).
    pub reward_batch: usize,
    /// Segment length T (`segment` 50).
    pub segment: usize,
    /// Segment start distribution.
    pub segment_starts: SegmentStarts,
    /// Query selection after the first (uniform) round (`feed_type` 1; PEBBLE 0).
    pub feed_type: QuerySelection,
    /// Candidate factor L (`large_batch` 10).
    pub large_batch: usize,
    /// Finished episodes kept for queries (`max_size` 100).
    pub max_trajectories: usize,
    /// Capacity of the preference buffer D (5e5).
    pub preference_capacity: usize,
    /// SAC updates right after the critic reset (`reset_update` 100).
    pub reset_update: usize,
    /// k of the k-NN state entropy (`topK` 5).
    pub top_k: usize,
    /// The running-std update of the entropy normaliser (§9.8: fixed by default).
    pub entropy_stat_update: RunningStatUpdate,
    /// Replay capacity; `None` is `num_train_steps` (never wraps, as coded).
    pub replay_capacity: Option<usize>,
    /// Evaluate at the first episode boundary at or after every multiple of this (10000).
    pub eval_frequency: u64,
    /// Episodes per evaluation (10).
    pub num_eval_episodes: usize,
    /// The intention SAC agent (`config/agent/sac_aua.yaml`).
    pub sac: SacConfig,
    /// The reward ensemble.
    pub reward_model: RewardModelConfig,
}

impl Default for PebbleConfig {
    fn default() -> Self {
        // docs/algorithm.md §2 (schedule), §3 (reward model, queries), §4 (intention SAC).
        PebbleConfig {
            num_train_steps: 1_000_000,
            num_seed_steps: 1000,
            num_unsup_steps: 9000,
            num_interact: 5000,
            max_feedback: 7000,
            feedback_budget: FeedbackBudget::Queries,
            reward_batch: 128,
            segment: 50,
            segment_starts: SegmentStarts::All,
            feed_type: QuerySelection::Disagreement,
            large_batch: 10,
            max_trajectories: 100,
            preference_capacity: 500_000,
            reset_update: 100,
            top_k: 5,
            entropy_stat_update: RunningStatUpdate::Fixed,
            replay_capacity: None,
            eval_frequency: 10_000,
            num_eval_episodes: 10,
            sac: SacConfig::intention(),
            reward_model: RewardModelConfig::default(),
        }
    }
}

impl PebbleConfig {
    /// A pendulum-sized setting (the one pbrl's PEBBLE learning test checks): SAC 2×128 ReLU
    /// (batch 128, the intention's learning rates), a reward ensemble of 3 × (3×64), 1000 seed
    /// steps, 2000 unsupervised steps, a round of 100 disagreement queries every 2000 steps up to
    /// 500, segments of 50, evaluation every 5000 steps over 10 episodes, 30 000 steps.
    pub fn pendulum() -> Self {
        PebbleConfig {
            num_train_steps: 30_000,
            num_seed_steps: 1000,
            num_unsup_steps: 2000,
            num_interact: 2000,
            max_feedback: 500,
            reward_batch: 100,
            segment: 50,
            feed_type: QuerySelection::Disagreement,
            large_batch: 10,
            eval_frequency: 5000,
            num_eval_episodes: 10,
            sac: SacConfig {
                hidden_dim: 128,
                hidden_depth: 2,
                batch_size: 128,
                ..SacConfig::intention()
            },
            reward_model: RewardModelConfig {
                hidden_dim: 64,
                ..RewardModelConfig::default()
            },
            ..PebbleConfig::default()
        }
    }

    /// Bytes the loop's buffers take at their largest, roughly: the replay buffer, the
    /// labelled segment pairs (at most `max_feedback`), the query candidates, and the SAC and
    /// reward-model batches.
    pub fn memory_bytes(&self, obs_dim: usize, act_dim: usize) -> u128 {
        let capacity = self
            .replay_capacity
            .unwrap_or(self.num_train_steps.max(1) as usize);
        let pair = 2 * self.segment as u128 * (obs_dim + act_dim + 1) as u128 * 4;
        let labels = (self.max_feedback as u128).min(self.preference_capacity as u128);
        let reward_width = (self.reward_model.hidden_dim * self.reward_model.hidden_depth) as u128;
        rl_core::ReplayBuffer::bytes_for(capacity, obs_dim, act_dim)
            + labels * pair
            + self.large_batch.max(1) as u128 * self.reward_batch as u128 * pair
            + self.sac.update_bytes(obs_dim, act_dim)
            + self.reward_model.train_batch_size as u128
                * self.segment as u128
                * 2
                * reward_width
                * 4
                * 8
    }

    /// Checks the schedule's values.
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("num_interact", self.num_interact as usize),
            ("reward_batch", self.reward_batch),
            ("segment", self.segment),
            ("large_batch", self.large_batch),
            ("eval_frequency", self.eval_frequency as usize),
            ("top_k", self.top_k),
        ];
        for (k, v) in positive {
            if v == 0 {
                return Err(PbrlError::config(k, "must be at least 1"));
            }
        }
        self.sac.validate()?;
        self.reward_model.validate()?;
        Ok(())
    }

    /// The step of the first feedback round (seed + unsupervised steps).
    pub fn first_feedback_step(&self) -> u64 {
        self.num_seed_steps + self.num_unsup_steps
    }
}

/// One point of the reward trace along an evaluation episode (the paper's Figure 9).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct RewardTracePoint {
    /// Step in the episode.
    pub t: usize,
    /// The environment's (teacher's) reward.
    pub true_reward: f64,
    /// The ensemble-mean r̂(s, a).
    pub learned_reward: f64,
    /// The ensemble's disagreement: the (population) std across members of r̂ₘ(s, a), each
    /// member first centred on its own mean along the episode (a member's offset is arbitrary).
    pub learned_std: f64,
}

/// One feedback round.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct FeedbackRound {
    /// Environment step of the round.
    pub step: u64,
    /// 0-based round.
    pub round: usize,
    /// Queries asked.
    pub queries: usize,
    /// Labels stored this round (strict + equal).
    pub stored: usize,
    /// Label counts after the round.
    pub counts: LabelCounts,
    /// Reward training.
    pub train: RewardTrainStats,
}

/// A progress event of [`run_pebble`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum PebbleProgress {
    /// A training episode ended.
    Episode {
        /// Environment step.
        step: u64,
        /// Its true (environment) return.
        true_return: f64,
    },
    /// A feedback round finished.
    Feedback(FeedbackRound),
    /// An evaluation finished.
    Eval {
        /// Environment step.
        step: u64,
        /// Mean true return of the deterministic policy.
        mean_return: f64,
    },
}

/// Serializable results of a run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PebbleStats {
    /// Environment steps taken.
    pub steps: u64,
    /// Stored labels (strict + equal).
    pub labels_used: u64,
    /// What the teacher was asked and answered.
    pub label_counts: LabelCounts,
    /// Every feedback round.
    pub rounds: Vec<FeedbackRound>,
    /// (step, mean true return) of each evaluation, the final one last.
    pub evals: Vec<(u64, f64)>,
    /// Mean true return of the final evaluation.
    pub final_mean_return: f64,
    /// True and learned reward along one deterministic evaluation episode at the end.
    pub reward_trace: Vec<RewardTracePoint>,
    /// Pearson correlation of the two rewards along that episode.
    pub reward_correlation: f64,
}

/// The results of [`run_pebble`]: statistics, the trained agent and reward model.
#[derive(Debug)]
pub struct PebbleReport {
    /// The statistics.
    pub stats: PebbleStats,
    /// The trained intention agent.
    pub agent: SacAgent,
    /// The learned reward r̂ψ.
    pub reward_model: RewardEnsemble,
}

impl PebbleReport {
    /// Stored labels (strict + equal).
    pub fn labels_used(&self) -> u64 {
        self.stats.labels_used
    }
}

/// Runs PEBBLE on `env` (actions in [−1, 1]: wrap bounded tasks in `envs::RescaleAction`) with
/// labels from `teacher`, calling `progress` at every episode end, feedback round and evaluation.
/// The teacher reward is the environment's reward. This is [`Pebble`] with [`PlainPebble`]
/// hooks, run to `num_train_steps`, then a final evaluation and a reward trace.
pub fn run_pebble<E: Env, T: Teacher + ?Sized>(
    env: &mut E,
    teacher: &mut T,
    config: &PebbleConfig,
    seed: u64,
    progress: &mut dyn FnMut(&PebbleProgress),
) -> Result<PebbleReport> {
    let mut pebble = Pebble::new(env.observation_dim(), env.action_dim(), config, seed)?;
    pebble.run_until(
        env,
        teacher,
        &mut PlainPebble,
        config.num_train_steps,
        progress,
    )?;
    let last = pebble.final_evaluation(env, &mut PlainPebble, progress)?;
    let steps = pebble.step();
    let counts = pebble.preferences().counts();
    let rounds = pebble.rounds().to_vec();
    let evals = pebble
        .evaluations()
        .iter()
        .map(|(step, e)| (*step, e.return_mean))
        .collect();
    let (mut agent, mut ensemble) = pebble.into_parts();
    let reward_trace = trace_episode(
        env,
        &mut agent,
        &mut ensemble,
        derive_seed(seed, Stream::EvalEpisode, u64::MAX),
    )?;
    Ok(PebbleReport {
        stats: PebbleStats {
            steps,
            labels_used: counts.stored(),
            label_counts: counts,
            rounds,
            evals,
            final_mean_return: last.return_mean,
            reward_correlation: reward_correlation(&reward_trace),
            reward_trace,
        },
        agent,
        reward_model: ensemble,
    })
}

/// One deterministic episode of `agent` recording the environment's and the learned reward at
/// every step.
fn trace_episode<E: Env>(
    env: &mut E,
    agent: &mut SacAgent,
    ensemble: &mut RewardEnsemble,
    seed: u64,
) -> Result<Vec<RewardTracePoint>> {
    reward_trace(env, agent, ensemble, seed, &mut |step, _| step.reward)
}

/// One deterministic episode of `policy` (reset with `seed`) recording, at every step, the true
/// reward `true_reward(step, info)` (the environment's, or whatever the teacher scores) and the
/// ensemble's r̂(s, a) with its disagreement: the paper's Figure 9 along any policy's episode.
pub fn reward_trace<E: Env + ?Sized>(
    env: &mut E,
    policy: &mut dyn Policy,
    ensemble: &mut RewardEnsemble,
    seed: u64,
    true_reward: &mut dyn FnMut(&envs::Step, &Info) -> f64,
) -> Result<Vec<RewardTracePoint>> {
    let (od, ad) = (env.observation_dim(), env.action_dim());
    let (mut obs, mut next) = (vec![0.0f32; od], vec![0.0f32; od]);
    let mut action = vec![0.0f32; ad];
    let mut info = Info::new();
    let mut rng = stream_rng(seed, Stream::EvalPolicy, 0);
    env.reset(Some(seed), &mut obs, &mut info)?;
    policy.episode_start();
    let mut out = Vec::new();
    let mut x = Vec::with_capacity(od + ad);
    let k = ensemble.len();
    let mut members = vec![0.0f32; k];
    let mut all: Vec<f64> = Vec::new(); // [t][member]
    for t in 0.. {
        policy.act(&obs, ActMode::Deterministic, &mut rng, &mut action);
        let learned = ensemble.reward(&obs, &action) as f64;
        x.clear();
        x.extend_from_slice(&obs);
        x.extend_from_slice(&action);
        ensemble.predict_members_into(&x, 1, &mut members);
        all.extend(members.iter().map(|&v| v as f64));
        let s = env.step(&action, &mut next, &mut info)?;
        policy.observe_reward(s.reward);
        out.push(RewardTracePoint {
            t,
            true_reward: true_reward(&s, &info),
            learned_reward: learned,
            learned_std: 0.0,
        });
        std::mem::swap(&mut obs, &mut next);
        if s.done() {
            break;
        }
    }
    // Each member's r̂ is defined only up to its own offset (eq. (2) sees differences of segment
    // sums), so the disagreement is the std across members of r̂ₘ(t) − meanₜ r̂ₘ.
    let n = out.len() as f64;
    let offsets: Vec<f64> = (0..k)
        .map(|m| all.iter().skip(m).step_by(k).sum::<f64>() / n)
        .collect();
    for (p, row) in out.iter_mut().zip(all.chunks_exact(k)) {
        let centred = row.iter().zip(&offsets).map(|(v, o)| v - o);
        let mu = centred.clone().sum::<f64>() / k as f64;
        p.learned_std = (centred.map(|c| (c - mu).powi(2)).sum::<f64>() / k as f64).sqrt();
    }
    Ok(out)
}

/// Pearson correlation of the true and learned rewards (0 when either is constant).
pub fn reward_correlation(trace: &[RewardTracePoint]) -> f64 {
    let n = trace.len() as f64;
    if trace.len() < 2 {
        return 0.0;
    }
    let mx = trace.iter().map(|p| p.true_reward).sum::<f64>() / n;
    let my = trace.iter().map(|p| p.learned_reward).sum::<f64>() / n;
    let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
    for p in trace {
        let (x, y) = (p.true_reward - mx, p.learned_reward - my);
        sxy += x * y;
        sxx += x * x;
        syy += y * y;
    }
    if sxx == 0.0 || syy == 0.0 {
        0.0
    } else {
        sxy / (sxx * syy).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::preference::{Answer, QueryBatch};
    use crate::teacher::{ScriptedTeacher, TeacherConfig, TeacherContext};
    use rand_chacha::ChaCha8Rng;

    fn tiny() -> PebbleConfig {
        PebbleConfig {
            num_train_steps: 1400,
            num_seed_steps: 200,
            num_unsup_steps: 200,
            num_interact: 300,
            max_feedback: 25,
            reward_batch: 10,
            segment: 20,
            large_batch: 3,
            reset_update: 5,
            eval_frequency: 1000,
            num_eval_episodes: 1,
            sac: SacConfig {
                hidden_dim: 16,
                hidden_depth: 2,
                batch_size: 16,
                ..SacConfig::intention()
            },
            reward_model: RewardModelConfig {
                hidden_dim: 8,
                max_epochs: 3,
                ..RewardModelConfig::default()
            },
            ..PebbleConfig::default()
        }
    }

    fn env() -> envs::RescaleAction<Box<dyn Env>> {
        let e = envs::make(
            "pendulum",
            &envs::EnvOptions {
                seed: 0,
                max_episode_steps: Some(100),
                ..Default::default()
            },
        )
        .unwrap();
        envs::RescaleAction::new(e).unwrap()
    }

    #[test]
    fn schedule_budget_and_determinism() {
        let c = tiny();
        let mut events = Vec::new();
        let mut teacher = ScriptedTeacher::new(TeacherConfig::scripted()).unwrap();
        let r = run_pebble(&mut env(), &mut teacher, &c, 3, &mut |p| {
            events.push(p.clone())
        })
        .unwrap();
        // Rounds at 400 (first, uniform), 700, 1000 (budget 25: 10 + 10 + 5).
        let steps: Vec<(u64, usize)> = r.stats.rounds.iter().map(|x| (x.step, x.queries)).collect();
        assert_eq!(steps, vec![(400, 10), (700, 10), (1000, 5)]);
        assert_eq!(r.labels_used(), 25);
        assert_eq!(r.stats.steps, 1400);
        assert_eq!(r.stats.evals.len(), 2, "{:?}", r.stats.evals);
        assert_eq!(r.stats.reward_trace.len(), 100);
        let stds: Vec<f64> = r.stats.reward_trace.iter().map(|p| p.learned_std).collect();
        assert!(stds.iter().all(|s| s.is_finite() && *s >= 0.0), "{stds:?}");
        assert!(
            stds.iter().any(|s| *s > 0.0),
            "members of other inits disagree"
        );
        assert!(
            events
                .iter()
                .any(|e| matches!(e, PebbleProgress::Episode { .. }))
        );
        let mut teacher = ScriptedTeacher::new(TeacherConfig::scripted()).unwrap();
        let again = run_pebble(&mut env(), &mut teacher, &c, 3, &mut |_| {}).unwrap();
        assert_eq!(again.stats, r.stats, "same seed, same run");
    }

    /// Skips every other query.
    struct HalfSkipper;
    impl Teacher for HalfSkipper {
        fn answer(
            &mut self,
            b: &QueryBatch,
            _: &TeacherContext,
            _: &mut ChaCha8Rng,
        ) -> Result<Vec<Answer>> {
            Ok((0..b.len())
                .map(|i| {
                    if i % 2 == 0 {
                        Answer::Skip
                    } else {
                        Answer::Prefer1
                    }
                })
                .collect())
        }
    }

    #[test]
    fn label_budget_counts_queries_or_labels() {
        let mut c = tiny();
        let r = run_pebble(&mut env(), &mut HalfSkipper, &c, 0, &mut |_| {}).unwrap();
        assert_eq!(r.stats.label_counts.asked, 25);
        assert_eq!((r.stats.label_counts.skipped, r.labels_used()), (13, 12));
        c.feedback_budget = FeedbackBudget::Labels;
        c.num_train_steps = 2000;
        let r = run_pebble(&mut env(), &mut HalfSkipper, &c, 0, &mut |_| {}).unwrap();
        // 5 labels per round of 10 queries at 400..1300 (20 labels), then 5 queries (2 labels) at
        // 1600 and 3 queries (1 label) at 1900: each round asks for at most the budget left.
        let asked: Vec<usize> = r.stats.rounds.iter().map(|x| x.queries).collect();
        assert_eq!(asked, vec![10, 10, 10, 10, 5, 3]);
        assert_eq!(r.labels_used(), 23);
    }

    #[test]
    fn config_serde_round_trip_and_unknown_field() {
        let c = PebbleConfig::default();
        let text = serde_json::to_string(&c).unwrap();
        assert_eq!(serde_json::from_str::<PebbleConfig>(&text).unwrap(), c);
        assert!(serde_json::from_str::<PebbleConfig>(r#"{"max_feedbak": 3}"#).is_err());
        let partial: PebbleConfig = serde_json::from_str(r#"{"max_feedback": 9000}"#).unwrap();
        assert_eq!(partial.max_feedback, 9000);
        assert_eq!(partial.reward_batch, 128);
    }
}
