//! Policy distributions on the tape: the diagonal Gaussian and the tanh-squashed Gaussian of
//! [SAC] (Haarnoja et al. 2018, App. C) as pytorch_sac's `SquashedNormal` computes it
//! (`agent/actor.py`), differentiable in reverse and forward mode.
//!
//! Everything here is built from `autodiff` primitives, so gradients (VJP) and tangents (JVP)
//! come for free and the adversary can differentiate through a policy. Tape-free twins
//! ([`tanh_normal_sample`], [`squash_log_std_value`]) serve acting and target computations.

use autodiff::{Float, Var};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

/// ½·ln(2π), the normaliser of a unit Gaussian's log-density.
pub const HALF_LN_2PI: f64 = 0.918_938_533_204_672_7;

/// ln 2, in the tanh correction 2(ln 2 − u − softplus(−2u)).
const LN_2: f64 = std::f64::consts::LN_2;

/// pytorch_sac's log-std squash `lo + ½(hi − lo)(tanh(raw) + 1)` (from SpinUp / Denis Yarats):
/// maps the actor's raw output smoothly into `[lo, hi]`.
pub fn squash_log_std<'t, T: Float>(raw: Var<'t, T>, lo: f64, hi: f64) -> Var<'t, T> {
    let half = 0.5 * (hi - lo);
    raw.tanh().affine(T::from_f64(half), T::from_f64(lo + half))
}

/// [`squash_log_std`] on one value, without a tape.
#[inline]
pub fn squash_log_std_value<T: Float>(raw: T, lo: f64, hi: f64) -> T {
    let half = 0.5 * (hi - lo);
    raw.tanh() * T::from_f64(half) + T::from_f64(lo + half)
}

/// Fills `out` with independent N(0, 1) draws from `rng` (the ε of a reparameterised sample).
pub fn fill_standard_normal<T: Float, R: Rng + ?Sized>(rng: &mut R, out: &mut [T]) {
    for v in out {
        let z: f64 = StandardNormal.sample(rng);
        *v = T::from_f64(z);
    }
}

/// A diagonal Gaussian N(μ, diag σ²) over the last axis: `mean` and `log_std` are
/// `[..., d]` vars of one tape.
#[derive(Clone, Copy)]
pub struct DiagGaussian<'t, T: Float> {
    mean: Var<'t, T>,
    log_std: Var<'t, T>,
    std: Var<'t, T>,
}

impl<'t, T: Float> DiagGaussian<'t, T> {
    /// The distribution with mean μ and log-std ln σ (same shapes).
    #[track_caller]
    pub fn new(mean: Var<'t, T>, log_std: Var<'t, T>) -> Self {
        assert_eq!(
            mean.shape(),
            log_std.shape(),
            "DiagGaussian: mean and log_std shapes differ"
        );
        DiagGaussian {
            mean,
            log_std,
            std: log_std.exp(),
        }
    }

    /// μ.
    pub fn mean(&self) -> Var<'t, T> {
        self.mean
    }

    /// The mode, μ.
    pub fn mode(&self) -> Var<'t, T> {
        self.mean
    }

    /// ln σ.
    pub fn log_std(&self) -> Var<'t, T> {
        self.log_std
    }

    /// σ.
    pub fn std(&self) -> Var<'t, T> {
        self.std
    }

    /// The reparameterised sample μ + σ·ε for given noise ε ~ N(0, I) (one value per element of
    /// μ, row-major); differentiable in μ and σ.
    #[track_caller]
    pub fn rsample(&self, eps: &[T]) -> Var<'t, T> {
        let tape = self.mean.tape();
        let e = tape.constant_slice(eps, self.mean.shape().dims());
        self.mean + self.std * e
    }

    /// Element-wise log-density `−½((x − μ)/σ)² − ln σ − ½ln 2π`, as `torch.distributions.Normal`.
    pub fn log_prob_elementwise(&self, value: Var<'t, T>) -> Var<'t, T> {
        let z = (value - self.mean) / self.std;
        z.square().scale(T::from_f64(-0.5)) - self.log_std - T::from_f64(HALF_LN_2PI)
    }

    /// Log-density of `value` summed over the last axis: `[..., d]` → `[..., 1]`.
    pub fn log_prob(&self, value: Var<'t, T>) -> Var<'t, T> {
        sum_last(self.log_prob_elementwise(value))
    }

    /// Differential entropy Σ(½ + ½ln 2π + ln σ) over the last axis: `[..., 1]`.
    pub fn entropy(&self) -> Var<'t, T> {
        sum_last(self.log_std + T::from_f64(0.5 + HALF_LN_2PI))
    }
}

