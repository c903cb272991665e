//! The learned baselines BATTLE compares against (\[RAT\] §5, Tables 4 and 6; spec:
//! docs/baselines.md §1 and §3): SA-RL (Zhang et al., ICLR 2021, "optimal state
//! adversary") and PA-AD (Sun et al., ICLR 2022, actor–director). Both are PPO agents in a
//! victim-in-the-loop MDP; this module holds the PPO core they share.
//!
//! The PPO core is [`rl_core::PpoLearner`] (the networks, the optimisers, the update of
//! \[PPO\] eq. (7)–(9)) fed by the attack's own loop: it records each sampled perturbation with its
//! reward as it arrives, updates when the rollout is full with the minibatch shuffles drawn from
//! the attack's generator, and checkpoints the learner with the rollout in progress.

mod pa_ad;
mod sa_rl;

pub use pa_ad::{
    PaAdActor, PaAdActorConfig, PaAdAttack, PaAdConfig, PaAdSign, PolicyOutput, RandomStart,
};
pub use sa_rl::{SaRlAttack, SaRlConfig};

use crate::error::AdversaryError;
use crate::interface::{AttackLosses, put_error, state_error};
use autodiff::{Mlp, StateDict, Tensor};
use rand::Rng;
use rl_core::{
    ActMode, GaeBootstrap, GaussianPolicy, PpoConfig, PpoLearner, RlError, RolloutBuffer, StepEnd,
    ValueOptimizer,
};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// PPO hyper-parameters of an attack's policy (the SA-RL adversary, the PA-AD director).
///
/// `Default` = BATTLE's Table 4 (appendix; docs/baselines.md §1.5) over the ATLA code's PPO
/// (docs/baselines.md §1.3): lr 5e-5, 32 minibatches ("mini-batch 32" is ATLA's minibatch *count*),
/// clip 0.2, entropy 0, γ 0.99, λ 0.95, 3 hidden layers of 256; rollout 2048 steps, 10 epochs,
/// Adam ε 1e-5, clipped value loss, per-minibatch advantage normalisation, initial σ 1 (ATLA).
/// Table 4's "KL target 0.01" is ATLA's `max_kl`, used only by TRPO (§7 item 7), so
/// `target_kl` is off. Rewards are used as passed (no reward filter: BATTLE's reward is the
/// learned preference reward, already bounded by a tanh), observations as passed (the
/// perturbation space is the victim's observation space).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PpoAttackConfig {
    /// Steps per rollout T (ATLA 2048); one PPO update per full rollout.
    pub num_steps: usize,
    /// Passes over each rollout (ATLA `ppo_epochs` 10).
    pub update_epochs: usize,
    /// Minibatches per epoch (Table 4 "mini-batch 32" = ATLA `num_minibatches`).
    pub num_minibatches: usize,
    /// Policy Adam learning rate (Table 4: 5e-5).
    pub learning_rate: f64,
    /// Critic Adam learning rate (separate optimiser as ATLA; Table 4 lists one rate, 5e-5).
    pub value_learning_rate: f64,
    /// Adam ε (ATLA 1e-5).
    pub adam_eps: f64,
    /// Discount γ (Table 4: 0.99).
    pub gamma: f64,
    /// GAE λ (Table 4: 0.95).
    pub gae_lambda: f64,
    /// Bootstrap convention of GAE ([`GaeBootstrap::Correct`]; ATLA's is `AtlaCode`).
    pub gae_bootstrap: GaeBootstrap,
    /// Surrogate clip ε (Table 4: 0.2).
    pub clip_coef: f64,
    /// Clip the value loss around the rollout values (ATLA true).
    pub clip_vloss: bool,
    /// Value clip range (ATLA 0.2).
    pub vf_clip_coef: f64,
    /// Normalise advantages per minibatch (ATLA true).
    pub norm_adv: bool,
    /// Entropy bonus (Table 4: 0).
    pub ent_coef: f64,
    /// Global gradient-norm clip per network; `None` = off (ATLA).
    pub max_grad_norm: Option<f64>,
    /// KL early stop; `None` = off (see the type docs).
    pub target_kl: Option<f64>,
    /// Hidden width of policy and critic (Table 4: 256).
    pub hidden_dim: usize,
    /// Hidden layers of policy and critic (Table 4: 3).
    pub hidden_depth: usize,
    /// Initial policy σ (ATLA: the adversary always starts at 1).
    pub initial_std: f64,
}

