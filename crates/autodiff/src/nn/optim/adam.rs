//! [`Adam`]: `torch.optim.Adam`, optionally with AdamW's decoupled weight decay.

use super::simd::{AdamScalars, FlushDenormals, adam_dispatch};
use super::{
    EXP_AVG_PREFIX, EXP_AVG_SQ_PREFIX, STEP_KEY, check_layout, check_non_negative, read_moment,
    read_step,
};
use crate::error::{Error, Result};
use crate::float::Float;
use crate::nn::params::ParamStore;
use crate::tensor::Tensor;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// Hyper-parameters of [`Adam`]; the defaults are `torch.optim.Adam`'s.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdamConfig {
    /// Learning rate η.
    pub lr: f64,
    /// First-moment decay β₁.
    pub beta1: f64,
    /// Second-moment decay β₂.
    pub beta2: f64,
    /// ε added to the denominator √v̂.
    pub eps: f64,
    /// Weight decay λ: L2 added to the gradient (`g + λθ`), or decoupled (`θ ← θ(1 − ηλ)`).
    pub weight_decay: f64,
    /// Decoupled weight decay, i.e. AdamW (`torch.optim.Adam(decoupled_weight_decay=True)`).
    #[serde(alias = "decoupled_weight_decay")]
    pub decoupled: bool,
}

impl Default for AdamConfig {
    /// `torch.optim.Adam` defaults: lr 1e-3, betas (0.9, 0.999), eps 1e-8, no weight decay.
    fn default() -> Self {
        AdamConfig {
            lr: 1e-3,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
            decoupled: false,
        }
    }
}

impl AdamConfig {
    /// The defaults with learning rate `lr`.
    pub fn with_lr(lr: f64) -> Self {
        AdamConfig {
            lr,
            ..Self::default()
        }
    }

    /// Checks the ranges `torch.optim.Adam` enforces: `lr, eps, weight_decay ≥ 0`, `β ∈ [0, 1)`.
    pub fn validate(&self) -> Result<()> {
        check_non_negative("Adam lr", self.lr)?;
        check_non_negative("Adam eps", self.eps)?;
        check_non_negative("Adam weight_decay", self.weight_decay)?;
        for (name, b) in [("beta1", self.beta1), ("beta2", self.beta2)] {
            if !(0.0..1.0).contains(&b) {
                return Err(Error::InvalidConfig(format!(
                    "Adam {name} = {b} is not in [0, 1)"
                )));
            }
        }
        Ok(())
    }
}

/// Parameter tensors at least this large are updated on two threads when the pool has them.
const PAR_UPDATE_MIN: usize = 1 << 15;

/// Adam (Kingma & Ba) exactly as `torch.optim.Adam` (non-AMSGrad, single-tensor path), with
/// optional L2 or decoupled (AdamW) weight decay, except that the update runs with subnormals
/// flushed to zero (a moment below 1.2e-38 becomes 0; torch keeps it, at about 8× the cost of
/// the whole update on x86).
///
/// State is kept per parameter by index in the order of the [`ParamStore`] it was built for;
/// every step checks that the store still has those names and shapes. All parameters share one
/// step count (torch keeps one per parameter, equal when every parameter gets a gradient each step).
#[derive(Clone, Debug)]
pub struct Adam<T: Float> {
    config: AdamConfig,
    step: u64,
    names: Vec<String>,
    exp_avg: Vec<Tensor<T>>,
    exp_avg_sq: Vec<Tensor<T>>,
}

impl<T: Float> Adam<T> {
    /// Zeroed moments for every parameter of `store`.
    ///
    /// # Panics
    /// If `config` is out of range ([`AdamConfig::validate`]), as `torch.optim.Adam` raises.
    #[track_caller]
    pub fn new(store: &ParamStore<T>, config: AdamConfig) -> Self {
        if let Err(e) = config.validate() {
            panic!("{e}");
        }
        Adam {
            config,
            step: 0,
            names: store.iter().map(|p| p.name().to_string()).collect(),
            exp_avg: store
                .iter()
                .map(|p| Tensor::zeros(p.value.dims()))
                .collect(),
            exp_avg_sq: store
                .iter()
                .map(|p| Tensor::zeros(p.value.dims()))
                .collect(),
        }
    }

    /// The hyper-parameters (with the current learning rate).
    pub fn config(&self) -> &AdamConfig {
        &self.config
    }

    /// The current learning rate.
    pub fn lr(&self) -> f64 {
        self.config.lr
    }

    /// Sets the learning rate (for schedules such as PPO's linear annealing).
    ///
    /// # Panics
    /// If `lr` is negative or not finite.
    #[track_caller]
    pub fn set_lr(&mut self, lr: f64) {
        assert!(
            lr.is_finite() && lr >= 0.0,
            "Adam lr {lr} must be finite and >= 0"
        );
        self.config.lr = lr;
    }