/// Sum over the last axis, keeping it (`[..., d]` → `[..., 1]`).
fn sum_last<T: Float>(x: Var<'_, T>) -> Var<'_, T> {
    let rank = x.shape().rank();
    x.sum_axis(rank - 1, true)
}

/// A reparameterised draw of a [`TanhNormal`]: the pre-squash value u, the action tanh(u) and
/// log π(action) summed over the last axis.
#[derive(Clone, Copy)]
pub struct TanhSample<'t, T: Float> {
    /// u = μ + σ·ε, `[..., d]`.
    pub pre_tanh: Var<'t, T>,
    /// a = tanh(u), `[..., d]`.
    pub action: Var<'t, T>,
    /// log π(a), `[..., 1]`.
    pub log_prob: Var<'t, T>,
}

/// The tanh-squashed diagonal Gaussian a = tanh(u), u ~ N(μ, diag σ²) of \[SAC\] App. C
/// (pytorch_sac's `SquashedNormal`).
#[derive(Clone, Copy)]
pub struct TanhNormal<'t, T: Float> {
    base: DiagGaussian<'t, T>,
}

impl<'t, T: Float> TanhNormal<'t, T> {
    /// The distribution with base mean μ and base log-std ln σ.
    #[track_caller]
    pub fn new(mean: Var<'t, T>, log_std: Var<'t, T>) -> Self {
        TanhNormal {
            base: DiagGaussian::new(mean, log_std),
        }
    }

    /// The Gaussian before the squash.
    pub fn base(&self) -> &DiagGaussian<'t, T> {
        &self.base
    }

    /// tanh(μ): pytorch_sac's `dist.mean` and the deterministic action.
    pub fn mean(&self) -> Var<'t, T> {
        self.base.mean.tanh()
    }

    /// The element-wise log|d tanh(u)/du| = 2(ln 2 − u − softplus(−2u)), the numerically stable
    /// form of ln(1 − tanh²u) ("Enforcing Action Bound", \[SAC\] eq. (21)).
    pub fn log_det_jacobian(u: Var<'t, T>) -> Var<'t, T> {
        // 2(ln 2 − u − softplus(−2u)) = −2·(u + softplus(−2u)) + 2 ln 2
        (u + u.scale(T::from_f64(-2.0)).softplus())
            .affine(T::from_f64(-2.0), T::from_f64(2.0 * LN_2))
    }

    /// log π(tanh u) = Σ [log N(u; μ, σ) − 2(ln 2 − u − softplus(−2u))] over the last axis
    /// (`[..., 1]`), for a given pre-squash value u.
    pub fn log_prob_pre_tanh(&self, u: Var<'t, T>) -> Var<'t, T> {
        sum_last(self.base.log_prob_elementwise(u) - Self::log_det_jacobian(u))
    }

    /// A reparameterised sample for the noise ε ~ N(0, I) with its log-probability.
    ///
    /// Since (u − μ)/σ = ε for u = μ + σ·ε, the Gaussian term is computed as −½ε² − ln σ − ½ln 2π:
    /// the same value and derivatives as `Normal.log_prob(u)` in PyTorch (whose quadratic term
    /// has a gradient that is zero up to rounding), with fewer operations.
    #[track_caller]
    pub fn rsample(&self, eps: &[T]) -> TanhSample<'t, T> {
        let tape = self.base.mean.tape();
        let e = tape.constant_slice(eps, self.base.mean.shape().dims());
        let u = self.base.mean + self.base.std * e;
        let gauss = e
            .square()
            .affine(T::from_f64(-0.5), T::from_f64(-HALF_LN_2PI))
            - self.base.log_std;
        let log_prob = sum_last(gauss - Self::log_det_jacobian(u));
        TanhSample {
            pre_tanh: u,
            action: u.tanh(),
            log_prob,
        }
    }
}

