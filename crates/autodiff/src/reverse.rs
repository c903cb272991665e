//! Reverse mode: the backward sweep, one exhaustive `match` over [`Op`] dispatching to the VJPs
//! beside each forward pass in `ops/*`.

use crate::float::Float;
use crate::op::Op;
use crate::ops::{elementwise, layout, matmul, reduce, rowwise};
use crate::tape::{Acc, Node, Pool, Tape};

/// What a VJP sees: the nodes, the gradient slots of its inputs and the buffer pool.
pub(crate) struct Grads<'a, T: Float> {
    pub(crate) nodes: &'a [Node<T>],
    pub(crate) arena: &'a [usize],
    pub(crate) grads: &'a mut [Option<Vec<T>>],
    pub(crate) pool: &'a mut Pool<T>,
}

impl<T: Float> Grads<'_, T> {
    /// The gradient buffer of `id` and whether to overwrite it (first contribution) or add to it;
    /// `None` if `id` needs no gradient.
    #[inline]
    pub(crate) fn slot(&mut self, id: u32) -> Option<(&mut [T], Acc)> {
        let node = &self.nodes[id as usize];
        if !node.requires_grad {
            return None;
        }
        let slot = &mut self.grads[id as usize];
        let acc = if slot.is_some() {
            Acc::Add
        } else {
            Acc::Replace
        };
        if slot.is_none() {
            *slot = Some(self.pool.take(node.value.len()));
        }
        slot.as_deref_mut().map(|g| (g, acc))
    }
}

/// Runs the reverse sweep from `root`, seeded with ones or with `cotangent`.
pub(crate) fn backward<T: Float>(tape: &Tape<T>, root: u32, cotangent: Option<&[T]>) {
    let mut guard = tape.inner.borrow_mut();
    let inner = &mut *guard;
    for g in inner.grads.drain(..).flatten() {
        inner.pool.give(g);
    }
    let n_nodes = inner.nodes.len();
    inner.grads.resize_with(n_nodes, || None);
    if !inner.nodes[root as usize].requires_grad {
        return;
    }
    let n = inner.nodes[root as usize].value.len();
    let mut seed = inner.pool.take(n);
    match cotangent {
        Some(c) => seed.copy_from_slice(c),
        None => seed.iter_mut().for_each(|v| *v = T::ONE),
    }
    inner.grads[root as usize] = Some(seed);
    let mut ctx = Grads {
        nodes: &inner.nodes,
        arena: &inner.arena,
        grads: &mut inner.grads,
        pool: &mut inner.pool,
    };
    for i in (0..=root as usize).rev() {
        let Some(g) = ctx.grads[i].take() else {
            continue;
        };
        let node = &ctx.nodes[i];
        vjp(&mut ctx, node, &g);
        ctx.grads[i] = Some(g);
    }
}

/// Adds gᵀ·∂node/∂input into the gradient of each input of `node`.
fn vjp<T: Float>(ctx: &mut Grads<'_, T>, node: &Node<T>, g: &[T]) {
    match node.op {
        Op::Leaf => {}
        Op::Unary { x, f } => elementwise::unary_vjp(ctx, node, g, x, f),
        Op::Binary { a, b, f } => elementwise::binary_vjp(ctx, node, g, a, b, f),
        Op::Affine { x, scale } => elementwise::affine_vjp(ctx, g, x, scale),
        Op::MatMul { a, b, ta, tb } => matmul::matmul_vjp(ctx, g, a, b, ta, tb),
        Op::Linear { x, w, b, act } => matmul::linear_vjp(ctx, node, g, x, w, b, act),
        Op::SumAll { .. }
        | Op::SumAxis { .. }
        | Op::MaxAll { .. }
        | Op::MaxAxis { .. }
        | Op::LogSumExp { .. }
        | Op::LogSoftmax { .. } => reduce::reduce_vjp(ctx, node, g, &node.op),
        Op::Concat { .. } | Op::SliceLast { .. } | Op::GatherRows { .. } | Op::Reshape { .. } => {
            layout::layout_vjp(ctx, node, g, &node.op)
        }
        Op::LayerNorm { x, w, b, eps } => rowwise::layer_norm_vjp(ctx, g, (x, w, b), eps),
        Op::MaskedSoftmax { x } => rowwise::masked_softmax_vjp(ctx, node, g, x),
    }
}
