//! Training a [`DecisionTransformer`] on a [`DtDataset`], as kzl's `gym/experiment.py` does
//! (docs/baselines.md §5.4; its defaults are [`DtTrainConfig::default`]):
//!
//! 1. state mean/std over the whole dataset (population std + 1e-6);
//! 2. each step, a batch of B windows of K steps ([`DtBatcher::sample`]): trajectory drawn ∝
//!    its length, start uniform in it, so each window starts at a step drawn uniformly from
//!    all N steps (the same distribution, drawn with one integer); states normalised, RTG the
//!    undiscounted suffix sum / scale, timesteps clamped to `max_ep_len − 1`, windows that run
//!    past the end left-padded (states 0 *before* normalisation, actions −10, RTG 0,
//!    timestep 0, mask 0);
//! 3. the forward pass in training mode (dropout), loss = MSE between the predicted and the
//!    dataset actions over the unmasked steps;
//! 4. backward, `clip_grad_norm_(0.25)`, AdamW (lr 1e-4, weight decay 1e-4) with the linear
//!    warm-up lr · min((step + 1)/10 000, 1) (`LambdaLR`, stepped after each update).
//!
//! The trainer's whole state (parameters, AdamW moments, step, the sampler's and dropout's
//! generators) goes into a [`StateDict`], so a run resumed from it continues bit for bit.

use autodiff::{Adam, AdamConfig, StateDict, Tape, clip_grad_norm};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::config::{DtActivation, DtConfig};
use super::dataset::DtDataset;
use super::model::{DecisionTransformer, DtDropout, DtInputs};
use crate::error::{Result, RlError};
use crate::seeding::{RngState, Stream, stream_rng};

/// The action value of left padding (kzl: `np.ones(...) * -10.`).
pub const PAD_ACTION: f32 = -10.0;
/// Added to the state std (kzl: `np.std(states, axis=0) + 1e-6`).
pub const STATE_STD_EPS: f64 = 1e-6;

/// The model and optimisation of a Decision Transformer training run; the defaults are kzl's
/// `experiment.py` defaults (the "reproduced with" settings of its README).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DtTrainConfig {
    /// Context K in timesteps (`--K 20`).
    pub context_len: usize,
    /// Windows per batch (`--batch_size 64`).
    pub batch_size: usize,
    /// Token width (`--embed_dim 128`).
    pub embed_dim: usize,
    /// GPT-2 blocks (`--n_layer 3`).
    pub n_layer: usize,
    /// Attention heads (`--n_head 1`).
    pub n_head: usize,
    /// MLP activation, `relu` (`--activation_function relu`) or `gelu_new`.
    pub activation: String,
    /// `resid_pdrop` and `attn_pdrop` (`--dropout 0.1`).
    pub dropout: f64,
    /// `embd_pdrop` (kzl leaves `GPT2Config`'s default, 0.1).
    pub embd_dropout: f64,
    /// AdamW learning rate (`--learning_rate 1e-4`).
    pub lr: f64,
    /// AdamW decoupled weight decay (`--weight_decay 1e-4`), on every parameter.
    pub weight_decay: f64,
    /// Linear warm-up length in updates (`--warmup_steps 10000`).
    pub warmup_steps: u64,
    /// Max global gradient norm (`clip_grad_norm_(…, .25)`).
    pub grad_clip: f64,
    /// Returns and rewards are divided by this (`scale = 1000.`).
    pub scale: f64,
    /// Rows of the timestep table; dataset timesteps are clamped below it (`max_ep_len = 1000`).
    pub max_ep_len: usize,
    /// tanh on the action head (kzl `action_tanh=True`).
    pub action_tanh: bool,
    /// Updates in all (`--max_iters 10` × `--num_steps_per_iter 10000`).
    pub steps: u64,
}