/// Tape-free twin of [`TanhNormal::rsample`] for `rows` actor outputs laid out
/// `[μ (d) | raw log-std (d)]` per row (`heads` is `[rows, 2d]`; the raw log-std is squashed
/// into `log_std_bounds`) and noise ε (`[rows, d]`): writes a = tanh(μ + σε) into `actions`
/// (`[rows, d]`) and log π(a) into `log_probs` (`[rows]`).
///
/// The work runs in passes over all elements, one transcendental function per pass, so the
/// library calls of neighbouring elements overlap (a per-element chain tanh → exp → softplus →
/// tanh is latency-bound and about ten times slower).
#[track_caller]
pub fn tanh_normal_sample<T: Float>(
    heads: &[T],
    eps: &[T],
    log_std_bounds: [f64; 2],
    actions: &mut [T],
    log_probs: &mut [T],
) {
    let rows = log_probs.len();
    let d = eps.len().checked_div(rows).unwrap_or(0);
    assert!(
        heads.len() == rows * 2 * d && eps.len() == rows * d && actions.len() == rows * d,
        "tanh_normal_sample: {rows} rows, heads {}, eps {}, actions {}",
        heads.len(),
        eps.len(),
        actions.len()
    );
    if d == 0 {
        log_probs.iter_mut().for_each(|lp| *lp = T::ZERO);
        return;
    }
    let [lo, hi] = log_std_bounds;
    let (half, two, ln2x2) = (T::from_f64(0.5), T::from_f64(2.0), T::from_f64(2.0 * LN_2));
    let c = T::from_f64(HALF_LN_2PI);
    // log σ = squash(raw), held in `actions` for the next two passes.
    for (a, head) in actions.chunks_exact_mut(d).zip(heads.chunks_exact(2 * d)) {
        for (a, &raw) in a.iter_mut().zip(&head[d..]) {
            *a = squash_log_std_value(raw, lo, hi);
        }
    }
    // The Gaussian part Σ(−½ε² − ½ln 2π − log σ); then u = μ + exp(log σ)·ε.
    for ((lp, a), e) in log_probs
        .iter_mut()
        .zip(actions.chunks_exact(d))
        .zip(eps.chunks_exact(d))
    {
        *lp = a.iter().zip(e).fold(T::ZERO, |acc, (&log_std, &e)| {
            acc + (-(half * e * e) - c - log_std)
        });
    }
    for ((a, head), e) in actions
        .chunks_exact_mut(d)
        .zip(heads.chunks_exact(2 * d))
        .zip(eps.chunks_exact(d))
    {
        for ((a, &mu), &e) in a.iter_mut().zip(&head[..d]).zip(e) {
            *a = mu + a.exp() * e;
        }
    }
    // − Σ 2(ln 2 − u − softplus(−2u)), then a = tanh(u).
    for (lp, u) in log_probs.iter_mut().zip(actions.chunks_exact(d)) {
        *lp -= u.iter().fold(T::ZERO, |acc, &u| {
            acc + (ln2x2 - two * (u + softplus(-two * u)))
        });
    }
    for a in actions.iter_mut() {
        *a = a.tanh();
    }
}

/// softplus(x) = ln(1 + eˣ), as autodiff computes it: max(x, 0) + ln(1 + e^{−|x|}).
#[inline]
fn softplus<T: Float>(x: T) -> T {
    x.max(T::ZERO) + (-x.abs()).exp().ln_1p()
}

#[cfg(test)]
mod tests {
    use super::*;
    use autodiff::check::{check_gradients, check_jvp};
    use autodiff::{Tape, Tensor};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn t(v: &[f64], dims: &[usize]) -> Tensor<f64> {
        Tensor::from_vec(v.to_vec(), dims).unwrap()
    }

    /// scipy.stats.norm.logpdf(x, μ, σ) written out: −(x−μ)²/(2σ²) − ln σ − ½ln 2π.
    fn norm_logpdf(x: f64, mu: f64, sigma: f64) -> f64 {
        -(x - mu).powi(2) / (2.0 * sigma * sigma)
            - sigma.ln()
            - 0.5 * (2.0 * std::f64::consts::PI).ln()
    }

