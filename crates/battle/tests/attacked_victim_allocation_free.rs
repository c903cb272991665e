//! The attacked victim's step (perturb, act, observe the reward) allocates nothing beyond what the
//! attack's own `perturb` does, once warm, for a SAC victim (the memory-victim mechanism adds no
//! allocation to its hot loop) and for a Decision Transformer victim (its context and action
//! buffers are reused). (`BattleAttack::perturb` is measured here as the baseline; it allocates
//! nothing itself, `crates/adversary/tests/battle_allocation_free.rs`.)

#[path = "../../rl-core/tests/common/mod.rs"]
mod counting;

use adversary::{BattleAttack, BattleConfig, DtVictim, DtVictimConfig, GaussianActor};
use battle::algorithm1::AttackedVictim;
use battle::dt_victim::AnyVictim;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rl_core::{ActMode, DecisionTransformer, Policy};
use std::sync::atomic::Ordering;

#[global_allocator]
static GLOBAL: counting::Counting = counting::Counting;

/// Allocations of the attack's `perturb` alone over the 60 steps of [`allocations`].
fn perturb_allocations(obs_dim: usize) -> u64 {
    use adversary::Attack;
    let mut attack = BattleAttack::new(obs_dim, BattleConfig::default(), 3).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (obs, mut delta) = (vec![0.2f32; obs_dim], vec![0.0f32; obs_dim]);
    let modes = [ActMode::Sample, ActMode::Deterministic];
    for t in 0..20 {
        attack.perturb(&obs, modes[t % 2], &mut rng, &mut delta);
    }
    counting::ALLOCS.store(0, Ordering::SeqCst);
    counting::REGION.store(true, Ordering::SeqCst);
    for t in 0..60 {
        attack.perturb(&obs, modes[t % 2], &mut rng, &mut delta);
    }
    counting::REGION.store(false, Ordering::SeqCst);
    counting::ALLOCS.load(Ordering::SeqCst)
}

/// Allocations during 60 steps (three episodes of 20) after a warm-up episode.
fn allocations(victim: &AnyVictim, obs_dim: usize, act_dim: usize) -> u64 {
    let mut attack = BattleAttack::new(obs_dim, BattleConfig::default(), 3).unwrap();
    let mut attacked = AttackedVictim::new(victim, &mut attack);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (obs, mut action) = (vec![0.2f32; obs_dim], vec![0.0f32; act_dim]);
    let mut episode = |attacked: &mut AttackedVictim<'_>, rng: &mut ChaCha8Rng| {
        attacked.episode_start();
        for t in 0..20 {
            let mode = if t % 2 == 0 {
                ActMode::Sample
            } else {
                ActMode::Deterministic
            };
            attacked.act(&obs, mode, rng, &mut action);
            attacked.observe_reward(0.5);
        }
    };
    episode(&mut attacked, &mut rng);
    counting::ALLOCS.store(0, Ordering::SeqCst);
    counting::REGION.store(true, Ordering::SeqCst);
    for _ in 0..3 {
        episode(&mut attacked, &mut rng);
    }
    counting::REGION.store(false, Ordering::SeqCst);
    counting::ALLOCS.load(Ordering::SeqCst)
}

#[test]
fn the_attacked_victims_step_allocates_only_what_the_attack_does() {
    counting::in_started_pool(compare_with_the_attack);
}

fn compare_with_the_attack() {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let sac = AnyVictim::Sac(GaussianActor::new(
        "victim",
        17,
        6,
        32,
        2,
        [-5.0, 2.0],
        &mut rng,
    ));
    let baseline = perturb_allocations(17);
    assert_eq!(allocations(&sac, 17, 6), baseline, "SAC victim");
    let fixture = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../rl-core/tests/fixtures/decision_transformer");
    let config = DtVictimConfig {
        state_mean: None,
        state_std: None,
        scale: 1000.0,
        target_return: 6000.0,
        context_len: 20,
    };
    let model = DecisionTransformer::from_pretrained(fixture).unwrap();
    let dt = AnyVictim::Dt(Box::new(DtVictim::new(model, &config).unwrap()));
    assert_eq!(allocations(&dt, 17, 6), baseline, "DT victim");
}
