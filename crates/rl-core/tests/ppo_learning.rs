//! Learning checks of PPO ([PPO] Schulman et al. 2017, as the ATLA code runs it): fixed seeds,
//! stated thresholds, deterministic evaluation on fresh episodes. Release only (`cargo test -p
//! rl-core --release`); each run takes about 10 s on one core.
//!
//! Thresholds and why:
//! * `point-reach`: the task's own "solved" bar (envs `PointReach` docs): final-step success in
//!   ≥ 90 % of 100 deterministic episodes and a mean return above −15. Uniform random actions get
//!   0 % and ≈ −80.6, the PD controller 100 % and ≈ −6. At 100 k steps seeds 1–4 reached
//!   100 % and −6.6 … −8.0 with the defaults.
//! * `cartpole-continuous` (`tests/ppo_cartpole.rs`): Gymnasium's `CartPole-v1` reward threshold
//!   475 (mean of 20 deterministic episodes, max 500) on two of three seeds.

use envs::{EnvOptions, make};
use rl_core::{
    ActMode, GaeBootstrap, PpoConfig, PpoProgress, SuccessMeasure, ValueOptimizer, evaluate_with,
    train_ppo,
};

fn log(p: &PpoProgress) {
    if p.iteration.is_multiple_of(10) || p.iteration == p.num_iterations {
        eprintln!(
            "iter {:>3}/{} step {:>6} return {:>8.2} success {:?} kl {:.4} std {:.3}",
            p.iteration,
            p.num_iterations,
            p.global_step,
            p.mean_return.unwrap_or(f64::NAN),
            p.success_rate,
            p.stats.approx_kl,
            p.stats.mean_std
        );
    }
}

fn solves_point_reach(config: &PpoConfig, seed: u64) {
    let mut env = make(
        "point-reach",
        &EnvOptions {
            seed,
            ..EnvOptions::default()
        },
    )
    .unwrap();
    let (mut agent, report) = train_ppo(env.as_mut(), config, 100_000, seed, &mut log).unwrap();
    let mut eval_env = make("point-reach", &EnvOptions::default()).unwrap();
    let eval = evaluate_with(
        eval_env.as_mut(),
        &mut agent,
        100,
        ActMode::Deterministic,
        1000 + seed,
        SuccessMeasure::FinalStep,
    )
    .unwrap();
    eprintln!(
        "point-reach seed {seed}: {} steps in {:.1} s; eval return {:.2} ± {:.2}, final-step success {:.2}",
        report.global_steps,
        report.wall_seconds,
        eval.return_mean,
        eval.return_std,
        eval.success_rate
    );
    assert!(eval.success_reported);
    assert!(eval.success_rate >= 0.9, "success {}", eval.success_rate);
    assert!(eval.return_mean > -15.0, "return {}", eval.return_mean);
}

#[test]
#[cfg_attr(debug_assertions, ignore = "learning test: run with --release")]
fn ppo_defaults_solve_point_reach() {
    solves_point_reach(&PpoConfig::default(), 1);
}

#[test]
#[cfg_attr(debug_assertions, ignore = "learning test: run with --release")]
fn ppo_atla_bootstrap_with_shared_optimizer_solves_point_reach() {
    // The other branches of the config: ATLA's GAE/value-mask convention, one CleanRL-style
    // shared loss (vf_coef 0.25 = CleanRL's 0.5 · ½) and gradient clipping 0.5.
    let config = PpoConfig {
        gae_bootstrap: GaeBootstrap::AtlaCode,
        value_optimizer: ValueOptimizer::Shared,
        vf_coef: 0.25,
        max_grad_norm: Some(0.5),
        ..PpoConfig::default()
    };
    solves_point_reach(&config, 2);
}
