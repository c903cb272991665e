//! Matrix products on faer: `matmul` (2-D and batched 3-D, optional transposes) and the fused
//! `linear` layer act(x·Wᵀ + b) with PyTorch's [out, in] weight layout.

use crate::float::Float;
use crate::kernels::{gemm_acc as gemm, gemv_rows, view};
use crate::op::{Activation, Op};
use crate::reverse::Grads;
use crate::shape::Shape;
use crate::tape::{Acc, Node, Var};

/// (batch, rows, cols) of a rank-2 or rank-3 operand.
#[track_caller]
fn bmk(s: Shape, what: &str) -> (usize, usize, usize) {
    match s.dims() {
        [r, c] => (1, *r, *c),
        [b, r, c] => (*b, *r, *c),
        _ => panic!("matmul: {what} must have rank 2 or 3, got shape {s}"),
    }
}

/// Shapes of a product: (batch, m, k, n, a batched?, b batched?).
struct MmDims {
    batch: usize,
    m: usize,
    k: usize,
    n: usize,
    a_rows: usize,
    a_cols: usize,
    b_rows: usize,
    b_cols: usize,
    a_batched: bool,
    b_batched: bool,
}

#[track_caller]
fn mm_dims(sa: Shape, sb: Shape, ta: bool, tb: bool) -> (MmDims, Shape) {
    let (ba, ar, ac) = bmk(sa, "lhs");
    let (bb, br, bc) = bmk(sb, "rhs");
    let (m, ka) = if ta { (ac, ar) } else { (ar, ac) };
    let (kb, n) = if tb { (bc, br) } else { (br, bc) };
    assert_eq!(
        ka,
        kb,
        "matmul: inner dimensions differ for shapes {sa}{} and {sb}{}",
        if ta { "ᵀ" } else { "" },
        if tb { "ᵀ" } else { "" }
    );
    let a_batched = sa.rank() == 3;
    let b_batched = sb.rank() == 3;
    if a_batched && b_batched {
        assert_eq!(
            ba, bb,
            "matmul: batch sizes differ for shapes {sa} and {sb}"
        );
    }
    let batch = ba.max(bb);
    let out = if a_batched || b_batched {
        Shape::new(&[batch, m, n])
    } else {
        Shape::new(&[m, n])
    };
    (
        MmDims {
            batch,
            m,
            k: ka,
            n,
            a_rows: ar,
            a_cols: ac,
            b_rows: br,
            b_cols: bc,
            a_batched,
            b_batched,
        },
        out,
    )
}

impl MmDims {
    fn a_at<'a, T: Float>(&self, a: &'a [T], i: usize) -> &'a [T] {
        let sz = self.a_rows * self.a_cols;
        if self.a_batched {
            &a[i * sz..(i + 1) * sz]
        } else {
            a
        }
    }
    fn b_at<'a, T: Float>(&self, b: &'a [T], i: usize) -> &'a [T] {
        let sz = self.b_rows * self.b_cols;
        if self.b_batched {
            &b[i * sz..(i + 1) * sz]
        } else {
            b
        }
    }
}

impl<'t, T: Float> Var<'t, T> {
    /// The matrix product self·other: `[m, k]·[k, n]`, or batched `[B, m, k]·[B, k, n]` (either side may
    /// be 2-D and is then shared by every batch element).
    #[track_caller]
    pub fn matmul(self, other: Var<'t, T>) -> Self {
        self.matmul_t(other, false, false)
    }

    /// op(self)·op(other) where op transposes the last two axes when its flag is set.
    #[track_caller]
    pub fn matmul_t(self, other: Var<'t, T>, transpose_self: bool, transpose_other: bool) -> Self {
        let (ta, tb) = (transpose_self, transpose_other);
        let (d, out) = mm_dims(self.shape(), other.shape(), ta, tb);
        let (a, b) = (self.id, other.id);
        self.tape
            .record(Op::MatMul { a, b, ta, tb }, out, &[a, b], |inner, y| {
                let (av, bv) = (
                    &inner.nodes[a as usize].value,
                    &inner.nodes[b as usize].value,
                );
                let osz = d.m * d.n;
                for i in 0..d.batch {
                    let lhs = view(d.a_at(av, i), d.a_rows, d.a_cols, ta);
                    let rhs = view(d.b_at(bv, i), d.b_rows, d.b_cols, tb);
                    gemm(
                        &mut y[i * osz..(i + 1) * osz],
                        d.m,
                        d.n,
                        Acc::Replace,
                        lhs,
                        rhs,
                    );
                }
            })
    }

