//! The two-core plumbing of a SAC update (bit-identical results on any thread count): each
//! update splits the batch rows into two fixed halves, each with its own tapes, run in
//! `rayon::join`. Rows are independent, so a half runs the whole critic step (target included)
//! and later the whole actor step on its rows, backward passes included, and the halves'
//! gradients are summed before each Adam step (Q1 ‖ Q2). The actor step's Q(s, a(θ)) couples Q1
//! and Q2 only through a, so ∂min(Q1, Q2)/∂a is assembled exactly, row by row, from the two
//! networks' input gradients (ties split evenly, as `torch.min`'s backward), with the critic
//! frozen (no critic weight gradients).

use crate::error::{Result, RlError};
use crate::replay_buffer::ReplayBatch;
use crate::tanh_normal::{TanhNormal, squash_log_std, tanh_normal_sample};
use autodiff::{Mlp, MlpScratch, ParamStore, Tape, Tensor};

/// The smallest per-half forward work (multiply–accumulates of the actor, Q1 and Q2 over half a
/// batch) for which the two halves of an update run on two threads: 2²² ≈ 4.2 M, a half's
/// whole update then being about half a millisecond of work. A pendulum-sized agent (2×64
/// networks, batch 256: 1.7 M) stays on one thread, where it measured twice as fast as on two;
/// the victim (3×256, batch 512 or 1024: 110 M or 219 M) splits.
pub const PAR_MIN_MACS: usize = 1 << 22;

/// Reusable buffers and tapes of the updates and of acting (not part of the agent's state).
///
/// Updates split the batch into two fixed halves, rows [0, ⌊B/2⌋) and [⌊B/2⌋, B), each with its
/// own tapes and buffers, run in `rayon::join`: rows are independent, so each half does the
/// whole critic step (target included) and the whole actor step (whose Q(s, a(θ)) couples Q1 and
/// Q2 through a) on its rows, backward passes included; the two halves' gradients are then
/// summed. The split is the same on any number of threads, and half a batch's activations stay
/// in a core's L2 cache.
#[derive(Default)]
pub(super) struct Workspace {
    pub(super) batch: usize,
    pub(super) halves: [Half; 2],
    pub(super) temp_tape: Tape<f32>,
    /// ε of the batch, row-major (the target's ε', then the actor step's ε).
    pub(super) eps: Vec<f32>,
    pub(super) act_out: Vec<f32>,
    pub(super) act_eps: Vec<f32>,
    pub(super) act_scratch: MlpScratch<f32>,
}

/// The buffers and tapes of one half of the batch rows.
#[derive(Default)]
pub(super) struct Half {
    /// First row and number of rows.
    pub(super) start: usize,
    pub(super) rows: usize,
    pub(super) actor_tape: Tape<f32>,
    /// Q1's and Q2's tapes: the critic step's, then the actor step's frozen passes.
    pub(super) q_tapes: [Tape<f32>; 2],
    pub(super) actor_scratch: MlpScratch<f32>,
    pub(super) q_scratch: [MlpScratch<f32>; 2],
    /// The actor's outputs [μ | raw log σ] on s'.
    pub(super) actor_out: Vec<f32>,
    pub(super) next_act: Vec<f32>,
    pub(super) next_log_prob: Vec<f32>,
    /// concat(s', a'), then concat(s, a).
    pub(super) sa: Vec<f32>,
    /// Q̄1, Q̄2 on (s', a'), then Q1, Q2 on (s, a(θ)).
    pub(super) q_out: [Vec<f32>; 2],
    pub(super) target: Vec<f32>,
    /// (s, a(θ)) as a one-tensor store per Q network, so ∂Q/∂(s, a) is read allocation-free.
    pub(super) sa_param: [ParamStore<f32>; 2],
    pub(super) ones: Vec<f32>,
    pub(super) act_grad: Vec<f32>,
}

impl Workspace {
    pub(super) fn ensure(&mut self, b: usize, obs_dim: usize, act_dim: usize) {
        if self.batch == b {
            return;
        }
        let d = obs_dim + act_dim;
        self.batch = b;
        self.eps = vec![0.0; b * act_dim];
        for (i, h) in self.halves.iter_mut().enumerate() {
            (h.start, h.rows) = if i == 0 {
                (0, b / 2)
            } else {
                (b / 2, b - b / 2)
            };
            let n = h.rows;
            h.actor_out = vec![0.0; n * 2 * act_dim];
            h.next_act = vec![0.0; n * act_dim];
            h.next_log_prob = vec![0.0; n];
            h.sa = vec![0.0; n * d];
            h.q_out = [vec![0.0; n], vec![0.0; n]];
            h.target = vec![0.0; n];
            h.sa_param = std::array::from_fn(|_| {
                let mut s = ParamStore::new();
                s.push("sa", Tensor::zeros(&[n, d]));
                s
            });
            h.ones = vec![1.0; n];
            h.act_grad = vec![0.0; n * act_dim];
        }
    }
}