    /// Number of steps taken (torch's `state["step"]`).
    pub fn step_count(&self) -> u64 {
        self.step
    }

    /// The parameter names the state is laid out for, in order.
    pub fn param_names(&self) -> &[String] {
        &self.names
    }

    /// One update of every parameter of `store` from its `.grad`; allocation-free.
    ///
    /// Returns [`Error::OptimState`] (and changes nothing) if the store's names or shapes differ
    /// from those the optimiser was built for.
    pub fn step(&mut self, store: &mut ParamStore<T>) -> Result<()> {
        check_layout("Adam", &self.names, &self.exp_avg, store)?;
        self.step += 1;
        let c = self.config;
        let t = self.step as f64;
        let bias_correction1 = 1.0 - c.beta1.powf(t);
        let bias_correction2 = 1.0 - c.beta2.powf(t);
        let step_size = c.lr / bias_correction1;
        let w1 = 1.0 - c.beta1;
        let s = AdamScalars {
            w1: T::from_f64(w1),
            w1c: T::ONE - T::from_f64(w1),
            beta2: T::from_f64(c.beta2),
            one_minus_beta2: T::from_f64(1.0 - c.beta2),
            bc2_sqrt: T::from_f64(bias_correction2.sqrt()),
            eps: T::from_f64(c.eps),
            neg_step_size: T::from_f64(-step_size),
            l2: T::from_f64(c.weight_decay),
            decay: T::from_f64(1.0 - c.lr * c.weight_decay),
        };
        let wd = match (c.weight_decay != 0.0, c.decoupled) {
            (false, _) => 0u8,
            (true, false) => 1,
            (true, true) => 2,
        };
        // torch's `is_lerp_weight_small`: |w| < 0.5.
        let small = w1.abs() < 0.5;
        for ((p, m), v) in store
            .iter_mut()
            .zip(self.exp_avg.iter_mut())
            .zip(self.exp_avg_sq.iter_mut())
        {
            let (pv, g) = (p.value.data_mut(), p.grad.data());
            let (m, v) = (m.data_mut(), v.data_mut());
            let kernel = |pv: &mut [T], g: &[T], m: &mut [T], v: &mut [T]| {
                let _flush = FlushDenormals::new();
                match (wd, small) {
                    (0, true) => adam_dispatch::<T, 0, true>(pv, g, m, v, s),
                    (0, false) => adam_dispatch::<T, 0, false>(pv, g, m, v, s),
                    (1, true) => adam_dispatch::<T, 1, true>(pv, g, m, v, s),
                    (1, false) => adam_dispatch::<T, 1, false>(pv, g, m, v, s),
                    (_, true) => adam_dispatch::<T, 2, true>(pv, g, m, v, s),
                    (_, false) => adam_dispatch::<T, 2, false>(pv, g, m, v, s),
                }
            };
            // Element-wise, so splitting a large tensor over two threads changes no result.
            if pv.len() >= PAR_UPDATE_MIN && rayon::current_num_threads() >= 2 {
                let h = pv.len() / 2;
                let (p0, p1) = pv.split_at_mut(h);
                let (g0, g1) = g.split_at(h);
                let (m0, m1) = m.split_at_mut(h);
                let (v0, v1) = v.split_at_mut(h);
                rayon::join(|| kernel(p0, g0, m0, v0), || kernel(p1, g1, m1, v1));
            } else {
                kernel(pv, g, m, v);
            }
        }
        Ok(())
    }

    /// Resets moments and step count to their initial zeros.
    pub fn reset(&mut self) {
        self.step = 0;
        self.exp_avg.iter_mut().for_each(|t| t.fill(T::ZERO));
        self.exp_avg_sq.iter_mut().for_each(|t| t.fill(T::ZERO));
    }

    /// The optimiser state as named tensors: `step` (rank 0; exact up to 2²⁴ in f32, by which
    /// point both bias corrections are exactly 1), `exp_avg.<param>` and `exp_avg_sq.<param>`.
    pub fn state(&self) -> Vec<(String, Tensor<T>)> {
        let mut out = Vec::with_capacity(1 + 2 * self.names.len());
        out.push((
            STEP_KEY.to_string(),
            Tensor::scalar(T::from_f64(self.step as f64)),
        ));
        for ((name, m), v) in self.names.iter().zip(&self.exp_avg).zip(&self.exp_avg_sq) {
            out.push((format!("{EXP_AVG_PREFIX}{name}"), m.clone()));
            out.push((format!("{EXP_AVG_SQ_PREFIX}{name}"), v.clone()));
        }
        out
    }

