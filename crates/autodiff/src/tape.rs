//! The [`Tape`]: a record of operations for reverse-mode gradients and forward-mode tangents.
//!
//! A [`Var`] is a `Copy` handle (an index) into one tape. Operations on vars compute their value
//! at once, record themselves, and — when any input carries a tangent — compute the output's
//! tangent too (forward mode, one pass). [`Var::backward`] then runs the reverse sweep.
//!
//! Buffers are recycled: [`Tape::reset`] returns every value, gradient and tangent buffer to a
//! pool, so a training loop that records the same graph each step allocates nothing after the
//! first step.

use crate::float::Float;
use crate::nn::params::{Param, ParamId, ParamStore};
use crate::op::Op;
use crate::shape::Shape;
use crate::tensor::Tensor;
use std::cell::{Ref, RefCell};

/// A recycled buffer pool: best-fit reuse by capacity.
#[derive(Default)]
pub(crate) struct Pool<T> {
    free: Vec<Vec<T>>,
}

impl<T: Float> Pool<T> {
    /// A buffer of length `n` whose contents are unspecified (callers overwrite every element).
    pub(crate) fn take(&mut self, n: usize) -> Vec<T> {
        let mut best: Option<usize> = None;
        for (i, b) in self.free.iter().enumerate() {
            if b.capacity() >= n && best.is_none_or(|j| b.capacity() < self.free[j].capacity()) {
                best = Some(i);
                if b.capacity() == n {
                    break;
                }
            }
        }
        match best {
            Some(i) => {
                let mut b = self.free.swap_remove(i);
                if b.len() >= n {
                    b.truncate(n);
                } else {
                    b.resize(n, T::ZERO);
                }
                b
            }
            None => vec![T::ZERO; n],
        }
    }

    /// A zero-filled buffer of length `n`.
    pub(crate) fn take_zeroed(&mut self, n: usize) -> Vec<T> {
        let mut b = self.take(n);
        b.iter_mut().for_each(|v| *v = T::ZERO);
        b
    }

    pub(crate) fn give(&mut self, b: Vec<T>) {
        if b.capacity() > 0 {
            self.free.push(b);
        }
    }
}

/// Whether a kernel overwrites its destination or adds into it (gradient accumulation).
#[derive(Clone, Copy, PartialEq, Eq, Debug)]
pub(crate) enum Acc {
    Replace,
    Add,
}

impl Acc {
    #[inline(always)]
    pub(crate) fn put<T: Float>(self, dst: &mut T, v: T) {
        match self {
            Acc::Replace => *dst = v,
            Acc::Add => *dst += v,
        }
    }

    pub(crate) fn faer(self) -> faer::Accum {
        match self {
            Acc::Replace => faer::Accum::Replace,
            Acc::Add => faer::Accum::Add,
        }
    }
}

pub(crate) struct Node<T> {
    pub(crate) value: Vec<T>,
    pub(crate) shape: Shape,
    pub(crate) op: Op<T>,
    pub(crate) requires_grad: bool,
    pub(crate) tangent: Option<Vec<T>>,
}

pub(crate) struct Inner<T> {
    pub(crate) nodes: Vec<Node<T>>,
    pub(crate) pool: Pool<T>,
    /// Index arena for ops with variable-length integer data (argmax, gather rows, concat inputs).
    pub(crate) arena: Vec<usize>,
    pub(crate) grads: Vec<Option<Vec<T>>>,
    bound: Vec<(ParamId, u32)>,
    param_tangents: Vec<(ParamId, Vec<T>)>,
    grad_enabled: bool,
    freeze_params: bool,
}

impl<T: Float> Inner<T> {
    /// Records a leaf holding `value` and returns its id.
    fn push_leaf(
        &mut self,
        value: Vec<T>,
        shape: Shape,
        requires_grad: bool,
        tangent: Option<Vec<T>>,
    ) -> u32 {
        let id = self.nodes.len() as u32;
        self.nodes.push(Node {
            value,
            shape,
            op: Op::Leaf,
            requires_grad,
            tangent,
        });
        id
    }
}

