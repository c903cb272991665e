//! `NormalizeObservation`: standardises observations with running statistics (Gymnasium's wrapper).

use serde::{Deserialize, Serialize};

use crate::{BoxSpace, Env, EnvError, Info, RunningMeanStd, RunningMeanStdState, Step};

/// Settings of [`NormalizeObservation`]; the defaults are Gymnasium's with CleanRL's clip.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NormalizeConfig {
    /// `ε` in `(o − μ)/√(σ² + ε)`; Gymnasium `1e-8`. Must be finite and `> 0`.
    pub epsilon: f64,
    /// Normalised values are clipped to `[−clip, clip]`; `None` disables clipping.
    /// Default `10` (CleanRL's `ppo_continuous_action.py`, SB3's `VecNormalize`). Must be `> 0`.
    pub clip: Option<f64>,
    /// Prior weight of `μ = 0, σ² = 1` in the statistics; Gymnasium `1e-4`
    /// ([`RunningMeanStd::GYMNASIUM_PRIOR_COUNT`]).
    pub prior_count: f64,
}

impl Default for NormalizeConfig {
    fn default() -> Self {
        Self {
            epsilon: 1e-8,
            clip: Some(10.0),
            prior_count: RunningMeanStd::GYMNASIUM_PRIOR_COUNT,
        }
    }
}

/// Replaces each observation `o` by `clip((o − μ)/√(σ² + ε), −clip, clip)`, where `(μ, σ²)` are
/// running statistics of all raw observations seen (reset ones included), updated *before*
/// normalising, as Gymnasium's `NormalizeObservation`.
///
/// [`freeze`](Self::freeze) stops the updates (evaluation; an attacker probing a fixed victim);
/// [`state`](Self::state) / [`set_state`](Self::set_state) checkpoint the statistics.
/// The observation space becomes `[−clip, clip]ⁿ` (unbounded without a clip).
#[derive(Debug, Clone)]
pub struct NormalizeObservation<E> {
    env: E,
    rms: RunningMeanStd,
    config: NormalizeConfig,
    frozen: bool,
    observation_space: BoxSpace,
}

impl<E: Env> NormalizeObservation<E> {
    /// Wraps `env` with fresh statistics; fails on an invalid `config`.
    pub fn new(env: E, config: NormalizeConfig) -> Result<Self, EnvError> {
        if !(config.epsilon.is_finite() && config.epsilon > 0.0) {
            return Err(EnvError::InvalidArgument {
                what: "normalisation epsilon",
                reason: format!("must be finite and > 0, got {}", config.epsilon),
            });
        }
        if let Some(clip) = config.clip
            && (clip.is_nan() || clip <= 0.0)
        {
            return Err(EnvError::InvalidArgument {
                what: "normalisation clip",
                reason: format!("must be > 0, got {clip}"),
            });
        }
        let dim = env.observation_space().dim();
        let rms = RunningMeanStd::with_prior(dim, config.prior_count)?;
        let bound = config.clip.map_or(f32::INFINITY, |c| c as f32);
        let observation_space = BoxSpace::uniform(dim, -bound, bound)?;
        Ok(Self {
            env,
            rms,
            config,
            frozen: false,
            observation_space,
        })
    }

    /// Stops updating the statistics; observations are still normalised with them.
    pub fn freeze(&mut self) {
        self.frozen = true;
    }

    /// Resumes updating the statistics.
    pub fn unfreeze(&mut self) {
        self.frozen = false;
    }

    /// Whether the statistics are frozen.
    pub fn is_frozen(&self) -> bool {
        self.frozen
    }

    /// The settings.
    pub fn config(&self) -> &NormalizeConfig {
        &self.config
    }

    /// The running statistics of the raw observations.
    pub fn running_mean_std(&self) -> &RunningMeanStd {
        &self.rms
    }

    /// A checkpoint of the statistics.
    pub fn state(&self) -> RunningMeanStdState {
        self.rms.state()
    }

    /// Restores the statistics from a checkpoint; fails if it is invalid or has another dimension.
    pub fn set_state(&mut self, state: RunningMeanStdState) -> Result<(), EnvError> {
        let rms = RunningMeanStd::from_state(state)?;
        if rms.dim() != self.rms.dim() {
            return Err(EnvError::DimensionMismatch {
                what: "restored observation statistics",
                expected: self.rms.dim(),
                got: rms.dim(),
            });
        }
        self.rms = rms;
        Ok(())
    }

    /// The wrapped environment.
    pub fn inner(&self) -> &E {
        &self.env
    }

    /// The wrapped environment, mutably.
    pub fn inner_mut(&mut self) -> &mut E {
        &mut self.env
    }

    /// Unwraps the environment (the statistics are dropped; save [`state`](Self::state) first).
    pub fn into_inner(self) -> E {
        self.env
    }

    fn process(&mut self, obs: &mut [f32]) -> Result<(), EnvError> {
        if !self.frozen {
            self.rms.update(obs)?;
        }
        self.rms
            .normalize(obs, self.config.epsilon, self.config.clip)
    }
}

impl<E: Env> Env for NormalizeObservation<E> {
    fn observation_space(&self) -> &BoxSpace {
        &self.observation_space
    }

    fn action_space(&self) -> &BoxSpace {
        self.env.action_space()
    }