    /// Restores a state written by [`Adam::state`]; extra entries are ignored. Fails with
    /// [`Error::OptimState`] (changing nothing) if an entry is missing or has the wrong shape.
    pub fn load_state(&mut self, state: &[(String, Tensor<T>)]) -> Result<()> {
        let entries: HashMap<&str, &Tensor<T>> =
            state.iter().map(|(n, t)| (n.as_str(), t)).collect();
        let step = read_step("Adam", &entries)?;
        let mut found = Vec::with_capacity(self.names.len());
        for (name, like) in self.names.iter().zip(&self.exp_avg) {
            let m = read_moment("Adam", &entries, EXP_AVG_PREFIX, name, like)?;
            let v = read_moment("Adam", &entries, EXP_AVG_SQ_PREFIX, name, like)?;
            found.push((m, v));
        }
        for ((m, v), (dm, dv)) in found
            .into_iter()
            .zip(self.exp_avg.iter_mut().zip(self.exp_avg_sq.iter_mut()))
        {
            dm.data_mut().copy_from_slice(m.data());
            dv.data_mut().copy_from_slice(v.data());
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
    fn adam_flushes_subnormal_moments_and_restores_the_float_mode() {
        // A gradient of 1e-20 gives exp_avg_sq = 1e-3 · 1e-40, subnormal in f32: flushed to 0,
        // so the denominator is ε alone; exp_avg = 1e-21 stays normal.
        let mut s = ParamStore::<f32>::new();
        s.push("w", Tensor::from_slice(&[1.0f32, 2.0], &[2]).unwrap());
        s.get_mut(0).grad.data_mut().copy_from_slice(&[1e-20, 0.5]);
        let mut adam = Adam::new(&s, AdamConfig::with_lr(0.1));
        adam.step(&mut s).unwrap();
        assert_eq!(adam.exp_avg_sq[0].data()[0], 0.0);
        assert!(adam.exp_avg_sq[0].data()[1] > 0.0);
        // p₀ −= 0.1/0.1 · 1e-21 / 1e-8 = 1e-13: below one ulp of 1.
        assert_eq!(s.get(0).value.data()[0], 1.0);
        // Outside the update, subnormals are kept again.
        let tiny = std::hint::black_box(f32::MIN_POSITIVE);
        assert!(std::hint::black_box(tiny / 4.0) > 0.0);
    }

    #[test]
    fn adam_matches_hand_computed_torch_steps() {
        // torch.optim.Adam([p], lr=0.1) on p = [1, -2] with the three gradients above. Values
        // from the update rule written out in f64 (m, v, bc1 = 1 − 0.9ᵗ, bc2 = 1 − 0.999ᵗ,
        // p −= (0.1/bc1)·m / (√v/√bc2 + 1e-8)):
        // t=1: m = [0.05, -0.1], v = [2.5e-4, 1e-3]       → p = [0.900000002, -1.900000001]
        // t=2: m = [0.055, -0.07], v = [2.5975e-4, 1.039e-3]        → p = [0.81969590638, ...]
        // t=3: m = [0.0195, -0.063], v = [3.4949025e-4, 1.037961e-3]
        let mut s = store(&[1.0, -2.0]);
        let mut adam = Adam::new(&s, AdamConfig::with_lr(0.1));
        let expected = [
            [0.900_000_002, -1.900_000_001],
            [0.819_695_906_384_651_7, -1.848_897_393_990_494_5],
            [0.798_624_611_763_508, -1.809_394_930_784_170_1],
        ];
        for (g, want) in GRADS.iter().zip(&expected) {
            set_grad(&mut s, g);
            adam.step(&mut s).unwrap();
            assert_close(s.get(0).value.data(), want, 1e-12);
        }
        assert_eq!(adam.step_count(), 3);
        let m = &adam.state()[1].1;
        assert_close(m.data(), &[0.0195, -0.063], 1e-15);
    }

    #[test]
    fn adam_weight_decay_l2_and_decoupled() {
        let cfg = AdamConfig {
            lr: 0.1,
            weight_decay: 0.1,
            ..AdamConfig::default()
        };
        // L2: g ← g + 0.1·p before the moments.
        let mut s = store(&[1.0, -2.0]);
        let mut adam = Adam::new(&s, cfg);
        let expected = [
            [0.900_000_001_666_666_7, -1.900_000_000_833_333_3],
            [0.813_648_345_429_757_5, -1.833_616_907_742_074_8],
            [0.771_581_821_050_995_5, -1.773_234_187_452_385_6],
        ];
        for (g, want) in GRADS.iter().zip(&expected) {
            set_grad(&mut s, g);
            adam.step(&mut s).unwrap();
            assert_close(s.get(0).value.data(), want, 1e-12);
        }
        // Decoupled (AdamW): p ← p·(1 − 0.01) before the Adam step.
        let mut s = store(&[1.0, -2.0]);
        let mut adam = Adam::new(
            &s,
            AdamConfig {
                decoupled: true,
                ..cfg
            },
        );
        let expected = [
            [0.890_000_002, -1.880_000_001],
            [0.800_795_906_364_651_7, -1.810_097_393_980_494_5],
            [0.771_716_652_679_861_4, -1.752_493_956_834_365_2],
        ];
        for (g, want) in GRADS.iter().zip(&expected) {
            set_grad(&mut s, g);
            adam.step(&mut s).unwrap();
            assert_close(s.get(0).value.data(), want, 1e-12);
        }
    }

    #[test]
    fn adam_first_step_is_lr_times_sign() {
        let g = [3.0, -0.05, 0.5, -250.0];
        let mut s = store(&[0.0; 4]);
        let mut adam = Adam::new(&s, AdamConfig::with_lr(0.01));
        set_grad(&mut s, &g);
        adam.step(&mut s).unwrap();
        for (p, g) in s.get(0).value.data().iter().zip(g) {
            assert!((p + 0.01 * g.signum()).abs() < 1e-7, "{p} for g = {g}");
        }
        // f32 too.
        let mut s = ParamStore::<f32>::new();
        s.push("w", Tensor::from_vec(vec![1.0, 1.0], &[2]).unwrap());
        s.get_mut(0).grad.data_mut().copy_from_slice(&[0.2, -7.0]);
        let mut adam = Adam::new(&s, AdamConfig::default());
        adam.step(&mut s).unwrap();
        assert_close(
            &s.get(0).value.cast::<f64>().into_vec(),
            &[0.999, 1.001],
            1e-6,
        );
    }

    #[test]
    fn adam_small_beta1_uses_other_lerp_branch() {
        // β₁ = 0.2 gives lerp weight 0.8 ≥ ½; the value is the same β₁m + (1−β₁)g.
        let cfg = AdamConfig {
            lr: 0.1,
            beta1: 0.2,
            ..AdamConfig::default()
        };
        let mut s = store(&[1.0, -2.0]);
        let mut adam = Adam::new(&s, cfg);
        for g in &GRADS[..2] {
            set_grad(&mut s, g);
            adam.step(&mut s).unwrap();
        }
        let m = &adam.state()[1].1;
        assert_close(
            m.data(),
            &[0.2 * 0.4 + 0.8 * 0.1, 0.2 * -0.8 + 0.8 * 0.2],
            1e-15,
        );
    }

    #[test]
    fn adam_layout_mismatch_is_an_error() {
        let s = store(&[1.0, -2.0]);
        let mut adam = Adam::new(&s, AdamConfig::default());
        let mut other = store(&[1.0, 2.0, 3.0]);
        assert!(matches!(adam.step(&mut other), Err(Error::OptimState(_))));
        let mut renamed = ParamStore::new();
        renamed.push("v", Tensor::from_vec(vec![1.0, 2.0], &[2]).unwrap());
        assert!(matches!(adam.step(&mut renamed), Err(Error::OptimState(_))));
        let mut longer = store(&[1.0, -2.0]);
        longer.push("b", Tensor::zeros(&[1]));
        assert!(matches!(adam.step(&mut longer), Err(Error::OptimState(_))));
        assert_eq!(adam.step_count(), 0);
        assert_eq!(other.get(0).value.data(), &[1.0, 2.0, 3.0]);
    }

    #[test]
    fn adam_state_round_trip() {
        let mut s = store(&[1.0, -2.0]);
        let mut a = Adam::new(&s, AdamConfig::with_lr(0.1));
        set_grad(&mut s, &GRADS[0]);
        a.step(&mut s).unwrap();
        let state = a.state();
        let names: Vec<&str> = state.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["step", "exp_avg.w", "exp_avg_sq.w"]);
        let mut b = Adam::new(&s, AdamConfig::with_lr(0.1));
        b.load_state(&state).unwrap();
        assert_eq!(b.step_count(), 1);
        let mut s2 = s.clone();
        set_grad(&mut s, &GRADS[1]);
        set_grad(&mut s2, &GRADS[1]);
        a.step(&mut s).unwrap();
        b.step(&mut s2).unwrap();
        assert_eq!(s.get(0).value.data(), s2.get(0).value.data());
        // Missing or misshapen entries are errors and leave the state alone.
        assert!(matches!(
            b.load_state(&state[..2]),
            Err(Error::OptimState(_))
        ));
        let mut bad = state.clone();
        bad[2].1 = Tensor::zeros(&[3]);
        assert!(matches!(b.load_state(&bad), Err(Error::OptimState(_))));
        bad[0].1 = Tensor::scalar(1.5);
        assert!(matches!(b.load_state(&bad), Err(Error::OptimState(_))));
        assert_eq!(b.step_count(), 2);
    }
}
