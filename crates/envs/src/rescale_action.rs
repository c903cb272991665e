//! `RescaleAction`: exposes a `[-1, 1]ⁿ` action space and maps it affinely onto the wrapped bounds.

use crate::{BoxSpace, Env, EnvError, Info, Step};

/// Presents the action space `[-1, 1]ⁿ` and maps each action onto the wrapped environment's
/// bounds `[low, high]`, Gymnasium's `RescaleAction(env, -1, 1)` plus clipping:
/// `a ← clip(a, −1, 1)`, `y = low + (high − low)·(a + 1)/2`, `y ← clip(y, low, high)`
/// (the last clip only absorbs rounding). Needs a bounded wrapped action space.
#[derive(Debug, Clone)]
pub struct RescaleAction<E> {
    env: E,
    action_space: BoxSpace,
    scaled: Vec<f32>,
}

impl<E: Env> RescaleAction<E> {
    /// Wraps `env`; fails with [`EnvError::UnboundedSpace`] if an action bound is infinite.
    pub fn new(env: E) -> Result<Self, EnvError> {
        let inner = env.action_space();
        inner.check_bounded()?;
        let dim = inner.dim();
        Ok(Self {
            env,
            action_space: BoxSpace::uniform(dim, -1.0, 1.0)?,
            scaled: vec![0.0; dim],
        })
    }

    /// Writes the wrapped-space action for `action` into `out` (same checks as `step`).
    pub fn rescale(&self, action: &[f32], out: &mut [f32]) -> Result<(), EnvError> {
        self.action_space.check_action(action)?;
        let inner = self.env.action_space();
        if out.len() != inner.dim() {
            return Err(EnvError::DimensionMismatch {
                what: "rescaled action buffer",
                expected: inner.dim(),
                got: out.len(),
            });
        }
        for (i, (y, &a)) in out.iter_mut().zip(action).enumerate() {
            let (low, high) = (inner.low()[i], inner.high()[i]);
            let a = f64::from(a.clamp(-1.0, 1.0));
            let v = f64::from(low) + (f64::from(high) - f64::from(low)) * (a + 1.0) / 2.0;
            *y = (v as f32).clamp(low, high);
        }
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

    /// Unwraps the environment.
    pub fn into_inner(self) -> E {
        self.env
    }
}

impl<E: Env> Env for RescaleAction<E> {
    fn observation_space(&self) -> &BoxSpace {
        self.env.observation_space()
    }

    fn action_space(&self) -> &BoxSpace {
        &self.action_space
    }

    fn reset(
        &mut self,
        seed: Option<u64>,
        obs: &mut [f32],
        info: &mut Info,
    ) -> Result<(), EnvError> {
        self.env.reset(seed, obs, info)
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32], info: &mut Info) -> Result<Step, EnvError> {
        let mut scaled = std::mem::take(&mut self.scaled);
        let result = self
            .rescale(action, &mut scaled)
            .and_then(|()| self.env.step(&scaled, obs, info));
        self.scaled = scaled;
        result
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Pendulum, TimeLimit};

    /// An env with bounds `[0, 10] × [-2, 2]` that records the last action it received.
    struct Recorder {
        action_space: BoxSpace,
        observation_space: BoxSpace,
        last: [f32; 2],
    }

    impl Recorder {
        fn new() -> Self {
            Self {
                action_space: BoxSpace::new(vec![0.0, -2.0], vec![10.0, 2.0]).unwrap(),
                observation_space: BoxSpace::uniform(1, -1.0, 1.0).unwrap(),
                last: [0.0; 2],
            }
        }
    }