impl Default for PpoAttackConfig {
    /// BATTLE appendix Table 4 with ATLA's PPO for the rest (see the type docs).
    fn default() -> Self {
        PpoAttackConfig {
            num_steps: 2048,
            update_epochs: 10,
            num_minibatches: 32,
            learning_rate: 5e-5,
            value_learning_rate: 5e-5,
            adam_eps: 1e-5,
            gamma: 0.99,
            gae_lambda: 0.95,
            gae_bootstrap: GaeBootstrap::Correct,
            clip_coef: 0.2,
            clip_vloss: true,
            vf_clip_coef: 0.2,
            norm_adv: true,
            ent_coef: 0.0,
            max_grad_norm: None,
            target_kl: None,
            hidden_dim: 256,
            hidden_depth: 3,
            initial_std: 1.0,
        }
    }
}

impl PpoAttackConfig {
    /// The equivalent [`PpoConfig`] (no normalisers, no annealing, separate critic optimiser).
    pub fn to_ppo_config(&self) -> PpoConfig {
        PpoConfig {
            num_steps: self.num_steps,
            gamma: self.gamma,
            gae_lambda: self.gae_lambda,
            gae_bootstrap: self.gae_bootstrap,
            update_epochs: self.update_epochs,
            num_minibatches: self.num_minibatches,
            learning_rate: self.learning_rate,
            value_learning_rate: self.value_learning_rate,
            value_optimizer: ValueOptimizer::Separate,
            adam_eps: self.adam_eps,
            anneal_lr: false,
            max_grad_norm: self.max_grad_norm,
            target_kl: self.target_kl,
            clip_coef: self.clip_coef,
            clip_vloss: self.clip_vloss,
            vf_clip_coef: self.vf_clip_coef,
            norm_adv: self.norm_adv,
            ent_coef: self.ent_coef,
            hidden_dim: self.hidden_dim,
            hidden_depth: self.hidden_depth,
            initial_std: self.initial_std,
            norm_obs: false,
            norm_reward: false,
            reward_clip: None,
            ..PpoConfig::default()
        }
    }

    /// Checks every value (the error names the field).
    pub fn validate(&self) -> Result<(), AdversaryError> {
        self.to_ppo_config().validate().map_err(|e| match e {
            RlError::Config { key, reason } => AdversaryError::Config {
                key: format!("ppo.{key}"),
                reason,
            },
            other => AdversaryError::Rl(Box::new(other)),
        })
    }
}

/// The sample the policy drew at the last `perturb`, waiting for its reward in `observe`.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct Pending {
    obs: Vec<f32>,
    action: Vec<f32>,
    log_prob: f32,
    value: f32,
}

/// PPO in a victim-in-the-loop MDP: an [`rl_core::PpoLearner`] (policy, critic, their
/// optimisers, the update), the rollout being collected and the sample awaiting its reward (see
/// the [module docs](self)).
#[derive(Clone, Debug)]
pub(crate) struct PpoCore {
    learner: PpoLearner,
    buffer: RolloutBuffer,
    pending: Option<Pending>,
    spare: Option<Pending>,
    last_next_obs: Vec<f32>,
    dropped: u64,
}

