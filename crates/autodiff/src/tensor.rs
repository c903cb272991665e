//! [`Tensor`]: an owned, contiguous, row-major array of rank 0–4.

use crate::error::{Error, Result};
use crate::float::Float;
use crate::shape::{MAX_RANK, Shape};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal, Uniform};

/// An owned, contiguous, row-major tensor of rank 0 to 4.
#[derive(Clone, PartialEq, Debug, Default)]
pub struct Tensor<T: Float> {
    data: Vec<T>,
    shape: Shape,
}

impl<T: Float> Tensor<T> {
    /// A tensor from data and dimensions; fails if they disagree.
    pub fn from_vec(data: Vec<T>, dims: &[usize]) -> Result<Self> {
        if dims.len() > MAX_RANK {
            return Err(Error::Rank(dims.to_vec()));
        }
        let shape = Shape::new(dims);
        if data.len() != shape.numel() {
            return Err(Error::DataShape {
                len: data.len(),
                shape: dims.to_vec(),
                numel: shape.numel(),
            });
        }
        Ok(Tensor { data, shape })
    }

    /// A tensor from data and a shape; panics if they disagree (for internal use with known sizes).
    #[track_caller]
    pub fn from_shape_vec(shape: Shape, data: Vec<T>) -> Self {
        assert_eq!(
            data.len(),
            shape.numel(),
            "data of length {} does not fit shape {shape}",
            data.len()
        );
        Tensor { data, shape }
    }

    /// A tensor copied from a slice.
    pub fn from_slice(data: &[T], dims: &[usize]) -> Result<Self> {
        Self::from_vec(data.to_vec(), dims)
    }

    /// A rank-0 tensor.
    pub fn scalar(v: T) -> Self {
        Tensor {
            data: vec![v],
            shape: Shape::scalar(),
        }
    }

    /// All zeros.
    #[track_caller]
    pub fn zeros(dims: &[usize]) -> Self {
        Self::full(dims, T::ZERO)
    }

    /// All ones.
    #[track_caller]
    pub fn ones(dims: &[usize]) -> Self {
        Self::full(dims, T::ONE)
    }

    /// Every element `v`.
    #[track_caller]
    pub fn full(dims: &[usize], v: T) -> Self {
        let shape = Shape::new(dims);
        Tensor {
            data: vec![v; shape.numel()],
            shape,
        }
    }

    /// Independent standard-normal entries.
    #[track_caller]
    pub fn randn<R: Rng + ?Sized>(dims: &[usize], rng: &mut R) -> Self {
        let shape = Shape::new(dims);
        let data = (0..shape.numel())
            .map(|_| {
                let z: f64 = StandardNormal.sample(rng);
                T::from_f64(z)
            })
            .collect();
        Tensor { data, shape }
    }

    /// Independent entries uniform in `[low, high)`.
    #[track_caller]
    pub fn uniform<R: Rng + ?Sized>(dims: &[usize], low: f64, high: f64, rng: &mut R) -> Self {
        let shape = Shape::new(dims);
        let dist = Uniform::new(low, high).expect("uniform bounds must satisfy low < high");
        let data = (0..shape.numel())
            .map(|_| T::from_f64(dist.sample(rng)))
            .collect();
        Tensor { data, shape }
    }

    /// The shape.
    pub fn shape(&self) -> Shape {
        self.shape
    }

    /// The dimensions.
    pub fn dims(&self) -> &[usize] {
        self.shape.dims()
    }

    /// Number of elements.
    pub fn numel(&self) -> usize {
        self.data.len()
    }

    /// The elements in row-major order.
    pub fn data(&self) -> &[T] {
        &self.data
    }

    /// The elements in row-major order, mutable.
    pub fn data_mut(&mut self) -> &mut [T] {
        &mut self.data
    }

    /// The elements, consuming the tensor.
    pub fn into_vec(self) -> Vec<T> {
        self.data
    }

    /// The single element of a one-element tensor.
    #[track_caller]
    pub fn item(&self) -> T {
        assert_eq!(
            self.data.len(),
            1,
            "item() on a tensor of shape {}",
            self.shape
        );
        self.data[0]
    }

    /// The same data with other dimensions of equal element count.
    pub fn reshape(mut self, dims: &[usize]) -> Result<Self> {
        if dims.len() > MAX_RANK {
            return Err(Error::Rank(dims.to_vec()));
        }
        let shape = Shape::new(dims);
        if shape.numel() != self.data.len() {
            return Err(Error::DataShape {
                len: self.data.len(),
                shape: dims.to_vec(),
                numel: shape.numel(),
            });
        }
        self.shape = shape;
        Ok(self)
    }

    /// Row `i` of the tensor seen as rows of its last dimension.
    #[track_caller]
    pub fn row(&self, i: usize) -> &[T] {
        let (_, cols) = self.shape.as_rows();
        &self.data[i * cols..(i + 1) * cols]
    }

    /// Element-wise conversion to another float type.
    pub fn cast<U: Float>(&self) -> Tensor<U> {
        Tensor {
            data: self.data.iter().map(|v| U::from_f64(v.to_f64())).collect(),
            shape: self.shape,
        }
    }

    /// Fills every element with `v`.
    pub fn fill(&mut self, v: T) {
        self.data.iter_mut().for_each(|x| *x = v);
    }

    /// `self += scale · other`, element-wise (shapes must match).
    #[track_caller]
    pub fn add_scaled(&mut self, other: &Tensor<T>, scale: T) {
        assert_eq!(
            self.shape, other.shape,
            "add_scaled: shapes {} and {}",
            self.shape, other.shape
        );
        for (a, &b) in self.data.iter_mut().zip(&other.data) {
            *a += scale * b;
        }
    }

    /// Σ xᵢ² (accumulated in f64).
    pub fn sum_squares(&self) -> f64 {
        self.data.iter().map(|v| v.to_f64() * v.to_f64()).sum()
    }

    /// True if every element is finite.
    pub fn all_finite(&self) -> bool {
        self.data.iter().all(|v| v.is_finite())
    }

    /// The largest |aᵢ − bᵢ| (∞ for different shapes).
    pub fn max_abs_diff(&self, other: &Tensor<T>) -> f64 {
        if self.shape != other.shape {
            return f64::INFINITY;
        }
        self.data
            .iter()
            .zip(&other.data)
            .map(|(a, b)| (a.to_f64() - b.to_f64()).abs())
            .fold(0.0, f64::max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn construction_checks_shape() {
        assert!(Tensor::<f32>::from_vec(vec![1.0; 6], &[2, 3]).is_ok());
        let e = Tensor::<f32>::from_vec(vec![1.0; 5], &[2, 3]).unwrap_err();
        assert!(e.to_string().contains("length 5"), "{e}");
        assert!(matches!(
            Tensor::<f32>::from_vec(vec![1.0], &[1, 1, 1, 1, 1]),
            Err(Error::Rank(_))
        ));
    }

    #[test]
    fn reshape_and_rows() {
        let t = Tensor::<f64>::from_vec((0..6).map(f64::from).collect(), &[2, 3]).unwrap();
        assert_eq!(t.row(1), &[3.0, 4.0, 5.0]);
        let r = t.clone().reshape(&[3, 2]).unwrap();
        assert_eq!(r.row(2), &[4.0, 5.0]);
        assert!(t.reshape(&[4]).is_err());
    }
}
