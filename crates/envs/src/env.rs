//! The `Env` trait (Gymnasium's `reset`/`step` API without per-step allocation) and its `Step` result.

use crate::{BoxSpace, EnvError, Info};

/// What a [`Env::step`] returns besides the observation and the info: Gymnasium's
/// `(reward, terminated, truncated)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// Reward `r(s, a, s')` of the transition.
    pub reward: f64,
    /// The episode reached a terminal state of the MDP (e.g. the pole fell): do not bootstrap.
    pub terminated: bool,
    /// The episode was cut short by something outside the MDP (e.g. a time limit): bootstrap
    /// from the returned observation.
    pub truncated: bool,
}

impl Step {
    /// Whether the episode is over (`terminated || truncated`); the next call must be a reset.
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// A reinforcement-learning environment with Gymnasium semantics, `f32` observations and actions
/// in [`BoxSpace`]s.
///
/// The caller owns the buffers: `reset` and `step` write the observation into `obs` (length
/// `observation_space().dim()`) and the named side values into `info`, which they clear first.
/// Neither call allocates in the environments of this crate, so a training loop that reuses its
/// buffers steps without touching the heap.
///
/// Randomness comes only from the environment's own ChaCha8 generator: `reset(Some(seed))`
/// reseeds it, so the same seed and the same actions give the same episode bit for bit, and
/// `reset(None)` continues the stream.
///
/// Contract of every implementation:
/// * `step` before the first `reset`, or after a step that returned `done()`, fails with
///   [`EnvError::ResetNeeded`];
/// * a wrong buffer length, a wrong action length or a non-finite action fails with the matching
///   [`EnvError`] and leaves the environment unchanged;
/// * finite actions outside the action space are clipped, never rejected.
///
/// The trait is object-safe and `Send`, so the registry can hand out `Box<dyn Env>`; wrappers are
/// generic over `E: Env` and `Box<dyn Env>` implements `Env`.
pub trait Env: Send {
    /// The box every observation lies in.
    fn observation_space(&self) -> &BoxSpace;

    /// The box of valid actions; `step` clips finite actions into it.
    fn action_space(&self) -> &BoxSpace;

    /// Starts a new episode and writes its first observation into `obs`.
    /// `Some(seed)` reseeds the environment's generator first; `None` continues its stream.
    fn reset(
        &mut self,
        seed: Option<u64>,
        obs: &mut [f32],
        info: &mut Info,
    ) -> Result<(), EnvError>;

    /// Applies `action` for one control step, writes the next observation into `obs` and returns
    /// the reward and the end-of-episode flags.
    fn step(&mut self, action: &[f32], obs: &mut [f32], info: &mut Info) -> Result<Step, EnvError>;

    /// Dimension of the observations (`observation_space().dim()`).
    fn observation_dim(&self) -> usize {
        self.observation_space().dim()
    }

    /// Dimension of the actions (`action_space().dim()`).
    fn action_dim(&self) -> usize {
        self.action_space().dim()
    }
}

impl<E: Env + ?Sized> Env for Box<E> {
    fn observation_space(&self) -> &BoxSpace {
        (**self).observation_space()
    }

    fn action_space(&self) -> &BoxSpace {
        (**self).action_space()
    }

    fn reset(
        &mut self,
        seed: Option<u64>,
        obs: &mut [f32],
        info: &mut Info,
    ) -> Result<(), EnvError> {
        (**self).reset(seed, obs, info)
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32], info: &mut Info) -> Result<Step, EnvError> {
        (**self).step(action, obs, info)
    }
}

impl<E: Env + ?Sized> Env for &mut E {
    fn observation_space(&self) -> &BoxSpace {
        (**self).observation_space()
    }

    fn action_space(&self) -> &BoxSpace {
        (**self).action_space()
    }

    fn reset(
        &mut self,
        seed: Option<u64>,
        obs: &mut [f32],
        info: &mut Info,
    ) -> Result<(), EnvError> {
        (**self).reset(seed, obs, info)
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32], info: &mut Info) -> Result<Step, EnvError> {
        (**self).step(action, obs, info)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Pendulum;

    #[test]
    fn done_is_either_flag() {
        let s = |terminated, truncated| Step {
            reward: 0.0,
            terminated,
            truncated,
        };
        assert!(!s(false, false).done());
        assert!(s(true, false).done());
        assert!(s(false, true).done());
    }

    #[test]
    fn boxed_and_borrowed_envs_forward() {
        fn is_send<T: Send>(_: &T) {}
        let mut boxed: Box<dyn Env> = Box::new(Pendulum::new(0));
        is_send(&boxed);
        assert_eq!(boxed.observation_dim(), 3);
        assert_eq!(boxed.action_dim(), 1);
        let mut obs = [0.0; 3];
        let mut info = Info::new();
        boxed.reset(Some(3), &mut obs, &mut info).unwrap();
        let mut direct = Pendulum::new(0);
        let mut obs2 = [0.0; 3];
        {
            let mut borrowed: &mut Pendulum = &mut direct;
            Env::reset(&mut borrowed, Some(3), &mut obs2, &mut info).unwrap();
        }
        assert_eq!(obs, obs2);
        let a = boxed.step(&[0.5], &mut obs, &mut info).unwrap();
        let b = direct.step(&[0.5], &mut obs2, &mut info).unwrap();
        assert_eq!(a, b);
        assert_eq!(obs, obs2);
    }
}
