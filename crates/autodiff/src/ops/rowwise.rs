//! The two row-wise ops a transformer block needs beyond products and element-wise maps: layer
//! normalisation with an affine weight and bias, and a softmax restricted to a mask (causal and
//! padding masks of attention). Each with its forward pass, VJP and JVP.

use crate::float::Float;
use crate::op::Op;
use crate::reverse::Grads;
use crate::shape::Shape;
use crate::tape::{Acc, Node, Var};

// ---------------------------------------------------------------- layer norm

/// (mean, 1/√(var + eps)) of one row, with the biased variance PyTorch's `LayerNorm` uses.
#[inline]
pub(crate) fn row_moments<T: Float>(row: &[T], eps: T) -> (T, T) {
    let n = T::from_usize(row.len());
    let mean = row.iter().fold(T::ZERO, |s, &v| s + v) / n;
    let var = row
        .iter()
        .fold(T::ZERO, |s, &v| s + (v - mean) * (v - mean))
        / n;
    (mean, T::ONE / (var + eps).sqrt())
}

/// y = (x − mean)/√(var + eps) ⊙ w + b for one row (biased variance, as PyTorch's
/// `LayerNorm`): the tape-free form of [`Var::layer_norm`].
#[inline]
pub fn layer_norm_row<T: Float>(x: &[T], w: &[T], b: &[T], eps: T, y: &mut [T]) {
    let (mean, rstd) = row_moments(x, eps);
    for (((o, &v), &wv), &bv) in y.iter_mut().zip(x).zip(w).zip(b) {
        *o = (v - mean) * rstd * wv + bv;
    }
}

impl<'t, T: Float> Var<'t, T> {
    /// Layer normalisation over the last axis, PyTorch's `nn.LayerNorm(d, eps)`:
    /// (x − mean)/√(var + eps) ⊙ weight + bias, with the biased variance; `weight` and `bias`
    /// are `[d]` for x `[..., d]`.
    #[track_caller]
    pub fn layer_norm(self, weight: Var<'t, T>, bias: Var<'t, T>, eps: T) -> Self {
        let s = self.shape();
        let d = s.last();
        for (what, v) in [("weight", weight), ("bias", bias)] {
            assert_eq!(
                v.shape().dims(),
                &[d],
                "layer_norm: {what} shape {} for input {s}",
                v.shape()
            );
        }
        let (x, w, b) = (self.id, weight.id, bias.id);
        self.tape
            .record(Op::LayerNorm { x, w, b, eps }, s, &[x, w, b], |inner, y| {
                let xv = &inner.nodes[x as usize].value;
                let wv = &inner.nodes[w as usize].value;
                let bv = &inner.nodes[b as usize].value;
                if d > 0 {
                    for (xr, yr) in xv.chunks_exact(d).zip(y.chunks_exact_mut(d)) {
                        layer_norm_row(xr, wv, bv, eps, yr);
                    }
                }
            })
    }
}

/// With x̂ = (x − mean)·rstd and ĝ = g ⊙ w: dx = rstd·(ĝ − mean(ĝ) − x̂·mean(ĝ ⊙ x̂)),
/// dw = Σ_rows g ⊙ x̂, db = Σ_rows g.
pub(crate) fn layer_norm_vjp<T: Float>(
    ctx: &mut Grads<'_, T>,
    g: &[T],
    (x, w, b): (u32, u32, u32),
    eps: T,
) {
    let nodes = ctx.nodes;
    let (xv, wv) = (&nodes[x as usize].value, &nodes[w as usize].value);
    let d = wv.len();
    if d == 0 {
        return;
    }
    let n = T::from_usize(d);
    if let Some((gx, acc)) = ctx.slot(x) {
        for ((xr, gr), dx) in xv
            .chunks_exact(d)
            .zip(g.chunks_exact(d))
            .zip(gx.chunks_exact_mut(d))
        {
            let (mean, rstd) = row_moments(xr, eps);
            let (mut sg, mut sgx) = (T::ZERO, T::ZERO);
            for i in 0..d {
                let gh = gr[i] * wv[i];
                sg += gh;
                sgx += gh * (xr[i] - mean) * rstd;
            }
            let (mg, mgx) = (sg / n, sgx / n);
            for i in 0..d {
                let xh = (xr[i] - mean) * rstd;
                acc.put(&mut dx[i], rstd * (gr[i] * wv[i] - mg - xh * mgx));
            }
        }
    }
    if let Some((gw, acc)) = ctx.slot(w) {
        if acc == Acc::Replace {
            gw.iter_mut().for_each(|v| *v = T::ZERO);
        }
        for (xr, gr) in xv.chunks_exact(d).zip(g.chunks_exact(d)) {
            let (mean, rstd) = row_moments(xr, eps);
            for i in 0..d {
                gw[i] += gr[i] * (xr[i] - mean) * rstd;
            }
        }
    }
    if let Some((gb, acc)) = ctx.slot(b) {
        if acc == Acc::Replace {
            gb.iter_mut().for_each(|v| *v = T::ZERO);
        }
        for gr in g.chunks_exact(d) {
            for (o, &v) in gb.iter_mut().zip(gr) {
                *o += v;
            }
        }
    }
}

