//! The batch-1 action of a [`DecisionTransformer`] without a tape: its forward pass (steps 1–5
//! of the type's documentation) for one context, into buffers of a [`DtScratch`] that are reused, so
//! that acting allocates nothing once the buffers have grown to the longest context.
//!
//! Two shortcuts give the same action as the full pass at the last state token: padding is not
//! materialised (a padded step never influences an unmasked one), and the context's last action
//! token (the placeholder of the action being chosen) is dropped (causality: no token before it
//! attends to it). A context of L steps is thus 3L − 1 tokens.

use autodiff::Float;
use autodiff::kernels::{gelu_tanh, gemm, gemv_rows, layer_norm_row, view};

use super::config::{DtActivation, EMBED_LN_EPS};
use super::model::{DecisionTransformer, check_steps, idx};
use crate::error::{Result, RlError};

/// Reusable buffers of [`DecisionTransformer::predict_action_into`].
#[derive(Clone, Debug, Default)]
pub struct DtScratch<T> {
    /// The residual stream, `[tokens, H]`.
    x: Vec<T>,
    /// LayerNorm output, then attention output, `[tokens, H]`.
    y: Vec<T>,
    /// [q | k | v] per token, `[tokens, 3H]`.
    qkv: Vec<T>,
    /// The MLP's hidden layer, `[tokens, n_inner]`.
    mlp: Vec<T>,
    /// Attention weights of one query, `[tokens]`.
    probs: Vec<T>,
    /// One token, `[H]`.
    row: Vec<T>,
}

impl<T: Float> DecisionTransformer<T> {
    /// The action â at the last state token of one context of L = `timesteps.len()` unpadded
    /// steps: `states` `[L, state_dim]`, `actions` `[L, act_dim]` (the last row, the
    /// placeholder for the action being chosen, is not read), `returns_to_go` `[L]`.
    ///
    /// Equal (to rounding) to [`DecisionTransformer::forward`]'s `actions[0, K − 1]` on the same
    /// context left-padded to any K ≥ L. Fails with [`RlError::Dimension`] or
    /// [`RlError::ModelInput`] for buffers of the wrong lengths or timesteps out of range.
    pub fn predict_action_into(
        &self,
        states: &[T],
        actions: &[T],
        returns_to_go: &[T],
        timesteps: &[usize],
        action: &mut [T],
        scratch: &mut DtScratch<T>,
    ) -> Result<()> {
        let c = &self.config;
        let steps = timesteps.len();
        if steps == 0 {
            return Err(RlError::ModelInput {
                what: "timesteps",
                reason: "the context is empty".into(),
            });
        }
        check_steps(c, timesteps, steps)?;
        for (what, got, expected) in [
            ("states", states.len(), steps * c.state_dim),
            ("actions", actions.len(), steps * c.act_dim),
            ("returns_to_go", returns_to_go.len(), steps),
            ("action", action.len(), c.act_dim),
        ] {
            if got != expected {
                return Err(RlError::Dimension {
                    what,
                    expected,
                    got,
                });
            }
        }
        let n = 3 * steps - 1;
        scratch.resize(n, c.hidden_size, c.n_inner);
        self.embed_into(states, actions, returns_to_go, timesteps, scratch);
        for l in 0..c.n_layer {
            self.block_into(l, n, scratch);
        }
        // ln_f and the action head at the last token (the last state token).
        let h = c.hidden_size;
        let t = self.tail();
        let p = |i: usize| self.params.get(i).value.data();
        let last = &scratch.x[(n - 1) * h..n * h];
        let eps = T::from_f64(c.layer_norm_epsilon);
        layer_norm_row(
            last,
            p(t + idx::LN_F),
            p(t + idx::LN_F + 1),
            eps,
            &mut scratch.row,
        );
        gemv_rows(p(t + idx::PREDICT_ACTION), &scratch.row, action);
        for (a, &b) in action.iter_mut().zip(p(t + idx::PREDICT_ACTION + 1)) {
            *a += b;
            if c.action_tanh {
                *a = a.tanh();
            }
        }
        Ok(())
    }

    /// Steps 1–3 and wpe[0] of step 4: the normalised tokens R̂₁, s₁, a₁, …, R̂_L, s_L in `x`.
    fn embed_into(
        &self,
        states: &[T],
        actions: &[T],
        returns_to_go: &[T],
        timesteps: &[usize],
        s: &mut DtScratch<T>,
    ) {
        let c = &self.config;
        let h = c.hidden_size;
        let p = |i: usize| self.params.get(i).value.data();
        let (sd, ad) = (c.state_dim, c.act_dim);
        let wpe0 = &p(idx::WPE)[..h];
        let eps = T::from_f64(EMBED_LN_EPS);
        for (t, &tau) in timesteps.iter().enumerate() {
            let time = &p(idx::TIMESTEP)[tau * h..(tau + 1) * h];
            let inputs: [(usize, &[T]); 3] = [
                (idx::RETURN, &returns_to_go[t..t + 1]),
                (idx::STATE, &states[t * sd..(t + 1) * sd]),
                (idx::ACTION, &actions[t * ad..(t + 1) * ad]),
            ];
            for (m, (param, input)) in inputs.into_iter().enumerate() {
                let token = 3 * t + m;
                if token >= s.x.len() / h {
                    break; // the placeholder action token of the last step
                }
                gemv_rows(p(param), input, &mut s.row);
                for ((r, &b), &e) in s.row.iter_mut().zip(p(param + 1)).zip(time) {
                    *r += b + e;
                }
                let out = &mut s.x[token * h..(token + 1) * h];
                layer_norm_row(&s.row, p(idx::EMBED_LN), p(idx::EMBED_LN + 1), eps, out);
                out.iter_mut().zip(wpe0).for_each(|(o, &w)| *o += w);
            }
        }
    }

