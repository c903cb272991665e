//! Named parameter stores: the values and gradients a model is trained through.
//!
//! A [`ParamStore`] is an ordered list of named [`Param`]s. Every parameter carries a process-unique
//! [`ParamId`] so a [`Tape`](crate::Tape) binds it once however often a forward pass reads it. A
//! store can be cloned (with fresh ids), offset (`θ − η·g`, a look-ahead step as a plain forward
//! pass with other values) or Polyak-averaged into another.

use crate::float::Float;
use crate::tensor::Tensor;
use std::sync::atomic::{AtomicU64, Ordering};

static NEXT_PARAM_ID: AtomicU64 = AtomicU64::new(1);

/// A process-unique identity of one parameter tensor.
#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug, PartialOrd, Ord)]
pub struct ParamId(u64);

impl ParamId {
    /// A new id, never handed out before in this process.
    pub fn fresh() -> ParamId {
        ParamId(NEXT_PARAM_ID.fetch_add(1, Ordering::Relaxed))
    }
}

/// One named trainable tensor with its gradient accumulator.
#[derive(Debug)]
pub struct Param<T: Float> {
    id: ParamId,
    name: String,
    /// The current value.
    pub value: Tensor<T>,
    /// The accumulated gradient (same shape as `value`), zeroed by [`ParamStore::zero_grads`].
    pub grad: Tensor<T>,
}

impl<T: Float> Param<T> {
    /// A parameter with a zero gradient.
    pub fn new(name: impl Into<String>, value: Tensor<T>) -> Param<T> {
        let grad = Tensor::zeros(value.dims());
        Param {
            id: ParamId::fresh(),
            name: name.into(),
            value,
            grad,
        }
    }

    /// Its identity.
    pub fn id(&self) -> ParamId {
        self.id
    }

    /// Its name, e.g. `trunk.0.weight`.
    pub fn name(&self) -> &str {
        &self.name
    }
}

impl<T: Float> Clone for Param<T> {
    /// A copy with a fresh [`ParamId`], so original and copy can share one tape.
    fn clone(&self) -> Self {
        Param {
            id: ParamId::fresh(),
            name: self.name.clone(),
            value: self.value.clone(),
            grad: self.grad.clone(),
        }
    }
}

/// An ordered collection of named parameters.
#[derive(Debug, Default)]
pub struct ParamStore<T: Float> {
    params: Vec<Param<T>>,
}

impl<T: Float> Clone for ParamStore<T> {
    /// A copy whose parameters have fresh ids.
    fn clone(&self) -> Self {
        ParamStore {
            params: self.params.clone(),
        }
    }
}

impl<T: Float> ParamStore<T> {
    /// An empty store.
    pub fn new() -> Self {
        ParamStore { params: Vec::new() }
    }

    /// Adds a parameter and returns its index.
    pub fn push(&mut self, name: impl Into<String>, value: Tensor<T>) -> usize {
        self.params.push(Param::new(name, value));
        self.params.len() - 1
    }

    /// Appends every parameter of `other` under `prefix.` (ids are kept).
    pub fn extend_prefixed(&mut self, prefix: &str, other: ParamStore<T>) {
        for mut p in other.params {
            p.name = format!("{prefix}.{}", p.name);
            self.params.push(p);
        }
    }

    /// Number of parameter tensors.
    pub fn len(&self) -> usize {
        self.params.len()
    }

    /// True if there are none.
    pub fn is_empty(&self) -> bool {
        self.params.is_empty()
    }

    /// Total number of scalar parameters.
    pub fn numel(&self) -> usize {
        self.params.iter().map(|p| p.value.numel()).sum()
    }

    /// The parameter at `index`.
    #[track_caller]
    pub fn get(&self, index: usize) -> &Param<T> {
        &self.params[index]
    }

    /// The parameter at `index`, mutable.
    #[track_caller]
    pub fn get_mut(&mut self, index: usize) -> &mut Param<T> {
        &mut self.params[index]
    }

    /// The parameter with this name.
    pub fn by_name(&self, name: &str) -> Option<&Param<T>> {
        self.params.iter().find(|p| p.name == name)
    }

    /// The parameter with this name, mutable.
    pub fn by_name_mut(&mut self, name: &str) -> Option<&mut Param<T>> {
        self.params.iter_mut().find(|p| p.name == name)
    }

