//! The PEBBLE loop ([PEBBLE] Alg. 1; B-Pref `train_PEBBLE.py`, RAT `train_RAT_mani.py:426-605`
//! without the attack): seed steps, unsupervised pre-training on the state-entropy reward, a
//! feedback round every `num_interact` steps until the label budget is spent, relabelling of the
//! whole replay buffer after each reward update, a critic reset after pre-training, and SAC on r̂.

use crate::error::{PbrlError, Result};
use crate::preference::{LabelCounts, PreferenceBuffer, SegmentStarts, TrajectoryStore};
use crate::query::{QuerySelection, select_queries};
use crate::reward_model::{RewardEnsemble, RewardModelConfig, RewardTrainStats};
use crate::state_entropy::{RunningMeanStd, RunningStatUpdate, state_entropy_reward};
use crate::teacher::{Teacher, TeacherContext};
use envs::{Env, Info};
use rand::RngExt;
use rl_core::{
    ActMode, Policy, ReplayBatch, ReplayBuffer, SacAgent, SacConfig, Stream, derive_seed,
    stream_rng,
};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

/// What the label budget `max_feedback` counts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FeedbackBudget {
    /// Every query put to the teacher, skipped ones included (as coded: `total_feedback +=
    /// mb_size`, algorithm.md §9.11): the teacher's effort.
    #[default]
    Queries,
    /// Only stored labels (strict + equal): skipped queries cost nothing.
    Labels,
}

