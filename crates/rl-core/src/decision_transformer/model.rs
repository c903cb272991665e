//! [`DecisionTransformer`]: Hugging Face's `DecisionTransformerModel` with its parameter names and
//! layouts, and its forward pass on a tape (batched, differentiable in states, actions,
//! returns-to-go and parameters; the steps are numbered in the type's documentation).

use autodiff::{Activation, Float, ParamStore, Tape, Tensor, Var};
use rand::{Rng, RngExt};
use rand_chacha::ChaCha8Rng;

use super::config::{DtActivation, DtConfig, EMBED_LN_EPS};
use crate::error::{Result, RlError};

/// Parameters before the first block: `embed_timestep`, `embed_return` (w, b), `embed_state`
/// (w, b), `embed_action` (w, b), `embed_ln` (w, b), `encoder.wpe`.
pub(crate) const HEAD_PARAMS: usize = 10;
/// Parameters per block: `ln_1` (w, b), `attn.c_attn` (w, b), `attn.c_proj` (w, b), `ln_2` (w, b),
/// `mlp.c_fc` (w, b), `mlp.c_proj` (w, b).
pub(crate) const BLOCK_PARAMS: usize = 12;

/// Indices into the parameter store (see [`DecisionTransformer::param_layout`]).
pub(crate) mod idx {
    pub const TIMESTEP: usize = 0;
    pub const RETURN: usize = 1;
    pub const STATE: usize = 3;
    pub const ACTION: usize = 5;
    pub const EMBED_LN: usize = 7;
    pub const WPE: usize = 9;
    // Within a block.
    pub const LN_1: usize = 0;
    pub const C_ATTN: usize = 2;
    pub const ATTN_PROJ: usize = 4;
    pub const LN_2: usize = 6;
    pub const C_FC: usize = 8;
    pub const MLP_PROJ: usize = 10;
    // After the blocks.
    pub const LN_F: usize = 0;
    pub const PREDICT_STATE: usize = 2;
    pub const PREDICT_ACTION: usize = 4;
    pub const PREDICT_RETURN: usize = 6;
}

/// A Decision Transformer with Hugging Face's parameter names and layouts, so a hub checkpoint's
/// `model.safetensors` loads unchanged ([`DecisionTransformer::from_pretrained`]), and
/// `autodiff::save_params` of [`DecisionTransformer::params`] writes one `from_pretrained` loads
/// (it lacks only the unused `encoder.wte`, which HF then initialises; older transformers want
/// the metadata `format` = `pt`).
///
/// The forward pass (docs/baselines.md §5.2), for a batch of contexts of K steps:
/// 1. E_t = `embed_timestep[τ_t]`.
/// 2. x^R_t = `embed_return`(R̂_t) + E_t, x^s_t = `embed_state`(ŝ_t) + E_t,
///    x^a_t = `embed_action`(a_t) + E_t.
/// 3. Interleave into 3K tokens (R̂₁, s₁, a₁, R̂₂, …) and apply `embed_ln`; each step's mask
///    covers its three tokens.
/// 4. Add `encoder.wpe[0]` to every token (HF passes all-zero position ids); then per block
///    h += Attn(LN₁ h) with causal and padding masks, h += MLP(LN₂ h); then `encoder.ln_f`.
///    The blocks' linear maps are GPT-2 `Conv1D`s: weight `[in, out]`, y = x·W + b, and `c_attn`
///    outputs [q | k | v].
/// 5. Heads: the action `predict_action` (+ tanh) reads each **state** token; `predict_state`
///    and `predict_return` read each action token.
///
/// Dropout is the identity (evaluation mode) except in [`DecisionTransformer::forward_train`],
/// which applies GPT-2's four dropouts ([`DtDropout`]). Padded (mask 0) steps never influence
/// unmasked ones; their own outputs are unspecified (finite): here their attention rows are zero.
#[derive(Clone, Debug)]
pub struct DecisionTransformer<T: Float> {
    pub(crate) config: DtConfig,
    pub(crate) params: ParamStore<T>,
}

/// The inputs of one batched forward pass: B contexts of K steps.
#[derive(Clone, Copy)]
pub struct DtInputs<'t, 'a, T: Float> {
    /// ŝ, `[B, K, state_dim]` (normalised states).
    pub states: Var<'t, T>,
    /// a, `[B, K, act_dim]`.
    pub actions: Var<'t, T>,
    /// R̂ (returns-to-go divided by the scale), `[B, K, 1]`.
    pub returns_to_go: Var<'t, T>,
    /// τ, B·K timesteps below `max_ep_len`, row-major.
    pub timesteps: &'a [usize],
    /// B·K flags, false on padding; `None` attends to every step (HF's default of all ones).
    pub attention_mask: Option<&'a [bool]>,
}