    /// The parameters in order.
    pub fn iter(&self) -> std::slice::Iter<'_, Param<T>> {
        self.params.iter()
    }

    /// The parameters in order, mutable.
    pub fn iter_mut(&mut self) -> std::slice::IterMut<'_, Param<T>> {
        self.params.iter_mut()
    }

    /// The names in order.
    pub fn names(&self) -> Vec<&str> {
        self.params.iter().map(|p| p.name.as_str()).collect()
    }

    /// Sets every gradient to zero.
    pub fn zero_grads(&mut self) {
        for p in &mut self.params {
            p.grad.fill(T::ZERO);
        }
    }

    /// √(Σ‖g‖²) over all gradients.
    pub fn grad_norm(&self) -> f64 {
        self.params
            .iter()
            .map(|p| p.grad.sum_squares())
            .sum::<f64>()
            .sqrt()
    }

    /// True if every value and gradient is finite.
    pub fn all_finite(&self) -> bool {
        self.params
            .iter()
            .all(|p| p.value.all_finite() && p.grad.all_finite())
    }

    /// A new store (fresh ids) with values `θ + scale · d`, where `d` is `directions[i]` for
    /// parameter `i`: a look-ahead step `θ − η·g` is `offset(grads, −η)`.
    #[track_caller]
    pub fn offset(&self, directions: &[&Tensor<T>], scale: T) -> ParamStore<T> {
        assert_eq!(
            directions.len(),
            self.params.len(),
            "offset: direction count"
        );
        let mut out = self.clone();
        for (p, d) in out.params.iter_mut().zip(directions) {
            p.value.add_scaled(d, scale);
        }
        out
    }

    /// A new store (fresh ids) with values `θ + scale · ∇θ` from this store's own gradients.
    pub fn offset_by_grads(&self, scale: T) -> ParamStore<T> {
        let mut out = self.clone();
        for p in out.params.iter_mut() {
            let g = p.grad.clone();
            p.value.add_scaled(&g, scale);
        }
        out
    }

    /// Copies every value from `source` (same names, order and shapes).
    #[track_caller]
    pub fn copy_values_from(&mut self, source: &ParamStore<T>) {
        self.assert_same_layout(source, "copy_values_from");
        for (p, s) in self.params.iter_mut().zip(&source.params) {
            p.value.data_mut().copy_from_slice(s.value.data());
        }
    }

    /// Polyak averaging `θ ← (1 − τ)·θ + τ·θ_source` (SAC's target update).
    #[track_caller]
    pub fn soft_update_from(&mut self, source: &ParamStore<T>, tau: T) {
        self.assert_same_layout(source, "soft_update_from");
        let keep = T::ONE - tau;
        for (p, s) in self.params.iter_mut().zip(&source.params) {
            for (t, &v) in p.value.data_mut().iter_mut().zip(s.value.data()) {
                *t = keep * *t + tau * v;
            }
        }
    }

    #[track_caller]
    fn assert_same_layout(&self, other: &ParamStore<T>, op: &str) {
        assert_eq!(
            self.params.len(),
            other.params.len(),
            "{op}: stores differ in length"
        );
        for (a, b) in self.params.iter().zip(&other.params) {
            assert_eq!(
                a.value.shape(),
                b.value.shape(),
                "{op}: `{}` shapes differ",
                a.name
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clone_gets_fresh_ids_and_offset_moves_values() {
        let mut s = ParamStore::<f64>::new();
        s.push("w", Tensor::from_vec(vec![1.0, 2.0], &[2]).unwrap());
        let c = s.clone();
        assert_ne!(s.get(0).id(), c.get(0).id());
        let d = Tensor::from_vec(vec![10.0, 20.0], &[2]).unwrap();
        let o = s.offset(&[&d], -0.1);
        assert_eq!(o.get(0).value.data(), &[0.0, 0.0]);
        assert_eq!(s.get(0).value.data(), &[1.0, 2.0]);
    }

    #[test]
    fn soft_update_is_polyak() {
        let mut t = ParamStore::<f64>::new();
        t.push("w", Tensor::from_vec(vec![0.0, 4.0], &[2]).unwrap());
        let mut s = ParamStore::<f64>::new();
        s.push("w", Tensor::from_vec(vec![1.0, 0.0], &[2]).unwrap());
        t.soft_update_from(&s, 0.25);
        assert_eq!(t.get(0).value.data(), &[0.25, 3.0]);
    }
}