    #[test]
    fn gaussian_log_prob_and_entropy_match_closed_forms() {
        let tape = Tape::<f64>::new();
        let mu = tape.constant(&t(&[0.0, 1.0, -2.0, 0.5], &[2, 2]));
        let ls = tape.constant(&t(&[0.0, 0.5f64.ln(), 2f64.ln(), -1.0], &[2, 2]));
        let x = tape.constant(&t(&[0.0, 2.0, 1.0, 0.5], &[2, 2]));
        let g = DiagGaussian::new(mu, ls);
        let lp = g.log_prob(x).value();
        assert_eq!(lp.dims(), &[2, 1]);
        // Known points: logpdf(0; 0, 1) = −0.918938533…, logpdf(2; 1, 0.5) = −2 + ln 2 − ½ln 2π.
        assert!((norm_logpdf(0.0, 0.0, 1.0) + 0.918_938_533_204_672_7).abs() < 1e-15);
        let e0 = norm_logpdf(0.0, 0.0, 1.0) + norm_logpdf(2.0, 1.0, 0.5);
        let e1 = norm_logpdf(1.0, -2.0, 2.0) + norm_logpdf(0.5, 0.5, (-1f64).exp());
        assert!(
            (lp.data()[0] - e0).abs() < 1e-12,
            "{} vs {e0}",
            lp.data()[0]
        );
        assert!(
            (lp.data()[1] - e1).abs() < 1e-12,
            "{} vs {e1}",
            lp.data()[1]
        );
        // Entropy of N(μ, σ²) per dimension: ½ ln(2πe σ²).
        let h = g.entropy().value();
        let he = |s: f64| 0.5 * (2.0 * std::f64::consts::PI * std::f64::consts::E * s * s).ln();
        assert!((h.data()[0] - (he(1.0) + he(0.5))).abs() < 1e-12);
        assert!((h.data()[1] - (he(2.0) + he((-1f64).exp()))).abs() < 1e-12);
        assert_eq!(g.mode().value().data(), g.mean().value().data());
    }

    #[test]
    fn tanh_log_prob_matches_change_of_variables() {
        // Moderate u: log π(tanh u) = log N(u) − ln(1 − tanh²u), evaluated naively in f64.
        let (mu, ls) = ([0.3, -0.7, 1.2], [-0.5, 0.2, -1.5]);
        let u = [0.9, -2.5, 1.0];
        let tape = Tape::<f64>::new();
        let d = TanhNormal::new(
            tape.constant(&t(&mu, &[1, 3])),
            tape.constant(&t(&ls, &[1, 3])),
        );
        let got = d.log_prob_pre_tanh(tape.constant(&t(&u, &[1, 3]))).item();
        let expected: f64 = (0..3)
            .map(|i| norm_logpdf(u[i], mu[i], ls[i].exp()) - (1.0 - u[i].tanh().powi(2)).ln())
            .sum();
        assert!((got - expected).abs() < 1e-12, "{got} vs {expected}");
        assert!(
            (d.mean().value().data()[1] - (-0.7f64).tanh()).abs() < 1e-15,
            "mean is tanh(μ)"
        );
    }

    #[test]
    fn tanh_log_prob_is_stable_where_the_naive_form_is_not() {
        for &u in &[20.0, -20.0, 40.0] {
            // The naive correction underflows: 1 − tanh²(20) rounds to 0 in f64.
            assert_eq!((1.0 - f64::tanh(u).powi(2)).ln(), f64::NEG_INFINITY);
            let tape = Tape::<f64>::new();
            let d = TanhNormal::new(
                tape.constant(&t(&[0.0], &[1])),
                tape.constant(&t(&[0.0], &[1])),
            );
            let got = d.log_prob_pre_tanh(tape.constant(&t(&[u], &[1]))).item();
            // ln(1 − tanh²u) = 2 ln 2 − 2|u| − 2 ln(1 + e^{−2|u|}) exactly.
            let log_det = 2.0 * LN_2 - 2.0 * u.abs() - 2.0 * (-2.0 * u.abs()).exp().ln_1p();
            let expected = norm_logpdf(u, 0.0, 1.0) - log_det;
            assert!(
                got.is_finite() && (got - expected).abs() < 1e-9,
                "u={u}: {got} vs {expected}"
            );
            // And in f32, where tanh saturates much earlier.
            let tape = Tape::<f32>::new();
            let d = TanhNormal::new(
                tape.constant(&Tensor::from_vec(vec![0.0f32], &[1]).unwrap()),
                tape.constant(&Tensor::from_vec(vec![0.0f32], &[1]).unwrap()),
            );
            let got32 = d
                .log_prob_pre_tanh(tape.constant(&Tensor::from_vec(vec![u as f32], &[1]).unwrap()))
                .item();
            assert!(got32.is_finite() && ((got32 as f64 - expected) / expected).abs() < 1e-5);
        }
    }