/// The predictions of one forward pass.
#[derive(Clone, Copy)]
pub struct DtOutputs<'t, T: Float> {
    /// â at each state token, `[B, K, act_dim]`.
    pub actions: Var<'t, T>,
    /// The action head before its tanh (equal to `actions` without `action_tanh`),
    /// `[B, K, act_dim]`: the pre-squash mean an attack's Gaussian view of the DT uses.
    pub action_preactivation: Var<'t, T>,
    /// The next-state prediction at each action token, `[B, K, state_dim]`.
    pub states: Var<'t, T>,
    /// The return prediction at each action token, `[B, K, 1]`.
    pub returns: Var<'t, T>,
}

impl<T: Float> DecisionTransformer<T> {
    /// A freshly initialised model in HF's scheme: weights N(0, 0.02²), zero biases, LayerNorms
    /// (1, 0).
    pub fn new<R: Rng + ?Sized>(config: DtConfig, rng: &mut R) -> Self {
        let mut params = ParamStore::new();
        for (name, dims) in Self::param_layout(&config) {
            let value = if name.contains("ln_") || name.starts_with("embed_ln") {
                if name.ends_with("weight") {
                    Tensor::ones(&dims)
                } else {
                    Tensor::zeros(&dims)
                }
            } else if name.ends_with("bias") {
                Tensor::zeros(&dims)
            } else {
                let mut w = Tensor::<T>::randn(&dims, rng);
                w.data_mut()
                    .iter_mut()
                    .for_each(|v| *v *= T::from_f64(0.02));
                w
            };
            params.push(name, value);
        }
        DecisionTransformer { config, params }
    }

    /// Every parameter's HF name and shape, in the store's order. `nn.Linear` weights are
    /// `[out, in]`; the blocks' `Conv1D` weights are `[in, out]`.
    pub fn param_layout(c: &DtConfig) -> Vec<(String, Vec<usize>)> {
        let (h, s, a) = (c.hidden_size, c.state_dim, c.act_dim);
        let mut v: Vec<(String, Vec<usize>)> = vec![
            ("embed_timestep.weight".into(), vec![c.max_ep_len, h]),
            ("embed_return.weight".into(), vec![h, 1]),
            ("embed_return.bias".into(), vec![h]),
            ("embed_state.weight".into(), vec![h, s]),
            ("embed_state.bias".into(), vec![h]),
            ("embed_action.weight".into(), vec![h, a]),
            ("embed_action.bias".into(), vec![h]),
            ("embed_ln.weight".into(), vec![h]),
            ("embed_ln.bias".into(), vec![h]),
            ("encoder.wpe.weight".into(), vec![c.n_positions, h]),
        ];
        for l in 0..c.n_layer {
            let p = format!("encoder.h.{l}");
            for (part, dims) in [
                ("ln_1.weight", vec![h]),
                ("ln_1.bias", vec![h]),
                ("attn.c_attn.weight", vec![h, 3 * h]),
                ("attn.c_attn.bias", vec![3 * h]),
                ("attn.c_proj.weight", vec![h, h]),
                ("attn.c_proj.bias", vec![h]),
                ("ln_2.weight", vec![h]),
                ("ln_2.bias", vec![h]),
                ("mlp.c_fc.weight", vec![h, c.n_inner]),
                ("mlp.c_fc.bias", vec![c.n_inner]),
                ("mlp.c_proj.weight", vec![c.n_inner, h]),
                ("mlp.c_proj.bias", vec![h]),
            ] {
                v.push((format!("{p}.{part}"), dims));
            }
        }
        v.extend([
            ("encoder.ln_f.weight".into(), vec![h]),
            ("encoder.ln_f.bias".into(), vec![h]),
            ("predict_state.weight".into(), vec![s, h]),
            ("predict_state.bias".into(), vec![s]),
            ("predict_action.0.weight".into(), vec![a, h]),
            ("predict_action.0.bias".into(), vec![a]),
            ("predict_return.weight".into(), vec![1, h]),
            ("predict_return.bias".into(), vec![1]),
        ]);
        v
    }

    /// The configuration.
    pub fn config(&self) -> &DtConfig {
        &self.config
    }

    /// The parameters, named as in HF's `state_dict` (without the unused `encoder.wte`).
    pub fn params(&self) -> &ParamStore<T> {
        &self.params
    }