impl PpoCore {
    /// A fresh learner for `config` (networks from the run's [`rl_core::Stream::Init`]
    /// generator, as [`PpoLearner::new`]).
    pub(crate) fn new(
        obs_dim: usize,
        act_dim: usize,
        config: &PpoAttackConfig,
        seed: u64,
    ) -> Result<Self, AdversaryError> {
        config.validate()?;
        let learner = PpoLearner::new(obs_dim, act_dim, &config.to_ppo_config(), seed).map_err(
            |e| match e {
                RlError::Config { key, reason } => AdversaryError::Config { key, reason },
                other => AdversaryError::Rl(Box::new(other)),
            },
        )?;
        Ok(PpoCore {
            buffer: learner.new_buffer(),
            learner,
            pending: None,
            spare: None,
            last_next_obs: vec![0.0; obs_dim],
            dropped: 0,
        })
    }

    pub(crate) fn policy(&self) -> &GaussianPolicy {
        self.learner.policy()
    }

    pub(crate) fn value_net(&self) -> &Mlp<f32> {
        self.learner.value_net()
    }

    pub(crate) fn buffer(&self) -> &RolloutBuffer {
        &self.buffer
    }

    pub(crate) fn num_updates(&self) -> u64 {
        self.learner.num_updates() as u64
    }

    /// The policy's action for `obs`: the mean μ(obs) (deterministic; nothing is recorded) or a
    /// sample x ~ N(μ, σ²), remembered with its log-probability and V(obs) for the next
    /// [`PpoCore::record`].
    pub(crate) fn act(
        &mut self,
        obs: &[f32],
        mode: ActMode,
        rng: &mut (impl Rng + ?Sized),
        action: &mut [f32],
    ) {
        match mode {
            ActMode::Deterministic => {
                self.learner.mean_action(obs, action);
                if let Some(p) = self.pending.take() {
                    self.spare = Some(p);
                }
            }
            ActMode::Sample => {
                let (log_prob, value) = self.learner.sample_action(obs, rng, action);
                let mut p = self
                    .pending
                    .take()
                    .or_else(|| self.spare.take())
                    .unwrap_or_else(|| Pending {
                        obs: Vec::new(),
                        action: Vec::new(),
                        log_prob: 0.0,
                        value: 0.0,
                    });
                p.obs.clear();
                p.obs.extend_from_slice(obs);
                p.action.clear();
                p.action.extend_from_slice(action);
                p.log_prob = log_prob;
                p.value = value;
                self.pending = Some(p);
            }
        }
    }

    /// Stores the pending sample with its reward and how the step ended (a time-limit
    /// truncation bootstraps from V(next_obs)). Without a pending sample (the step was acted
    /// deterministically) nothing is stored; a step that arrives while a full rollout awaits its
    /// update is dropped and counted.
    pub(crate) fn record(
        &mut self,
        reward: f32,
        next_obs: &[f32],
        terminated: bool,
        truncated: bool,
    ) {
        let Some(p) = self.pending.take() else {
            return;
        };
        if self.buffer.is_full() {
            self.dropped += 1;
        } else {
            let end = if terminated {
                StepEnd::Terminated
            } else if truncated {
                StepEnd::Truncated {
                    final_value: self.learner.value(next_obs),
                }
            } else {
                StepEnd::Continue
            };
            self.buffer
                .push(&p.obs, &p.action, p.log_prob, reward, p.value, end);
            self.last_next_obs.copy_from_slice(next_obs);
        }
        // Consumed: keep its buffers for the next sample.
        self.spare = Some(p);
    }

