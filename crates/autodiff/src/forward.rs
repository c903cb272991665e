//! Forward mode: Jacobian–vector products, one exhaustive `match` over [`Op`]. A node's tangent is
//! computed right after its value whenever any input carries one, so a single forward pass yields
//! J·v for the tangents v set on the leaves or parameters.

use crate::float::Float;
use crate::op::Op;
use crate::ops::{elementwise, layout, matmul, reduce, rowwise};
use crate::shape::Shape;
use crate::tape::Node;

/// Writes the tangent of a node with op `op`, output `shape` and value `y` into `t`
/// (inputs without a tangent count as zero).
pub(crate) fn jvp<T: Float>(
    nodes: &[Node<T>],
    arena: &[usize],
    op: &Op<T>,
    shape: Shape,
    y: &[T],
    t: &mut [T],
) {
    match *op {
        Op::Leaf => t.iter_mut().for_each(|v| *v = T::ZERO),
        Op::Unary { x, f } => elementwise::unary_jvp(nodes, x, f, y, t),
        Op::Binary { a, b, f } => elementwise::binary_jvp(nodes, shape, a, b, f, t),
        Op::Affine { x, scale } => elementwise::affine_jvp(nodes, x, scale, t),
        Op::MatMul { a, b, ta, tb } => matmul::matmul_jvp(nodes, a, b, ta, tb, t),
        Op::Linear { x, w, b, act } => matmul::linear_jvp(nodes, shape, x, w, b, act, y, t),
        Op::SumAll { .. }
        | Op::SumAxis { .. }
        | Op::MaxAll { .. }
        | Op::MaxAxis { .. }
        | Op::LogSumExp { .. }
        | Op::LogSoftmax { .. } => reduce::reduce_jvp(nodes, op, y, t),
        Op::Concat { .. } | Op::SliceLast { .. } | Op::GatherRows { .. } | Op::Reshape { .. } => {
            layout::layout_jvp(nodes, arena, op, shape, t)
        }
        Op::LayerNorm { x, w, b, eps } => rowwise::layer_norm_jvp(nodes, (x, w, b), eps, t),
        Op::MaskedSoftmax { x } => rowwise::masked_softmax_jvp(nodes, shape, x, y, t),
    }
}