    fn reset(
        &mut self,
        seed: Option<u64>,
        obs: &mut [f32],
        info: &mut Info,
    ) -> Result<(), EnvError> {
        self.env.reset(seed, obs, info)?;
        self.process(obs)
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32], info: &mut Info) -> Result<Step, EnvError> {
        let step = self.env.step(action, obs, info)?;
        self.process(obs)?;
        Ok(step)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{EnvOptions, Pendulum, make};

    fn raw_and_normalised(
        steps: usize,
    ) -> (Vec<[f32; 3]>, NormalizeObservation<Pendulum>, Vec<[f32; 3]>) {
        let mut raw_env = Pendulum::new(0);
        let mut env =
            NormalizeObservation::new(Pendulum::new(0), NormalizeConfig::default()).unwrap();
        let (mut raw, mut norm) = (vec![], vec![]);
        let (mut o1, mut o2) = ([0.0; 3], [0.0; 3]);
        let mut info = Info::new();
        raw_env.reset(Some(1), &mut o1, &mut info).unwrap();
        env.reset(Some(1), &mut o2, &mut info).unwrap();
        raw.push(o1);
        norm.push(o2);
        for t in 0..steps {
            let a = [((t as f32) * 0.3).sin() * 2.0];
            raw_env.step(&a, &mut o1, &mut info).unwrap();
            env.step(&a, &mut o2, &mut info).unwrap();
            raw.push(o1);
            norm.push(o2);
        }
        (raw, env, norm)
    }

    #[test]
    fn statistics_and_output_match_a_reference() {
        let (raw, env, norm) = raw_and_normalised(99);
        let mut reference = RunningMeanStd::with_prior(3, 1e-4).unwrap();
        for (r, n) in raw.iter().zip(&norm) {
            reference.update(r).unwrap();
            let mut expect = *r;
            reference.normalize(&mut expect, 1e-8, Some(10.0)).unwrap();
            assert_eq!(*n, expect);
        }
        assert_eq!(env.running_mean_std(), &reference);
        assert!((env.running_mean_std().count() - 100.0001).abs() < 1e-9);
        // After 100 observations the outputs are roughly standardised.
        let last = norm.last().unwrap();
        assert!(last.iter().all(|v| v.abs() < 5.0), "{last:?}");
        assert!(norm.iter().all(|o| env.observation_space().contains(o)));
    }

    #[test]
    fn freeze_stops_updates_but_keeps_normalising() {
        let (_, mut env, _) = raw_and_normalised(50);
        env.freeze();
        assert!(env.is_frozen());
        let frozen = env.running_mean_std().clone();
        let mut obs = [0.0; 3];
        let mut info = Info::new();
        for _ in 0..20 {
            env.step(&[2.0], &mut obs, &mut info).unwrap();
        }
        assert_eq!(env.running_mean_std(), &frozen);
        // The output is the raw observation normalised with the frozen statistics.
        let (th, thd) = env.inner().state();
        let mut expect = [th.cos() as f32, th.sin() as f32, thd as f32];
        frozen.normalize(&mut expect, 1e-8, Some(10.0)).unwrap();
        assert_eq!(obs, expect);
        env.unfreeze();
        env.step(&[2.0], &mut obs, &mut info).unwrap();
        assert_ne!(env.running_mean_std(), &frozen);
        assert_eq!(env.running_mean_std().count(), frozen.count() + 1.0);
    }

    #[test]
    fn checkpoint_roundtrip() {
        let (_, env, _) = raw_and_normalised(30);
        let state = env.state();
        let mut fresh =
            NormalizeObservation::new(Pendulum::new(0), NormalizeConfig::default()).unwrap();
        fresh.set_state(state.clone()).unwrap();
        assert_eq!(fresh.running_mean_std(), env.running_mean_std());
        let wrong = RunningMeanStd::new(2).state();
        assert!(fresh.set_state(wrong).is_err());
        assert_eq!(fresh.state(), state, "a failed restore changes nothing");
    }

    #[test]
    fn config_validation_and_spaces() {
        let pend = || Pendulum::new(0);
        let with = |c: NormalizeConfig| NormalizeObservation::new(pend(), c);
        let d = NormalizeConfig::default();
        assert!(with(NormalizeConfig { epsilon: 0.0, ..d }).is_err());
        assert!(
            with(NormalizeConfig {
                epsilon: f64::NAN,
                ..d
            })
            .is_err()
        );
        assert!(
            with(NormalizeConfig {
                clip: Some(0.0),
                ..d
            })
            .is_err()
        );
        assert!(
            with(NormalizeConfig {
                clip: Some(f64::NAN),
                ..d
            })
            .is_err()
        );
        assert!(
            with(NormalizeConfig {
                prior_count: -1.0,
                ..d
            })
            .is_err()
        );
        let unclipped = with(NormalizeConfig { clip: None, ..d }).unwrap();
        assert!(!unclipped.observation_space().is_bounded());
        let clipped = with(d).unwrap();
        assert_eq!(clipped.observation_space().high(), &[10.0; 3]);
        assert_eq!(clipped.action_space(), pend().action_space());
        // Works over a boxed registry env.
        let boxed = make("point-reach", &EnvOptions::default()).unwrap();
        let mut env = NormalizeObservation::new(boxed, d).unwrap();
        let mut obs = [0.0; 6];
        let mut info = Info::new();
        env.reset(Some(0), &mut obs, &mut info).unwrap();
        assert!(info.contains(Info::SUCCESS), "info passes through");
        assert!(env.step(&[0.0], &mut obs, &mut info).is_err());
        assert!(env.config().clip == Some(10.0));
    }
}
