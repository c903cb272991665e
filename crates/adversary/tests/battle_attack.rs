//! The BATTLE attacker driven through the `Attack` trait: perturbations stay in the budget after
//! every update and at every act, updates follow the schedule, save → load restores it exactly.

use adversary::{
    Attack, BattleAttack, BattleConfig, Budget, GaussianActor, Intention, Mapping, Norm,
    UpdateContext,
};
use autodiff::{Init, Mlp, MlpConfig};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rl_core::{ActMode, ReplayBuffer};

const OBS: usize = 6;
const ACT: usize = 2;

fn small_config(budget: Budget) -> BattleConfig {
    BattleConfig {
        budget,
        inner_frequency: 2,
        inner_steps: 2,
        outer_frequency: 4,
        batch_size: 32,
        hidden_dim: 16,
        hidden_depth: 2,
        ..BattleConfig::default()
    }
}

struct World {
    victim: GaussianActor<f32>,
    intention: GaussianActor<f32>,
    critics: [Mlp<f32>; 2],
    replay: ReplayBuffer,
}

fn world() -> World {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut q = MlpConfig::relu(OBS + ACT, 16, 2, 1);
    q.init = Init::Orthogonal { gain: 1.0 };
    let mut replay = ReplayBuffer::new(256, OBS, ACT).unwrap();
    for _ in 0..200 {
        let o: Vec<f32> = (0..OBS).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        let a: Vec<f32> = (0..ACT).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        replay.add(&o, &a, 0.0, &o, false, false).unwrap();
    }
    World {
        victim: GaussianActor::new("victim", OBS, ACT, 16, 2, [-5.0, 2.0], &mut rng),
        intention: GaussianActor::new("intention", OBS, ACT, 16, 2, [-5.0, 2.0], &mut rng),
        critics: [
            Mlp::new("q1", q.clone(), &mut rng),
            Mlp::new("q2", q, &mut rng),
        ],
        replay,
    }
}

/// The update context of step `step` over `w`'s replay buffer, victim and intention.
fn context<'a>(w: &'a World, step: u64, rng: &'a mut ChaCha8Rng) -> UpdateContext<'a> {
    UpdateContext {
        step,
        replay: &w.replay,
        victim: &w.victim,
        victim_log: None,
        intention: Some(Intention {
            actor: &w.intention,
            critics: [&w.critics[0], &w.critics[1]],
            temp: 0.1,
        }),
        rng,
    }
}

fn budgets() -> Vec<Budget> {
    vec![
        Budget::new(0.1, Norm::Linf),
        Budget::new(0.3, Norm::L2),
        Budget::new(0.5, Norm::L1),
        Budget {
            eps: 0.5,
            norm: Norm::L1,
            mapping: Mapping::Rescale,
            scale: Some(vec![1.0, 2.0, 0.5, 1.0, 1.0, 3.0]),
        },
    ]
}

#[test]
fn perturbations_stay_in_the_budget_after_every_update() {
    let w = world();
    for budget in budgets() {
        let mut attack = BattleAttack::new(OBS, small_config(budget.clone()), 1).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut delta = vec![0f32; OBS];
        let mut updates = 0;
        for step in 1..=12u64 {
            let mut ctx = context(&w, step, &mut rng);
            let losses = attack.update(&mut ctx).unwrap();
            if let Some(l) = &losses {
                updates += 1;
                assert!(l.get("inner_loss").is_some_and(f64::is_finite), "{l:?}");
                if step % 4 == 0 {
                    assert!(l.get("outer_loss").is_some_and(f64::is_finite), "{l:?}");
                }
            } else {
                assert!(step % 2 != 0, "step {step} should update");
            }
            for i in 0..50 {
                let obs: Vec<f32> = (0..OBS)
                    .map(|k| ((i * 7 + k) as f32 * 0.37).sin() * 3.0)
                    .collect();
                for mode in [ActMode::Deterministic, ActMode::Sample] {
                    attack.perturb(&obs, mode, &mut rng, &mut delta);
                    assert!(
                        budget.contains(&delta, 1e-5),
                        "{budget:?}: ‖δ‖ = {} after step {step}",
                        budget.norm_of(&delta)
                    );
                }
            }
        }
        assert_eq!(updates, 6);
    }
}

