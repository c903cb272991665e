//! Optimisers with PyTorch's exact update rules: [`Adam`] (`torch.optim.Adam`, optionally AdamW's
//! decoupled decay) and [`Sgd`] (`torch.optim.SGD`), plus `torch.nn.utils.clip_grad_norm_` /
//! `clip_grad_value_`. Each `step` is one fused, allocation-free loop per parameter tensor.

mod adam;
mod clip;
mod sgd;
mod simd;

pub use adam::{Adam, AdamConfig};
pub use clip::{clip_grad_norm, clip_grad_norm_stores, clip_grad_value};
pub use sgd::{Sgd, SgdConfig};

use crate::error::{Error, Result};
use crate::float::Float;
use crate::nn::params::ParamStore;
use crate::tensor::Tensor;
use std::collections::HashMap;

/// The name of the step-count entry in [`Adam::state`] and [`Sgd::state`].
pub const STEP_KEY: &str = "step";
/// The prefix of Adam's first-moment entries in [`Adam::state`] (`exp_avg.<param name>`).
pub const EXP_AVG_PREFIX: &str = "exp_avg.";
/// The prefix of Adam's second-moment entries in [`Adam::state`] (`exp_avg_sq.<param name>`).
pub const EXP_AVG_SQ_PREFIX: &str = "exp_avg_sq.";
/// The prefix of SGD's momentum entries in [`Sgd::state`] (`momentum_buffer.<param name>`).
pub const MOMENTUM_PREFIX: &str = "momentum_buffer.";
/// The ε added to the total norm in `clip_grad_norm_`.
pub const CLIP_NORM_EPS: f64 = 1e-6;

fn check_non_negative(what: &str, v: f64) -> Result<()> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(Error::InvalidConfig(format!(
            "{what} = {v} must be finite and >= 0"
        )))
    }
}

/// Checks that `store` has the layout (names, shapes) recorded by an optimiser.
fn check_layout<T: Float>(
    opt: &str,
    names: &[String],
    moments: &[Tensor<T>],
    store: &ParamStore<T>,
) -> Result<()> {
    if store.len() != names.len() {
        return Err(Error::OptimState(format!(
            "{opt} holds state for {} parameters, the store has {}",
            names.len(),
            store.len()
        )));
    }
    for ((p, name), m) in store.iter().zip(names).zip(moments) {
        if p.name() != name {
            return Err(Error::OptimState(format!(
                "{opt}: parameter `{}` where the state has `{name}`",
                p.name()
            )));
        }
        if p.value.shape() != m.shape() || p.grad.shape() != m.shape() {
            return Err(Error::OptimState(format!(
                "{opt}: `{name}` has value {} and grad {}, the state {}",
                p.value.shape(),
                p.grad.shape(),
                m.shape()
            )));
        }
    }
    Ok(())
}

/// Reads the step count from an optimiser state list.
fn read_step<T: Float>(opt: &str, entries: &HashMap<&str, &Tensor<T>>) -> Result<u64> {
    let t = entries
        .get(STEP_KEY)
        .ok_or_else(|| Error::OptimState(format!("{opt} state has no `{STEP_KEY}`")))?;
    let s = if t.numel() == 1 {
        t.data()[0].to_f64()
    } else {
        f64::NAN
    };
    if !(s.is_finite() && s >= 0.0 && s.fract() == 0.0 && s <= u64::MAX as f64) {
        return Err(Error::OptimState(format!(
            "{opt} `{STEP_KEY}` must be one non-negative integer, got shape {} value {s}",
            t.shape()
        )));
    }
    Ok(s as u64)
}

/// Looks up `<prefix><name>` and checks its shape against `like`.
fn read_moment<'a, T: Float>(
    opt: &str,
    entries: &HashMap<&str, &'a Tensor<T>>,
    prefix: &str,
    name: &str,
    like: &Tensor<T>,
) -> Result<&'a Tensor<T>> {
    let key = format!("{prefix}{name}");
    let t = entries
        .get(key.as_str())
        .ok_or_else(|| Error::OptimState(format!("{opt} state has no `{key}`")))?;
    if t.shape() != like.shape() {
        return Err(Error::OptimState(format!(
            "{opt} `{key}` has shape {}, expected {}",
            t.shape(),
            like.shape()
        )));
    }
    Ok(t)
}

/// Parameter stores and gradients shared by the optimisers' tests.
#[cfg(test)]
mod test_util {
    use super::*;

    pub(super) fn store(values: &[f64]) -> ParamStore<f64> {
        let mut s = ParamStore::new();
        s.push("w", Tensor::from_slice(values, &[values.len()]).unwrap());
        s
    }

    pub(super) fn set_grad(s: &mut ParamStore<f64>, g: &[f64]) {
        s.get_mut(0).grad.data_mut().copy_from_slice(g);
    }

    pub(super) fn assert_close(a: &[f64], b: &[f64], tol: f64) {
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() <= tol, "{a:?} vs {b:?}");
        }
    }

    pub(super) const GRADS: [[f64; 2]; 3] = [[0.5, -1.0], [0.1, 0.2], [-0.3, 0.0]];
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn config_validation_and_serde() {
        assert!(AdamConfig::default().validate().is_ok());
        let bad = AdamConfig {
            beta2: 1.0,
            ..AdamConfig::default()
        };
        assert!(matches!(bad.validate(), Err(Error::InvalidConfig(_))));
        let c: AdamConfig = serde_json::from_str(r#"{"lr": 0.0003}"#).unwrap();
        assert_eq!(c, AdamConfig::with_lr(3e-4));
        assert!(serde_json::from_str::<AdamConfig>(r#"{"learning_rate": 1}"#).is_err());
        let sgd = SgdConfig {
            nesterov: true,
            ..SgdConfig::default()
        };
        assert!(matches!(sgd.validate(), Err(Error::InvalidConfig(_))));
    }
}
