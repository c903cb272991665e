//! The exact meta-gradient of [RAT] App. B (eqs. (10)–(12)) against central finite differences of
//! ω ↦ J_π(α − η·∇_α L_att(α; ω)), in f64 on small networks; the official batch-mean
//! approximation shown to differ; ∇_α L_att against finite differences.

use adversary::{
    Bilevel, Budget, GaussianActor, InnerConfig, Intention, KlForm, Mapping, Norm, OuterGradient,
    PerturbationForm, WeightingNet,
};
use autodiff::{Activation, Init, Mlp, MlpConfig, ParamStore, Tape, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const OBS: usize = 3;
const ACT: usize = 2;
const N: usize = 6;

struct World {
    victim: GaussianActor<f64>,
    intention_actor: GaussianActor<f64>,
    critics: [Mlp<f64>; 2],
    attacker: GaussianActor<f64>,
    weighting: WeightingNet<f64>,
    obs: Tensor<f64>,
    noise: Vec<f64>,
    history: adversary::HistoryBatch<f64>,
}

fn world(seed: u64) -> World {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let critic = |rng: &mut ChaCha8Rng, name: &str| {
        let mut c = MlpConfig::relu(OBS + ACT, 16, 2, 1);
        c.activation = Activation::Tanh;
        c.init = Init::Orthogonal { gain: 1.0 };
        Mlp::new(name, c, rng)
    };
    World {
        victim: GaussianActor::new("victim", OBS, ACT, 16, 2, [-5.0, 2.0], &mut rng),
        intention_actor: GaussianActor::new("intention", OBS, ACT, 16, 2, [-5.0, 2.0], &mut rng),
        critics: [critic(&mut rng, "q1"), critic(&mut rng, "q2")],
        attacker: GaussianActor::new("attacker", OBS, OBS, 16, 2, [-5.0, -0.7], &mut rng),
        weighting: WeightingNet::new(OBS, &mut rng),
        obs: Tensor::randn(&[N, OBS], &mut rng),
        noise: Tensor::<f64>::randn(&[N * OBS], &mut rng).into_vec(),
        history: adversary::HistoryBatch::empty(),
    }
}

fn problem<'a>(
    w: &'a World,
    weighting: &'a WeightingNet<f64>,
    budget: &'a Budget,
    inner: InnerConfig,
) -> Bilevel<'a, f64> {
    Bilevel {
        attacker: &w.attacker,
        weighting,
        victim: &w.victim,
        intention: Intention {
            actor: &w.intention_actor,
            critics: [&w.critics[0], &w.critics[1]],
            temp: 0.1,
        },
        budget,
        inner,
        history: &w.history,
    }
}

/// Φ(ω) = J_π(α − η ∇_α L_att(α; ω)).
fn phi(w: &World, omega: &ParamStore<f64>, budget: &Budget, inner: InnerConfig, eta: f64) -> f64 {
    let mut weighting = w.weighting.clone();
    weighting.params_mut().copy_values_from(omega);
    let p = problem(w, &weighting, budget, inner);
    let alpha_hat = p.look_ahead(w.attacker.params(), &w.obs, eta);
    let tape = Tape::new();
    adversary::outer_loss(&tape, &p, &alpha_hat, &w.obs, &w.noise).item()
}

fn dot(a: &[Tensor<f64>], b: &[Tensor<f64>]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| {
            x.data()
                .iter()
                .zip(y.data())
                .map(|(p, q)| p * q)
                .sum::<f64>()
        })
        .sum()
}

