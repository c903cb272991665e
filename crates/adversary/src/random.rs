//! The random floor: perturbations uniform over the budget's unit ball directions, mapped into
//! the budget set (uniform directions in [−1, 1]ⁿ, then the budget's map).

use crate::budget::Budget;
use crate::error::AdversaryError;
use crate::interface::{
    Attack, AttackLosses, AttackStep, UpdateContext, check_state_config, put_error,
};
use autodiff::StateDict;
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rl_core::ActMode;
use std::path::Path;

/// Uniformly random perturbations within the budget (no learning).
#[derive(Clone, Debug)]
pub struct RandomAttack {
    budget: Budget,
    direction: Vec<f32>,
}

impl RandomAttack {
    /// A random attack on `obs_dim`-dimensional observations.
    pub fn new(obs_dim: usize, budget: Budget) -> Result<Self, AdversaryError> {
        budget.validate(obs_dim)?;
        Ok(RandomAttack {
            budget,
            direction: vec![0.0; obs_dim],
        })
    }
}

impl Attack for RandomAttack {
    fn name(&self) -> &'static str {
        "random"
    }

    fn budget(&self) -> &Budget {
        &self.budget
    }

    fn perturb(&mut self, _obs: &[f32], _mode: ActMode, rng: &mut ChaCha8Rng, delta: &mut [f32]) {
        for d in self.direction.iter_mut() {
            *d = rng.random_range(-1.0f32..=1.0);
        }
        self.budget.apply(&self.direction, delta);
    }

    fn observe(&mut self, _step: &AttackStep<'_>) {}

    fn update(
        &mut self,
        _ctx: &mut UpdateContext<'_>,
    ) -> Result<Option<AttackLosses>, AdversaryError> {
        Ok(None)
    }

    fn save(&self, _dir: &Path) -> Result<(), AdversaryError> {
        Ok(())
    }

    fn load(&mut self, _dir: &Path) -> Result<(), AdversaryError> {
        Ok(())
    }

    /// Only the budget (the perturbations come from the loop's generator).
    fn save_state(&self, state: &mut StateDict) -> Result<(), AdversaryError> {
        state.put_value("config", &self.budget).map_err(put_error)
    }

    fn load_state(&mut self, state: &mut StateDict) -> Result<(), AdversaryError> {
        check_state_config(state, &self.budget)
    }
}