    /// The fused layer act(x·Wᵀ + b): x is `[..., in]`, `weight` is `[out, in]` (PyTorch's layout)
    /// and `bias` is `[out]`. The result is `[..., out]`.
    #[track_caller]
    pub fn linear(self, weight: Var<'t, T>, bias: Option<Var<'t, T>>, act: Activation) -> Self {
        let (sx, sw) = (self.shape(), weight.shape());
        let (rows, inp) = sx.as_rows();
        let [outd, win] = *sw.dims() else {
            panic!("linear: weight must be [out, in], got shape {sw}");
        };
        assert_eq!(
            inp, win,
            "linear: input shape {sx} does not match weight shape {sw}"
        );
        if let Some(b) = bias {
            assert_eq!(
                b.shape().dims(),
                &[outd],
                "linear: bias shape {} for weight {sw}",
                b.shape()
            );
        }
        let shape = sx.with_last(outd);
        let (x, w, b) = (self.id, weight.id, bias.map(|v| v.id));
        let ids = [x, w, b.unwrap_or(x)];
        self.tape
            .record(Op::Linear { x, w, b, act }, shape, &ids, |inner, y| {
                let xv = &inner.nodes[x as usize].value;
                let wv = &inner.nodes[w as usize].value;
                let bv = b.map(|b| inner.nodes[b as usize].value.as_slice());
                linear_forward(xv, wv, bv, act, rows, inp, outd, y);
            })
    }
}

/// y = act(x·Wᵀ + b) for row-major x [rows, inp], W [outd, inp], b [outd].
#[allow(clippy::too_many_arguments)]
pub(crate) fn linear_forward<T: Float>(
    x: &[T],
    w: &[T],
    b: Option<&[T]>,
    act: Activation,
    rows: usize,
    inp: usize,
    outd: usize,
    y: &mut [T],
) {
    if rows <= 4 {
        for r in 0..rows {
            gemv_rows(
                w,
                &x[r * inp..(r + 1) * inp],
                &mut y[r * outd..(r + 1) * outd],
            );
        }
    } else {
        gemm(
            y,
            rows,
            outd,
            Acc::Replace,
            view(x, rows, inp, false),
            view(w, outd, inp, true),
        );
    }
    bias_act(y, b, act, outd);
}

/// y ← act(y + b) row by row, in one pass.
#[inline]
pub(crate) fn bias_act<T: Float>(y: &mut [T], b: Option<&[T]>, act: Activation, outd: usize) {
    let rows = y.len() / outd.max(1);
    if y.len() >= PAR_ELEMENTWISE_MIN && rows >= 2 && rayon::current_num_threads() >= 2 {
        let (y0, y1) = y.split_at_mut(rows / 2 * outd);
        rayon::join(
            || bias_act_seq(y0, b, act, outd),
            || bias_act_seq(y1, b, act, outd),
        );
    } else {
        bias_act_seq(y, b, act, outd);
    }
}

/// Row-parallel element-wise passes pay for themselves from about this many elements.
pub(crate) const PAR_ELEMENTWISE_MIN: usize = 1 << 16;

fn bias_act_seq<T: Float>(y: &mut [T], b: Option<&[T]>, act: Activation, outd: usize) {
    match (b, act) {
        (None, Activation::Identity) => {}
        (Some(b), Activation::Identity) => {
            for row in y.chunks_exact_mut(outd) {
                for (v, &bb) in row.iter_mut().zip(b) {
                    *v += bb;
                }
            }
        }
        (Some(b), Activation::Relu) => {
            for row in y.chunks_exact_mut(outd) {
                for (v, &bb) in row.iter_mut().zip(b) {
                    *v = (*v + bb).max(T::ZERO);
                }
            }
        }
        (None, Activation::Relu) => y.iter_mut().for_each(|v| *v = v.max(T::ZERO)),
        (Some(b), act) => {
            for row in y.chunks_exact_mut(outd) {
                for (v, &bb) in row.iter_mut().zip(b) {
                    *v = act.apply(*v + bb);
                }
            }
        }
        (None, act) => y.iter_mut().for_each(|v| *v = act.apply(*v)),
    }
}