    /// The parameters, mutable.
    pub fn params_mut(&mut self) -> &mut ParamStore<T> {
        &mut self.params
    }

    /// Index of block `l`'s first parameter.
    pub(crate) fn block(&self, l: usize) -> usize {
        HEAD_PARAMS + BLOCK_PARAMS * l
    }

    /// Index of the first parameter after the blocks (`encoder.ln_f.weight`).
    pub(crate) fn tail(&self) -> usize {
        self.block(self.config.n_layer)
    }

    /// The attention-score scale of block `l`.
    pub(crate) fn attn_scale(&self, l: usize) -> T {
        let mut s = 1.0;
        if self.config.scale_attn_weights {
            s /= (self.config.head_dim() as f64).sqrt();
        }
        if self.config.scale_attn_by_inverse_layer_idx {
            s /= (l + 1) as f64;
        }
        T::from_f64(s)
    }

    /// The forward pass with the model's own parameters.
    pub fn forward<'t>(
        &self,
        tape: &'t Tape<T>,
        inputs: &DtInputs<'t, '_, T>,
    ) -> Result<DtOutputs<'t, T>> {
        self.forward_with(&self.params, tape, inputs)
    }

    /// The forward pass (steps 1–5 of the module doc) with the parameter values `params` (a store
    /// of this model's layout, e.g. a look-ahead step). Fails with [`RlError::Dimension`] or
    /// [`RlError::ModelInput`] for inputs of the wrong shapes or timesteps out of range.
    ///
    /// Each call builds the `[B, 3K, 3K]` attention mask in a new buffer (the tape recycles the
    /// rest); acting in an environment goes through the allocation-free
    /// [`DecisionTransformer::predict_action_into`] instead.
    pub fn forward_with<'t>(
        &self,
        params: &ParamStore<T>,
        tape: &'t Tape<T>,
        inputs: &DtInputs<'t, '_, T>,
    ) -> Result<DtOutputs<'t, T>> {
        let mut mask = Vec::new();
        self.forward_impl(params, tape, inputs, &mut mask, None)
    }

    /// The forward pass in training mode: [`DecisionTransformer::forward_with`] with GPT-2's
    /// dropouts drawn from `dropout` (after `wpe` is added, on the attention weights, after
    /// each block's attention projection and after its MLP), whose buffers it reuses, the
    /// attention mask's included.
    pub fn forward_train<'t>(
        &self,
        params: &ParamStore<T>,
        tape: &'t Tape<T>,
        inputs: &DtInputs<'t, '_, T>,
        dropout: &mut DtDropout<T>,
    ) -> Result<DtOutputs<'t, T>> {
        let mut mask = std::mem::take(&mut dropout.attn_mask);
        let out = self.forward_impl(params, tape, inputs, &mut mask, Some(dropout));
        dropout.attn_mask = mask;
        out
    }

    /// Steps 1–5, with dropout when `dropout` is given; `mask` is the attention mask's buffer.
    fn forward_impl<'t>(
        &self,
        params: &ParamStore<T>,
        tape: &'t Tape<T>,
        inputs: &DtInputs<'t, '_, T>,
        mask: &mut Vec<T>,
        mut dropout: Option<&mut DtDropout<T>>,
    ) -> Result<DtOutputs<'t, T>> {
        let (b, k) = self.check_inputs(inputs)?;
        let c = &self.config;
        let (h, n) = (c.hidden_size, b * k);
        let p = |i: usize| tape.param(params.get(i));
        let linear = |x: Var<'t, T>, i: usize, act| x.linear(p(i), Some(p(i + 1)), act);
        // 1–2. Embeddings of each modality plus the timestep embedding.
        let time = p(idx::TIMESTEP).gather_rows(inputs.timesteps);
        let r = linear(
            inputs.returns_to_go.reshape(&[n, 1]),
            idx::RETURN,
            Activation::Identity,
        );
        let s = linear(
            inputs.states.reshape(&[n, c.state_dim]),
            idx::STATE,
            Activation::Identity,
        );
        let a = linear(
            inputs.actions.reshape(&[n, c.act_dim]),
            idx::ACTION,
            Activation::Identity,
        );
        // 3. Interleave (R̂_t, s_t, a_t) and normalise.
        let tokens = tape
            .concat(&[r + time, s + time, a + time])
            .reshape(&[3 * n, h]);
        let x = tokens.layer_norm(
            p(idx::EMBED_LN),
            p(idx::EMBED_LN + 1),
            T::from_f64(EMBED_LN_EPS),
        );
        // 4. wpe[0] on every token, the blocks, ln_f.
        let mut x = x + p(idx::WPE).gather_rows(&[0]);
        if let Some(d) = dropout.as_deref_mut() {
            x = d.apply(tape, x, d.embd);
        }
        attention_mask_into(mask, b, k, inputs.attention_mask);
        let mask = tape.constant_slice(mask, &[b, 3 * k, 3 * k]);
        for l in 0..c.n_layer {
            x = self.block_forward(params, tape, l, x, mask, b, dropout.as_deref_mut());
        }
        let t = self.tail();
        let eps = T::from_f64(c.layer_norm_epsilon);
        let x = x
            .layer_norm(p(t + idx::LN_F), p(t + idx::LN_F + 1), eps)
            .reshape(&[n, 3 * h]);
        // 5. Heads at the state tokens (actions) and the action tokens (states, returns).
        let (state_tok, action_tok) = (x.slice_last(h, h), x.slice_last(2 * h, h));
        let pre = linear(state_tok, t + idx::PREDICT_ACTION, Activation::Identity)
            .reshape(&[b, k, c.act_dim]);
        Ok(DtOutputs {
            actions: if c.action_tanh { pre.tanh() } else { pre },
            action_preactivation: pre,
            states: linear(action_tok, t + idx::PREDICT_STATE, Activation::Identity).reshape(&[
                b,
                k,
                c.state_dim,
            ]),
            returns: linear(action_tok, t + idx::PREDICT_RETURN, Activation::Identity)
                .reshape(&[b, k, 1]),
        })
    }

    /// One pre-LN GPT-2 block on the `[B·3K, H]` token matrix.
    #[allow(clippy::too_many_arguments)]
    fn block_forward<'t>(
        &self,
        params: &ParamStore<T>,
        tape: &'t Tape<T>,
        l: usize,
        x: Var<'t, T>,
        mask: Var<'t, T>,
        batch: usize,
        mut dropout: Option<&mut DtDropout<T>>,
    ) -> Var<'t, T> {
        let c = &self.config;
        let (h, hd) = (c.hidden_size, c.head_dim());
        let tokens = x.dims()[0] / batch;
        let base = self.block(l);
        let p = |i: usize| tape.param(params.get(base + i));
        let conv1d = |x: Var<'t, T>, i: usize| x.matmul(p(i)) + p(i + 1);
        let eps = T::from_f64(c.layer_norm_epsilon);
        let qkv = conv1d(
            x.layer_norm(p(idx::LN_1), p(idx::LN_1 + 1), eps),
            idx::C_ATTN,
        );
        let mut heads: Vec<Var<'t, T>> = Vec::with_capacity(c.n_head);
        for head in 0..c.n_head {
            let part = |j: usize| {
                qkv.slice_last(j * h + head * hd, hd)
                    .reshape(&[batch, tokens, hd])
            };
            let scores = part(0)
                .matmul_t(part(1), false, true)
                .scale(self.attn_scale(l));
            let mut weights = scores.masked_softmax(mask);
            if let Some(d) = dropout.as_deref_mut() {
                weights = d.apply(tape, weights, d.attn);
            }
            heads.push(weights.matmul(part(2)).reshape(&[batch * tokens, hd]));
        }
        let attn = if heads.len() == 1 {
            heads[0]
        } else {
            tape.concat(&heads)
        };
        let mut resid = |y: Var<'t, T>| match dropout.as_deref_mut() {
            Some(d) => d.apply(tape, y, d.resid),
            None => y,
        };
        let x = x + resid(conv1d(attn, idx::ATTN_PROJ));
        let hidden = conv1d(x.layer_norm(p(idx::LN_2), p(idx::LN_2 + 1), eps), idx::C_FC);
        let hidden = match c.activation {
            DtActivation::Relu => hidden.relu(),
            DtActivation::GeluTanh => hidden.gelu_tanh(),
        };
        x + resid(conv1d(hidden, idx::MLP_PROJ))
    }

    /// (B, K) of well-formed inputs.
    fn check_inputs(&self, inputs: &DtInputs<'_, '_, T>) -> Result<(usize, usize)> {
        let c = &self.config;
        let sd = inputs.states.dims();
        let [b, k, _] = sd[..] else {
            return Err(RlError::ModelInput {
                what: "states",
                reason: format!("shape {sd:?} is not [batch, steps, state_dim]"),
            });
        };
        for (what, got, want) in [
            ("states", sd.clone(), vec![b, k, c.state_dim]),
            ("actions", inputs.actions.dims(), vec![b, k, c.act_dim]),
            ("returns_to_go", inputs.returns_to_go.dims(), vec![b, k, 1]),
        ] {
            if got != want {
                return Err(RlError::ModelInput {
                    what,
                    reason: format!("shape {got:?}, expected {want:?}"),
                });
            }
        }
        if b == 0 || k == 0 {
            return Err(RlError::ModelInput {
                what: "states",
                reason: format!("shape {sd:?} is empty"),
            });
        }
        check_steps(c, inputs.timesteps, b * k)?;
        if let Some(m) = inputs.attention_mask
            && m.len() != b * k
        {
            return Err(RlError::Dimension {
                what: "attention_mask",
                expected: b * k,
                got: m.len(),
            });
        }
        Ok((b, k))
    }
}

