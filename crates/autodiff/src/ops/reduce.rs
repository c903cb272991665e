//! Reductions: sum and mean (all elements or one axis), max, logsumexp and log-softmax.

use crate::float::Float;
use crate::op::Op;
use crate::reverse::Grads;
use crate::shape::Shape;
use crate::tape::{Acc, Node, Var};

/// Sum of a slice with eight independent partial sums (vectorisable, fixed order).
#[inline]
pub(crate) fn sum_slice<T: Float>(xs: &[T]) -> T {
    let mut acc = [T::ZERO; 8];
    let chunks = xs.chunks_exact(8);
    let rest = chunks.remainder();
    for c in chunks {
        for l in 0..8 {
            acc[l] += c[l];
        }
    }
    let mut s = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    for &v in rest {
        s += v;
    }
    s
}

impl<'t, T: Float> Var<'t, T> {
    /// Σ of all elements (a scalar).
    pub fn sum(self) -> Self {
        let x = self.id;
        self.tape
            .record(Op::SumAll { x }, Shape::scalar(), &[x], |inner, out| {
                out[0] = sum_slice(&inner.nodes[x as usize].value);
            })
    }

    /// Mean of all elements (a scalar).
    pub fn mean(self) -> Self {
        let n = self.shape().numel();
        self.sum().scale(T::ONE / T::from_usize(n))
    }

    /// Σ along `axis`, removing it (or keeping it as size 1 with `keepdim`).
    #[track_caller]
    pub fn sum_axis(self, axis: usize, keepdim: bool) -> Self {
        let s = self.shape();
        let out = s.reduce(axis, keepdim);
        let (outer, n, inner_n) = s.around(axis);
        let x = self.id;
        self.tape.record(
            Op::SumAxis {
                x,
                axis: axis as u8,
            },
            out,
            &[x],
            |inner, y| {
                let xv = &inner.nodes[x as usize].value;
                y.iter_mut().for_each(|v| *v = T::ZERO);
                for o in 0..outer {
                    let yo = &mut y[o * inner_n..(o + 1) * inner_n];
                    for j in 0..n {
                        let row = &xv[(o * n + j) * inner_n..(o * n + j + 1) * inner_n];
                        for (a, &b) in yo.iter_mut().zip(row) {
                            *a += b;
                        }
                    }
                }
            },
        )
    }

    /// Mean along `axis`.
    #[track_caller]
    pub fn mean_axis(self, axis: usize, keepdim: bool) -> Self {
        let n = self.shape().dim(axis);
        self.sum_axis(axis, keepdim)
            .scale(T::ONE / T::from_usize(n))
    }

    /// Max of all elements (a scalar); the gradient goes to the first maximal element.
    pub fn max(self) -> Self {
        let x = self.id;
        self.tape
            .record(Op::MaxAll { x }, Shape::scalar(), &[x], |inner, out| {
                let xv = &inner.nodes[x as usize].value;
                out[0] = xv[first_argmax(xv)];
            })
    }

    /// Max along `axis`; the gradient goes to the first maximal element of each slice.
    #[track_caller]
    pub fn max_axis(self, axis: usize, keepdim: bool) -> Self {
        let s = self.shape();
        let out = s.reduce(axis, keepdim);
        let (outer, n, inner_n) = s.around(axis);
        let x = self.id;
        self.tape.record(
            Op::MaxAxis {
                x,
                axis: axis as u8,
            },
            out,
            &[x],
            |inner, y| {
                let xv = &inner.nodes[x as usize].value;
                for o in 0..outer {
                    for i in 0..inner_n {
                        let (v, _) = argmax_along(xv, o, n, inner_n, i);
                        y[o * inner_n + i] = v;
                    }
                }
            },
        )
    }

    /// ln Σ exp along `axis`, computed stably (max-shifted).
    #[track_caller]
    pub fn logsumexp(self, axis: usize, keepdim: bool) -> Self {
        let s = self.shape();
        let out = s.reduce(axis, keepdim);
        let (outer, n, inner_n) = s.around(axis);
        let x = self.id;
        self.tape.record(
            Op::LogSumExp {
                x,
                axis: axis as u8,
            },
            out,
            &[x],
            |inner, y| {
                let xv = &inner.nodes[x as usize].value;
                for o in 0..outer {
                    for i in 0..inner_n {
                        y[o * inner_n + i] = lse_along(xv, o, n, inner_n, i);
                    }
                }
            },
        )
    }