impl Default for DtTrainConfig {
    fn default() -> Self {
        DtTrainConfig {
            context_len: 20,
            batch_size: 64,
            embed_dim: 128,
            n_layer: 3,
            n_head: 1,
            activation: "relu".into(),
            dropout: 0.1,
            embd_dropout: 0.1,
            lr: 1e-4,
            weight_decay: 1e-4,
            warmup_steps: 10_000,
            grad_clip: 0.25,
            scale: 1000.0,
            max_ep_len: 1000,
            action_tanh: true,
            steps: 100_000,
        }
    }
}

impl DtTrainConfig {
    /// Checks every value; errors name the key.
    pub fn validate(&self) -> Result<()> {
        let positive = [
            ("context_len", self.context_len),
            ("batch_size", self.batch_size),
            ("embed_dim", self.embed_dim),
            ("n_layer", self.n_layer),
            ("n_head", self.n_head),
            ("max_ep_len", self.max_ep_len),
        ];
        if let Some((k, _)) = positive.iter().find(|(_, v)| *v == 0) {
            return Err(RlError::config(*k, "must be at least 1"));
        }
        if !self.embed_dim.is_multiple_of(self.n_head) {
            return Err(RlError::config("n_head", "must divide embed_dim"));
        }
        self.activation()?;
        for (k, p) in [
            ("dropout", self.dropout),
            ("embd_dropout", self.embd_dropout),
        ] {
            if !(0.0..1.0).contains(&p) {
                return Err(RlError::config(k, format!("{p} is not in [0, 1)")));
            }
        }
        let finite_pos = [
            ("lr", self.lr),
            ("grad_clip", self.grad_clip),
            ("scale", self.scale),
        ];
        if let Some((k, v)) = finite_pos
            .iter()
            .find(|(_, v)| !(v.is_finite() && *v > 0.0))
        {
            return Err(RlError::config(
                *k,
                format!("{v} is not a finite number > 0"),
            ));
        }
        if !(self.weight_decay.is_finite() && self.weight_decay >= 0.0) {
            return Err(RlError::config("weight_decay", "must be finite and ≥ 0"));
        }
        if self.warmup_steps == 0 {
            return Err(RlError::config("warmup_steps", "must be at least 1"));
        }
        Ok(())
    }

    fn activation(&self) -> Result<DtActivation> {
        match self.activation.as_str() {
            "relu" => Ok(DtActivation::Relu),
            "gelu_new" | "gelu" => Ok(DtActivation::GeluTanh),
            other => Err(RlError::config(
                "activation",
                format!("`{other}` is not `relu` or `gelu_new`"),
            )),
        }
    }

    /// The model configuration for states of `state_dim` and actions of `act_dim`: GPT-2 with
    /// `n_inner` = 4·embed and 1024 positions, as kzl's and the hub checkpoints'.
    pub fn model_config(&self, state_dim: usize, act_dim: usize) -> Result<DtConfig> {
        Ok(DtConfig {
            state_dim,
            act_dim,
            hidden_size: self.embed_dim,
            n_layer: self.n_layer,
            n_head: self.n_head,
            n_inner: 4 * self.embed_dim,
            max_ep_len: self.max_ep_len,
            n_positions: 1024,
            activation: self.activation()?,
            action_tanh: self.action_tanh,
            layer_norm_epsilon: 1e-5,
            scale_attn_weights: true,
            scale_attn_by_inverse_layer_idx: false,
            context_len: self.context_len,
        })
    }

    /// The learning-rate multiplier of update `step` (0-based): min((step + 1)/warmup, 1).
    pub fn warmup_factor(&self, step: u64) -> f64 {
        ((step + 1) as f64 / self.warmup_steps as f64).min(1.0)
    }
}