/// rows of [x | y]: `dst[r] = concat(x[r], y[r])`.
pub(super) fn concat_rows(dst: &mut [f32], x: &[f32], y: &[f32], xd: usize, yd: usize) {
    for (r, row) in dst.chunks_exact_mut(xd + yd).enumerate() {
        row[..xd].copy_from_slice(&x[r * xd..(r + 1) * xd]);
        row[xd..].copy_from_slice(&y[r * yd..(r + 1) * yd]);
    }
}

/// [RAT] eq. (3) on the rows of `half`: a' = tanh(μ + σε') and log π(a'|s') (tape-free), the
/// target y = r + not_done_no_max·γ·(min(Q̄1, Q̄2)(s', a') − temp·log π(a'|s')), then for each
/// Q_i the backward pass of Σ_rows (Q_i(s, a) − y)² / B on its own tape (F.mse_loss over the
/// whole batch, summed over the halves). Returns the half's share of MSE(Q1, y) + MSE(Q2, y).
#[allow(clippy::too_many_arguments)]
pub(super) fn critic_half(
    actor: &Mlp<f32>,
    critic: &[Mlp<f32>; 2],
    critic_target: &[Mlp<f32>; 2],
    half: &mut Half,
    batch: &ReplayBatch,
    eps: &[f32],
    temp: f32,
    gamma: f32,
    bounds: [f64; 2],
) -> f32 {
    let Half {
        start,
        rows,
        q_tapes,
        actor_scratch,
        q_scratch,
        actor_out,
        next_act,
        next_log_prob,
        sa,
        q_out,
        target,
        ..
    } = half;
    let (start, rows, b) = (*start, *rows, batch.batch_size);
    q_tapes.iter_mut().for_each(Tape::reset);
    if rows == 0 {
        return 0.0;
    }
    let (od, ad) = (batch.obs_dim, batch.act_dim);
    fn rows_of(v: &[f32], start: usize, rows: usize, width: usize) -> &[f32] {
        &v[start * width..(start + rows) * width]
    }
    let row = |v, w| rows_of(v, start, rows, w);
    let next_obs = row(&batch.next_obs, od);
    // a' ~ π(·|s') (no gradient: the target is detached), log π(a'|s') summed over |A|.
    actor.predict_into(next_obs, rows, actor_out, actor_scratch);
    clear_simd_upper();
    tanh_normal_sample(actor_out, row(eps, ad), bounds, next_act, next_log_prob);
    concat_rows(sa, next_obs, next_act, od, ad);
    for i in 0..2 {
        critic_target[i].predict_into(sa, rows, &mut q_out[i], &mut q_scratch[i]);
    }
    clear_simd_upper();
    let (reward, not_done_no_max) = (row(&batch.reward, 1), row(&batch.not_done_no_max, 1));
    for r in 0..rows {
        let target_v = q_out[0][r].min(q_out[1][r]) - temp * next_log_prob[r];
        target[r] = reward[r] + not_done_no_max[r] * gamma * target_v;
    }
    // Σ_rows (Q_i(s, a) − y)² / B for Q1 and Q2, each on its own tape.
    concat_rows(sa, row(&batch.obs, od), row(&batch.act, ad), od, ad);
    let mut loss = 0.0;
    for (q, tape) in critic.iter().zip(q_tapes.iter()) {
        let pred = q.forward(tape, tape.constant_slice(sa, &[rows, od + ad]));
        let err = pred - tape.constant_slice(target, &[rows, 1]);
        let l = err.square().sum() * (1.0 / b as f32);
        loss += l.item();
        l.backward();
    }
    loss
}