    /// log-softmax along `axis`: x − logsumexp(x).
    #[track_caller]
    pub fn log_softmax(self, axis: usize) -> Self {
        let s = self.shape();
        let (outer, n, inner_n) = s.around(axis);
        let x = self.id;
        self.tape.record(
            Op::LogSoftmax {
                x,
                axis: axis as u8,
            },
            s,
            &[x],
            |inner, y| {
                let xv = &inner.nodes[x as usize].value;
                for o in 0..outer {
                    for i in 0..inner_n {
                        let l = lse_along(xv, o, n, inner_n, i);
                        for j in 0..n {
                            let k = (o * n + j) * inner_n + i;
                            y[k] = xv[k] - l;
                        }
                    }
                }
            },
        )
    }

    /// softmax along `axis` (exp of [`Var::log_softmax`]).
    #[track_caller]
    pub fn softmax(self, axis: usize) -> Self {
        self.log_softmax(axis).exp()
    }
}

#[inline]
fn argmax_along<T: Float>(xv: &[T], o: usize, n: usize, inner_n: usize, i: usize) -> (T, usize) {
    let (mut best, mut bj) = (xv[o * n * inner_n + i], 0);
    for j in 1..n {
        let v = xv[(o * n + j) * inner_n + i];
        if v > best {
            best = v;
            bj = j;
        }
    }
    (best, bj)
}

#[inline]
fn lse_along<T: Float>(xv: &[T], o: usize, n: usize, inner_n: usize, i: usize) -> T {
    let (m, _) = argmax_along(xv, o, n, inner_n, i);
    if !m.is_finite() {
        return m;
    }
    let mut s = T::ZERO;
    for j in 0..n {
        s += (xv[(o * n + j) * inner_n + i] - m).exp();
    }
    m + s.ln()
}

fn first_argmax<T: Float>(xv: &[T]) -> usize {
    let mut bi = 0;
    for (i, &v) in xv.iter().enumerate() {
        if v > xv[bi] {
            bi = i;
        }
    }
    bi
}

pub(crate) fn reduce_vjp<T: Float>(ctx: &mut Grads<'_, T>, out: &Node<T>, g: &[T], op: &Op<T>) {
    let nodes = ctx.nodes;
    match *op {
        Op::SumAll { x } => {
            if let Some((gx, acc)) = ctx.slot(x) {
                gx.iter_mut().for_each(|v| acc.put(v, g[0]));
            }
        }
        Op::SumAxis { x, axis } => {
            let (outer, n, inner_n) = nodes[x as usize].shape.around(axis as usize);
            if let Some((gx, acc)) = ctx.slot(x) {
                for o in 0..outer {
                    for j in 0..n {
                        for i in 0..inner_n {
                            acc.put(&mut gx[(o * n + j) * inner_n + i], g[o * inner_n + i]);
                        }
                    }
                }
            }
        }
        Op::MaxAll { x } => {
            let bi = first_argmax(&nodes[x as usize].value);
            if let Some((gx, acc)) = ctx.slot(x) {
                if acc == Acc::Replace {
                    gx.iter_mut().for_each(|v| *v = T::ZERO);
                }
                gx[bi] += g[0];
            }
        }
        Op::MaxAxis { x, axis } => {
            let nx = &nodes[x as usize];
            let (outer, n, inner_n) = nx.shape.around(axis as usize);
            if let Some((gx, acc)) = ctx.slot(x) {
                if acc == Acc::Replace {
                    gx.iter_mut().for_each(|v| *v = T::ZERO);
                }
                for o in 0..outer {
                    for i in 0..inner_n {
                        let (_, j) = argmax_along(&nx.value, o, n, inner_n, i);
                        gx[(o * n + j) * inner_n + i] += g[o * inner_n + i];
                    }
                }
            }
        }
        Op::LogSumExp { x, axis } => {
            // ∂/∂x_j = softmax_j = exp(x_j − y)
            let nx = &nodes[x as usize];
            let (outer, n, inner_n) = nx.shape.around(axis as usize);
            if let Some((gx, acc)) = ctx.slot(x) {
                for o in 0..outer {
                    for i in 0..inner_n {
                        let (y, gy) = (out.value[o * inner_n + i], g[o * inner_n + i]);
                        for j in 0..n {
                            let k = (o * n + j) * inner_n + i;
                            acc.put(&mut gx[k], gy * (nx.value[k] - y).exp());
                        }
                    }
                }
            }
        }
        Op::LogSoftmax { x, axis } => {
            // g_x = g − softmax · Σ g
            let (outer, n, inner_n) = nodes[x as usize].shape.around(axis as usize);
            if let Some((gx, acc)) = ctx.slot(x) {
                for o in 0..outer {
                    for i in 0..inner_n {
                        let mut gs = T::ZERO;
                        for j in 0..n {
                            gs += g[(o * n + j) * inner_n + i];
                        }
                        for j in 0..n {
                            let k = (o * n + j) * inner_n + i;
                            acc.put(&mut gx[k], g[k] - out.value[k].exp() * gs);
                        }
                    }
                }
            }
        }
        _ => unreachable!("reduce_vjp called for {op:?}"),
    }
}