/// One batch of B windows of K steps, in the buffers the forward pass reads.
#[derive(Clone, Debug, Default)]
pub struct DtBatch {
    /// ŝ, `[B, K, state_dim]`.
    pub states: Vec<f32>,
    /// a (inputs and targets), `[B, K, act_dim]`.
    pub actions: Vec<f32>,
    /// R̂, `[B, K]`.
    pub returns_to_go: Vec<f32>,
    /// τ, `[B, K]`.
    pub timesteps: Vec<usize>,
    /// False on padding, `[B, K]`.
    pub mask: Vec<bool>,
    /// The loss weight of each action entry: 1/(unmasked steps · act_dim) where unmasked, else
    /// 0, `[B, K, act_dim]` (so the weighted sum of squares is the masked MSE).
    pub loss_weights: Vec<f32>,
}

/// What batch construction needs from a dataset, computed once: the normalisation, each
/// step's return-to-go and where each trajectory starts.
#[derive(Clone, Debug)]
pub struct DtBatcher {
    /// Dataset state mean.
    pub state_mean: Vec<f32>,
    /// Dataset state std (+ 1e-6).
    pub state_std: Vec<f32>,
    /// R̂ of every step: the suffix sum of its trajectory's rewards (f64) / scale.
    rtg: Vec<f32>,
    /// The first global step of each trajectory, then N.
    starts: Vec<usize>,
    context_len: usize,
    batch_size: usize,
    max_ep_len: usize,
}

impl DtBatcher {
    /// The batcher of `data` for `config`'s K, B, scale and `max_ep_len`.
    pub fn new(data: &DtDataset, config: &DtTrainConfig) -> Result<Self> {
        if data.trajectories.is_empty() {
            return Err(RlError::ModelInput {
                what: "dataset",
                reason: "it holds no trajectory".into(),
            });
        }
        let (state_mean, state_std) = data.state_stats();
        let mut rtg = Vec::with_capacity(data.num_steps());
        let mut starts = vec![0];
        for t in &data.trajectories {
            let mut suffix = vec![0f64; t.len()];
            let mut acc = 0f64;
            for (i, &r) in t.rewards.iter().enumerate().rev() {
                acc += f64::from(r);
                suffix[i] = acc;
            }
            rtg.extend(suffix.iter().map(|&g| (g / config.scale) as f32));
            starts.push(starts.last().copied().unwrap_or(0) + t.len());
        }
        Ok(DtBatcher {
            state_mean,
            state_std,
            rtg,
            starts,
            context_len: config.context_len,
            batch_size: config.batch_size,
            max_ep_len: config.max_ep_len,
        })
    }

    /// Fills `batch` with `batch_size` windows whose starts are drawn from `rng`, and the loss
    /// weights.
    pub fn sample(&self, data: &DtDataset, rng: &mut ChaCha8Rng, batch: &mut DtBatch) {
        let total = *self.starts.last().expect("starts begins with 0");
        self.resize(data, batch);
        for b in 0..self.batch_size {
            let global = rng.random_range(0..total);
            let traj = self.starts.partition_point(|&s| s <= global) - 1;
            self.fill_window(data, traj, global - self.starts[traj], b, batch);
        }
        self.finish_weights(data.act_dim, batch);
    }

    fn resize(&self, data: &DtDataset, batch: &mut DtBatch) {
        let n = self.batch_size * self.context_len;
        batch.states.resize(n * data.state_dim, 0.0);
        batch.actions.resize(n * data.act_dim, 0.0);
        batch.returns_to_go.resize(n, 0.0);
        batch.timesteps.resize(n, 0);
        batch.mask.resize(n, false);
        batch.loss_weights.resize(n * data.act_dim, 0.0);
    }