    impl Env for Recorder {
        fn observation_space(&self) -> &BoxSpace {
            &self.observation_space
        }
        fn action_space(&self) -> &BoxSpace {
            &self.action_space
        }
        fn reset(
            &mut self,
            _: Option<u64>,
            _: &mut [f32],
            info: &mut Info,
        ) -> Result<(), EnvError> {
            info.clear();
            Ok(())
        }
        fn step(
            &mut self,
            action: &[f32],
            _: &mut [f32],
            info: &mut Info,
        ) -> Result<Step, EnvError> {
            self.action_space.check_action(action)?;
            info.clear();
            self.last = [action[0], action[1]];
            Ok(Step {
                reward: 0.0,
                terminated: false,
                truncated: false,
            })
        }
    }

    #[test]
    fn maps_and_clips() {
        let mut env = RescaleAction::new(Recorder::new()).unwrap();
        assert_eq!(env.action_space().low(), &[-1.0, -1.0]);
        assert_eq!(env.action_space().high(), &[1.0, 1.0]);
        let mut obs = [0.0];
        let mut info = Info::new();
        env.reset(None, &mut obs, &mut info).unwrap();
        for (a, expect) in [
            ([-1.0, -1.0], [0.0, -2.0]),
            ([1.0, 1.0], [10.0, 2.0]),
            ([0.0, 0.0], [5.0, 0.0]),
            ([0.5, -0.25], [7.5, -0.5]),
            // Outside [-1, 1]: clipped first.
            ([3.0, -7.0], [10.0, -2.0]),
        ] {
            env.step(&a, &mut obs, &mut info).unwrap();
            assert_eq!(env.inner().last, expect, "action {a:?}");
        }
        let mut out = [0.0; 2];
        env.rescale(&[-0.5, 1.0], &mut out).unwrap();
        assert_eq!(out, [2.5, 2.0]);
    }

    #[test]
    fn rejects_bad_actions_and_unbounded_spaces() {
        let mut env = RescaleAction::new(Recorder::new()).unwrap();
        let mut obs = [0.0];
        let mut info = Info::new();
        assert!(matches!(
            env.step(&[0.0, f32::NAN], &mut obs, &mut info),
            Err(EnvError::NonFiniteAction { index: 1, .. })
        ));
        assert!(matches!(
            env.step(&[0.0], &mut obs, &mut info),
            Err(EnvError::ActionLength {
                expected: 2,
                got: 1
            })
        ));
        assert!(env.rescale(&[0.0, 0.0], &mut [0.0; 3]).is_err());
        // The scratch buffer survives an error.
        env.step(&[1.0, 1.0], &mut obs, &mut info).unwrap();
        assert_eq!(env.inner().last, [10.0, 2.0]);

        let mut unbounded = Recorder::new();
        unbounded.action_space = BoxSpace::new(vec![0.0, 0.0], vec![1.0, f32::INFINITY]).unwrap();
        assert!(matches!(
            RescaleAction::new(unbounded),
            Err(EnvError::UnboundedSpace { index: 1, .. })
        ));
    }

    #[test]
    fn pendulum_full_scale() {
        // a = 1 ↦ u = 2: identical to stepping the raw pendulum with 2.
        let mut wrapped =
            RescaleAction::new(TimeLimit::new(Pendulum::new(0), 200).unwrap()).unwrap();
        let mut raw = Pendulum::new(0);
        let (mut o1, mut o2) = ([0.0; 3], [0.0; 3]);
        let mut info = Info::new();
        wrapped.reset(Some(4), &mut o1, &mut info).unwrap();
        raw.reset(Some(4), &mut o2, &mut info).unwrap();
        for _ in 0..10 {
            let a = wrapped.step(&[1.0], &mut o1, &mut info).unwrap();
            let b = raw.step(&[2.0], &mut o2, &mut info).unwrap();
            assert_eq!((a.reward, o1), (b.reward, o2));
        }
        let a = wrapped.step(&[-0.25], &mut o1, &mut info).unwrap();
        let b = raw.step(&[-0.5], &mut o2, &mut info).unwrap();
        assert_eq!((a.reward, o1), (b.reward, o2));
        assert_eq!(wrapped.into_inner().max_episode_steps(), 200);
    }
}
