//! [`Sgd`]: `torch.optim.SGD`.

use super::{MOMENTUM_PREFIX, STEP_KEY, check_layout, check_non_negative, read_moment, read_step};
use crate::error::{Error, Result};
use crate::float::Float;
use crate::nn::params::ParamStore;
use crate::tensor::Tensor;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// Hyper-parameters of [`Sgd`]; the defaults are `torch.optim.SGD`'s.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SgdConfig {
    /// Learning rate η.
    pub lr: f64,
    /// Momentum μ (0 for plain SGD).
    pub momentum: f64,
    /// Dampening of the momentum buffer's gradient term.
    pub dampening: f64,
    /// L2 weight decay λ added to the gradient.
    pub weight_decay: f64,
    /// Nesterov momentum (needs μ > 0 and no dampening).
    pub nesterov: bool,
}

impl Default for SgdConfig {
    /// `torch.optim.SGD` defaults: lr 1e-3, no momentum, dampening or decay.
    fn default() -> Self {
        SgdConfig {
            lr: 1e-3,
            momentum: 0.0,
            dampening: 0.0,
            weight_decay: 0.0,
            nesterov: false,
        }
    }
}

impl SgdConfig {
    /// Checks the ranges `torch.optim.SGD` enforces.
    pub fn validate(&self) -> Result<()> {
        check_non_negative("SGD lr", self.lr)?;
        check_non_negative("SGD momentum", self.momentum)?;
        check_non_negative("SGD weight_decay", self.weight_decay)?;
        if !self.dampening.is_finite() {
            return Err(Error::InvalidConfig(format!(
                "SGD dampening = {} must be finite",
                self.dampening
            )));
        }
        if self.nesterov && (self.momentum <= 0.0 || self.dampening != 0.0) {
            return Err(Error::InvalidConfig(
                "Nesterov momentum requires a momentum and zero dampening".to_string(),
            ));
        }
        Ok(())
    }
}

/// Stochastic gradient descent exactly as `torch.optim.SGD` (single-tensor path): optional L2
/// decay, momentum (the buffer starts as the first gradient), dampening and Nesterov.
#[derive(Clone, Debug)]
pub struct Sgd<T: Float> {
    config: SgdConfig,
    step: u64,
    names: Vec<String>,
    /// One buffer per parameter (kept even without momentum, to check the layout).
    momentum_buffer: Vec<Tensor<T>>,
}

impl<T: Float> Sgd<T> {
    /// An optimiser for every parameter of `store`.
    ///
    /// # Panics
    /// If `config` is out of range ([`SgdConfig::validate`]).
    #[track_caller]
    pub fn new(store: &ParamStore<T>, config: SgdConfig) -> Self {
        if let Err(e) = config.validate() {
            panic!("{e}");
        }
        Sgd {
            config,
            step: 0,
            names: store.iter().map(|p| p.name().to_string()).collect(),
            momentum_buffer: store
                .iter()
                .map(|p| Tensor::zeros(p.value.dims()))
                .collect(),
        }
    }

    /// The hyper-parameters (with the current learning rate).
    pub fn config(&self) -> &SgdConfig {
        &self.config
    }

    /// Sets the learning rate.
    ///
    /// # Panics
    /// If `lr` is negative or not finite.
    #[track_caller]
    pub fn set_lr(&mut self, lr: f64) {
        assert!(
            lr.is_finite() && lr >= 0.0,
            "SGD lr {lr} must be finite and >= 0"
        );
        self.config.lr = lr;
    }

    /// Number of steps taken.
    pub fn step_count(&self) -> u64 {
        self.step
    }

    /// One update of every parameter of `store` from its `.grad`; allocation-free.
    ///
    /// Returns [`Error::OptimState`] (and changes nothing) on a layout mismatch.
    pub fn step(&mut self, store: &mut ParamStore<T>) -> Result<()> {
        check_layout("SGD", &self.names, &self.momentum_buffer, store)?;
        let c = self.config;
        let first = self.step == 0;
        self.step += 1;
        let neg_lr = T::from_f64(-c.lr);
        let wd = T::from_f64(c.weight_decay);
        let has_wd = c.weight_decay != 0.0;
        let mu = T::from_f64(c.momentum);
        let one_minus_damp = T::from_f64(1.0 - c.dampening);
        let has_momentum = c.momentum != 0.0;
        for (p, buf) in store.iter_mut().zip(self.momentum_buffer.iter_mut()) {
            let (pv, g) = (p.value.data_mut(), p.grad.data());
            let n = pv.len();
            let (g, b) = (&g[..n], &mut buf.data_mut()[..n]);
            for i in 0..n {
                let mut gi = g[i];
                if has_wd {
                    gi += wd * pv[i];
                }
                if has_momentum {
                    // torch: the buffer is `clone(grad)` on the first step.
                    let bi = if first {
                        gi
                    } else {
                        b[i] * mu + one_minus_damp * gi
                    };
                    b[i] = bi;
                    gi = if c.nesterov { gi + mu * bi } else { bi };
                }
                pv[i] += neg_lr * gi;
            }
        }
        Ok(())
    }

