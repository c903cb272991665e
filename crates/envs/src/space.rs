//! `BoxSpace`: a product of closed intervals `[low_i, high_i]` in `f32`, as Gymnasium's `spaces.Box`.

use rand::{Rng, RngExt};
use rand_distr::{Distribution, Exp1, StandardNormal};

use crate::EnvError;

/// A box `∏ᵢ [low_i, high_i] ⊂ ℝⁿ` of `f32` vectors, Gymnasium's `spaces.Box`.
///
/// Bounds may be infinite (`±f32::INFINITY`) for unbounded dimensions but never NaN, and
/// `low_i ≤ high_i` always holds (checked by the constructors).
#[derive(Debug, Clone, PartialEq)]
pub struct BoxSpace {
    low: Vec<f32>,
    high: Vec<f32>,
}

impl BoxSpace {
    /// A box with per-dimension bounds. Fails if the lengths differ, a bound is NaN or `low > high`.
    pub fn new(low: Vec<f32>, high: Vec<f32>) -> Result<Self, EnvError> {
        if low.len() != high.len() {
            return Err(EnvError::DimensionMismatch {
                what: "BoxSpace high bounds",
                expected: low.len(),
                got: high.len(),
            });
        }
        for (index, (&l, &h)) in low.iter().zip(&high).enumerate() {
            if l.is_nan() || h.is_nan() || l > h || l == f32::INFINITY || h == f32::NEG_INFINITY {
                return Err(EnvError::InvalidBounds {
                    index,
                    low: l,
                    high: h,
                });
            }
        }
        Ok(Self { low, high })
    }

    /// A box of dimension `dim` with the same bounds `[low, high]` on every dimension.
    pub fn uniform(dim: usize, low: f32, high: f32) -> Result<Self, EnvError> {
        Self::new(vec![low; dim], vec![high; dim])
    }

    /// The symmetric box `[-high_i, high_i]`.
    pub fn symmetric(high: Vec<f32>) -> Result<Self, EnvError> {
        Self::new(high.iter().map(|&h| -h).collect(), high)
    }

    /// Number of dimensions `n`.
    pub fn dim(&self) -> usize {
        self.low.len()
    }

    /// Lower bounds, length [`dim`](Self::dim).
    pub fn low(&self) -> &[f32] {
        &self.low
    }

    /// Upper bounds, length [`dim`](Self::dim).
    pub fn high(&self) -> &[f32] {
        &self.high
    }

    /// Whether every bound is finite.
    pub fn is_bounded(&self) -> bool {
        self.first_unbounded().is_none()
    }

    /// Fails with [`EnvError::UnboundedSpace`] naming the first dimension with an infinite bound.
    pub fn check_bounded(&self) -> Result<(), EnvError> {
        match self.first_unbounded() {
            None => Ok(()),
            Some(index) => Err(EnvError::UnboundedSpace {
                index,
                low: self.low[index],
                high: self.high[index],
            }),
        }
    }

    fn first_unbounded(&self) -> Option<usize> {
        (0..self.dim()).find(|&i| !self.low[i].is_finite() || !self.high[i].is_finite())
    }

    /// Whether `x` has the right length and lies inside the box (NaN lies nowhere).
    pub fn contains(&self, x: &[f32]) -> bool {
        x.len() == self.dim()
            && x.iter()
                .zip(self.low.iter().zip(&self.high))
                .all(|(&v, (&l, &h))| l <= v && v <= h)
    }

    /// Clips `x` into the box, component by component. Fails if the length is wrong.
    pub fn clip(&self, x: &mut [f32]) -> Result<(), EnvError> {
        self.check_len(x.len(), "clipped vector")?;
        for (v, (&l, &h)) in x.iter_mut().zip(self.low.iter().zip(&self.high)) {
            *v = v.clamp(l, h);
        }
        Ok(())
    }

    /// Checks that `action` is a valid input to `step` for this action space: the right length
    /// ([`EnvError::ActionLength`]) and finite ([`EnvError::NonFiniteAction`]).
    /// Values outside the bounds are allowed; the environment clips them.
    pub fn check_action(&self, action: &[f32]) -> Result<(), EnvError> {
        if action.len() != self.dim() {
            return Err(EnvError::ActionLength {
                expected: self.dim(),
                got: action.len(),
            });
        }
        match action.iter().position(|v| !v.is_finite()) {
            None => Ok(()),
            Some(index) => Err(EnvError::NonFiniteAction {
                index,
                value: action[index],
            }),
        }
    }

    /// Checks that an observation buffer has this space's dimension ([`EnvError::ObservationLength`]).
    pub fn check_observation_buffer(&self, obs: &[f32]) -> Result<(), EnvError> {
        if obs.len() == self.dim() {
            Ok(())
        } else {
            Err(EnvError::ObservationLength {
                expected: self.dim(),
                got: obs.len(),
            })
        }
    }

    fn check_len(&self, got: usize, what: &'static str) -> Result<(), EnvError> {
        if got == self.dim() {
            Ok(())
        } else {
            Err(EnvError::DimensionMismatch {
                what,
                expected: self.dim(),
                got,
            })
        }
    }