/// t_y = w ⊙ t_x̂ + t_w ⊙ x̂ + t_b with t_x̂ = rstd·(t_x − mean(t_x) − x̂·mean(x̂ ⊙ t_x)).
pub(crate) fn layer_norm_jvp<T: Float>(
    nodes: &[Node<T>],
    (x, w, b): (u32, u32, u32),
    eps: T,
    t: &mut [T],
) {
    let (nx, nw, nb) = (&nodes[x as usize], &nodes[w as usize], &nodes[b as usize]);
    let d = nw.value.len();
    if d == 0 {
        return;
    }
    let n = T::from_usize(d);
    for (r, (xr, tr)) in nx
        .value
        .chunks_exact(d)
        .zip(t.chunks_exact_mut(d))
        .enumerate()
    {
        let (mean, rstd) = row_moments(xr, eps);
        let tx = nx.tangent.as_deref().map(|tx| &tx[r * d..(r + 1) * d]);
        let (mut st, mut sxt) = (T::ZERO, T::ZERO);
        if let Some(tx) = tx {
            for i in 0..d {
                st += tx[i];
                sxt += (xr[i] - mean) * rstd * tx[i];
            }
        }
        let (mt, mxt) = (st / n, sxt / n);
        for i in 0..d {
            let xh = (xr[i] - mean) * rstd;
            let txh = tx.map_or(T::ZERO, |tx| rstd * (tx[i] - mt - xh * mxt));
            let tw = nw.tangent.as_deref().map_or(T::ZERO, |tw| tw[i]);
            let tb = nb.tangent.as_deref().map_or(T::ZERO, |tb| tb[i]);
            tr[i] = nw.value[i] * txh + tw * xh + tb;
        }
    }
}

// ---------------------------------------------------------------- masked softmax

/// softmax over the entries of `x` where `mask` is non-zero, written to `y` (zero elsewhere); a
/// row with no allowed entry is all zeros. Max-shifted, so any finite scores are safe.
#[inline]
pub(crate) fn masked_softmax_row<T: Float>(x: &[T], mask: &[T], y: &mut [T]) {
    let mut m = T::ZERO;
    let mut any = false;
    for (&v, &k) in x.iter().zip(mask) {
        if k != T::ZERO && (!any || v > m) {
            m = v;
            any = true;
        }
    }
    let mut s = T::ZERO;
    for ((o, &v), &k) in y.iter_mut().zip(x).zip(mask) {
        *o = if k != T::ZERO { (v - m).exp() } else { T::ZERO };
        s += *o;
    }
    if any {
        let inv = T::ONE / s;
        y.iter_mut().for_each(|o| *o *= inv);
    }
}

impl<'t, T: Float> Var<'t, T> {
    /// softmax along the last axis over the entries where `mask` is non-zero; masked entries
    /// are exactly 0 and get no gradient, and a row with no allowed entry is all zeros.
    ///
    /// `mask` has self's shape, or self's last two dimensions (one `[rows, cols]` mask shared by
    /// every batch element, e.g. a causal mask); it is read as a constant (no gradient or
    /// tangent flows into it). This is attention's `softmax(scores + mask_bias)` with the
    /// masked weights exactly zero instead of exp(−10⁹).
    #[track_caller]
    pub fn masked_softmax(self, mask: Var<'t, T>) -> Self {
        let (s, sm) = (self.shape(), mask.shape());
        let tail = &s.dims()[s.rank().saturating_sub(2)..];
        assert!(
            sm == s || (sm.rank() == 2 && sm.dims() == tail),
            "masked_softmax: mask shape {sm} for scores of shape {s}"
        );
        let (x, mask) = (self.id, mask.id);
        let d = s.last();
        self.tape
            .record(Op::MaskedSoftmax { x }, s, &[x], |inner, y| {
                let xv = &inner.nodes[x as usize].value;
                let mv = &inner.nodes[mask as usize].value;
                if d == 0 {
                    return;
                }
                for (r, (xr, yr)) in xv.chunks_exact(d).zip(y.chunks_exact_mut(d)).enumerate() {
                    let mr = mask_row(mv, r, d);
                    masked_softmax_row(xr, mr, yr);
                }
            })
    }
}

/// Row `r` of a mask that is either full-size or one matrix repeated over the batch.
#[inline]
fn mask_row<T>(mask: &[T], r: usize, d: usize) -> &[T] {
    let rows = mask.len() / d;
    let r = r % rows;
    &mask[r * d..(r + 1) * d]
}

/// dx = y ⊙ (g − Σ y ⊙ g) per row (masked entries have y = 0).
pub(crate) fn masked_softmax_vjp<T: Float>(ctx: &mut Grads<'_, T>, out: &Node<T>, g: &[T], x: u32) {
    let d = out.shape.last();
    if d == 0 {
        return;
    }
    if let Some((gx, acc)) = ctx.slot(x) {
        for ((yr, gr), dx) in out
            .value
            .chunks_exact(d)
            .zip(g.chunks_exact(d))
            .zip(gx.chunks_exact_mut(d))
        {
            let dot = yr.iter().zip(gr).fold(T::ZERO, |s, (&y, &g)| s + y * g);
            for i in 0..d {
                acc.put(&mut dx[i], yr[i] * (gr[i] - dot));
            }
        }
    }
}

/// t = y ⊙ (t_x − Σ y ⊙ t_x) per row.
pub(crate) fn masked_softmax_jvp<T: Float>(
    nodes: &[Node<T>],
    shape: Shape,
    x: u32,
    y: &[T],
    t: &mut [T],
) {
    let d = shape.last();
    let tx = nodes[x as usize].tangent.as_deref().unwrap_or_default();
    if d == 0 {
        return;
    }
    for ((yr, txr), tr) in y
        .chunks_exact(d)
        .zip(tx.chunks_exact(d))
        .zip(t.chunks_exact_mut(d))
    {
        let dot = yr.iter().zip(txr).fold(T::ZERO, |s, (&y, &t)| s + y * t);
        for i in 0..d {
            tr[i] = yr[i] * (txr[i] - dot);
        }
    }
}