    /// The optimiser state: `step` and, with momentum, `momentum_buffer.<param>`.
    pub fn state(&self) -> Vec<(String, Tensor<T>)> {
        let mut out = vec![(
            STEP_KEY.to_string(),
            Tensor::scalar(T::from_f64(self.step as f64)),
        )];
        if self.config.momentum != 0.0 {
            for (name, b) in self.names.iter().zip(&self.momentum_buffer) {
                out.push((format!("{MOMENTUM_PREFIX}{name}"), b.clone()));
            }
        }
        out
    }

    /// Restores a state written by [`Sgd::state`]; fails with [`Error::OptimState`] (changing
    /// nothing) if an entry is missing or has the wrong shape.
    pub fn load_state(&mut self, state: &[(String, Tensor<T>)]) -> Result<()> {
        let entries: HashMap<&str, &Tensor<T>> =
            state.iter().map(|(n, t)| (n.as_str(), t)).collect();
        let step = read_step("SGD", &entries)?;
        if self.config.momentum != 0.0 && step > 0 {
            let mut found = Vec::with_capacity(self.names.len());
            for (name, like) in self.names.iter().zip(&self.momentum_buffer) {
                found.push(read_moment("SGD", &entries, MOMENTUM_PREFIX, name, like)?);
            }
            for (src, dst) in found.into_iter().zip(self.momentum_buffer.iter_mut()) {
                dst.data_mut().copy_from_slice(src.data());
            }
        }
        self.step = step;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::{GRADS, assert_close, set_grad, store};
    use super::*;

    #[test]
    fn sgd_momentum_hand_computed() {
        // torch.optim.SGD([p], lr=0.1, momentum=0.9) on p = [1, -2]:
        // t=1: b = g₁ = [0.5, -1]                     p = [0.95, -1.9]
        // t=2: b = 0.9·b + g₂ = [0.55, -0.7]          p = [0.895, -1.83]
        // t=3: b = 0.9·b + g₃ = [0.195, -0.63]        p = [0.8755, -1.767]
        let cfg = SgdConfig {
            lr: 0.1,
            momentum: 0.9,
            ..SgdConfig::default()
        };
        let mut s = store(&[1.0, -2.0]);
        let mut sgd = Sgd::new(&s, cfg);
        let expected = [[0.95, -1.9], [0.895, -1.83], [0.8755, -1.767]];
        for (g, want) in GRADS.iter().zip(&expected) {
            set_grad(&mut s, g);
            sgd.step(&mut s).unwrap();
            assert_close(s.get(0).value.data(), want, 1e-12);
        }
        // Nesterov with dampening 0 and weight decay 0.1:
        // t=1: g' = g + 0.1p = [0.6, -1.2], b = g', step g' + 0.9b = [1.14, -2.28]
        //      p = [0.886, -1.772]
        // t=2: g' = [0.1886, 0.0228], b = 0.9·[0.6, -1.2] + g' = [0.7286, -1.0572],
        //      step = g' + 0.9b = [0.84434, -0.92868], p = [0.801566, -1.679132]
        let cfg = SgdConfig {
            lr: 0.1,
            momentum: 0.9,
            weight_decay: 0.1,
            nesterov: true,
            ..SgdConfig::default()
        };
        let mut s = store(&[1.0, -2.0]);
        let mut sgd = Sgd::new(&s, cfg);
        for (g, want) in GRADS
            .iter()
            .zip(&[[0.886, -1.772], [0.801_566, -1.679_132]])
        {
            set_grad(&mut s, g);
            sgd.step(&mut s).unwrap();
            assert_close(s.get(0).value.data(), want, 1e-12);
        }
        // Plain SGD with dampening ignored (no momentum).
        let mut s = store(&[1.0, -2.0]);
        let mut sgd = Sgd::new(&s, SgdConfig::default());
        set_grad(&mut s, &[10.0, -10.0]);
        sgd.step(&mut s).unwrap();
        assert_close(s.get(0).value.data(), &[0.99, -1.99], 1e-15);
    }

    #[test]
    fn sgd_state_round_trip() {
        let cfg = SgdConfig {
            lr: 0.1,
            momentum: 0.9,
            dampening: 0.5,
            ..SgdConfig::default()
        };
        let mut s = store(&[1.0, -2.0]);
        let mut a = Sgd::new(&s, cfg);
        set_grad(&mut s, &GRADS[0]);
        a.step(&mut s).unwrap();
        let mut b = Sgd::new(&s, cfg);
        b.load_state(&a.state()).unwrap();
        let mut s2 = s.clone();
        for g in &GRADS[1..] {
            set_grad(&mut s, g);
            set_grad(&mut s2, g);
            a.step(&mut s).unwrap();
            b.step(&mut s2).unwrap();
        }
        assert_eq!(s.get(0).value.data(), s2.get(0).value.data());
        // Dampening applies from the second step: b₂ = 0.9·0.5 + 0.5·0.1, b₃ = 0.9·b₂ + 0.5·(−0.3).
        let b3 = 0.9 * (0.9 * 0.5 + 0.5 * 0.1) + 0.5 * -0.3;
        assert_close(&[a.state()[1].1.data()[0]], &[b3], 1e-15);
    }
}
