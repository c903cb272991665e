//! [`PebbleHooks`]: what a loop built on [`Pebble`](crate::Pebble) changes (see its docs), with
//! PEBBLE's behaviour as every default ([`PlainPebble`]), and the [`Transition`] the hooks see.

use crate::error::Result;
use envs::{Env, Info, Step};
use rand_chacha::ChaCha8Rng;
use rl_core::{ActMode, EvalStats, Policy, ReplayBuffer, SacAgent};

/// What a loop built on [`Pebble`](crate::Pebble) changes. Every method has PEBBLE's behaviour as its default.
pub trait PebbleHooks {
    /// A new episode starts (after the reset); `rng` is the loop's action stream (BATTLE draws
    /// its switch step h ~ U(0, H) here).
    fn episode_start(&mut self, _rng: &mut ChaCha8Rng) {}

    /// The action for `obs` at step `episode_step` of the episode, after the seed steps.
    fn act(
        &mut self,
        agent: &mut SacAgent,
        obs: &[f32],
        _episode_step: usize,
        rng: &mut ChaCha8Rng,
        action: &mut [f32],
    ) {
        agent.act(obs, ActMode::Sample, rng, action);
    }

    /// The reward the teacher scores for a transition (stored with the trajectories the queries
    /// are cut from).
    fn teacher_reward(&mut self, step: &Step, _info: &Info) -> f64 {
        step.reward
    }

    /// A transition was taken: `obs`, `action`, the teacher's reward, r̂ψ(obs, action) as stored
    /// in the replay buffer, `next_obs` and the step's end flags (on-policy attackers such as
    /// SA-RL collect their rollouts here).
    fn transition(&mut self, _t: &Transition<'_>) {}

    /// Learning besides π_θ, called after π_θ's update at every step past the first feedback.
    fn after_update(
        &mut self,
        _step: u64,
        _agent: &SacAgent,
        _replay: &ReplayBuffer,
    ) -> Result<()> {
        Ok(())
    }

    /// An evaluation at an episode boundary (and at the end): by default `episodes`
    /// deterministic episodes of π_θ on the environment's reward.
    fn evaluate(
        &mut self,
        env: &mut dyn Env,
        agent: &mut SacAgent,
        episodes: usize,
        seed: u64,
    ) -> Result<EvalStats> {
        Ok(rl_core::evaluate(
            env,
            agent,
            episodes,
            ActMode::Deterministic,
            seed,
        )?)
    }
}

/// One environment step as [`PebbleHooks::transition`] sees it.
#[derive(Clone, Copy, Debug)]
pub struct Transition<'a> {
    /// The loop's step (before this transition: 0 for the first).
    pub step: u64,
    /// s.
    pub obs: &'a [f32],
    /// a.
    pub action: &'a [f32],
    /// The teacher's reward ([`PebbleHooks::teacher_reward`]).
    pub teacher_reward: f64,
    /// r̂ψ(s, a), the ensemble mean at the time of the step.
    pub learned_reward: f32,
    /// s'.
    pub next_obs: &'a [f32],
    /// The environment's end flags.
    pub end: Step,
}

/// Plain PEBBLE: every hook at its default.
#[derive(Clone, Copy, Debug, Default)]
pub struct PlainPebble;

impl PebbleHooks for PlainPebble {}