    /// Window `b` of the batch: trajectory `traj` from its step `start`, at most K steps,
    /// left-padded to K (the loss weights are set by [`DtBatcher::finish_weights`]).
    ///
    /// # Panics
    /// If `traj`, `start` or `b` is out of range.
    pub fn fill_window(
        &self,
        data: &DtDataset,
        traj: usize,
        start: usize,
        b: usize,
        batch: &mut DtBatch,
    ) {
        let (k, sd, ad) = (self.context_len, data.state_dim, data.act_dim);
        if batch.mask.len() < (b + 1) * k {
            self.resize(data, batch);
        }
        let t = &data.trajectories[traj];
        let len = (t.len() - start).min(k);
        let pad = k - len;
        for j in 0..k {
            let row = b * k + j;
            let states = &mut batch.states[row * sd..(row + 1) * sd];
            let actions = &mut batch.actions[row * ad..(row + 1) * ad];
            if j < pad {
                // Padding: state 0 before normalisation, action −10, RTG 0, timestep 0, mask 0.
                for ((s, m), sdv) in states.iter_mut().zip(&self.state_mean).zip(&self.state_std) {
                    *s = (0.0 - m) / sdv;
                }
                actions.fill(PAD_ACTION);
                batch.returns_to_go[row] = 0.0;
                batch.timesteps[row] = 0;
                batch.mask[row] = false;
                continue;
            }
            let i = start + j - pad;
            let obs = &t.observations[i * sd..(i + 1) * sd];
            for (((s, &x), m), sdv) in states
                .iter_mut()
                .zip(obs)
                .zip(&self.state_mean)
                .zip(&self.state_std)
            {
                *s = (x - m) / sdv;
            }
            actions.copy_from_slice(&t.actions[i * ad..(i + 1) * ad]);
            batch.returns_to_go[row] = self.rtg[self.starts[traj] + i];
            batch.timesteps[row] = i.min(self.max_ep_len - 1);
            batch.mask[row] = true;
        }
    }

    /// Sets the loss weights from the masks: the MSE averages over the whole batch's unmasked
    /// entries (kzl's `torch.mean` over the selected rows).
    pub fn finish_weights(&self, act_dim: usize, batch: &mut DtBatch) {
        let unmasked = batch.mask.iter().filter(|&&m| m).count();
        let w = 1.0 / (unmasked * act_dim) as f32;
        for (row, &m) in batch.mask.iter().enumerate() {
            batch.loss_weights[row * act_dim..(row + 1) * act_dim].fill(if m { w } else { 0.0 });
        }
    }
}

/// A Decision Transformer being trained: the model, AdamW, dropout, the batch sampler and the
/// update count (see the module docs for one step).
pub struct DtTrainer {
    config: DtTrainConfig,
    model: DecisionTransformer<f32>,
    adam: Adam<f32>,
    dropout: DtDropout<f32>,
    sampler: ChaCha8Rng,
    batcher: DtBatcher,
    batch: DtBatch,
    tape: Tape<f32>,
    step: u64,
}

impl DtTrainer {
    /// A fresh trainer for `data`: the model initialised from `stream_rng(seed, Init, 0)` (HF's
    /// scheme), batches from `(seed, Sampler, 0)`, dropout from `(seed, Update, 0)`.
    pub fn new(config: &DtTrainConfig, data: &DtDataset, seed: u64) -> Result<Self> {
        config.validate()?;
        let model_config = config.model_config(data.state_dim, data.act_dim)?;
        let model = DecisionTransformer::new(model_config, &mut stream_rng(seed, Stream::Init, 0));
        let adam = Adam::new(
            model.params(),
            AdamConfig {
                lr: config.lr,
                weight_decay: config.weight_decay,
                decoupled: true,
                ..AdamConfig::default()
            },
        );
        let dropout = DtDropout::new(
            config.embd_dropout,
            config.dropout,
            config.dropout,
            stream_rng(seed, Stream::Update, 0),
        )?;
        Ok(DtTrainer {
            config: config.clone(),
            model,
            adam,
            dropout,
            sampler: stream_rng(seed, Stream::Sampler, 0),
            batcher: DtBatcher::new(data, config)?,
            batch: DtBatch::default(),
            tape: Tape::new(),
            step: 0,
        })
    }

    /// Updates done.
    pub fn step(&self) -> u64 {
        self.step
    }

    /// The model.
    pub fn model(&self) -> &DecisionTransformer<f32> {
        &self.model
    }