/// A record of tensor operations for automatic differentiation.
///
/// A [`Var`] is a `Copy` handle into one tape. Operations compute their value at once, record
/// themselves, and compute the output's tangent too whenever an input carries one (forward mode);
/// [`Var::backward`] runs the reverse sweep. [`Tape::reset`] recycles every buffer, so a loop that
/// records the same graph each step allocates nothing after the first.
pub struct Tape<T: Float> {
    pub(crate) inner: RefCell<Inner<T>>,
}

/// A handle to one tensor recorded on a [`Tape`]: cheap to copy, valid until the tape is reset.
#[derive(Clone, Copy)]
pub struct Var<'t, T: Float> {
    pub(crate) tape: &'t Tape<T>,
    pub(crate) id: u32,
}

impl<T: Float> Default for Tape<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: Float> Tape<T> {
    /// An empty tape with gradients enabled.
    pub fn new() -> Self {
        Tape {
            inner: RefCell::new(Inner {
                nodes: Vec::new(),
                pool: Pool { free: Vec::new() },
                arena: Vec::new(),
                grads: Vec::new(),
                bound: Vec::new(),
                param_tangents: Vec::new(),
                grad_enabled: true,
                freeze_params: false,
            }),
        }
    }

    /// Forgets every recorded op, keeping all buffers for reuse.
    pub fn reset(&mut self) {
        let inner = self.inner.get_mut();
        let Inner {
            nodes,
            pool,
            arena,
            grads,
            bound,
            param_tangents,
            ..
        } = inner;
        for n in nodes.drain(..) {
            pool.give(n.value);
            if let Some(t) = n.tangent {
                pool.give(t);
            }
        }
        for g in grads.drain(..).flatten() {
            pool.give(g);
        }
        for (_, t) in param_tangents.drain(..) {
            pool.give(t);
        }
        arena.clear();
        bound.clear();
        inner.grad_enabled = true;
        inner.freeze_params = false;
    }

    /// Number of recorded nodes.
    pub fn len(&self) -> usize {
        self.inner.borrow().nodes.len()
    }