    /// Draws a random element into `out`, as Gymnasium's `Box.sample`: uniform on bounded
    /// dimensions, `N(0, 1)` on dimensions unbounded on both sides, `low + Exp(1)` / `high − Exp(1)`
    /// on dimensions bounded on one side only. Fails if `out` has the wrong length.
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R, out: &mut [f32]) -> Result<(), EnvError> {
        self.check_len(out.len(), "sample buffer")?;
        for (v, (&l, &h)) in out.iter_mut().zip(self.low.iter().zip(&self.high)) {
            *v = match (l.is_finite(), h.is_finite()) {
                (true, true) => {
                    let u: f64 = rng.random();
                    // Sampled in f64 so `u < 1` maps inside [l, h] even for wide boxes.
                    ((f64::from(l) + (f64::from(h) - f64::from(l)) * u) as f32).clamp(l, h)
                }
                (false, false) => {
                    let z: f64 = StandardNormal.sample(rng);
                    z as f32
                }
                (true, false) => {
                    let e: f64 = Exp1.sample(rng);
                    l + e as f32
                }
                (false, true) => {
                    let e: f64 = Exp1.sample(rng);
                    h - e as f32
                }
            };
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn constructors_validate_bounds() {
        assert!(BoxSpace::new(vec![0.0], vec![1.0]).is_ok());
        assert!(matches!(
            BoxSpace::new(vec![0.0, 0.0], vec![1.0]),
            Err(EnvError::DimensionMismatch {
                expected: 2,
                got: 1,
                ..
            })
        ));
        assert!(matches!(
            BoxSpace::new(vec![0.0, 2.0], vec![1.0, 1.0]),
            Err(EnvError::InvalidBounds { index: 1, .. })
        ));
        assert!(matches!(
            BoxSpace::new(vec![f32::NAN], vec![1.0]),
            Err(EnvError::InvalidBounds { index: 0, .. })
        ));
        assert!(BoxSpace::new(vec![f32::INFINITY], vec![f32::INFINITY]).is_err());
        let s = BoxSpace::symmetric(vec![1.0, 8.0]).unwrap();
        assert_eq!(s.low(), &[-1.0, -8.0]);
        assert_eq!(s.high(), &[1.0, 8.0]);
        assert_eq!(s.dim(), 2);
    }

    #[test]
    fn contains_and_clip() {
        let s = BoxSpace::uniform(2, -1.0, 1.0).unwrap();
        assert!(s.contains(&[0.0, 1.0]));
        assert!(!s.contains(&[0.0, 1.5]));
        assert!(!s.contains(&[0.0]));
        assert!(!s.contains(&[f32::NAN, 0.0]));
        let mut x = [3.0, -7.0];
        s.clip(&mut x).unwrap();
        assert_eq!(x, [1.0, -1.0]);
        assert!(s.clip(&mut [0.0; 3]).is_err());
    }

    #[test]
    fn check_action_rejects_bad_input() {
        let s = BoxSpace::uniform(2, -1.0, 1.0).unwrap();
        assert_eq!(s.check_action(&[5.0, -5.0]), Ok(()));
        assert_eq!(
            s.check_action(&[0.0]),
            Err(EnvError::ActionLength {
                expected: 2,
                got: 1
            })
        );
        assert!(matches!(
            s.check_action(&[0.0, f32::NAN]),
            Err(EnvError::NonFiniteAction { index: 1, .. })
        ));
        assert!(matches!(
            s.check_action(&[f32::INFINITY, 0.0]),
            Err(EnvError::NonFiniteAction { index: 0, .. })
        ));
        assert!(s.check_observation_buffer(&[0.0; 3]).is_err());
    }

    #[test]
    fn boundedness() {
        let s = BoxSpace::new(vec![0.0, f32::NEG_INFINITY], vec![1.0, 0.0]).unwrap();
        assert!(!s.is_bounded());
        assert!(matches!(
            s.check_bounded(),
            Err(EnvError::UnboundedSpace { index: 1, .. })
        ));
        assert!(BoxSpace::uniform(3, -2.0, 2.0).unwrap().is_bounded());
    }

    #[test]
    fn samples_lie_in_the_box_and_are_seeded() {
        let s = BoxSpace::new(
            vec![-2.0, 0.0, f32::NEG_INFINITY, f32::NEG_INFINITY],
            vec![2.0, 0.0, f32::INFINITY, 5.0],
        )
        .unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut x = [0.0; 4];
        let mut sum0 = 0.0;
        for _ in 0..2000 {
            s.sample(&mut rng, &mut x).unwrap();
            assert!(s.contains(&x), "{x:?}");
            assert_eq!(x[1], 0.0);
            sum0 += f64::from(x[0]);
        }
        // The uniform dimension has mean 0 and sd 2/√3: 2000 samples put the mean within ±0.15.
        assert!((sum0 / 2000.0).abs() < 0.15);
        let mut a = [0.0; 4];
        let mut b = [0.0; 4];
        s.sample(&mut ChaCha8Rng::seed_from_u64(1), &mut a).unwrap();
        s.sample(&mut ChaCha8Rng::seed_from_u64(1), &mut b).unwrap();
        assert_eq!(a, b);
        assert!(s.sample(&mut rng, &mut [0.0; 2]).is_err());
    }
}
