//! Gradient clipping: `torch.nn.utils.clip_grad_norm_` and `clip_grad_value_`.

use super::CLIP_NORM_EPS;
use crate::float::Float;
use crate::nn::params::ParamStore;

/// `torch.nn.utils.clip_grad_norm_(params, max_norm)` (2-norm, `error_if_nonfinite=False`):
/// `total = √Σ g²` over every gradient, `coef = max_norm / (total + 1e-6)`, and every gradient is
/// scaled by `coef` when `coef < 1` (NaN propagates, as with `clamp`). Returns the total norm
/// before clipping, accumulated in f64.
pub fn clip_grad_norm<T: Float>(store: &mut ParamStore<T>, max_norm: f64) -> f64 {
    clip_grad_norm_stores(&mut [store], max_norm)
}

/// [`clip_grad_norm`] over the gradients of several stores together (one total norm), as when
/// one `clip_grad_norm_` call covers several modules.
pub fn clip_grad_norm_stores<T: Float>(stores: &mut [&mut ParamStore<T>], max_norm: f64) -> f64 {
    let total = stores
        .iter()
        .flat_map(|s| s.iter())
        .map(|p| p.grad.sum_squares())
        .sum::<f64>()
        .sqrt();
    let coef = max_norm / (total + CLIP_NORM_EPS);
    // `torch.clamp(coef, max=1.0)`: scale unless coef ≥ 1 (a NaN coefficient is applied).
    if coef < 1.0 || coef.is_nan() {
        let c = T::from_f64(coef);
        for s in stores.iter_mut() {
            for p in s.iter_mut() {
                p.grad.data_mut().iter_mut().for_each(|g| *g *= c);
            }
        }
    }
    total
}

/// `torch.nn.utils.clip_grad_value_(params, clip_value)`: clamps every gradient entry to
/// `[−clip_value, clip_value]` (NaN stays NaN).
pub fn clip_grad_value<T: Float>(store: &mut ParamStore<T>, clip_value: f64) {
    let hi = T::from_f64(clip_value);
    let lo = -hi;
    for p in store.iter_mut() {
        for g in p.grad.data_mut() {
            if *g > hi {
                *g = hi;
            } else if *g < lo {
                *g = lo;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::{assert_close, set_grad, store};
    use super::*;
    use crate::tensor::Tensor;

    #[test]
    fn clip_grad_norm_hand_computed() {
        // Gradients [3, 4] and [12]: total = √(9 + 16 + 144) = 13.
        let mut s = store(&[0.0, 0.0]);
        s.push("b", Tensor::zeros(&[1]));
        set_grad(&mut s, &[3.0, 4.0]);
        s.get_mut(1).grad.data_mut()[0] = 12.0;
        let total = clip_grad_norm(&mut s, 1.0);
        assert_eq!(total, 13.0);
        let coef = 1.0 / (13.0 + 1e-6);
        assert_close(s.get(0).grad.data(), &[3.0 * coef, 4.0 * coef], 1e-15);
        assert_close(s.get(1).grad.data(), &[12.0 * coef], 1e-15);
        // Below the threshold nothing changes (coef = 20 / 13.000001 > 1).
        set_grad(&mut s, &[3.0, 4.0]);
        s.get_mut(1).grad.data_mut()[0] = 12.0;
        assert_eq!(clip_grad_norm(&mut s, 20.0), 13.0);
        assert_eq!(s.get(0).grad.data(), &[3.0, 4.0]);
        // Exactly at the norm, coef = 13 / 13.000001 < 1 scales slightly, as in torch.
        clip_grad_norm(&mut s, 13.0);
        assert_close(s.get(1).grad.data(), &[12.0 * 13.0 / (13.0 + 1e-6)], 1e-15);
        // Several stores share one norm.
        let mut a = store(&[0.0]);
        let mut b = store(&[0.0]);
        set_grad(&mut a, &[6.0]);
        set_grad(&mut b, &[8.0]);
        assert_eq!(clip_grad_norm_stores(&mut [&mut a, &mut b], 5.0), 10.0);
        assert_close(a.get(0).grad.data(), &[6.0 * 5.0 / (10.0 + 1e-6)], 1e-15);
    }

    #[test]
    fn clip_grad_value_clamps() {
        let mut s = store(&[0.0; 4]);
        set_grad(&mut s, &[-3.0, 0.5, 2.0, f64::NAN]);
        clip_grad_value(&mut s, 1.0);
        let g = s.get(0).grad.data();
        assert_eq!(&g[..3], &[-1.0, 0.5, 1.0]);
        assert!(g[3].is_nan());
    }
}