    /// A PPO update when the rollout is full (\[PPO\] Alg. 1): GAE with V(last next_obs) as the
    /// end-of-rollout bootstrap, then [`PpoLearner::update_with`] with the attack's generator;
    /// the rollout is cleared afterwards.
    pub(crate) fn update_if_full(
        &mut self,
        rng: &mut (impl Rng + ?Sized),
        attack: &'static str,
        step: u64,
    ) -> Result<Option<AttackLosses>, AdversaryError> {
        if !self.buffer.is_full() {
            return Ok(None);
        }
        self.learner
            .finish_rollout(&mut self.buffer, &self.last_next_obs);
        let reward_mean = self
            .buffer
            .rewards()
            .iter()
            .map(|&r| f64::from(r))
            .sum::<f64>()
            / self.buffer.len() as f64;
        let result = self.learner.update_with(&self.buffer, rng);
        self.buffer.clear();
        let stats = result.map_err(|e| match e {
            RlError::NonFinite { what, .. } => AdversaryError::NonFinite { attack, what, step },
            other => AdversaryError::Rl(Box::new(other)),
        })?;
        let dropped = std::mem::take(&mut self.dropped);
        Ok(Some(AttackLosses {
            values: vec![
                ("policy_loss", stats.policy_loss),
                ("value_loss", stats.value_loss),
                ("entropy", stats.entropy),
                ("approx_kl", stats.approx_kl),
                ("clip_fraction", stats.clip_fraction),
                ("explained_variance", stats.explained_variance),
                ("mean_std", stats.mean_std),
                ("rollout_reward_mean", reward_mean),
                ("dropped_steps", dropped as f64),
            ],
        }))
    }

    /// The networks and optimiser moments as named tensors ([`PpoLearner::put_tensors`]).
    pub(crate) fn checkpoint_tensors(&self) -> Result<Vec<(String, Tensor<f32>)>, AdversaryError> {
        let mut state = StateDict::new();
        self.learner.put_tensors(&mut state).map_err(put_error)?;
        Ok(state.into_tensors())
    }

    /// Restores [`PpoCore::checkpoint_tensors`] (all or nothing); the rollout in progress is
    /// discarded. `updates` is the update counter saved in the metadata.
    pub(crate) fn restore(
        &mut self,
        path: &Path,
        tensors: Vec<(String, Tensor<f32>)>,
        updates: u64,
    ) -> Result<(), AdversaryError> {
        let mut state = StateDict::from_tensors(path, tensors).map_err(|source| {
            AdversaryError::Checkpoint {
                path: path.to_path_buf(),
                source: Box::new(source),
            }
        })?;
        self.learner
            .load_tensors(&mut state)
            .map_err(|e| rl_checkpoint_error(path, e))?;
        self.learner.set_num_updates(updates as usize);
        self.buffer.clear();
        self.pending = None;
        self.dropped = 0;
        Ok(())
    }

    /// Writes the full state into `state`: [`PpoCore::checkpoint_tensors`], the rollout being
    /// collected (`rollout.`), the sample awaiting its reward, the last next observation and the
    /// counters.
    pub(crate) fn save_state(&self, state: &mut StateDict) -> Result<(), AdversaryError> {
        self.learner.put_tensors(state).map_err(put_error)?;
        state
            .scoped("rollout.", |s| self.buffer.save_state(s))
            .map_err(put_error)?;
        state
            .put_value("pending", &self.pending)
            .map_err(put_error)?;
        state
            .put_value("last_next_obs", &self.last_next_obs)
            .map_err(put_error)?;
        state
            .put_value("counters", &[self.dropped, self.num_updates()])
            .map_err(put_error)
    }

    /// Restores a state written by [`PpoCore::save_state`] (all or nothing).
    pub(crate) fn load_state(&mut self, state: &mut StateDict) -> Result<(), AdversaryError> {
        let (pending, last_next_obs, [dropped, updates]) = {
            let err = state_error(state);
            let pending: Option<Pending> = state.value("pending").map_err(&err)?;
            let last_next_obs: Vec<f32> = state.value("last_next_obs").map_err(&err)?;
            let counters: [u64; 2] = state.value("counters").map_err(&err)?;
            (pending, last_next_obs, counters)
        };
        let (od, ad) = (self.buffer.obs_dim(), self.buffer.act_dim());
        if last_next_obs.len() != od
            || pending
                .as_ref()
                .is_some_and(|p| p.obs.len() != od || p.action.len() != ad)
        {
            return Err(AdversaryError::Metadata {
                path: state.origin().to_path_buf(),
                reason: "PPO state of other dimensions".into(),
            });
        }
        let mut buffer = self.buffer.clone();
        state
            .scoped("rollout.", |s| buffer.load_state(s))
            .map_err(state_error(state))?;
        let path = state.origin().to_path_buf();
        self.learner
            .load_tensors(state)
            .map_err(|e| rl_checkpoint_error(&path, e))?;
        self.learner.set_num_updates(updates as usize);
        self.buffer = buffer;
        (self.pending, self.last_next_obs) = (pending, last_next_obs);
        self.dropped = dropped;
        Ok(())
    }
}