pub(crate) fn matmul_vjp<T: Float>(
    ctx: &mut Grads<'_, T>,
    g: &[T],
    a: u32,
    b: u32,
    ta: bool,
    tb: bool,
) {
    let nodes = ctx.nodes;
    let (na, nb) = (&nodes[a as usize], &nodes[b as usize]);
    let (d, _) = mm_dims(na.shape, nb.shape, ta, tb);
    let osz = d.m * d.n;
    let (av, bv) = (&na.value, &nb.value);
    if let Some((ga, acc)) = ctx.slot(a) {
        let asz = d.a_rows * d.a_cols;
        for i in 0..d.batch {
            let gi = view(&g[i * osz..(i + 1) * osz], d.m, d.n, false);
            let opb = view(d.b_at(bv, i), d.b_rows, d.b_cols, tb);
            let (dst, acc_i) = if d.a_batched {
                (&mut ga[i * asz..(i + 1) * asz], acc)
            } else {
                (&mut ga[..], if i == 0 { acc } else { Acc::Add })
            };
            if ta {
                // A is stored [k, m]: dA = op(B)·dCᵀ.
                gemm(dst, d.k, d.m, acc_i, opb, gi.transpose());
            } else {
                gemm(dst, d.m, d.k, acc_i, gi, opb.transpose());
            }
        }
    }
    if let Some((gb, acc)) = ctx.slot(b) {
        let bsz = d.b_rows * d.b_cols;
        for i in 0..d.batch {
            let gi = view(&g[i * osz..(i + 1) * osz], d.m, d.n, false);
            let opa = view(d.a_at(av, i), d.a_rows, d.a_cols, ta);
            let (dst, acc_i) = if d.b_batched {
                (&mut gb[i * bsz..(i + 1) * bsz], acc)
            } else {
                (&mut gb[..], if i == 0 { acc } else { Acc::Add })
            };
            if tb {
                // B is stored [n, k]: dB = dCᵀ·op(A).
                gemm(dst, d.n, d.k, acc_i, gi.transpose(), opa);
            } else {
                gemm(dst, d.k, d.n, acc_i, opa.transpose(), gi);
            }
        }
    }
}

