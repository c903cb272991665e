//! Optimisers with PyTorch's exact update rules: [`Adam`] (`torch.optim.Adam`, optionally AdamW's
//! decoupled decay) and [`Sgd`] (`torch.optim.SGD`), plus `torch.nn.utils.clip_grad_norm_` /
//! `clip_grad_value_`. Each `step` is one fused, allocation-free loop per parameter tensor.

use crate::error::{Error, Result};
use crate::float::Float;
use crate::nn::params::ParamStore;
use crate::tensor::Tensor;
use serde::{Deserialize, Serialize};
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

/// The per-step scalars of one Adam update, computed once in f64 and cast to `T` (as PyTorch
/// passes Python floats to its kernels).
#[derive(Clone, Copy)]
struct AdamScalars<T> {
    /// `1 − β₁`, the `lerp_` weight.
    w1: T,
    /// `1 − (1 − β₁)`, the complement used for large lerp weights.
    w1c: T,
    beta2: T,
    one_minus_beta2: T,
    /// `√(1 − β₂ᵗ)`.
    bc2_sqrt: T,
    eps: T,
    /// `−η / (1 − β₁ᵗ)`.
    neg_step_size: T,
    /// λ for L2 decay.
    l2: T,
    /// `1 − ηλ` for decoupled decay.
    decay: T,
}

/// Parameter tensors at least this large are updated on two threads when the pool has them.
const PAR_UPDATE_MIN: usize = 1 << 15;

/// One Adam update of a parameter tensor, `torch.optim.adam._single_tensor_adam` element-wise:
/// `exp_avg.lerp_(g, 1−β₁)`, `exp_avg_sq.mul_(β₂).addcmul_(g, g, value=1−β₂)`,
/// `denom = sqrt(exp_avg_sq) / √bc₂ + ε`, `p.addcdiv_(exp_avg, denom, value=−step_size)`.
/// `WD`: 0 none, 1 L2 (`g + λp`), 2 decoupled (`p ← p(1 − ηλ)` first). `SMALL_W`: torch's lerp
/// branch for a weight below ½ (`m + w(g − m)`, else `g − (g − m)(1 − w)`).
#[inline(always)]
fn adam_kernel<T: Float, const WD: u8, const SMALL_W: bool>(
    p: &mut [T],
    g: &[T],
    m: &mut [T],
    v: &mut [T],
    s: AdamScalars<T>,
) {
    let n = p.len();
    let (g, m, v) = (&g[..n], &mut m[..n], &mut v[..n]);
    for i in 0..n {
        let mut pi = p[i];
        let mut gi = g[i];
        if WD == 1 {
            gi += s.l2 * pi;
        } else if WD == 2 {
            pi *= s.decay;
        }
        let mi = if SMALL_W {
            m[i] + s.w1 * (gi - m[i])
        } else {
            gi - (gi - m[i]) * s.w1c
        };
        let vi = v[i] * s.beta2 + s.one_minus_beta2 * gi * gi;
        let denom = vi.sqrt() / s.bc2_sqrt + s.eps;
        m[i] = mi;
        v[i] = vi;
        p[i] = pi + s.neg_step_size * mi / denom;
    }
}

/// [`adam_kernel`] compiled for the widest vector unit the CPU has. The kernel has no fused
/// operations, so every width computes the same bits.
#[inline(always)]
fn adam_dispatch<T: Float, const WD: u8, const SMALL_W: bool>(
    p: &mut [T],
    g: &[T],
    m: &mut [T],
    v: &mut [T],
    s: AdamScalars<T>,
) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F.
            return unsafe { adam_kernel_avx512::<T, WD, SMALL_W>(p, g, m, v, s) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2.
            return unsafe { adam_kernel_avx2::<T, WD, SMALL_W>(p, g, m, v, s) };
        }
    }
    adam_kernel::<T, WD, SMALL_W>(p, g, m, v, s)
}

/// [`adam_kernel`] compiled with a target feature enabled (callers check the CPU has it).
macro_rules! adam_kernel_with {
    ($name:ident, $feature:literal) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feature)]
        unsafe fn $name<T: Float, const WD: u8, const SMALL_W: bool>(
            p: &mut [T],
            g: &[T],
            m: &mut [T],
            v: &mut [T],
            s: AdamScalars<T>,
        ) {
            adam_kernel::<T, WD, SMALL_W>(p, g, m, v, s)
        }
    };
}
adam_kernel_with!(adam_kernel_avx512, "avx512f");
adam_kernel_with!(adam_kernel_avx2, "avx2");

/// While alive, the current thread's SSE/AVX unit flushes subnormal results to zero and reads
/// subnormal inputs as zero (MXCSR FTZ and DAZ); dropping it restores the previous mode.
///
/// Adam's moments decay geometrically, so a weight whose gradient has gone to zero spends about
/// 150 steps with subnormal `exp_avg` and `exp_avg_sq`, and each operation on a subnormal costs
/// a microcode assist (about 8× the whole update measured on the reference machine). Flushed,
/// those moments become exactly zero instead: the update they would have made is below
/// 1.2e-38 · lr / ε relative, far under one ulp of any weight. torch keeps subnormals.
struct FlushDenormals {
    #[cfg(target_arch = "x86_64")]
    saved: u32,
}

impl FlushDenormals {
    #[inline]
    fn new() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            const FTZ_DAZ: u32 = (1 << 15) | (1 << 6);
            let mut saved: u32 = 0;
            // SAFETY: stmxcsr/ldmxcsr read and write the calling thread's MXCSR from a valid,
            // aligned u32; only the FTZ and DAZ bits change.
            unsafe {
                std::arch::asm!("stmxcsr [{}]", in(reg) &mut saved, options(nostack));
                let flushed = saved | FTZ_DAZ;
                std::arch::asm!("ldmxcsr [{}]", in(reg) &flushed, options(nostack));
            }
            FlushDenormals { saved }
        }
        #[cfg(not(target_arch = "x86_64"))]
        FlushDenormals {}
    }
}

impl Drop for FlushDenormals {
    #[inline]
    fn drop(&mut self) {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: restores the MXCSR value read in `new` on this thread.
        unsafe {
            std::arch::asm!("ldmxcsr [{}]", in(reg) &self.saved, options(nostack));
        }
    }
}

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
    use super::*;

    fn store(values: &[f64]) -> ParamStore<f64> {
        let mut s = ParamStore::new();
        s.push("w", Tensor::from_slice(values, &[values.len()]).unwrap());
        s
    }

    fn set_grad(s: &mut ParamStore<f64>, g: &[f64]) {
        s.get_mut(0).grad.data_mut().copy_from_slice(g);
    }

    fn assert_close(a: &[f64], b: &[f64], tol: f64) {
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() <= tol, "{a:?} vs {b:?}");
        }
    }

    const GRADS: [[f64; 2]; 3] = [[0.5, -1.0], [0.1, 0.2], [-0.3, 0.0]];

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