/// An [`RlError`] from restoring the learner's tensors, as the attack's error naming `path`.
fn rl_checkpoint_error(path: &Path, e: RlError) -> AdversaryError {
    match e {
        RlError::Checkpoint { source, .. } => AdversaryError::Checkpoint {
            path: path.to_path_buf(),
            source,
        },
        RlError::CheckpointFormat { reason, .. } => AdversaryError::Metadata {
            path: path.to_path_buf(),
            reason,
        },
        other => AdversaryError::Rl(Box::new(other)),
    }
}

/// Writes `tensors` and the metadata `attack`, `config` (JSON) and `updates` atomically to
/// `dir/file`.
pub(crate) fn save_checkpoint<C: Serialize>(
    dir: &Path,
    file: &str,
    attack: &str,
    config: &C,
    updates: u64,
    tensors: &[(String, Tensor<f32>)],
) -> Result<(), AdversaryError> {
    let path = dir.join(file);
    let named: Vec<(&str, &Tensor<f32>)> = tensors.iter().map(|(n, t)| (n.as_str(), t)).collect();
    let mut meta = BTreeMap::new();
    meta.insert("attack".to_string(), attack.to_string());
    meta.insert(
        "config".to_string(),
        serde_json::to_string(config).map_err(|e| AdversaryError::Metadata {
            path: path.clone(),
            reason: e.to_string(),
        })?,
    );
    meta.insert("updates".to_string(), updates.to_string());
    autodiff::save_safetensors(&path, &named, &meta).map_err(|source| AdversaryError::Checkpoint {
        path,
        source: Box::new(source),
    })
}

/// Reads `dir/file`, checks that it belongs to `attack` and that its recorded config equals
/// `config` (networks of another shape or budget would silently change the attack); returns the
/// path, the tensors and the update counter.
/// What [`load_checkpoint`] returns: the file, its tensors and the update counter.
pub(crate) type LoadedCheckpoint = (std::path::PathBuf, Vec<(String, Tensor<f32>)>, u64);

