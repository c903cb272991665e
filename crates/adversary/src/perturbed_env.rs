//! [`Perturbed`]: an environment seen through a frozen attack. Every observation it returns is
//! s̃ = s + δ(s), δ from [`Attack::perturb`] in deterministic mode, so an agent trained on it
//! (ATLA-style robust training) stores s̃ and s̃′ both perturbed. The attack is frozen and
//! deterministic and its generator restarts at every reset, so an episode is still a function of
//! its seed and the actions.

use crate::interface::Attack;
use envs::{BoxSpace, Env, EnvError, Info, Step};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rl_core::ActMode;

/// `env` with every observation perturbed by `attack` (see the module docs).
pub struct Perturbed<'a, E, A: ?Sized> {
    env: E,
    attack: &'a mut A,
    rng: ChaCha8Rng,
    clean: Vec<f32>,
    delta: Vec<f32>,
}

impl<'a, E: Env, A: Attack + Send + ?Sized> Perturbed<'a, E, A> {
    /// `env` seen through `attack`.
    pub fn new(env: E, attack: &'a mut A) -> Self {
        let dim = env.observation_dim();
        Perturbed {
            env,
            attack,
            rng: ChaCha8Rng::seed_from_u64(0),
            clean: vec![0.0; dim],
            delta: vec![0.0; dim],
        }
    }

    /// The last observation before its perturbation.
    pub fn clean_observation(&self) -> &[f32] {
        &self.clean
    }

    /// The last perturbation δ.
    pub fn last_delta(&self) -> &[f32] {
        &self.delta
    }

    /// The wrapped environment.
    pub fn inner(&self) -> &E {
        &self.env
    }

    /// Writes s̃ = s + δ(s) into `obs`, which holds s.
    fn perturb(&mut self, obs: &mut [f32]) {
        self.clean.copy_from_slice(obs);
        self.attack.perturb(
            &self.clean,
            ActMode::Deterministic,
            &mut self.rng,
            &mut self.delta,
        );
        for (o, d) in obs.iter_mut().zip(&self.delta) {
            *o += d;
        }
    }
}

impl<E: Env, A: Attack + Send + ?Sized> Env for Perturbed<'_, E, A> {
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
        self.rng = ChaCha8Rng::seed_from_u64(0);
        self.perturb(obs);
        Ok(())
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32], info: &mut Info) -> Result<Step, EnvError> {
        let step = self.env.step(action, obs, info)?;
        self.perturb(obs);
        Ok(step)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Budget, Norm, RandomAttack};

    fn episode(seed: u64, eps: f64) -> (Vec<Vec<f32>>, Vec<Vec<f32>>) {
        let env = envs::make("drawer-open", &envs::EnvOptions::default()).unwrap();
        let dim = env.observation_dim();
        let mut attack = RandomAttack::new(dim, Budget::new(eps, Norm::Linf)).unwrap();
        let mut p = Perturbed::new(env, &mut attack);
        let (mut obs, mut info) = (vec![0.0; dim], Info::default());
        let (mut seen, mut clean) = (Vec::new(), Vec::new());
        p.reset(Some(seed), &mut obs, &mut info).unwrap();
        let action = vec![0.3f32; p.action_dim()];
        for _ in 0..20 {
            seen.push(obs.clone());
            clean.push(p.clean_observation().to_vec());
            p.step(&action, &mut obs, &mut info).unwrap();
        }
        (seen, clean)
    }

    #[test]
    fn observations_are_the_clean_ones_plus_a_perturbation_in_the_budget() {
        let (seen, clean) = episode(3, 0.1);
        let mut moved = false;
        for (s, c) in seen.iter().zip(&clean) {
            for (a, b) in s.iter().zip(c) {
                assert!((a - b).abs() <= 0.1 + 1e-6, "{a} vs {b}");
                moved |= a != b;
            }
        }
        assert!(moved, "the attack perturbed nothing");
        // ε = 0: the clean episode.
        let (seen, clean) = episode(3, 0.0);
        assert_eq!(seen, clean);
    }

    #[test]
    fn an_episode_is_a_function_of_its_seed_and_actions() {
        assert_eq!(episode(5, 0.1), episode(5, 0.1));
        assert_ne!(episode(5, 0.1).1, episode(6, 0.1).1);
    }
}