    /// True if nothing is recorded.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Records a leaf holding a copy of `t`.
    fn leaf(
        &self,
        data: &[T],
        shape: Shape,
        requires_grad: bool,
        tangent: Option<&[T]>,
    ) -> Var<'_, T> {
        let mut inner = self.inner.borrow_mut();
        let rg = requires_grad && inner.grad_enabled;
        let mut value = inner.pool.take(data.len());
        value.copy_from_slice(data);
        let tangent = tangent.map(|t| {
            let mut b = inner.pool.take(t.len());
            b.copy_from_slice(t);
            b
        });
        let id = inner.push_leaf(value, shape, rg, tangent);
        Var { tape: self, id }
    }

    /// A constant (no gradient is computed for it).
    pub fn constant(&self, t: &Tensor<T>) -> Var<'_, T> {
        self.leaf(t.data(), t.shape(), false, None)
    }

    /// A constant from a slice and dimensions (panics if they disagree).
    #[track_caller]
    pub fn constant_slice(&self, data: &[T], dims: &[usize]) -> Var<'_, T> {
        let shape = Shape::new(dims);
        assert_eq!(
            data.len(),
            shape.numel(),
            "constant_slice: {} values for shape {shape}",
            data.len()
        );
        self.leaf(data, shape, false, None)
    }

    /// A constant of dimensions `dims` whose element `i` (row-major) is `f(i)`, written straight
    /// into a recycled buffer (no allocation once the tape is warm).
    pub fn constant_fn(&self, dims: &[usize], f: impl Fn(usize) -> T) -> Var<'_, T> {
        let shape = Shape::new(dims);
        let mut inner = self.inner.borrow_mut();
        let mut value = inner.pool.take(shape.numel());
        for (i, v) in value.iter_mut().enumerate() {
            *v = f(i);
        }
        let id = inner.push_leaf(value, shape, false, None);
        Var { tape: self, id }
    }

    /// A constant of `src`'s shape whose elements are `f` of `src`'s values: a mask or a weight
    /// computed from a value, through which no gradient or tangent flows (no allocation once
    /// the tape is warm).
    #[track_caller]
    pub fn constant_map(&self, src: Var<'_, T>, f: impl Fn(T) -> T) -> Var<'_, T> {
        assert!(
            std::ptr::eq(src.tape, self),
            "constant_map: var from another tape"
        );
        let mut guard = self.inner.borrow_mut();
        let inner = &mut *guard;
        let source = &inner.nodes[src.id as usize];
        let shape = source.shape;
        let mut value = inner.pool.take(source.value.len());
        for (v, &x) in value.iter_mut().zip(&source.value) {
            *v = f(x);
        }
        let id = inner.push_leaf(value, shape, false, None);
        Var { tape: self, id }
    }

    /// A rank-0 constant.
    pub fn scalar(&self, v: T) -> Var<'_, T> {
        self.leaf(&[v], Shape::scalar(), false, None)
    }

    /// An input whose gradient is wanted.
    pub fn variable(&self, t: &Tensor<T>) -> Var<'_, T> {
        self.leaf(t.data(), t.shape(), true, None)
    }

    /// An input with a forward-mode tangent (and a gradient, if gradients are enabled).
    #[track_caller]
    pub fn variable_with_tangent(&self, t: &Tensor<T>, tangent: &Tensor<T>) -> Var<'_, T> {
        assert_eq!(
            t.shape(),
            tangent.shape(),
            "tangent shape {} for a value of shape {}",
            tangent.shape(),
            t.shape()
        );
        self.leaf(t.data(), t.shape(), true, Some(tangent.data()))
    }

    /// A constant with a tangent but no gradient.
    #[track_caller]
    pub fn constant_with_tangent(&self, t: &Tensor<T>, tangent: &Tensor<T>) -> Var<'_, T> {
        assert_eq!(
            t.shape(),
            tangent.shape(),
            "tangent shape {} for a value of shape {}",
            tangent.shape(),
            t.shape()
        );
        self.leaf(t.data(), t.shape(), false, Some(tangent.data()))
    }

    /// The var of a parameter, binding it on first use (its value is copied once per tape).
    ///
    /// It requires a gradient unless gradients are disabled ([`Tape::no_grad`]) or parameters are
    /// frozen ([`Tape::frozen`]) at the first binding; a tangent registered with
    /// [`Tape::set_param_tangent`] is attached.
    pub fn param(&self, p: &Param<T>) -> Var<'_, T> {
        let found = {
            let inner = self.inner.borrow();
            inner
                .bound
                .iter()
                .find(|(id, _)| *id == p.id())
                .map(|&(_, v)| v)
        };
        if let Some(id) = found {
            return Var { tape: self, id };
        }
        let (rg, tangent) = {
            let mut inner = self.inner.borrow_mut();
            let rg = !inner.freeze_params;
            let pos = inner
                .param_tangents
                .iter()
                .position(|(id, _)| *id == p.id());
            (rg, pos.map(|i| inner.param_tangents.swap_remove(i).1))
        };
        let v = self.leaf(p.value.data(), p.value.shape(), rg, None);
        let mut inner = self.inner.borrow_mut();
        if let Some(t) = tangent {
            assert_eq!(
                t.len(),
                p.value.numel(),
                "tangent of `{}` has the wrong length",
                p.name()
            );
            inner.nodes[v.id as usize].tangent = Some(t);
        }
        inner.bound.push((p.id(), v.id));
        v
    }

    /// Registers a forward-mode tangent for a parameter; it must be set before the parameter is
    /// first used on this tape.
    #[track_caller]
    pub fn set_param_tangent(&self, p: &Param<T>, tangent: &Tensor<T>) {
        assert_eq!(
            p.value.shape(),
            tangent.shape(),
            "tangent for `{}`: shape {} vs {}",
            p.name(),
            tangent.shape(),
            p.value.shape()
        );
        let mut inner = self.inner.borrow_mut();
        assert!(
            !inner.bound.iter().any(|(id, _)| *id == p.id()),
            "set_param_tangent: `{}` is already bound on this tape",
            p.name()
        );
        let mut b = inner.pool.take(tangent.numel());
        b.copy_from_slice(tangent.data());
        inner.param_tangents.push((p.id(), b));
    }

    /// Registers tangents for every parameter of a store (`tangents[i]` for parameter `i`).
    #[track_caller]
    pub fn set_store_tangents(&self, store: &ParamStore<T>, tangents: &[&Tensor<T>]) {
        assert_eq!(store.len(), tangents.len(), "set_store_tangents: count");
        for (p, t) in store.iter().zip(tangents) {
            self.set_param_tangent(p, t);
        }
    }

    /// Runs `f` with gradients disabled: everything recorded inside is a constant.
    pub fn no_grad<R>(&self, f: impl FnOnce() -> R) -> R {
        let prev = std::mem::replace(&mut self.inner.borrow_mut().grad_enabled, false);
        let r = f();
        self.inner.borrow_mut().grad_enabled = prev;
        r
    }

    /// Runs `f` with parameters frozen: parameters first bound inside get no gradient, while
    /// gradients still flow through them to other inputs (e.g. ∂Q/∂a in SAC's actor step).
    pub fn frozen<R>(&self, f: impl FnOnce() -> R) -> R {
        let prev = std::mem::replace(&mut self.inner.borrow_mut().freeze_params, true);
        let r = f();
        self.inner.borrow_mut().freeze_params = prev;
        r
    }

    /// True while gradients are recorded.
    pub fn grad_enabled(&self) -> bool {
        self.inner.borrow().grad_enabled
    }

    /// Copies the tape's gradient of every bound parameter of `store` into its `grad`
    /// (zero for parameters the tape did not reach).
    pub fn write_param_grads(&self, store: &mut ParamStore<T>) {
        self.param_grads_impl(store, false)
    }

    /// Adds the tape's gradient of every bound parameter of `store` into its `grad`.
    pub fn add_param_grads(&self, store: &mut ParamStore<T>) {
        self.param_grads_impl(store, true)
    }

    fn param_grads_impl(&self, store: &mut ParamStore<T>, add: bool) {
        let inner = self.inner.borrow();
        for p in store.iter_mut() {
            let id = p.id();
            let g = inner
                .bound
                .iter()
                .find(|(pid, _)| *pid == id)
                .and_then(|&(_, v)| inner.grads.get(v as usize).and_then(|g| g.as_ref()));
            match (g, add) {
                (Some(g), false) => p.grad.data_mut().copy_from_slice(g),
                (Some(g), true) => {
                    for (d, &s) in p.grad.data_mut().iter_mut().zip(g) {
                        *d += s;
                    }
                }
                (None, false) => p.grad.fill(T::ZERO),
                (None, true) => {}
            }
        }
    }

    /// The gradient of a parameter after [`Var::backward`], if it was reached.
    pub fn param_grad(&self, p: &Param<T>) -> Option<Tensor<T>> {
        let inner = self.inner.borrow();
        let (_, v) = *inner.bound.iter().find(|(pid, _)| *pid == p.id())?;
        inner
            .grads
            .get(v as usize)?
            .as_ref()
            .map(|g| Tensor::from_shape_vec(p.value.shape(), g.clone()))
    }

    /// Records a node whose value `compute` writes into a buffer of `shape.numel()` elements
    /// (every element must be written). `inputs` decide whether the node requires a gradient.
    pub(crate) fn record(
        &self,
        op: Op<T>,
        shape: Shape,
        inputs: &[u32],
        compute: impl FnOnce(&Inner<T>, &mut [T]),
    ) -> Var<'_, T> {
        let mut guard = self.inner.borrow_mut();
        let inner = &mut *guard;
        let mut value = inner.pool.take(shape.numel());
        compute(inner, &mut value);
        let Inner {
            nodes,
            pool,
            arena,
            grad_enabled,
            ..
        } = inner;
        let requires_grad =
            *grad_enabled && inputs.iter().any(|&i| nodes[i as usize].requires_grad);
        let has_tangent = inputs.iter().any(|&i| nodes[i as usize].tangent.is_some());
        let tangent = if has_tangent {
            let mut t = pool.take(shape.numel());
            crate::forward::jvp(nodes, arena, &op, shape, &value, &mut t);
            Some(t)
        } else {
            None
        };
        let id = nodes.len() as u32;
        nodes.push(Node {
            value,
            shape,
            op,
            requires_grad,
            tangent,
        });
        Var { tape: self, id }
    }

    /// Pushes integers into the index arena and returns where they start.
    pub(crate) fn push_arena(&self, items: impl IntoIterator<Item = usize>) -> u32 {
        let mut inner = self.inner.borrow_mut();
        let start = inner.arena.len() as u32;
        inner.arena.extend(items);
        start
    }

    pub(crate) fn shape_of(&self, id: u32) -> Shape {
        self.inner.borrow().nodes[id as usize].shape
    }
}

