//! Layout ops: concatenation and slicing along the last axis, row gathering, reshaping.

use crate::float::Float;
use crate::op::Op;
use crate::reverse::Grads;
use crate::shape::Shape;
use crate::tape::{Node, Tape, Var};

impl<T: Float> Tape<T> {
    /// Concatenates vars along their last axis (all leading dimensions must agree).
    #[track_caller]
    pub fn concat<'t>(&'t self, vars: &[Var<'t, T>]) -> Var<'t, T> {
        assert!(!vars.is_empty(), "concat: no inputs");
        let first = vars[0].shape();
        let mut total = 0;
        for v in vars {
            assert!(std::ptr::eq(v.tape, self), "concat: var from another tape");
            let s = v.shape();
            assert_eq!(
                s.rank(),
                first.rank(),
                "concat: shapes {first} and {s} differ in rank"
            );
            assert_eq!(
                &s.dims()[..s.rank().saturating_sub(1)],
                &first.dims()[..first.rank().saturating_sub(1)],
                "concat: shapes {first} and {s} differ before the last axis"
            );
            total += s.last();
        }
        let shape = first.with_last(total);
        let start = self.push_arena(vars.iter().map(|v| v.id as usize));
        // Input ids on the stack for the common case (no allocation on the hot path).
        let mut small = [0u32; 16];
        let heap: Vec<u32>;
        let ids: &[u32] = if vars.len() <= small.len() {
            for (s, v) in small.iter_mut().zip(vars) {
                *s = v.id;
            }
            &small[..vars.len()]
        } else {
            heap = vars.iter().map(|v| v.id).collect();
            &heap
        };
        let len = ids.len() as u32;
        self.record(Op::Concat { start, len }, shape, ids, |inner, y| {
            let rows = shape.as_rows().0;
            let mut off = 0;
            for &id in ids {
                let n = &inner.nodes[id as usize];
                let w = n.shape.last();
                for r in 0..rows {
                    y[r * total + off..r * total + off + w]
                        .copy_from_slice(&n.value[r * w..(r + 1) * w]);
                }
                off += w;
            }
        })
    }
}

impl<'t, T: Float> Var<'t, T> {
    /// self\[..., start..start+len\] along the last axis.
    #[track_caller]
    pub fn slice_last(self, start: usize, len: usize) -> Self {
        let s = self.shape();
        let w = s.last();
        assert!(
            start + len <= w,
            "slice_last: {start}..{} out of range for shape {s}",
            start + len
        );
        let shape = s.with_last(len);
        let x = self.id;
        self.tape.record(
            Op::SliceLast {
                x,
                start: start as u32,
            },
            shape,
            &[x],
            |inner, y| {
                let xv = &inner.nodes[x as usize].value;
                if len > 0 {
                    for (r, yr) in y.chunks_exact_mut(len).enumerate() {
                        yr.copy_from_slice(&xv[r * w + start..r * w + start + len]);
                    }
                }
            },
        )
    }

    /// Splits along the last axis into pieces of the given widths (which must sum to it).
    #[track_caller]
    pub fn split_last(self, widths: &[usize]) -> Vec<Self> {
        let total: usize = widths.iter().sum();
        assert_eq!(
            total,
            self.shape().last(),
            "split_last: widths {widths:?} for shape {}",
            self.shape()
        );
        let mut off = 0;
        widths
            .iter()
            .map(|&w| {
                let v = self.slice_last(off, w);
                off += w;
                v
            })
            .collect()
    }

    /// Rows of self (along its first axis) picked by `indices`, in that order (repeats allowed).
    #[track_caller]
    pub fn gather_rows(self, indices: &[usize]) -> Self {
        let s = self.shape();
        assert!(s.rank() >= 1, "gather_rows: needs rank ≥ 1, got a scalar");
        let n = s.dim(0);
        for &i in indices {
            assert!(i < n, "gather_rows: index {i} out of range for {n} rows");
        }
        let mut dims = s.dims().to_vec();
        dims[0] = indices.len();
        let shape = Shape::new(&dims);
        let row = s.numel().checked_div(n).unwrap_or(0);
        let x = self.id;
        let start = self.tape.push_arena(indices.iter().copied());
        let len = indices.len() as u32;
        self.tape
            .record(Op::GatherRows { x, start, len }, shape, &[x], |inner, y| {
                let xv = &inner.nodes[x as usize].value;
                let idx = &inner.arena[start as usize..start as usize + len as usize];
                for (k, &i) in idx.iter().enumerate() {
                    y[k * row..(k + 1) * row].copy_from_slice(&xv[i * row..(i + 1) * row]);
                }
            })
    }

