//! Policy evaluation as pytorch_sac / RAT's `evaluate()` (`train_RAT_mani.py:280-364`): run
//! whole episodes, report the mean and spread of returns and the success rate.
//!
//! Statistics use the population standard deviation (ddof = 0, NumPy's default `np.std`).
//! Success is read from `info["success"]` ([`envs::Info::SUCCESS`]): by default an episode
//! succeeds if **any** step reports success (mani evaluation and all training-time success in
//! RAT); [`SuccessMeasure::FinalStep`] reproduces the oppo/Robust evaluation, which reads the
//! last step only (docs/algorithm.md §9 item 7).

use crate::error::Result;
use crate::policy::{ActMode, Policy};
use crate::seeding::{Stream, derive_seed, stream_rng};
use envs::{Env, Info};
use serde::{Deserialize, Serialize};

/// When an episode counts as a success.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum SuccessMeasure {
    /// `info["success"] > 0` at any step of the episode.
    #[default]
    AnyStep,
    /// `info["success"] > 0` at the episode's last step (as coded: `train_RAT_oppo.py:284-285`).
    FinalStep,
}

/// Results of an evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EvalStats {
    /// Episodes run.
    pub episodes: usize,
    /// Mean undiscounted return.
    pub return_mean: f64,
    /// Population standard deviation (ddof 0) of the returns.
    pub return_std: f64,
    /// Fraction of successful episodes in [0, 1] (0 when the task reports no success).
    pub success_rate: f64,
    /// Population standard deviation of the per-episode success indicator.
    pub success_std: f64,
    /// Whether the environment reported `info["success"]` at all.
    pub success_reported: bool,
    /// Mean episode length in steps.
    pub length_mean: f64,
    /// Every episode's return, in order.
    pub returns: Vec<f64>,
}

/// Runs `episodes` episodes of `policy` in `mode` with [`SuccessMeasure::AnyStep`].
///
/// Episode `k` resets `env` with `derive_seed(seed, EvalEpisode, k)` and the policy's noise (in
/// [`ActMode::Sample`]) comes from a generator seeded by `seed`, so the result is a function of
/// `seed` and the policy alone.
pub fn evaluate(
    env: &mut dyn Env,
    policy: &mut dyn Policy,
    episodes: usize,
    mode: ActMode,
    seed: u64,
) -> Result<EvalStats> {
    evaluate_with(env, policy, episodes, mode, seed, SuccessMeasure::AnyStep)
}

/// [`evaluate`] with an explicit success criterion.
pub fn evaluate_with(
    env: &mut dyn Env,
    policy: &mut dyn Policy,
    episodes: usize,
    mode: ActMode,
    seed: u64,
    success: SuccessMeasure,
) -> Result<EvalStats> {
    if policy.observation_dim() != env.observation_dim() || policy.action_dim() != env.action_dim()
    {
        return Err(crate::error::RlError::config(
            "policy",
            format!(
                "acts on observations of dim {} with actions of dim {}, the environment has {} and {}",
                policy.observation_dim(),
                policy.action_dim(),
                env.observation_dim(),
                env.action_dim()
            ),
        ));
    }
    let mut rng = stream_rng(seed, Stream::EvalPolicy, 0);
    let mut obs = vec![0.0f32; env.observation_dim()];
    let mut action = vec![0.0f32; env.action_dim()];
    let mut info = Info::new();
    let mut returns = Vec::with_capacity(episodes);
    let mut successes = Vec::with_capacity(episodes);
    let (mut reported, mut steps) = (false, 0usize);
    for k in 0..episodes {
        env.reset(
            Some(derive_seed(seed, Stream::EvalEpisode, k as u64)),
            &mut obs,
            &mut info,
        )?;
        policy.episode_start();
        let (mut ret, mut any) = (0.0, false);
        loop {
            policy.act(&obs, mode, &mut rng, &mut action);
            let step = env.step(&action, &mut obs, &mut info)?;
            policy.observe_reward(step.reward);
            ret += step.reward;
            steps += 1;
            let now = match info.get(Info::SUCCESS) {
                Some(s) => {
                    reported = true;
                    s > 0.0
                }
                None => false,
            };
            any |= now;
            if step.done() {
                successes.push(match success {
                    SuccessMeasure::AnyStep => any,
                    SuccessMeasure::FinalStep => now,
                });
                break;
            }
        }
        returns.push(ret);
    }
    Ok(EvalStats::of_episodes(returns, &successes, steps, reported))
}