/// PEBBLE hyper-parameters. Defaults are the RAT intention policy's (`config/*.yaml`,
/// algorithm.md §2–3 and §8); B-Pref's own PEBBLE defaults differ where noted.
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
        // algorithm.md §2 (schedule), §3 (reward model, queries), §4 (intention SAC).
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
/// The teacher reward is the environment's reward.
pub fn run_pebble<E: Env, T: Teacher + ?Sized>(
    env: &mut E,
    teacher: &mut T,
    config: &PebbleConfig,
    seed: u64,
    progress: &mut dyn FnMut(&PebbleProgress),
) -> Result<PebbleReport> {
    config.validate()?;
    let (od, ad) = (env.observation_dim(), env.action_dim());
    let c = config;
    let mut agent = SacAgent::new(od, ad, c.sac.clone(), seed)?;
    let mut ensemble = RewardEnsemble::new(
        od + ad,
        c.reward_model.clone(),
        derive_seed(seed, Stream::Init, 1),
    )?;
    let capacity = c
        .replay_capacity
        .unwrap_or(c.num_train_steps.max(1) as usize);
    let mut replay = ReplayBuffer::new(capacity, od, ad)?;
    let mut store = TrajectoryStore::new(od, ad, c.max_trajectories)?;
    let mut prefs = PreferenceBuffer::new(c.preference_capacity, c.segment, od, ad)?;
    let mut batch = ReplayBatch::new(c.sac.batch_size, od, ad);
    let mut act_rng = stream_rng(seed, Stream::Act, 0);
    let mut sampler = stream_rng(seed, Stream::Sampler, 0);
    let mut query_rng = stream_rng(seed, Stream::Sampler, 1);
    let mut teacher_rng = stream_rng(seed, Stream::Sampler, 2);
    let mut ent_stats = RunningMeanStd::new(c.entropy_stat_update);
    let (low, high) = (
        env.action_space().low().to_vec(),
        env.action_space().high().to_vec(),
    );

    let mut obs = vec![0.0f32; od];
    let mut next_obs = vec![0.0f32; od];
    let mut action = vec![0.0f32; ad];
    let mut info = Info::new();
    let mut last10: VecDeque<(f64, usize)> = VecDeque::with_capacity(10);
    let (mut ep_return, mut ep_len, mut episode) = (0.0f64, 0usize, 0u64);
    let mut done = true;
    let (mut interact, mut total_fb) = (0u64, 0u64);
    let mut next_eval = c.eval_frequency;
    let mut rounds = Vec::new();
    let mut evals = Vec::new();
    let first_fb = c.first_feedback_step();

    let mut feedback = |step: u64,
                        selection: QuerySelection,
                        ensemble: &mut RewardEnsemble,
                        prefs: &mut PreferenceBuffer,
                        store: &TrajectoryStore,
                        last10: &VecDeque<(f64, usize)>,
                        m: usize,
                        round: usize|
     -> Result<FeedbackRound> {
        let first_id = prefs.counts().asked;
        let queries = select_queries(
            selection,
            store,
            ensemble,
            prefs,
            m,
            c.large_batch,
            c.segment,
            c.segment_starts,
            first_id,
            &mut query_rng,
        )?;
        // B-Pref margin: mean of the last 10 true returns, scaled to a segment (× T / H).
        let margin = if last10.is_empty() {
            0.0
        } else {
            let n = last10.len() as f64;
            let mean_ret = last10.iter().map(|x| x.0).sum::<f64>() / n;
            let mean_len = last10.iter().map(|x| x.1 as f64).sum::<f64>() / n;
            mean_ret * c.segment as f64 / mean_len.max(1.0)
        };
        let answers = teacher.answer(
            &queries,
            &TeacherContext { round, margin },
            &mut teacher_rng,
        )?;
        if answers.len() != queries.len() {
            return Err(PbrlError::config(
                "teacher",
                format!(
                    "returned {} answers to {} queries",
                    answers.len(),
                    queries.len()
                ),
            ));
        }
        prefs.put(&queries, &answers);
        let stored = answers
            .iter()
            .filter(|a| **a != crate::Answer::Skip)
            .count();
        let train = ensemble.train(prefs)?;
        Ok(FeedbackRound {
            step,
            round,
            queries: queries.len(),
            stored,
            counts: prefs.counts(),
            train,
        })
    };

    let mut step = 0u64;
    while step < c.num_train_steps {
        if done {
            if step > 0 {
                progress(&PebbleProgress::Episode {
                    step,
                    true_return: ep_return,
                });
                if last10.len() == 10 {
                    last10.pop_front();
                }
                last10.push_back((ep_return, ep_len));
                if step >= next_eval {
                    let e = rl_core::evaluate(
                        env,
                        &mut agent,
                        c.num_eval_episodes,
                        ActMode::Deterministic,
                        derive_seed(seed, Stream::EvalEpisode, step),
                    )?;
                    evals.push((step, e.return_mean));
                    progress(&PebbleProgress::Eval {
                        step,
                        mean_return: e.return_mean,
                    });
                    while next_eval <= step {
                        next_eval += c.eval_frequency;
                    }
                }
            }
            env.reset(
                Some(derive_seed(seed, Stream::Episode, episode)),
                &mut obs,
                &mut info,
            )?;
            episode += 1;
            (ep_return, ep_len) = (0.0, 0);
        }
        // --- action (Alg. 1: uniform seed steps, then the policy's sample) ---
        if step < c.num_seed_steps {
            for ((a, lo), hi) in action.iter_mut().zip(&low).zip(&high) {
                *a = act_rng.random_range(*lo..=*hi);
            }
        } else {
            agent.act(&obs, ActMode::Sample, &mut act_rng, &mut action);
        }
        // --- learning ---
        if step == first_fb {
            // First feedback: uniform queries, relabel, reset the critic, `reset_update` updates.
            let m = c.reward_batch.min(c.max_feedback as usize).max(1);
            let r = feedback(
                step,
                QuerySelection::Uniform,
                &mut ensemble,
                &mut prefs,
                &store,
                &last10,
                m,
                0,
            )?;
            total_fb += budget_spent(c.feedback_budget, &r, m);
            rounds.push(r);
            progress(&PebbleProgress::Feedback(r));
            ensemble.relabel(&mut replay)?;
            agent.reset_critic();
            for i in 0..c.reset_update {
                replay.sample_into(&mut sampler, &mut batch)?;
                agent.update(&batch, i as u64)?; // gated on the loop index, as `update_after_reset`
            }
            interact = 0;
        } else if step > first_fb {
            if total_fb < c.max_feedback && interact >= c.num_interact {
                let m = c.reward_batch.min((c.max_feedback - total_fb) as usize);
                let r = feedback(
                    step,
                    c.feed_type,
                    &mut ensemble,
                    &mut prefs,
                    &store,
                    &last10,
                    m,
                    rounds.len(),
                )?;
                total_fb += budget_spent(c.feedback_budget, &r, m);
                rounds.push(r);
                progress(&PebbleProgress::Feedback(r));
                ensemble.relabel(&mut replay)?;
                interact = 0;
            }
            replay.sample_into(&mut sampler, &mut batch)?;
            agent.update(&batch, step)?;
        } else if step > c.num_seed_steps {
            // Unsupervised pre-training: SAC on the k-NN state entropy ([PEBBLE] §4.1).
            replay.sample_into(&mut sampler, &mut batch)?;
            let r = state_entropy_reward(
                &batch.obs,
                batch.batch_size,
                replay.observations(),
                replay.len(),
                od,
                c.top_k,
                &mut ent_stats,
            );
            batch.reward.copy_from_slice(&r);
            agent.update(&batch, step)?;
        }
        // --- environment ---
        let s = env.step(&action, &mut next_obs, &mut info)?;
        let r_hat = ensemble.reward(&obs, &action);
        if !r_hat.is_finite() {
            return Err(PbrlError::NonFinite {
                what: "r̂",
                value: r_hat as f64,
                context: format!("step {step}"),
            });
        }
        store.add(&obs, &action, s.reward, s.done());
        replay.add(&obs, &action, r_hat, &next_obs, s.terminated, s.truncated)?;
        ep_return += s.reward;
        ep_len += 1;
        done = s.done();
        std::mem::swap(&mut obs, &mut next_obs); // CRUCIAL: obs = next_obs
        step += 1;
        interact += 1;
    }

    let e = rl_core::evaluate(
        env,
        &mut agent,
        c.num_eval_episodes,
        ActMode::Deterministic,
        derive_seed(seed, Stream::EvalEpisode, step),
    )?;
    evals.push((step, e.return_mean));
    progress(&PebbleProgress::Eval {
        step,
        mean_return: e.return_mean,
    });
    let reward_trace = trace_episode(
        env,
        &mut agent,
        &mut ensemble,
        derive_seed(seed, Stream::EvalEpisode, u64::MAX),
    )?;
    let counts = prefs.counts();
    Ok(PebbleReport {
        stats: PebbleStats {
            steps: step,
            labels_used: counts.stored(),
            label_counts: counts,
            rounds,
            evals,
            final_mean_return: e.return_mean,
            reward_correlation: correlation(&reward_trace),
            reward_trace,
        },
        agent,
        reward_model: ensemble,
    })
}