/// [RAT] eq. (4) on the rows of `half`: a = tanh(μ + σε) from its own actor tape, Q1(s, a) and
/// Q2(s, a) with the critic frozen (input gradients only), then the backward pass of
/// Σ_rows [temp·log π − min(Q1, Q2)] / B, leaving ∂/∂θ on the half's actor tape.
/// Returns (Σ log π, Σ min(Q1, Q2)) over the rows.
#[allow(clippy::too_many_arguments)]
pub(super) fn actor_half(
    actor: &Mlp<f32>,
    critic: &[Mlp<f32>; 2],
    half: &mut Half,
    obs: &[f32],
    eps: &[f32],
    b: usize,
    temp: f32,
    bounds: [f64; 2],
) -> (f64, f64) {
    let Half {
        start,
        rows,
        actor_tape,
        q_tapes,
        sa_param,
        q_out,
        ones,
        act_grad,
        ..
    } = half;
    let (start, rows) = (*start, *rows);
    actor_tape.reset();
    if rows == 0 {
        return (0.0, 0.0);
    }
    let (od, ad) = (obs.len() / b, eps.len() / b);
    let obs = &obs[start * od..(start + rows) * od];
    let eps = &eps[start * ad..(start + rows) * ad];
    let tape = &*actor_tape;
    let out = actor.forward(tape, tape.constant_slice(obs, &[rows, od]));
    clear_simd_upper();
    let (mu, raw) = (out.slice_last(0, ad), out.slice_last(ad, ad));
    let s = TanhNormal::new(mu, squash_log_std(raw, bounds[0], bounds[1])).rsample(eps);
    {
        let a = s.action.data();
        let [p1, p2] = &mut *sa_param;
        concat_rows(p1.get_mut(0).value.data_mut(), obs, &a, od, ad);
        p2.get_mut(0)
            .value
            .data_mut()
            .copy_from_slice(p1.get(0).value.data());
    }
    for i in 0..2 {
        q_and_input_grad(
            &critic[i],
            &mut q_tapes[i],
            &mut sa_param[i],
            &mut q_out[i],
            ones,
        );
    }
    clear_simd_upper();
    // ∂/∂a of −Σ min(Q1, Q2) / B; torch.min's backward splits ties evenly.
    let (j1, j2) = (
        sa_param[0].get(0).grad.data(),
        sa_param[1].get(0).grad.data(),
    );
    let [o1, o2] = &*q_out;
    let d = od + ad;
    let mut min_q_sum = 0.0f64;
    for r in 0..rows {
        let w1 = match o1[r].partial_cmp(&o2[r]) {
            Some(std::cmp::Ordering::Less) => 1.0,
            Some(std::cmp::Ordering::Greater) => 0.0,
            _ => 0.5,
        };
        min_q_sum += f64::from(o1[r].min(o2[r]));
        for j in 0..ad {
            let g = w1 * j1[r * d + od + j] + (1.0 - w1) * j2[r * d + od + j];
            act_grad[r * ad + j] = -g / b as f32;
        }
    }
    let log_prob_sum = s.log_prob.data().iter().map(|&v| f64::from(v)).sum::<f64>();
    // Same gradient as the loss: Σ temp·log π / B + Σ a ⊙ ∂(−Σ min Q / B)/∂a.
    let g = tape.constant_slice(act_grad, &[rows, ad]);
    let surrogate = (s.log_prob * (temp / b as f32)).sum() + (s.action * g).sum();
    surrogate.backward();
    (log_prob_sum, min_q_sum)
}

/// Q(s, a) into `q_out` and ∂Q(s, a)_r/∂(s, a)_r into the gradient of `sa`'s only parameter,
/// with the Q network frozen (only input gradients are computed).
pub(super) fn q_and_input_grad(
    q: &Mlp<f32>,
    tape: &mut Tape<f32>,
    sa: &mut ParamStore<f32>,
    q_out: &mut [f32],
    ones: &[f32],
) {
    tape.reset();
    let tape = &*tape;
    let x = tape.param(sa.get(0));
    let value = tape.frozen(|| q.forward(tape, x));
    q_out.copy_from_slice(&value.data());
    value.backward_with(ones);
    tape.write_param_grads(sa);
}

/// Marks the upper halves of the vector registers clean (`vzeroupper`).
///
/// faer's AVX-512 GEMM micro-kernels return with them dirty; until they are cleared, every
/// SSE-encoded instruction that follows (the scalar `libm` calls of the distribution heads, the
/// Adam loop) carries a false dependency on them, which measured 10–13× slower on the
/// element-wise loops of an update. Called after each block of matrix products.
#[inline]
pub(super) fn clear_simd_upper() {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx") {
        // SAFETY: `vzeroupper` needs AVX, which the CPU was just checked to support. The
        // intrinsic is known to the compiler, which keeps no live value in the upper halves
        // across it.
        unsafe { std::arch::x86_64::_mm256_zeroupper() }
    }
}

/// `rayon::join(a, b)` when `parallel`, else `(a(), b())`: the same computation either way.
pub(super) fn join<A, B, RA, RB>(parallel: bool, a: A, b: B) -> (RA, RB)
where
    A: FnOnce() -> RA + Send,
    B: FnOnce() -> RB + Send,
    RA: Send,
    RB: Send,
{
    if parallel {
        rayon::join(a, b)
    } else {
        (a(), b())
    }
}

pub(super) fn finite(what: &'static str, update: u64, value: f32) -> Result<()> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(RlError::NonFinite {
            what,
            update,
            value: f64::from(value),
        })
    }
}