    #[test]
    fn rsample_log_prob_equals_log_prob_of_its_pre_tanh_value() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mu = Tensor::<f64>::randn(&[4, 3], &mut rng);
        let raw = Tensor::<f64>::randn(&[4, 3], &mut rng);
        let mut eps = vec![0.0; 12];
        fill_standard_normal(&mut rng, &mut eps);
        let tape = Tape::<f64>::new();
        let ls = squash_log_std(tape.constant(&raw), -5.0, 2.0);
        let d = TanhNormal::new(tape.constant(&mu), ls);
        let s = d.rsample(&eps);
        let direct = d.log_prob_pre_tanh(s.pre_tanh);
        let (a, b) = (s.log_prob.value(), direct.value());
        assert!(a.max_abs_diff(&b) < 1e-12);
        // The tape-free twin gives the same actions and log-probs.
        let mut heads = vec![0.0; 4 * 6];
        for r in 0..4 {
            heads[r * 6..r * 6 + 3].copy_from_slice(mu.row(r));
            heads[r * 6 + 3..r * 6 + 6].copy_from_slice(raw.row(r));
        }
        let (mut act, mut lp) = (vec![0.0; 12], vec![0.0; 4]);
        tanh_normal_sample(&heads, &eps, [-5.0, 2.0], &mut act, &mut lp);
        let act = Tensor::from_vec(act, &[4, 3]).unwrap();
        assert!(act.max_abs_diff(&s.action.value()) < 1e-15);
        assert!(Tensor::from_vec(lp, &[4, 1]).unwrap().max_abs_diff(&a) < 1e-12);
    }

    #[test]
    fn log_std_squash_spans_the_bounds() {
        for &(lo, hi) in &[(-5.0, 2.0), (-5.0, -0.7)] {
            assert!((squash_log_std_value(-30.0f64, lo, hi) - lo).abs() < 1e-12);
            assert!((squash_log_std_value(30.0f64, lo, hi) - hi).abs() < 1e-12);
            assert!((squash_log_std_value(0.0f64, lo, hi) - 0.5 * (lo + hi)).abs() < 1e-12);
        }
    }

    #[test]
    fn gradients_of_log_probs_match_finite_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mu = Tensor::<f64>::randn(&[3, 2], &mut rng);
        let ls = Tensor::<f64>::uniform(&[3, 2], -1.0, 0.5, &mut rng);
        let x = Tensor::<f64>::randn(&[3, 2], &mut rng);
        // Gaussian log-density w.r.t. μ, ln σ and the value.
        let r = check_gradients(
            |_, v| DiagGaussian::new(v[0], v[1]).log_prob(v[2]).sum(),
            &[mu.clone(), ls.clone(), x.clone()],
            1e-6,
        );
        r.assert_within(1e-7, "Gaussian log_prob");
        // Tanh-Gaussian log-density of a pre-squash value.
        let r = check_gradients(
            |_, v| TanhNormal::new(v[0], v[1]).log_prob_pre_tanh(v[2]).sum(),
            &[mu.clone(), ls.clone(), x.clone()],
            1e-6,
        );
        r.assert_within(1e-7, "tanh-Gaussian log_prob");
        // Reparameterised sample and its log-prob w.r.t. μ and the raw log-std (through the squash).
        let mut eps = vec![0.0; 6];
        fill_standard_normal(&mut rng, &mut eps);
        check_gradients(
            |_, v| {
                let s = sample(v, &eps, 2.0);
                s.log_prob.sum() + (s.action * 0.7).sum()
            },
            &[mu.clone(), ls.clone()],
            1e-6,
        )
        .assert_within(1e-7, "rsample");
        check_gradients(
            |_, v| DiagGaussian::new(v[0], v[1]).entropy().sum(),
            &[mu, ls],
            1e-6,
        )
        .assert_within(1e-8, "entropy");
    }

    /// The reparameterised sample of TanhNormal(v[0], squash(v[1], −5, hi)) for noise `eps`.
    fn sample<'t>(v: &[Var<'t, f64>], eps: &[f64], hi: f64) -> TanhSample<'t, f64> {
        TanhNormal::new(v[0], squash_log_std(v[1], -5.0, hi)).rsample(eps)
    }

    #[test]
    fn forward_mode_tangents_match_finite_differences_and_reverse_mode() {
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let mu = Tensor::<f64>::randn(&[3, 2], &mut rng);
        let raw = Tensor::<f64>::randn(&[3, 2], &mut rng);
        let (tm, tr) = (
            Tensor::<f64>::randn(&[3, 2], &mut rng),
            Tensor::<f64>::randn(&[3, 2], &mut rng),
        );
        let mut eps = vec![0.0; 6];
        fill_standard_normal(&mut rng, &mut eps);
        // The per-row log-prob [3, 1] of a reparameterised sample, and the squashed action.
        let (inputs, tangents) = ([mu, raw], [tm, tr]);
        let (fd, dot) = check_jvp(
            |_, v| sample(v, &eps, -0.7).log_prob,
            &inputs,
            &tangents,
            1e-6,
            &mut rng,
        );
        fd.assert_within(1e-7, "JVP of log π");
        dot.assert_within(1e-10, "JVP vs VJP of log π");
        let (fd, dot) = check_jvp(
            |_, v| sample(v, &eps, 2.0).action,
            &inputs,
            &tangents,
            1e-6,
            &mut rng,
        );
        fd.assert_within(1e-7, "JVP of the action");
        dot.assert_within(1e-10, "JVP vs VJP of the action");
    }

    #[test]
    fn sample_statistics_match_the_distribution() {
        const N: usize = 20_000;
        let (mu, sigma) = (0.3f64, 0.5f64);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut eps = vec![0.0; N];
        fill_standard_normal(&mut rng, &mut eps);
        let tape = Tape::<f64>::new();
        let g = DiagGaussian::new(
            tape.constant(&Tensor::full(&[N, 1], mu)),
            tape.constant(&Tensor::full(&[N, 1], sigma.ln())),
        );
        let x = g.rsample(&eps).value();
        let mean = x.data().iter().sum::<f64>() / N as f64;
        let var = x.data().iter().map(|v| (v - mean).powi(2)).sum::<f64>() / N as f64;
        // 3σ bands: sd(mean) = σ/√N, sd(sample std) ≈ σ/√(2N).
        let n = N as f64;
        assert!((mean - mu).abs() < 3.0 * sigma / n.sqrt(), "mean {mean}");
        assert!(
            (var.sqrt() - sigma).abs() < 3.0 * sigma / (2.0 * n).sqrt(),
            "std {}",
            var.sqrt()
        );
        // The squashed samples: E[tanh u] by quadrature against the Monte-Carlo mean.
        let a = TanhNormal::new(g.mean(), g.log_std())
            .rsample(&eps)
            .action
            .value();
        let mc = a.data().iter().sum::<f64>() / n;
        let mc_sd = (a.data().iter().map(|v| (v - mc).powi(2)).sum::<f64>() / n).sqrt() / n.sqrt();
        let steps = 20_000;
        let (lo, hi) = (mu - 10.0 * sigma, mu + 10.0 * sigma);
        let h = (hi - lo) / steps as f64;
        let exact: f64 = (0..steps)
            .map(|k| {
                let u = lo + (k as f64 + 0.5) * h;
                u.tanh() * norm_logpdf(u, mu, sigma).exp() * h
            })
            .sum();
        assert!(
            (mc - exact).abs() < 3.0 * mc_sd,
            "E[tanh u]: {mc} vs {exact}"
        );
        assert!(a.data().iter().all(|v| v.abs() < 1.0));
    }
}