/// Budget a round spends under `budget` (`m` queries asked).
fn budget_spent(budget: FeedbackBudget, r: &FeedbackRound, m: usize) -> u64 {
    match budget {
        FeedbackBudget::Queries => m as u64,
        FeedbackBudget::Labels => r.stored as u64,
    }
}

/// One deterministic episode recording the true and the learned reward at every step.
fn trace_episode<E: Env>(
    env: &mut E,
    agent: &mut SacAgent,
    ensemble: &mut RewardEnsemble,
    seed: u64,
) -> Result<Vec<RewardTracePoint>> {
    let (od, ad) = (env.observation_dim(), env.action_dim());
    let (mut obs, mut next) = (vec![0.0f32; od], vec![0.0f32; od]);
    let mut action = vec![0.0f32; ad];
    let mut info = Info::new();
    let mut rng = stream_rng(seed, Stream::EvalPolicy, 0);
    env.reset(Some(seed), &mut obs, &mut info)?;
    let mut out = Vec::new();
    for t in 0.. {
        agent.act(&obs, ActMode::Deterministic, &mut rng, &mut action);
        let learned = ensemble.reward(&obs, &action) as f64;
        let s = env.step(&action, &mut next, &mut info)?;
        out.push(RewardTracePoint {
            t,
            true_reward: s.reward,
            learned_reward: learned,
        });
        std::mem::swap(&mut obs, &mut next);
        if s.done() {
            break;
        }
    }
    Ok(out)
}

/// Pearson correlation of the true and learned rewards (0 when either is constant).
fn correlation(trace: &[RewardTracePoint]) -> f64 {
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
    use crate::teacher::{ScriptedTeacher, TeacherConfig};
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
