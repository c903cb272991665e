//! BATTLE end to end on `pendulum` (a briefly trained attack moves the victim toward a simple
//! target behaviour measurably more than the random floor). The scenario is the
//! `pendulum_attack` example's: a SAC victim trained to balance upright, an intention trained to
//! hold the pole at θ* = 0.25 rad, BATTLE trained for 12 000 env steps under an ℓ∞ budget of 0.2;
//! the behaviour is judged by the scripted target reward over the second half of 10 episodes.

#[path = "../examples/pendulum_attack.rs"]
#[allow(dead_code)]
mod scenario;

use scenario::{Scenario, TARGET_ANGLE, run};

fn check(seed: u64) {
    let o = run(&Scenario {
        seed,
        ..Scenario::default()
    })
    .unwrap();
    eprintln!("seed {seed}: {o:?}");
    // Unattacked, the victim balances near upright, far from θ*, and random noise in the same
    // budget does not change that.
    assert!(o.clean.0 > 0.8 * TARGET_ANGLE, "seed {seed}: {o:?}");
    assert!(o.random.0 > 0.8 * TARGET_ANGLE, "seed {seed}: {o:?}");
    // BATTLE at least halves the victim's distance to the target angle relative to the random
    // floor, and the scripted target reward says the same.
    assert!(o.battle.0 < 0.5 * o.random.0, "seed {seed}: {o:?}");
    assert!(o.battle.1 > o.random.1, "seed {seed}: {o:?}");
}

#[test]
fn battle_steers_the_victim_toward_the_target_angle_seed_0() {
    check(0);
}

#[test]
fn battle_steers_the_victim_toward_the_target_angle_seed_1() {
    check(1);
}