/// `n` timesteps, each below `max_ep_len`.
pub(crate) fn check_steps(c: &DtConfig, timesteps: &[usize], n: usize) -> Result<()> {
    if timesteps.len() != n {
        return Err(RlError::Dimension {
            what: "timesteps",
            expected: n,
            got: timesteps.len(),
        });
    }
    if let Some(&t) = timesteps.iter().find(|&&t| t >= c.max_ep_len) {
        return Err(RlError::ModelInput {
            what: "timesteps",
            reason: format!("timestep {t} is not below max_ep_len {}", c.max_ep_len),
        });
    }
    Ok(())
}

/// The `[B, 3K, 3K]` attention mask into `out`: token j is visible from token i when j ≤ i and
/// j's step is not padding (1 allowed, 0 masked).
fn attention_mask_into<T: Float>(
    out: &mut Vec<T>,
    batch: usize,
    steps: usize,
    mask: Option<&[bool]>,
) {
    let n = 3 * steps;
    out.clear();
    out.resize(batch * n * n, T::ZERO);
    for b in 0..batch {
        for i in 0..n {
            for j in 0..=i {
                let visible = mask.is_none_or(|m| m[b * steps + j / 3]);
                if visible {
                    out[(b * n + i) * n + j] = T::ONE;
                }
            }
        }
    }
}