    /// The normalisation and batch construction of this run's dataset.
    pub fn batcher(&self) -> &DtBatcher {
        &self.batcher
    }

    /// One update (module docs, steps 2–4); returns the batch's loss before the update.
    pub fn train_step(&mut self, data: &DtDataset) -> Result<f32> {
        let c = &self.config;
        let (b, k, sd, ad) = (c.batch_size, c.context_len, data.state_dim, data.act_dim);
        // 2. A batch of B windows of K steps.
        self.batcher
            .sample(data, &mut self.sampler, &mut self.batch);
        // 3. Forward in training mode; MSE over the unmasked steps.
        self.tape.reset();
        let tape = &self.tape;
        let batch = &self.batch;
        let inputs = DtInputs {
            states: tape.constant_slice(&batch.states, &[b, k, sd]),
            actions: tape.constant_slice(&batch.actions, &[b, k, ad]),
            returns_to_go: tape.constant_slice(&batch.returns_to_go, &[b, k, 1]),
            timesteps: &batch.timesteps,
            attention_mask: Some(&batch.mask),
        };
        let out =
            self.model
                .forward_train(self.model.params(), tape, &inputs, &mut self.dropout)?;
        let weights = tape.constant_slice(&batch.loss_weights, &[b, k, ad]);
        let loss = ((out.actions - inputs.actions).square() * weights).sum();
        let value = loss.item();
        if !value.is_finite() {
            return Err(RlError::NonFinite {
                what: "DT loss",
                update: self.step,
                value: f64::from(value),
            });
        }
        // 4. Backward, clip to 0.25, AdamW at the warmed-up learning rate.
        loss.backward();
        self.tape.write_param_grads(self.model.params_mut());
        clip_grad_norm(self.model.params_mut(), c.grad_clip);
        self.adam.set_lr(c.lr * c.warmup_factor(self.step));
        self.adam
            .step(self.model.params_mut())
            .map_err(|source| RlError::Optimizer {
                what: "decision transformer",
                source,
            })?;
        self.step += 1;
        Ok(value)
    }

    /// Writes the trainer's state under `prefix`: the parameters (HF names), the AdamW state,
    /// the update count and both generators' positions.
    pub fn save_state(&self, state: &mut StateDict, prefix: &str) -> Result<()> {
        let err = |e| RlError::checkpoint("<dt trainer state>", e);
        state.scoped(prefix, |s| {
            s.scoped("model.", |s| s.put_params(self.model.params()))
                .map_err(err)?;
            s.put_adam("adam.", &self.adam).map_err(err)?;
            s.put_value("step", &self.step).map_err(err)?;
            s.put_value("sampler_rng", &RngState::of(&self.sampler))
                .map_err(err)?;
            s.put_value("dropout_rng", &RngState::of(self.dropout.rng()))
                .map_err(err)
        })
    }

    /// Restores a state [`DtTrainer::save_state`] wrote into a trainer built with the same
    /// config and dataset.
    pub fn load_state(&mut self, state: &mut StateDict, prefix: &str) -> Result<()> {
        let path = state.origin().to_path_buf();
        let err = |e| RlError::checkpoint(path.clone(), e);
        let bad_rng = |what: &str| RlError::CheckpointFormat {
            path: path.clone(),
            reason: format!("`{prefix}{what}` is not a generator state"),
        };
        state.scoped(prefix, |s| {
            s.scoped("model.", |s| s.load_params(self.model.params_mut()))
                .map_err(err)?;
            s.load_adam("adam.", &mut self.adam).map_err(err)?;
            self.step = s.value("step").map_err(err)?;
            let rng = |s: &StateDict, k: &str| -> Result<ChaCha8Rng> {
                let st: RngState = s.value(k).map_err(err)?;
                st.restore().ok_or_else(|| bad_rng(k))
            };
            self.sampler = rng(s, "sampler_rng")?;
            self.dropout.set_rng(rng(s, "dropout_rng")?);
            Ok(())
        })
    }
}
