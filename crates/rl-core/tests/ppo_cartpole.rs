//! PPO learns to balance continuous CartPole (terminations exercise GAE's no-bootstrap
//! branch). Its own test binary: it sets the process-wide portable kernel mode.

use envs::{EnvOptions, make};
use rl_core::{ActMode, PpoConfig, SuccessMeasure, evaluate_with, train_ppo};

/// Environment steps of each training run.
const STEPS: usize = 160_000;

/// PPO's defaults on continuous CartPole over three seeds, in the portable kernel mode (the same
/// numbers on every x86-64 CPU with AVX2): at least two of them balance the pole (deterministic
/// eval return ≥ 475 of 500, Gymnasium's `CartPole-v1` threshold) within 160 000 steps. At the
/// 80 000 steps this test used to train, the seeds' outcome hung on the kernels' rounding: all
/// three reached 500 with the AVX-512 kernels of the machine it was written on, but 363.7, 235.5
/// and 500 with the AVX2 ones; at 160 000 steps all three reach 500 with the AVX2 ones.
#[test]
#[cfg_attr(debug_assertions, ignore = "learning test: run with --release")]
fn ppo_balances_cartpole_continuous_on_two_of_three_seeds() {
    autodiff::kernels::set_kernel_mode(autodiff::kernels::KernelMode::Portable);
    let returns: Vec<(u64, f64, bool)> = std::thread::scope(|scope| {
        let runs: Vec<_> = [1u64, 2, 3]
            .into_iter()
            .map(|seed| {
                scope.spawn(move || {
                    let pool = rayon::ThreadPoolBuilder::new()
                        .num_threads(1)
                        .build()
                        .unwrap();
                    pool.install(|| balance_cartpole(seed))
                })
            })
            .collect();
        runs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (seed, ret, _) in &returns {
        eprintln!("cartpole-continuous seed {seed}: eval return {ret:.1}");
    }
    // Terminations (the pole falls) exercise the no-bootstrap branch of GAE.
    assert!(
        returns.iter().all(|r| r.2),
        "some training episode terminated"
    );
    let solved = returns.iter().filter(|r| r.1 >= 475.0).count();
    assert!(solved >= 2, "{solved} of 3 seeds reach 475: {returns:?}");
}

/// Trains PPO (defaults) for 80 000 steps on continuous CartPole from `seed`: the deterministic
/// eval return over 20 episodes, and whether some training episode terminated early.
fn balance_cartpole(seed: u64) -> (u64, f64, bool) {
    let mut env = make(
        "cartpole-continuous",
        &EnvOptions {
            seed,
            ..EnvOptions::default()
        },
    )
    .unwrap();
    let (mut agent, report) = train_ppo(
        env.as_mut(),
        &PpoConfig::default(),
        STEPS,
        seed,
        &mut |_| {},
    )
    .unwrap();
    let mut eval_env = make("cartpole-continuous", &EnvOptions::default()).unwrap();
    let eval = evaluate_with(
        eval_env.as_mut(),
        &mut agent,
        20,
        ActMode::Deterministic,
        7,
        SuccessMeasure::FinalStep,
    )
    .unwrap();
    let terminated = report.episodes.iter().any(|e| e.length < 500);
    (seed, eval.return_mean, terminated)
}
