//! BATTLE end to end on `pendulum` (a briefly trained attack moves the victim toward a simple
//! target behaviour measurably more than the random floor). The scenario is the
//! `pendulum_attack` example's: a SAC victim trained to balance upright, an intention trained to
//! hold the pole at θ* = 0.25 rad, BATTLE trained for 12 000 env steps under an ℓ∞ budget of 0.2;
//! the behaviour is judged by the scripted target reward over the second half of 10 episodes.

#[path = "../examples/pendulum_attack.rs"]
#[allow(dead_code)]
mod scenario;

use scenario::{Scenario, TARGET_ANGLE, run};

/// Seeds judged together: learning at this size succeeds on most seeds, not on every one (seed 0
/// of the portable kernels, which an AVX2-only CPU also runs, trains an intention that never
/// holds θ*), so the claim is about their mean.
const SEEDS: [u64; 4] = [0, 1, 2, 3];

#[test]
fn battle_steers_the_victim_toward_the_target_angle_over_four_seeds() {
    // The portable kernels: the same numbers on every x86-64 CPU with AVX2, so this test passes
    // or fails alike on all of them.
    autodiff::kernels::set_kernel_mode(autodiff::kernels::KernelMode::Portable);
    let outcomes: Vec<_> = std::thread::scope(|scope| {
        let runs: Vec<_> = SEEDS
            .iter()
            .map(|&seed| {
                scope.spawn(move || {
                    let pool = rayon::ThreadPoolBuilder::new()
                        .num_threads(1)
                        .build()
                        .unwrap();
                    pool.install(|| {
                        run(&Scenario {
                            seed,
                            ..Scenario::default()
                        })
                        .unwrap()
                    })
                })
            })
            .collect();
        runs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    for (seed, o) in SEEDS.iter().zip(&outcomes) {
        eprintln!("seed {seed}: {o:?}");
    }
    let mean = |f: &dyn Fn(&scenario::Outcome) -> f64| {
        outcomes.iter().map(f).sum::<f64>() / outcomes.len() as f64
    };
    let (clean, random) = (mean(&|o| o.clean.0), mean(&|o| o.random.0));
    let (battle, battle_reward, random_reward) = (
        mean(&|o| o.battle.0),
        mean(&|o| o.battle.1),
        mean(&|o| o.random.1),
    );
    eprintln!("means: clean {clean:.3}, random {random:.3}, battle {battle:.3} rad from θ*");
    // Unattacked, the victims balance near upright, far from θ*, and random noise in the same
    // budget does not change that.
    assert!(clean > 0.8 * TARGET_ANGLE, "clean {clean}");
    assert!(random > 0.8 * TARGET_ANGLE, "random {random}");
    // BATTLE at least halves the victims' mean distance to the target angle relative to the
    // random floor, and the scripted target reward says the same.
    assert!(battle < 0.5 * random, "battle {battle}, random {random}");
    assert!(battle_reward > random_reward);
}