impl EvalStats {
    /// The statistics of finished episodes: their returns and successes, in order, the steps
    /// they took in all, and whether the task reported success at all.
    pub(crate) fn of_episodes(
        returns: Vec<f64>,
        successes: &[bool],
        steps: usize,
        success_reported: bool,
    ) -> Self {
        let episodes = returns.len();
        let (return_mean, return_std) = mean_std(returns.iter().copied());
        let (success_rate, success_std) =
            mean_std(successes.iter().map(|&s| f64::from(u8::from(s))));
        EvalStats {
            episodes,
            return_mean,
            return_std,
            success_rate,
            success_std,
            success_reported,
            length_mean: if episodes == 0 {
                0.0
            } else {
                steps as f64 / episodes as f64
            },
            returns,
        }
    }
}

/// Mean and population standard deviation (ddof 0); (0, 0) for no values.
fn mean_std(values: impl Iterator<Item = f64> + Clone) -> (f64, f64) {
    let n = values.clone().count();
    if n == 0 {
        return (0.0, 0.0);
    }
    let mean = values.clone().sum::<f64>() / n as f64;
    let var = values.map(|v| (v - mean).powi(2)).sum::<f64>() / n as f64;
    (mean, var.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use envs::{BoxSpace, EnvError, Step};
    use rand_chacha::ChaCha8Rng;

    /// A 3-step episode paying the action; success at step 2 of odd episodes.
    struct Counter {
        space: BoxSpace,
        t: usize,
        episode: u64,
    }

    impl Env for Counter {
        fn observation_space(&self) -> &BoxSpace {
            &self.space
        }
        fn action_space(&self) -> &BoxSpace {
            &self.space
        }
        fn reset(
            &mut self,
            _: Option<u64>,
            obs: &mut [f32],
            info: &mut Info,
        ) -> std::result::Result<(), EnvError> {
            info.clear();
            self.t = 0;
            self.episode += 1;
            obs[0] = self.episode as f32;
            Ok(())
        }
        fn step(
            &mut self,
            a: &[f32],
            _obs: &mut [f32],
            info: &mut Info,
        ) -> std::result::Result<Step, EnvError> {
            info.clear();
            self.t += 1;
            if self.episode % 2 == 1 {
                info.set(Info::SUCCESS, if self.t == 2 { 1.0 } else { 0.0 });
            }
            Ok(Step {
                reward: f64::from(a[0]),
                terminated: false,
                truncated: self.t == 3,
            })
        }
    }

    /// Acts with the episode number carried in the observation.
    struct Echo;
    impl Policy for Echo {
        fn observation_dim(&self) -> usize {
            1
        }
        fn action_dim(&self) -> usize {
            1
        }
        fn act(&mut self, obs: &[f32], _: ActMode, _: &mut ChaCha8Rng, action: &mut [f32]) {
            action[0] = obs[0];
        }
    }

    #[test]
    fn statistics_are_population_and_success_follows_the_measure() {
        let mut env = Counter {
            space: BoxSpace::uniform(1, -10.0, 10.0).unwrap(),
            t: 0,
            episode: 0,
        };
        let s = evaluate(&mut env, &mut Echo, 4, ActMode::Deterministic, 0).unwrap();
        // Returns 3·k for k = 1..4: mean 7.5, population std 3·√1.25.
        assert_eq!(s.returns, [3.0, 6.0, 9.0, 12.0]);
        assert!((s.return_mean - 7.5).abs() < 1e-12);
        assert!((s.return_std - 3.0 * 1.25f64.sqrt()).abs() < 1e-12);
        assert_eq!((s.success_rate, s.success_std), (0.5, 0.5));
        assert!(s.success_reported);
        assert_eq!(s.length_mean, 3.0);
        let f = evaluate_with(
            &mut env,
            &mut Echo,
            4,
            ActMode::Deterministic,
            0,
            SuccessMeasure::FinalStep,
        )
        .unwrap();
        assert_eq!(f.success_rate, 0.0);
    }
}
