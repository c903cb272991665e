//! BATTLE's hot paths allocate nothing once warm: the inner updates (π_α's Adam steps on eq. (6),
//! ten of them every 100 steps at batch 2048 in a paper run) and `perturb` (every attacked step),
//! for each budget map that needs no sort (the ℓ1 projection sorts its direction, and allocates).
//! The outer update (every 1000 steps) is not covered.

#[path = "../../rl-core/tests/common/mod.rs"]
mod counting;

use adversary::{
    Attack, BattleAttack, BattleConfig, Budget, GaussianActor, Intention, Mapping, Norm,
    UpdateContext,
};
use autodiff::{Init, Mlp, MlpConfig};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rl_core::{ActMode, ReplayBuffer};
use std::sync::atomic::Ordering;

#[global_allocator]
static GLOBAL: counting::Counting = counting::Counting;

const OBS: usize = 9;
const ACT: usize = 3;

/// Allocations counted while `f` runs.
fn counted(f: impl FnOnce()) -> u64 {
    counting::ALLOCS.store(0, Ordering::SeqCst);
    counting::REGION.store(true, Ordering::SeqCst);
    f();
    counting::REGION.store(false, Ordering::SeqCst);
    counting::ALLOCS.load(Ordering::SeqCst)
}

#[test]
fn inner_updates_and_perturb_allocate_nothing_once_warm() {
    counting::in_started_pool(check);
}

fn check() {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut q = MlpConfig::relu(OBS + ACT, 32, 2, 1);
    q.init = Init::Orthogonal { gain: 1.0 };
    let victim = GaussianActor::new("victim", OBS, ACT, 32, 2, [-5.0, 2.0], &mut rng);
    let intention = GaussianActor::new("intention", OBS, ACT, 32, 2, [-5.0, 2.0], &mut rng);
    let critics = [
        Mlp::new("q1", q.clone(), &mut rng),
        Mlp::new("q2", q, &mut rng),
    ];
    let mut replay = ReplayBuffer::new(512, OBS, ACT).unwrap();
    for _ in 0..400 {
        let o: Vec<f32> = (0..OBS).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        let a: Vec<f32> = (0..ACT).map(|_| rng.random_range(-1.0f32..1.0)).collect();
        replay.add(&o, &a, 0.0, &o, false, false).unwrap();
    }
    let budgets = [
        Budget::new(0.1, Norm::Linf),
        Budget::new(0.3, Norm::L2),
        Budget {
            eps: 0.5,
            norm: Norm::L1,
            mapping: Mapping::Rescale,
            scale: None,
        },
        Budget {
            eps: 0.2,
            norm: Norm::Linf,
            mapping: Mapping::Rescale,
            scale: Some(vec![1.0, 2.0, 0.5, 1.0, 1.0, 3.0, 1.0, 1.0, 0.25]),
        },
    ];
    for budget in budgets {
        let config = BattleConfig {
            budget: budget.clone(),
            inner_frequency: 2,
            inner_steps: 3,
            // No outer update in the counted steps (it allocates its look-ahead point).
            outer_frequency: 1_000,
            batch_size: 128,
            hidden_dim: 32,
            hidden_depth: 2,
            ..BattleConfig::default()
        };
        let mut attack = BattleAttack::new(OBS, config, 1).unwrap();
        let update = |attack: &mut BattleAttack, step: u64, rng: &mut ChaCha8Rng| {
            let mut ctx = UpdateContext {
                step,
                replay: &replay,
                victim: &victim,
                victim_log: None,
                intention: Some(Intention {
                    actor: &intention,
                    critics: [&critics[0], &critics[1]],
                    temp: 0.1,
                }),
                rng,
            };
            let losses = attack.update(&mut ctx).unwrap();
            assert!(losses.is_some(), "step {step} updates");
            // The losses are reported as a Vec of (name, value): dropped here, outside the count.
            losses
        };
        // Warm-up: the first update sizes every buffer (and its losses' Vec).
        drop(update(&mut attack, 2, &mut rng));
        let mut kept = Vec::with_capacity(8);
        let allocs = counted(|| {
            for step in [4u64, 6, 8, 10] {
                kept.push(update(&mut attack, step, &mut rng));
            }
        });
        // Each update reports its three losses in a Vec of its own: one allocation each.
        assert_eq!(
            allocs, 4,
            "{budget:?}: four inner updates allocated {allocs} times (4 are the reports)"
        );
        let obs: Vec<f32> = (0..OBS).map(|k| (k as f32 * 0.37).sin() * 3.0).collect();
        let mut delta = vec![0f32; OBS];
        for mode in [ActMode::Sample, ActMode::Deterministic] {
            attack.perturb(&obs, mode, &mut rng, &mut delta);
        }
        let allocs = counted(|| {
            for t in 0..50 {
                let mode = [ActMode::Sample, ActMode::Deterministic][t % 2];
                attack.perturb(&obs, mode, &mut rng, &mut delta);
            }
        });
        assert_eq!(
            allocs, 0,
            "{budget:?}: 50 perturbations allocated {allocs} times"
        );
        assert!(budget.contains(&delta, 1e-5), "{budget:?}");
    }
}
