//! [`DtContext`]: the rolling context of the return-conditioned inference loop
//! (docs/baselines.md §5.3), in fixed buffers of K steps.
//!
//! An episode starts with [`DtContext::reset`] (ŝ₀, R̂₀ = target/scale, τ₀ = 0); each step,
//! [`DtContext::act`] computes â_t at the newest state token (the zero placeholder of a_t in the
//! context is not read), and [`DtContext::advance`] stores â_t, decrements the return-to-go by
//! r_t/scale and appends ŝ_{t+1} at τ_{t+1} = τ_t + 1, dropping the oldest step once K are held.
//! Nothing allocates after [`DtContext::new`].

use autodiff::Float;

use super::inference::DtScratch;
use super::model::DecisionTransformer;
use crate::error::{Result, RlError};

/// The last K steps of an episode: states, actions, returns-to-go and timesteps.
#[derive(Clone, Debug)]
pub struct DtContext<T> {
    capacity: usize,
    state_dim: usize,
    act_dim: usize,
    len: usize,
    states: Vec<T>,
    actions: Vec<T>,
    returns_to_go: Vec<T>,
    timesteps: Vec<usize>,
}

impl<T: Float> DtContext<T> {
    /// An empty context of `capacity` (K) steps for `model`'s dimensions.
    pub fn new(model: &DecisionTransformer<T>, capacity: usize) -> Self {
        let c = model.config();
        DtContext {
            capacity: capacity.max(1),
            state_dim: c.state_dim,
            act_dim: c.act_dim,
            len: 0,
            states: vec![T::ZERO; capacity.max(1) * c.state_dim],
            actions: vec![T::ZERO; capacity.max(1) * c.act_dim],
            returns_to_go: vec![T::ZERO; capacity.max(1)],
            timesteps: vec![0; capacity.max(1)],
        }
    }

    /// Starts an episode at the (normalised) state `state` with return-to-go `return_to_go`
    /// (the target return divided by the scale) at timestep 0.
    pub fn reset(&mut self, state: &[T], return_to_go: T) -> Result<()> {
        self.len = 0;
        self.push(state, return_to_go, 0)
    }

    /// Steps held (at most K).
    pub fn len(&self) -> usize {
        self.len
    }

    /// True before [`DtContext::reset`].
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// â at the newest state token, into `action`.
    pub fn act(
        &self,
        model: &DecisionTransformer<T>,
        action: &mut [T],
        scratch: &mut DtScratch<T>,
    ) -> Result<()> {
        let n = self.len;
        model.predict_action_into(
            &self.states[..n * self.state_dim],
            &self.actions[..n * self.act_dim],
            &self.returns_to_go[..n],
            &self.timesteps[..n],
            action,
            scratch,
        )
    }

    /// Records the action taken at the newest step and its reward divided by the scale, then
    /// appends the next (normalised) state.
    pub fn advance(&mut self, action: &[T], scaled_reward: T, next_state: &[T]) -> Result<()> {
        if self.len == 0 {
            return Err(RlError::ModelInput {
                what: "context",
                reason: "advance before reset".into(),
            });
        }
        if action.len() != self.act_dim {
            return Err(RlError::Dimension {
                what: "action",
                expected: self.act_dim,
                got: action.len(),
            });
        }
        let last = self.len - 1;
        self.actions[last * self.act_dim..self.len * self.act_dim].copy_from_slice(action);
        let rtg = self.returns_to_go[last] - scaled_reward;
        let tau = self.timesteps[last] + 1;
        self.push(next_state, rtg, tau)
    }

    /// Appends a step with a zero action placeholder, first dropping the oldest if full.
    fn push(&mut self, state: &[T], return_to_go: T, timestep: usize) -> Result<()> {
        if state.len() != self.state_dim {
            return Err(RlError::Dimension {
                what: "state",
                expected: self.state_dim,
                got: state.len(),
            });
        }
        if self.len == self.capacity {
            let (sd, ad) = (self.state_dim, self.act_dim);
            self.states.copy_within(sd.., 0);
            self.actions.copy_within(ad.., 0);
            self.returns_to_go.copy_within(1.., 0);
            self.timesteps.copy_within(1.., 0);
            self.len -= 1;
        }
        let (i, sd, ad) = (self.len, self.state_dim, self.act_dim);
        self.states[i * sd..(i + 1) * sd].copy_from_slice(state);
        self.actions[i * ad..(i + 1) * ad].fill(T::ZERO);
        self.returns_to_go[i] = return_to_go;
        self.timesteps[i] = timestep;
        self.len += 1;
        Ok(())
    }
}
