//! `TimeLimit`: truncates episodes after a fixed number of steps (Gymnasium's `TimeLimit`).

use crate::{BoxSpace, Env, EnvError, Info, Step};

/// Sets `truncated` on the `max_episode_steps`-th step of every episode, Gymnasium's
/// `TimeLimit` wrapper. A step that also terminates reports both flags.
///
/// After a step with `done()`, further steps fail with [`EnvError::ResetNeeded`] until `reset`.
#[derive(Debug, Clone)]
pub struct TimeLimit<E> {
    env: E,
    max_episode_steps: usize,
    elapsed_steps: usize,
    needs_reset: bool,
}

impl<E: Env> TimeLimit<E> {
    /// Wraps `env`; fails if `max_episode_steps` is 0.
    pub fn new(env: E, max_episode_steps: usize) -> Result<Self, EnvError> {
        if max_episode_steps == 0 {
            return Err(EnvError::InvalidArgument {
                what: "max_episode_steps",
                reason: "must be at least 1".into(),
            });
        }
        Ok(Self {
            env,
            max_episode_steps,
            elapsed_steps: 0,
            needs_reset: true,
        })
    }

    /// The episode length `N`: step `N` is truncated.
    pub fn max_episode_steps(&self) -> usize {
        self.max_episode_steps
    }

    /// Steps taken since the last reset.
    pub fn elapsed_steps(&self) -> usize {
        self.elapsed_steps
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

impl<E: Env> Env for TimeLimit<E> {
    fn observation_space(&self) -> &BoxSpace {
        self.env.observation_space()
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
        self.elapsed_steps = 0;
        self.needs_reset = false;
        Ok(())
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32], info: &mut Info) -> Result<Step, EnvError> {
        if self.needs_reset {
            // Input errors still take precedence, so every env reports them the same way.
            self.env.observation_space().check_observation_buffer(obs)?;
            self.env.action_space().check_action(action)?;
            return Err(EnvError::ResetNeeded);
        }
        let mut step = self.env.step(action, obs, info)?;
        self.elapsed_steps += 1;
        if self.elapsed_steps >= self.max_episode_steps {
            step.truncated = true;
        }
        self.needs_reset = step.done();
        Ok(step)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{CartPoleContinuous, EnvOptions, Pendulum, make};

    #[test]
    fn pendulum_truncates_at_exactly_200() {
        let mut env = make("pendulum", &EnvOptions::default()).unwrap();
        let mut obs = [0.0; 3];
        let mut info = Info::new();
        for episode in 0..2 {
            env.reset(Some(episode), &mut obs, &mut info).unwrap();
            for t in 1..=200 {
                let s = env.step(&[1.0], &mut obs, &mut info).unwrap();
                assert!(!s.terminated);
                assert_eq!(s.truncated, t == 200, "episode {episode} step {t}");
            }
            assert_eq!(
                env.step(&[1.0], &mut obs, &mut info),
                Err(EnvError::ResetNeeded)
            );
        }
    }

    #[test]
    fn custom_limit_and_counters() {
        let mut env = TimeLimit::new(Pendulum::new(0), 3).unwrap();
        let mut obs = [0.0; 3];
        let mut info = Info::new();
        assert_eq!(
            env.step(&[0.0], &mut obs, &mut info),
            Err(EnvError::ResetNeeded)
        );
        env.reset(None, &mut obs, &mut info).unwrap();
        assert!(!env.step(&[0.0], &mut obs, &mut info).unwrap().truncated);
        assert_eq!(env.elapsed_steps(), 1);
        // A bad action is not a step.
        assert!(env.step(&[f32::NAN], &mut obs, &mut info).is_err());
        assert_eq!(env.elapsed_steps(), 1);
        assert!(!env.step(&[0.0], &mut obs, &mut info).unwrap().truncated);
        assert!(env.step(&[0.0], &mut obs, &mut info).unwrap().truncated);
        assert_eq!(env.max_episode_steps(), 3);
        // Reset mid-episode restarts the count.
        env.reset(None, &mut obs, &mut info).unwrap();
        assert_eq!(env.elapsed_steps(), 0);
        assert!(TimeLimit::new(Pendulum::new(0), 0).is_err());
        // Wrapping a boxed env works too.
        let boxed: Box<dyn Env> = Box::new(Pendulum::new(0));
        let mut env = TimeLimit::new(boxed, 1).unwrap();
        env.reset(None, &mut obs, &mut info).unwrap();
        assert!(env.step(&[0.0], &mut obs, &mut info).unwrap().truncated);
        assert_eq!(env.into_inner().action_dim(), 1);
    }

    #[test]
    fn termination_on_the_last_step_reports_both() {
        let mut inner = CartPoleContinuous::new(0);
        let mut obs = [0.0; 4];
        let mut info = Info::new();
        inner.reset(None, &mut obs, &mut info).unwrap();
        let mut env = TimeLimit::new(inner, 1).unwrap();
        env.reset(None, &mut obs, &mut info).unwrap();
        env.inner_mut().set_state([2.4, 1.0, 0.0, 0.0]).unwrap();
        let s = env.step(&[0.0], &mut obs, &mut info).unwrap();
        assert!(s.terminated && s.truncated);
        assert!(env.inner().state()[0] > 2.4);
    }
}