#[test]
fn inner_updates_reduce_the_inner_loss() {
    let w = world();
    let mut attack = BattleAttack::new(OBS, small_config(Budget::new(0.5, Norm::Linf)), 3).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let obs = autodiff::Tensor::<f32>::uniform(&[64, OBS], -1.0, 1.0, &mut rng);
    let intention = Intention {
        actor: &w.intention,
        critics: [&w.critics[0], &w.critics[1]],
        temp: 0.1,
    };
    let first = attack
        .inner_step(&w.victim, intention, &obs, 0)
        .unwrap()
        .loss;
    let mut last = first;
    for _ in 0..200 {
        last = attack
            .inner_step(&w.victim, intention, &obs, 0)
            .unwrap()
            .loss;
    }
    assert!(last < 0.9 * first, "inner loss {first} → {last}");
}

#[test]
fn save_load_round_trip_and_bad_checkpoints() {
    let w = world();
    let mut attack = BattleAttack::new(OBS, small_config(Budget::new(0.2, Norm::L2)), 5).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    for step in 1..=4 {
        let mut ctx = context(&w, step, &mut rng);
        attack.update(&mut ctx).unwrap();
    }
    let dir = tempfile::tempdir().unwrap();
    attack.save(dir.path()).unwrap();
    let mut restored =
        BattleAttack::new(OBS, small_config(Budget::new(0.2, Norm::L2)), 99).unwrap();
    restored.load(dir.path()).unwrap();
    let obs = [0.3f32, -0.2, 0.9, 0.1, -0.7, 0.4];
    let (mut a, mut b) = (vec![0f32; OBS], vec![0f32; OBS]);
    attack.perturb(&obs, ActMode::Deterministic, &mut rng, &mut a);
    restored.perturb(&obs, ActMode::Deterministic, &mut rng, &mut b);
    assert_eq!(a, b);
    for (p, q) in attack
        .weighting()
        .params()
        .iter()
        .zip(restored.weighting().params().iter())
    {
        assert_eq!(p.value, q.value);
    }
    // A checkpoint of another shape is refused, as is a corrupt file.
    let mut other =
        BattleAttack::new(OBS + 1, small_config(Budget::new(0.2, Norm::L2)), 1).unwrap();
    assert!(other.load(dir.path()).is_err());
    std::fs::write(
        dir.path().join("battle_attack.safetensors"),
        b"not a checkpoint",
    )
    .unwrap();
    let err = restored.load(dir.path()).unwrap_err();
    assert!(
        err.to_string().contains("battle_attack.safetensors"),
        "{err}"
    );
}

#[test]
fn bad_configs_are_refused() {
    let mut c = small_config(Budget::new(-1.0, Norm::L2));
    assert!(BattleAttack::new(OBS, c.clone(), 0).is_err());
    c.budget = Budget::new(0.1, Norm::L2);
    c.inner_frequency = 0;
    let e = BattleAttack::new(OBS, c, 0).unwrap_err();
    assert!(e.to_string().contains("inner_frequency"), "{e}");
}

#[test]
fn recycled_update_buffers_change_no_number() {
    // One attacker keeps its tape and batch buffers across updates; the other is cloned before
    // every update (a clone starts with empty buffers). Same seeds, same numbers, bit for bit.
    let w = world();
    let config = BattleConfig {
        outer_frequency: 3,
        ..small_config(Budget::new(0.3, Norm::L2))
    };
    let mut kept = BattleAttack::new(OBS, config.clone(), 7).unwrap();
    let mut fresh = kept.clone();
    let (mut rng_a, mut rng_b) = (ChaCha8Rng::seed_from_u64(8), ChaCha8Rng::seed_from_u64(8));
    for step in 1..=12u64 {
        for (attack, rng) in [(&mut kept, &mut rng_a), (&mut fresh, &mut rng_b)] {
            let mut ctx = context(&w, step, rng);
            attack.update(&mut ctx).unwrap();
        }
        fresh = fresh.clone();
    }
    let params = |a: &BattleAttack| -> Vec<Vec<u32>> {
        a.attacker()
            .params()
            .iter()
            .chain(a.weighting().params().iter())
            .map(|p| p.value.data().iter().map(|v| v.to_bits()).collect())
            .collect()
    };
    assert_eq!(params(&kept), params(&fresh));
}