pub(crate) fn matmul_jvp<T: Float>(
    nodes: &[Node<T>],
    a: u32,
    b: u32,
    ta: bool,
    tb: bool,
    t: &mut [T],
) {
    let (na, nb) = (&nodes[a as usize], &nodes[b as usize]);
    let (d, _) = mm_dims(na.shape, nb.shape, ta, tb);
    let osz = d.m * d.n;
    t.iter_mut().for_each(|v| *v = T::ZERO);
    for i in 0..d.batch {
        let dst = &mut t[i * osz..(i + 1) * osz];
        if let Some(tav) = &na.tangent {
            let lhs = view(d.a_at(tav, i), d.a_rows, d.a_cols, ta);
            let rhs = view(d.b_at(&nb.value, i), d.b_rows, d.b_cols, tb);
            gemm(dst, d.m, d.n, Acc::Add, lhs, rhs);
        }
        if let Some(tbv) = &nb.tangent {
            let lhs = view(d.a_at(&na.value, i), d.a_rows, d.a_cols, ta);
            let rhs = view(d.b_at(tbv, i), d.b_rows, d.b_cols, tb);
            gemm(dst, d.m, d.n, Acc::Add, lhs, rhs);
        }
    }
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn linear_vjp<T: Float>(
    ctx: &mut Grads<'_, T>,
    out: &Node<T>,
    g: &[T],
    x: u32,
    w: u32,
    b: Option<u32>,
    act: Activation,
) {
    let nodes = ctx.nodes;
    let (nx, nw) = (&nodes[x as usize], &nodes[w as usize]);
    let (rows, inp) = nx.shape.as_rows();
    let outd = out.shape.last();
    let need_b = b.is_some_and(|b| nodes[b as usize].requires_grad);
    // g_pre = g ⊙ act'(y), with the bias gradient (column sums) fused into the same pass.
    let mut scratch = None;
    let gpre: &[T] = if act == Activation::Identity {
        if let (true, Some(b)) = (need_b, b)
            && let Some((gb, acc)) = ctx.slot(b)
        {
            column_sums(g, outd, gb, acc);
        }
        g
    } else {
        let mut buf = ctx.pool.take(g.len());
        // Two fixed row halves, each with its own bias-gradient partial sum: run on two threads
        // when the pool has them, and the same sums in the same order when it does not.
        let rows = g.len() / outd.max(1);
        let h = rows / 2 * outd;
        let mut db0 = if need_b {
            Some(ctx.pool.take_zeroed(outd))
        } else {
            None
        };
        let mut db1 = if need_b {
            Some(ctx.pool.take_zeroed(outd))
        } else {
            None
        };
        {
            let (g0, g1) = g.split_at(h);
            let (y0, y1) = out.value.split_at(h);
            let (p0, p1) = buf.split_at_mut(h);
            let (d0, d1) = (db0.as_deref_mut(), db1.as_deref_mut());
            if g.len() >= PAR_ELEMENTWISE_MIN && rayon::current_num_threads() >= 2 {
                rayon::join(
                    || activation_backward(act, g0, y0, p0, d0, outd),
                    || activation_backward(act, g1, y1, p1, d1, outd),
                );
            } else {
                activation_backward(act, g0, y0, p0, d0, outd);
                activation_backward(act, g1, y1, p1, d1, outd);
            }
        }
        if let (Some(d0), Some(d1), Some(b)) = (db0, db1, b) {
            if let Some((gb, acc)) = ctx.slot(b) {
                for o in 0..outd {
                    acc.put(&mut gb[o], d0[o] + d1[o]);
                }
            }
            ctx.pool.give(d0);
            ctx.pool.give(d1);
        }
        scratch = Some(buf);
        scratch.as_deref().unwrap_or_default()
    };
    if let Some((gx, acc)) = ctx.slot(x) {
        // dx = g_pre · W
        gemm(
            gx,
            rows,
            inp,
            acc,
            view(gpre, rows, outd, false),
            view(&nw.value, outd, inp, false),
        );
    }
    if let Some((gw, acc)) = ctx.slot(w) {
        // dW = g_preᵀ · x
        gemm(
            gw,
            outd,
            inp,
            acc,
            view(gpre, rows, outd, true),
            view(&nx.value, rows, inp, false),
        );
    }
    if let Some(buf) = scratch {
        ctx.pool.give(buf);
    }
}

/// g_pre = g ⊙ act'(y) row by row, with the column sums of g_pre added into `db` in the same
/// pass; the activation is matched once, outside the loops, so each loop vectorises.
fn activation_backward<T: Float>(
    act: Activation,
    g: &[T],
    y: &[T],
    gpre: &mut [T],
    db: Option<&mut [T]>,
    outd: usize,
) {
    match act {
        Activation::Identity => backward_rows(g, y, gpre, db, outd, |g, _| g),
        Activation::Relu => {
            backward_rows(
                g,
                y,
                gpre,
                db,
                outd,
                |g, y| if y > T::ZERO { g } else { T::ZERO },
            )
        }
        Activation::LeakyRelu(s) => {
            let s = T::from_f64(s);
            backward_rows(
                g,
                y,
                gpre,
                db,
                outd,
                move |g, y| if y > T::ZERO { g } else { s * g },
            )
        }
        Activation::Tanh => backward_rows(g, y, gpre, db, outd, |g, y| g * (T::ONE - y * y)),
        Activation::Sigmoid => backward_rows(g, y, gpre, db, outd, |g, y| g * y * (T::ONE - y)),
    }
}

#[inline(always)]
fn backward_rows<T: Float>(
    g: &[T],
    y: &[T],
    gpre: &mut [T],
    db: Option<&mut [T]>,
    outd: usize,
    f: impl Fn(T, T) -> T,
) {
    let rows = g
        .chunks_exact(outd)
        .zip(y.chunks_exact(outd))
        .zip(gpre.chunks_exact_mut(outd));
    match db {
        Some(db) => {
            for ((gr, yr), pr) in rows {
                for (((p, &gv), &yv), d) in pr.iter_mut().zip(gr).zip(yr).zip(db.iter_mut()) {
                    *p = f(gv, yv);
                    *d += *p;
                }
            }
        }
        None => {
            for ((gr, yr), pr) in rows {
                for ((p, &gv), &yv) in pr.iter_mut().zip(gr).zip(yr) {
                    *p = f(gv, yv);
                }
            }
        }
    }
}

/// dst\[o\] (+)= Σ_r g\[r, o\].
fn column_sums<T: Float>(g: &[T], cols: usize, dst: &mut [T], acc: Acc) {
    if acc == Acc::Replace {
        dst.iter_mut().for_each(|v| *v = T::ZERO);
    }
    for row in g.chunks_exact(cols) {
        for (d, &v) in dst.iter_mut().zip(row) {
            *d += v;
        }
    }
}

#[allow(clippy::too_many_arguments)]
pub(crate) fn linear_jvp<T: Float>(
    nodes: &[Node<T>],
    out_shape: Shape,
    x: u32,
    w: u32,
    b: Option<u32>,
    act: Activation,
    y: &[T],
    t: &mut [T],
) {
    let (nx, nw) = (&nodes[x as usize], &nodes[w as usize]);
    let (rows, inp) = nx.shape.as_rows();
    let outd = out_shape.last();
    // t_pre = t_x·Wᵀ + x·t_Wᵀ + t_b
    t.iter_mut().for_each(|v| *v = T::ZERO);
    if let Some(tx) = &nx.tangent {
        gemm(
            t,
            rows,
            outd,
            Acc::Add,
            view(tx, rows, inp, false),
            view(&nw.value, outd, inp, true),
        );
    }
    if let Some(tw) = &nw.tangent {
        gemm(
            t,
            rows,
            outd,
            Acc::Add,
            view(&nx.value, rows, inp, false),
            view(tw, outd, inp, true),
        );
    }
    let tb = b.and_then(|b| nodes[b as usize].tangent.as_deref());
    for (tr, yr) in t.chunks_exact_mut(outd).zip(y.chunks_exact(outd)) {
        for o in 0..outd {
            let pre = tr[o] + tb.map_or(T::ZERO, |tb| tb[o]);
            tr[o] = act.derivative_from_output(yr[o]) * pre;
        }
    }
}
