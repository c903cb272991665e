//! Tensor shapes: row-major, rank 0 to 4, with NumPy-style broadcasting.

use std::fmt;

/// The largest rank a tensor may have.
pub const MAX_RANK: usize = 4;

/// The dimensions of a row-major tensor, rank 0 (a scalar) to [`MAX_RANK`].
#[derive(Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Shape {
    dims: [usize; MAX_RANK],
    rank: u8,
}

impl Shape {
    /// The shape with the given dimensions. Panics if the rank exceeds [`MAX_RANK`].
    #[track_caller]
    pub fn new(dims: &[usize]) -> Shape {
        assert!(
            dims.len() <= MAX_RANK,
            "shape {dims:?} has rank {} > {MAX_RANK}",
            dims.len()
        );
        let mut d = [1; MAX_RANK];
        d[..dims.len()].copy_from_slice(dims);
        Shape {
            dims: d,
            rank: dims.len() as u8,
        }
    }

    /// The rank-0 shape of a scalar.
    pub fn scalar() -> Shape {
        Shape::new(&[])
    }

    /// The dimensions.
    pub fn dims(&self) -> &[usize] {
        &self.dims[..self.rank as usize]
    }

    /// The number of dimensions.
    pub fn rank(&self) -> usize {
        self.rank as usize
    }

    /// The number of elements (1 for a scalar).
    pub fn numel(&self) -> usize {
        self.dims().iter().product()
    }

    /// Dimension `axis` (panics when out of range).
    #[track_caller]
    pub fn dim(&self, axis: usize) -> usize {
        assert!(
            axis < self.rank(),
            "axis {axis} out of range for shape {self}"
        );
        self.dims[axis]
    }

    /// The last dimension (1 for a scalar).
    pub fn last(&self) -> usize {
        if self.rank == 0 {
            1
        } else {
            self.dims[self.rank as usize - 1]
        }
    }

    /// The shape seen as a matrix: (product of all but the last dimension, last dimension).
    pub fn as_rows(&self) -> (usize, usize) {
        let last = self.last();
        (self.numel().checked_div(last).unwrap_or(0), last)
    }

    /// This shape with the last dimension replaced.
    pub fn with_last(&self, last: usize) -> Shape {
        let mut s = *self;
        if s.rank == 0 {
            return Shape::new(&[last]);
        }
        s.dims[s.rank as usize - 1] = last;
        s
    }

    /// This shape with `axis` removed (`keepdim = false`) or set to 1 (`keepdim = true`).
    #[track_caller]
    pub fn reduce(&self, axis: usize, keepdim: bool) -> Shape {
        assert!(
            axis < self.rank(),
            "axis {axis} out of range for shape {self}"
        );
        if keepdim {
            let mut s = *self;
            s.dims[axis] = 1;
            s
        } else {
            let mut v = [0usize; MAX_RANK];
            let mut n = 0;
            for (i, &d) in self.dims().iter().enumerate() {
                if i != axis {
                    v[n] = d;
                    n += 1;
                }
            }
            Shape::new(&v[..n])
        }
    }

    /// Splits the shape around `axis` into (outer, axis length, inner) element counts.
    #[track_caller]
    pub fn around(&self, axis: usize) -> (usize, usize, usize) {
        let dims = self.dims();
        assert!(
            axis < dims.len(),
            "axis {axis} out of range for shape {self}"
        );
        let outer = dims[..axis].iter().product();
        let inner = dims[axis + 1..].iter().product();
        (outer, dims[axis], inner)
    }

    /// The dimensions right-aligned into [`MAX_RANK`] slots, leading slots 1.
    pub fn padded(&self) -> [usize; MAX_RANK] {
        let mut out = [1; MAX_RANK];
        let r = self.rank();
        out[MAX_RANK - r..].copy_from_slice(self.dims());
        out
    }

    /// Row-major strides of [`Shape::padded`], with 0 for dimensions of size 1 (for broadcasting).
    pub fn broadcast_strides(&self) -> [usize; MAX_RANK] {
        let p = self.padded();
        let mut strides = [0; MAX_RANK];
        let mut acc = 1;
        for i in (0..MAX_RANK).rev() {
            strides[i] = if p[i] == 1 { 0 } else { acc };
            acc *= p[i];
        }
        strides
    }

    /// The NumPy broadcast of two shapes, or `None` if they are incompatible.
    pub fn broadcast(a: Shape, b: Shape) -> Option<Shape> {
        let rank = a.rank().max(b.rank());
        let (pa, pb) = (a.padded(), b.padded());
        let mut out = [1; MAX_RANK];
        for i in 0..MAX_RANK {
            out[i] = match (pa[i], pb[i]) {
                (x, y) if x == y => x,
                (1, y) => y,
                (x, 1) => x,
                _ => return None,
            };
        }
        Some(Shape::new(&out[MAX_RANK - rank..]))
    }
}

impl fmt::Debug for Shape {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:?}", self.dims())
    }
}

impl fmt::Display for Shape {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{:?}", self.dims())
    }
}

impl From<&[usize]> for Shape {
    fn from(d: &[usize]) -> Shape {
        Shape::new(d)
    }
}

impl<const N: usize> From<[usize; N]> for Shape {
    fn from(d: [usize; N]) -> Shape {
        Shape::new(&d)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn broadcast_rules() {
        let s = |d: &[usize]| Shape::new(d);
        assert_eq!(Shape::broadcast(s(&[4, 3]), s(&[3])), Some(s(&[4, 3])));
        assert_eq!(Shape::broadcast(s(&[4, 1]), s(&[1, 3])), Some(s(&[4, 3])));
        assert_eq!(Shape::broadcast(s(&[]), s(&[2, 5])), Some(s(&[2, 5])));
        assert_eq!(
            Shape::broadcast(s(&[2, 4, 3]), s(&[4, 1])),
            Some(s(&[2, 4, 3]))
        );
        assert_eq!(Shape::broadcast(s(&[4, 3]), s(&[4])), None);
    }

    #[test]
    fn reduce_and_around() {
        let s = Shape::new(&[2, 3, 4]);
        assert_eq!(s.reduce(1, false), Shape::new(&[2, 4]));
        assert_eq!(s.reduce(1, true), Shape::new(&[2, 1, 4]));
        assert_eq!(s.around(1), (2, 3, 4));
        assert_eq!(s.as_rows(), (6, 4));
        assert_eq!(s.broadcast_strides(), [0, 12, 4, 1]);
        assert_eq!(Shape::new(&[3, 1]).broadcast_strides(), [0, 0, 1, 0]);
    }
}