impl<'t, T: Float> Var<'t, T> {
    /// The tape this var lives on.
    pub fn tape(&self) -> &'t Tape<T> {
        self.tape
    }

    /// Its shape.
    pub fn shape(&self) -> Shape {
        self.tape.shape_of(self.id)
    }

    /// Its dimensions (a copy).
    pub fn dims(&self) -> Vec<usize> {
        self.shape().dims().to_vec()
    }

    /// Borrowed view of its value (row-major). Do not record ops while holding it.
    pub fn data(&self) -> Ref<'t, [T]> {
        Ref::map(self.tape.inner.borrow(), |i| {
            i.nodes[self.id as usize].value.as_slice()
        })
    }

    /// Its value, copied into a tensor.
    pub fn value(&self) -> Tensor<T> {
        let inner = self.tape.inner.borrow();
        let n = &inner.nodes[self.id as usize];
        Tensor::from_shape_vec(n.shape, n.value.clone())
    }

    /// The single element of a one-element var.
    #[track_caller]
    pub fn item(&self) -> T {
        let d = self.data();
        assert_eq!(d.len(), 1, "item() on a var with {} elements", d.len());
        d[0]
    }

    /// Its forward-mode tangent, if any input carried one.
    pub fn tangent(&self) -> Option<Tensor<T>> {
        let inner = self.tape.inner.borrow();
        let n = &inner.nodes[self.id as usize];
        n.tangent
            .as_ref()
            .map(|t| Tensor::from_shape_vec(n.shape, t.clone()))
    }

    /// Its gradient after [`Var::backward`], if it was reached.
    pub fn grad(&self) -> Option<Tensor<T>> {
        let inner = self.tape.inner.borrow();
        let n = &inner.nodes[self.id as usize];
        inner
            .grads
            .get(self.id as usize)?
            .as_ref()
            .map(|g| Tensor::from_shape_vec(n.shape, g.clone()))
    }

    /// True if a gradient flows to it from some input.
    pub fn requires_grad(&self) -> bool {
        self.tape.inner.borrow().nodes[self.id as usize].requires_grad
    }

    /// A constant copy, cut off from gradients and tangents.
    pub fn detach(self) -> Var<'t, T> {
        let mut guard = self.tape.inner.borrow_mut();
        let inner = &mut *guard;
        let src = &inner.nodes[self.id as usize];
        let shape = src.shape;
        let mut value = inner.pool.take(src.value.len());
        value.copy_from_slice(&src.value);
        let id = inner.push_leaf(value, shape, false, None);
        Var {
            tape: self.tape,
            id,
        }
    }

    /// Reverse sweep from this scalar (its gradient seeded with 1): afterwards every var that
    /// requires a gradient and leads here holds ∂self/∂var.
    #[track_caller]
    pub fn backward(self) {
        let n = self.shape().numel();
        assert_eq!(
            n,
            1,
            "backward() needs a scalar, got shape {}; use backward_with",
            self.shape()
        );
        crate::reverse::backward(self.tape, self.id, None);
    }

    /// Reverse sweep with an explicit cotangent `u` (a vector–Jacobian product uᵀJ).
    #[track_caller]
    pub fn backward_with(self, cotangent: &[T]) {
        assert_eq!(
            cotangent.len(),
            self.shape().numel(),
            "backward_with: cotangent length"
        );
        crate::reverse::backward(self.tape, self.id, Some(cotangent));
    }
}