    /// Block `l` on the `n` tokens in `x` (step 4).
    fn block_into(&self, l: usize, n: usize, s: &mut DtScratch<T>) {
        let c = &self.config;
        let (h, hd, inner) = (c.hidden_size, c.head_dim(), c.n_inner);
        let base = self.block(l);
        let p = |i: usize| self.params.get(base + i).value.data();
        let eps = T::from_f64(c.layer_norm_epsilon);
        layer_norms(&s.x, p(idx::LN_1), p(idx::LN_1 + 1), eps, h, &mut s.y);
        conv1d(
            &s.y,
            p(idx::C_ATTN),
            p(idx::C_ATTN + 1),
            n,
            h,
            &mut s.qkv,
            false,
        );
        // Causal attention, one query at a time, into y.
        let scale = self.attn_scale(l);
        for head in 0..c.n_head {
            let (qo, ko, vo) = (head * hd, h + head * hd, 2 * h + head * hd);
            for i in 0..n {
                let q = &s.qkv[i * 3 * h + qo..i * 3 * h + qo + hd];
                let probs = &mut s.probs[..=i];
                for (j, pj) in probs.iter_mut().enumerate() {
                    let k = &s.qkv[j * 3 * h + ko..j * 3 * h + ko + hd];
                    *pj = q.iter().zip(k).fold(T::ZERO, |a, (&x, &y)| a + x * y) * scale;
                }
                softmax_in_place(probs);
                let out = &mut s.y[i * h + qo..i * h + qo + hd];
                out.iter_mut().for_each(|o| *o = T::ZERO);
                for (j, &pj) in probs.iter().enumerate() {
                    let v = &s.qkv[j * 3 * h + vo..j * 3 * h + vo + hd];
                    out.iter_mut().zip(v).for_each(|(o, &v)| *o += pj * v);
                }
            }
        }
        conv1d(
            &s.y,
            p(idx::ATTN_PROJ),
            p(idx::ATTN_PROJ + 1),
            n,
            h,
            &mut s.x,
            true,
        );
        layer_norms(&s.x, p(idx::LN_2), p(idx::LN_2 + 1), eps, h, &mut s.y);
        conv1d(
            &s.y,
            p(idx::C_FC),
            p(idx::C_FC + 1),
            n,
            h,
            &mut s.mlp,
            false,
        );
        match c.activation {
            DtActivation::Relu => s.mlp.iter_mut().for_each(|v| *v = v.max(T::ZERO)),
            DtActivation::GeluTanh => s.mlp.iter_mut().for_each(|v| *v = gelu_tanh(*v)),
        }
        conv1d(
            &s.mlp,
            p(idx::MLP_PROJ),
            p(idx::MLP_PROJ + 1),
            n,
            inner,
            &mut s.x,
            true,
        );
    }
}

impl<T: Float> DtScratch<T> {
    /// Buffers for `n` tokens (growing only: no allocation once they are large enough).
    fn resize(&mut self, n: usize, h: usize, inner: usize) {
        self.x.resize(n * h, T::ZERO);
        self.y.resize(n * h, T::ZERO);
        self.qkv.resize(n * 3 * h, T::ZERO);
        self.mlp.resize(n * inner, T::ZERO);
        self.probs.resize(n, T::ZERO);
        self.row.resize(h, T::ZERO);
    }
}

/// Every `h`-wide row of `x` layer-normalised into `y`.
fn layer_norms<T: Float>(x: &[T], w: &[T], b: &[T], eps: T, h: usize, y: &mut [T]) {
    for (xr, yr) in x.chunks_exact(h).zip(y.chunks_exact_mut(h)) {
        layer_norm_row(xr, w, b, eps, yr);
    }
}

/// A GPT-2 `Conv1D`: out = x·W + b for x `[n, inp]` and W `[inp, out]`; with `add`, the result
/// is added into `out` (the residual connection).
fn conv1d<T: Float>(x: &[T], w: &[T], b: &[T], n: usize, inp: usize, out: &mut [T], add: bool) {
    let width = b.len();
    let out = &mut out[..n * width];
    gemm(
        out,
        n,
        width,
        add,
        view(&x[..n * inp], n, inp, false),
        view(w, inp, width, false),
    );
    for row in out.chunks_exact_mut(width) {
        row.iter_mut().zip(b).for_each(|(o, &b)| *o += b);
    }
}

/// softmax of a slice, max-shifted.
fn softmax_in_place<T: Float>(v: &mut [T]) {
    let m = v.iter().fold(v[0], |m, &x| m.max(x));
    let mut sum = T::ZERO;
    v.iter_mut().for_each(|x| {
        *x = (*x - m).exp();
        sum += *x;
    });
    let inv = T::ONE / sum;
    v.iter_mut().for_each(|x| *x *= inv);
}