/// GPT-2's dropouts for [`DecisionTransformer::forward_train`], as `nn.Dropout` in training mode:
/// each element is zeroed with probability p and the rest scaled by 1/(1 − p), the masks drawn
/// from the generator this holds (seeded, so a run is reproducible and resumable from its
/// position). Rates as in `GPT2Config`: `embd` (after `wpe`), `attn` (the attention weights),
/// `resid` (after each block's attention projection and after its MLP).
#[derive(Clone, Debug)]
pub struct DtDropout<T> {
    /// `embd_pdrop`.
    pub embd: f64,
    /// `attn_pdrop`.
    pub attn: f64,
    /// `resid_pdrop`.
    pub resid: f64,
    rng: ChaCha8Rng,
    keep: Vec<T>,
    attn_mask: Vec<T>,
}

impl<T: Float> DtDropout<T> {
    /// Dropout with the rates `embd`, `attn`, `resid` (each in [0, 1)) drawing from `rng`.
    pub fn new(embd: f64, attn: f64, resid: f64, rng: ChaCha8Rng) -> Result<Self> {
        for (what, p) in [
            ("embd_pdrop", embd),
            ("attn_pdrop", attn),
            ("resid_pdrop", resid),
        ] {
            if !(0.0..1.0).contains(&p) {
                return Err(RlError::config(what, format!("{p} is not in [0, 1)")));
            }
        }
        Ok(DtDropout {
            embd,
            attn,
            resid,
            rng,
            keep: Vec::new(),
            attn_mask: Vec::new(),
        })
    }

    /// The generator (its position is part of a resumable run's state).
    pub fn rng(&self) -> &ChaCha8Rng {
        &self.rng
    }

    /// Replaces the generator (restoring a run's state).
    pub fn set_rng(&mut self, rng: ChaCha8Rng) {
        self.rng = rng;
    }

    /// `x` with dropout of rate `p`: one uniform draw per element, kept when u ≥ p.
    fn apply<'t>(&mut self, tape: &'t Tape<T>, x: Var<'t, T>, p: f64) -> Var<'t, T> {
        if p == 0.0 {
            return x;
        }
        let dims = x.dims();
        let n: usize = dims.iter().product();
        let scale = T::from_f64(1.0 / (1.0 - p));
        self.keep.clear();
        let rng = &mut self.rng;
        self.keep.extend((0..n).map(|_| {
            if rng.random::<f64>() >= p {
                scale
            } else {
                T::ZERO
            }
        }));
        x * tape.constant_slice(&self.keep, &dims)
    }
}