pub(crate) fn load_checkpoint<C: Serialize + for<'de> Deserialize<'de> + PartialEq>(
    dir: &Path,
    file: &str,
    attack: &str,
    config: &C,
) -> Result<LoadedCheckpoint, AdversaryError> {
    let path = dir.join(file);
    let (tensors, meta) =
        autodiff::load_safetensors::<f32>(&path).map_err(|source| AdversaryError::Checkpoint {
            path: path.clone(),
            source: Box::new(source),
        })?;
    let bad = |reason: String| AdversaryError::Metadata {
        path: path.clone(),
        reason,
    };
    if meta.get("attack").map(String::as_str) != Some(attack) {
        return Err(bad(format!(
            "not a {attack} attack checkpoint (metadata `attack` = {:?})",
            meta.get("attack")
        )));
    }
    let saved: C = serde_json::from_str(
        meta.get("config")
            .ok_or_else(|| bad("metadata `config` is missing".into()))?,
    )
    .map_err(|e| bad(format!("metadata `config`: {e}")))?;
    if &saved != config {
        return Err(bad(
            "the checkpoint was written with another configuration than this attack's".into(),
        ));
    }
    let updates = meta
        .get("updates")
        .ok_or_else(|| bad("metadata `updates` is missing".into()))?
        .parse::<u64>()
        .map_err(|e| bad(format!("metadata `updates`: {e}")))?;
    Ok((path, tensors, updates))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Every parameter value of the policy and the critic, as bits.
    fn bits<'a>(policy: &'a GaussianPolicy, value: &'a Mlp<f32>) -> Vec<u32> {
        policy
            .mean_net()
            .params()
            .iter()
            .chain(policy.log_std().iter())
            .chain(value.params().iter())
            .flat_map(|p| p.value.data().iter().map(|v| v.to_bits()))
            .collect()
    }

    #[test]
    fn the_attack_loop_feeds_the_learner_as_a_hand_written_rollout_would() {
        // act → record → update_if_full (with terminations, a truncation and deterministic steps
        // in between, which record nothing) gives the parameters of PpoLearner driven by hand
        // with the same generator, bit for bit.
        let config = PpoAttackConfig {
            num_steps: 64,
            num_minibatches: 4,
            update_epochs: 3,
            hidden_dim: 16,
            hidden_depth: 2,
            learning_rate: 1e-3,
            value_learning_rate: 1e-3,
            ..PpoAttackConfig::default()
        };
        let seed = 5;
        let mut core = PpoCore::new(3, 2, &config, seed).unwrap();
        let mut learner = PpoLearner::new(3, 2, &config.to_ppo_config(), seed).unwrap();
        let (mut rng_core, mut rng_hand) =
            (ChaCha8Rng::seed_from_u64(9), ChaCha8Rng::seed_from_u64(9));
        let mut buffer = learner.new_buffer();
        let (mut a_core, mut a_hand) = ([0.0f32; 2], [0.0f32; 2]);
        let obs_at = |t: usize| [(t as f32 * 0.37).sin(), (t as f32 * 0.11).cos(), 0.5];
        for t in 0..64 {
            let (obs, next) = (obs_at(t), obs_at(t + 1));
            core.act(&obs, ActMode::Deterministic, &mut rng_core, &mut a_core);
            core.record(1.0, &next, false, false);
            core.act(&obs, ActMode::Sample, &mut rng_core, &mut a_core);
            let (lp, v) = learner.sample_action(&obs, &mut rng_hand, &mut a_hand);
            assert_eq!(a_core, a_hand);
            let reward = a_hand[0] - a_hand[1].abs();
            let (terminated, truncated) = (t % 16 == 15, t == 40);
            core.record(reward, &next, terminated, truncated);
            let end = if terminated {
                StepEnd::Terminated
            } else if truncated {
                StepEnd::Truncated {
                    final_value: learner.value(&next),
                }
            } else {
                StepEnd::Continue
            };
            buffer.push(&obs, &a_hand, lp, reward, v, end);
        }
        assert_eq!(core.buffer().len(), 64);
        let losses = core
            .update_if_full(&mut rng_core, "test", 64)
            .unwrap()
            .unwrap();
        learner.finish_rollout(&mut buffer, &obs_at(64));
        let want = learner.update_with(&buffer, &mut rng_hand).unwrap();
        assert_eq!(losses.values[0], ("policy_loss", want.policy_loss));
        assert_eq!(
            bits(core.policy(), core.value_net()),
            bits(learner.policy(), learner.value_net())
        );
        assert_eq!((core.num_updates(), core.buffer().len()), (1, 0));
    }

    #[test]
    fn ppo_attack_config_validation_names_the_field() {
        let bad = PpoAttackConfig {
            clip_coef: -1.0,
            ..PpoAttackConfig::default()
        };
        match bad.validate() {
            Err(AdversaryError::Config { key, .. }) => assert_eq!(key, "ppo.clip_coef"),
            other => panic!("{other:?}"),
        }
        assert!(PpoAttackConfig::default().validate().is_ok());
        let json = serde_json::to_string(&PpoAttackConfig::default()).unwrap();
        assert_eq!(
            serde_json::from_str::<PpoAttackConfig>(&json).unwrap(),
            PpoAttackConfig::default()
        );
        assert!(serde_json::from_str::<PpoAttackConfig>(r#"{"bogus": 1}"#).is_err());
    }
}