pub(crate) fn reduce_jvp<T: Float>(nodes: &[Node<T>], op: &Op<T>, y: &[T], t: &mut [T]) {
    let zero_tangent: &[T] = &[];
    match *op {
        Op::SumAll { x } => {
            t[0] = sum_slice(nodes[x as usize].tangent.as_deref().unwrap_or(zero_tangent));
        }
        Op::SumAxis { x, axis } => {
            let nx = &nodes[x as usize];
            let tx = nx.tangent.as_deref().unwrap_or(zero_tangent);
            let (outer, n, inner_n) = nx.shape.around(axis as usize);
            t.iter_mut().for_each(|v| *v = T::ZERO);
            for o in 0..outer {
                for j in 0..n {
                    for i in 0..inner_n {
                        t[o * inner_n + i] += tx[(o * n + j) * inner_n + i];
                    }
                }
            }
        }
        Op::MaxAll { x } => {
            let nx = &nodes[x as usize];
            t[0] = nx.tangent.as_deref().unwrap_or(zero_tangent)[first_argmax(&nx.value)];
        }
        Op::MaxAxis { x, axis } => {
            let nx = &nodes[x as usize];
            let tx = nx.tangent.as_deref().unwrap_or(zero_tangent);
            let (outer, n, inner_n) = nx.shape.around(axis as usize);
            for o in 0..outer {
                for i in 0..inner_n {
                    let (_, j) = argmax_along(&nx.value, o, n, inner_n, i);
                    t[o * inner_n + i] = tx[(o * n + j) * inner_n + i];
                }
            }
        }
        Op::LogSumExp { x, axis } => {
            let nx = &nodes[x as usize];
            let tx = nx.tangent.as_deref().unwrap_or(zero_tangent);
            let (outer, n, inner_n) = nx.shape.around(axis as usize);
            for o in 0..outer {
                for i in 0..inner_n {
                    let yv = y[o * inner_n + i];
                    let mut s = T::ZERO;
                    for j in 0..n {
                        let k = (o * n + j) * inner_n + i;
                        s += (nx.value[k] - yv).exp() * tx[k];
                    }
                    t[o * inner_n + i] = s;
                }
            }
        }
        Op::LogSoftmax { x, axis } => {
            let nx = &nodes[x as usize];
            let tx = nx.tangent.as_deref().unwrap_or(zero_tangent);
            let (outer, n, inner_n) = nx.shape.around(axis as usize);
            for o in 0..outer {
                for i in 0..inner_n {
                    let mut s = T::ZERO;
                    for j in 0..n {
                        let k = (o * n + j) * inner_n + i;
                        s += y[k].exp() * tx[k];
                    }
                    for j in 0..n {
                        let k = (o * n + j) * inner_n + i;
                        t[k] = tx[k] - s;
                    }
                }
            }
        }
        _ => unreachable!("reduce_jvp called for {op:?}"),
    }
}
