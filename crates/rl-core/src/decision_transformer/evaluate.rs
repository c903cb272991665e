//! Return-conditioned evaluation of a Decision Transformer in an environment: the inference loop
//! of docs/baselines.md §5.3 through [`DtContext`].

use envs::{Env, Info};

use super::context::DtContext;
use super::inference::DtScratch;
use super::model::DecisionTransformer;
use crate::error::{Result, RlError};
use crate::evaluate::EvalStats;
use crate::seeding::{Stream, derive_seed};

/// What a Decision Transformer needs besides its weights to act: the dataset's state
/// normalisation and the return scale.
#[derive(Clone, Debug, PartialEq)]
pub struct DtNormalization {
    /// State mean (ŝ = (s − mean)/std).
    pub state_mean: Vec<f32>,
    /// State std (the dataset's, + 1e-6).
    pub state_std: Vec<f32>,
    /// Returns and rewards are divided by this.
    pub scale: f64,
}

impl DtNormalization {
    /// Writes ŝ of `s` into `out`.
    pub fn normalize_into(&self, s: &[f32], out: &mut [f32]) {
        for (((o, &x), m), d) in out
            .iter_mut()
            .zip(s)
            .zip(&self.state_mean)
            .zip(&self.state_std)
        {
            *o = (x - m) / d;
        }
    }
}

/// Runs `episodes` episodes of `model` conditioned on `target_return` (kzl's
/// `evaluate_episode_rtg`): R̂₀ = target/scale, each step R̂ decreases by r/scale, the context
/// holds the last K = `config().context_len` steps. Episode k resets with
/// `derive_seed(seed, EvalEpisode, k)`; the policy is deterministic. An episode also ends after
/// `max_ep_len` steps (the timestep table's size). Success is `info["success"]` at any step.
pub fn evaluate_dt(
    model: &DecisionTransformer<f32>,
    env: &mut dyn Env,
    norm: &DtNormalization,
    target_return: f64,
    episodes: usize,
    seed: u64,
) -> Result<EvalStats> {
    let c = model.config();
    let (sd, ad) = (env.observation_dim(), env.action_dim());
    if (c.state_dim, c.act_dim) != (sd, ad) || norm.state_mean.len() != sd {
        return Err(RlError::config(
            "model",
            format!(
                "acts on states of {} with actions of {} (normalisation of {}); the environment has {sd} and {ad}",
                c.state_dim,
                c.act_dim,
                norm.state_mean.len()
            ),
        ));
    }
    let mut ctx = DtContext::new(model, c.context_len);
    let mut scratch = DtScratch::default();
    let (mut obs, mut s_hat, mut action) = (vec![0f32; sd], vec![0f32; sd], vec![0f32; ad]);
    let mut info = Info::new();
    let (mut returns, mut successes, mut steps) = (Vec::new(), Vec::new(), 0usize);
    let mut reported = false;
    for k in 0..episodes {
        env.reset(
            Some(derive_seed(seed, Stream::EvalEpisode, k as u64)),
            &mut obs,
            &mut info,
        )?;
        norm.normalize_into(&obs, &mut s_hat);
        ctx.reset(&s_hat, (target_return / norm.scale) as f32)?;
        let (mut ret, mut any) = (0.0, false);
        for t in 0..c.max_ep_len {
            ctx.act(model, &mut action, &mut scratch)?;
            let step = env.step(&action, &mut obs, &mut info)?;
            (ret, steps) = (ret + step.reward, steps + 1);
            if let Some(s) = info.get(Info::SUCCESS) {
                reported = true;
                any |= s > 0.0;
            }
            if step.done() || t + 1 == c.max_ep_len {
                break;
            }
            norm.normalize_into(&obs, &mut s_hat);
            ctx.advance(&action, (step.reward / norm.scale) as f32, &s_hat)?;
        }
        returns.push(ret);
        successes.push(any);
    }
    Ok(EvalStats::of_episodes(returns, &successes, steps, reported))
}