    /// The same elements with other dimensions of equal count.
    #[track_caller]
    pub fn reshape(self, dims: &[usize]) -> Self {
        let shape = Shape::new(dims);
        assert_eq!(
            shape.numel(),
            self.shape().numel(),
            "reshape: {} to {shape}",
            self.shape()
        );
        let x = self.id;
        self.tape
            .record(Op::Reshape { x }, shape, &[x], |inner, y| {
                y.copy_from_slice(&inner.nodes[x as usize].value);
            })
    }
}

pub(crate) fn layout_vjp<T: Float>(ctx: &mut Grads<'_, T>, out: &Node<T>, g: &[T], op: &Op<T>) {
    let nodes = ctx.nodes;
    let arena = ctx.arena;
    match *op {
        Op::Concat { start, len } => {
            let total = out.shape.last();
            let rows = out.shape.as_rows().0;
            let mut off = 0;
            for &id in &arena[start as usize..(start + len) as usize] {
                let id = id as u32;
                let w = nodes[id as usize].shape.last();
                if let Some((gx, acc)) = ctx.slot(id) {
                    for r in 0..rows {
                        for c in 0..w {
                            acc.put(&mut gx[r * w + c], g[r * total + off + c]);
                        }
                    }
                }
                off += w;
            }
        }
        Op::SliceLast { x, start } => {
            let nx = &nodes[x as usize];
            let (rows, w) = nx.shape.as_rows();
            let len = out.shape.last();
            let start = start as usize;
            if let Some((gx, acc)) = ctx.slot(x) {
                for r in 0..rows {
                    for c in 0..w {
                        let v = if c >= start && c < start + len {
                            g[r * len + c - start]
                        } else {
                            T::ZERO
                        };
                        acc.put(&mut gx[r * w + c], v);
                    }
                }
            }
        }
        Op::GatherRows { x, start, len } => {
            let nx = &nodes[x as usize];
            let n = nx.shape.dim(0);
            let row = nx.shape.numel().checked_div(n).unwrap_or(0);
            if let Some((gx, acc)) = ctx.slot(x) {
                if acc == crate::tape::Acc::Replace {
                    gx.iter_mut().for_each(|v| *v = T::ZERO);
                }
                for (k, &i) in arena[start as usize..(start + len) as usize]
                    .iter()
                    .enumerate()
                {
                    for c in 0..row {
                        gx[i * row + c] += g[k * row + c];
                    }
                }
            }
        }
        Op::Reshape { x } => {
            if let Some((gx, acc)) = ctx.slot(x) {
                for (d, &v) in gx.iter_mut().zip(g) {
                    acc.put(d, v);
                }
            }
        }
        _ => unreachable!("layout_vjp called for {op:?}"),
    }
}

pub(crate) fn layout_jvp<T: Float>(
    nodes: &[Node<T>],
    arena: &[usize],
    op: &Op<T>,
    out_shape: Shape,
    t: &mut [T],
) {
    match *op {
        Op::Concat { start, len } => {
            let total = out_shape.last();
            let rows = out_shape.as_rows().0;
            let mut off = 0;
            for &id in &arena[start as usize..(start + len) as usize] {
                let n = &nodes[id];
                let w = n.shape.last();
                for r in 0..rows {
                    for c in 0..w {
                        t[r * total + off + c] =
                            n.tangent.as_ref().map_or(T::ZERO, |tx| tx[r * w + c]);
                    }
                }
                off += w;
            }
        }
        Op::SliceLast { x, start } => {
            let nx = &nodes[x as usize];
            let tx = nx.tangent.as_deref().unwrap_or_default();
            let w = nx.shape.last();
            let len = out_shape.last();
            let rows = out_shape.as_rows().0;
            for r in 0..rows {
                for c in 0..len {
                    t[r * len + c] = tx[r * w + start as usize + c];
                }
            }
        }
        Op::GatherRows { x, start, len } => {
            let nx = &nodes[x as usize];
            let tx = nx.tangent.as_deref().unwrap_or_default();
            let n = nx.shape.dim(0);
            let row = nx.shape.numel().checked_div(n).unwrap_or(0);
            for (k, &i) in arena[start as usize..(start + len) as usize]
                .iter()
                .enumerate()
            {
                t[k * row..(k + 1) * row].copy_from_slice(&tx[i * row..(i + 1) * row]);
            }
        }
        Op::Reshape { x } => {
            t.copy_from_slice(nodes[x as usize].tangent.as_deref().unwrap_or_default())
        }
        _ => unreachable!("layout_jvp called for {op:?}"),
    }
}