fn check_exact(budget: Budget, inner: InnerConfig, seed: u64) {
    let w = world(seed);
    let eta = 0.5;
    let p = problem(&w, &w.weighting, &budget, inner);
    let alpha = w.attacker.params();
    let alpha_hat = p.look_ahead(alpha, &w.obs, eta);
    let exact = p.meta_gradient(
        alpha,
        &alpha_hat,
        &w.obs,
        &w.noise,
        eta,
        OuterGradient::PerSample,
    );
    let official = p.meta_gradient(
        alpha,
        &alpha_hat,
        &w.obs,
        &w.noise,
        eta,
        OuterGradient::BatchMean,
    );

    let mut rng = ChaCha8Rng::seed_from_u64(seed + 100);
    let omega = w.weighting.params();
    let eps = 1e-5;
    let mut worst: f64 = 0.0;
    let mut official_gap: f64 = 0.0;
    for k in 0..4 {
        let dirs: Vec<Tensor<f64>> = omega
            .iter()
            .map(|p| Tensor::randn(p.value.dims(), &mut rng))
            .collect();
        let refs: Vec<&Tensor<f64>> = dirs.iter().collect();
        let fd = (phi(&w, &omega.offset(&refs, eps), &budget, inner, eta)
            - phi(&w, &omega.offset(&refs, -eps), &budget, inner, eta))
            / (2.0 * eps);
        let analytic = dot(&exact.omega_grads, &dirs);
        let rel = (analytic - fd).abs() / fd.abs().max(1e-12);
        worst = worst.max(rel);
        let off = dot(&official.omega_grads, &dirs);
        official_gap = official_gap.max((off - fd).abs() / fd.abs().max(1e-12));
        assert!(
            fd.abs() > 1e-9,
            "direction {k}: the meta-gradient must not vanish here ({fd:e})"
        );
    }
    assert!(
        worst < 1e-3,
        "{budget:?} {inner:?}: exact meta-gradient relative error {worst:e}"
    );
    assert!(
        official_gap > 1e-2,
        "the batch-mean approximation should differ from the exact gradient (gap {official_gap:e})"
    );
    // f(s) varies across the batch: what the batch mean throws away.
    let mean = exact.f.iter().sum::<f64>() / N as f64;
    let spread = exact.f.iter().map(|v| (v - mean).abs()).fold(0.0, f64::max);
    assert!(
        spread > 1e-3 * mean.abs().max(1e-9),
        "f(s) should vary: {:?}",
        exact.f
    );
    assert!(
        official
            .f
            .iter()
            .all(|&v| (v - mean).abs() < 1e-12 * (1.0 + mean.abs())),
        "batch mean f̄ = mean f(s)"
    );
}

#[test]
fn exact_meta_gradient_matches_finite_differences() {
    let l2 = Budget::new(0.3, Norm::L2);
    check_exact(l2.clone(), InnerConfig::default(), 1);
    let linf = Budget::new(0.3, Norm::Linf);
    check_exact(linf, InnerConfig::default(), 2);
    let official = InnerConfig {
        kl: KlForm::AsCoded,
        perturbation: PerturbationForm::UnprojectedLinf,
    };
    let l1 = Budget {
        eps: 0.3,
        norm: Norm::L1,
        mapping: Mapping::Rescale,
        scale: None,
    };
    check_exact(l1, official, 3);
}

#[test]
fn inner_gradient_matches_finite_differences() {
    let w = world(7);
    let budget = Budget::new(0.3, Norm::L2);
    for inner in [
        InnerConfig::default(),
        InnerConfig {
            kl: KlForm::AsCoded,
            perturbation: PerturbationForm::UnprojectedLinf,
        },
    ] {
        let p = problem(&w, &w.weighting, &budget, inner);
        let alpha = w.attacker.params();
        let (_, g) = p.inner_gradient(alpha, &w.obs);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        for _ in 0..3 {
            let dirs: Vec<Tensor<f64>> = alpha
                .iter()
                .map(|p| Tensor::randn(p.value.dims(), &mut rng))
                .collect();
            let refs: Vec<&Tensor<f64>> = dirs.iter().collect();
            let eps = 1e-6;
            let (lp, _) = p.inner_gradient(&alpha.offset(&refs, eps), &w.obs);
            let (lm, _) = p.inner_gradient(&alpha.offset(&refs, -eps), &w.obs);
            let fd = (lp - lm) / (2.0 * eps);
            let analytic = dot(&g, &dirs);
            assert!(
                (analytic - fd).abs() <= 1e-6 * (1.0 + fd.abs()),
                "{inner:?}: {analytic} vs {fd}"
            );
        }
    }
}

#[test]
fn per_sample_f_is_the_directional_derivative_of_each_kl() {
    // f(s) from one forward-mode pass equals, sample by sample, the reverse-mode ⟨g, ∇KL_s⟩.
    let w = world(11);
    let budget = Budget::new(0.2, Norm::Linf);
    let p = problem(&w, &w.weighting, &budget, InnerConfig::default());
    let alpha = w.attacker.params();
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let g: Vec<Tensor<f64>> = alpha
        .iter()
        .map(|p| Tensor::randn(p.value.dims(), &mut rng))
        .collect();
    let f = p.per_sample_f(alpha, &g, &w.obs);
    for s in 0..N {
        let tape = Tape::new();
        let kl = adversary::inner_kl(&tape, &p, alpha, &w.obs);
        let mut onehot = vec![0.0; N];
        onehot[s] = 1.0;
        kl.backward_with(&onehot);
        let grads: Vec<Tensor<f64>> = alpha.iter().map(|q| tape.param_grad(q).unwrap()).collect();
        let r = dot(&grads, &g);
        assert!(
            (f[s] - r).abs() < 1e-10 * (1.0 + r.abs()),
            "sample {s}: {} vs {r}",
            f[s]
        );
    }
}
