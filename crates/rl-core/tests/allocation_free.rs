//! Steady-state SAC work touches no heap: after warm-up, an update (critic, actor, temperature,
//! target EMA), a minibatch draw and an action allocate nothing, on any thread, inside a rayon
//! pool of one or two threads. (Called from outside a pool, every `rayon::join` goes through the
//! global pool's injector queue, which allocates a block per 63 jobs.)

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rl_core::{ActMode, Policy, ReplayBatch, ReplayBuffer, SacAgent, SacConfig};
use std::sync::atomic::Ordering;

mod common;

use common::{ALLOCS, REGION};

#[global_allocator]
static GLOBAL: common::Counting = common::Counting;

#[test]
fn sac_update_sampling_and_acting_allocate_nothing_in_steady_state() {
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        // faer's packing buffers are thread-local, created at a thread's first product: create
        // them on every pool thread first (a worker may otherwise run its first product only
        // later, whenever it first steals one).
        pool.broadcast(|_| first_product());
        let n = pool.install(steady_state_allocations);
        assert_eq!(
            n, 0,
            "{threads} thread(s): allocations in 20 steady-state steps"
        );
    }
}

/// Warm-up steps (the tapes and workspaces grow to size in the first).
const WARMUP: u64 = 3;

/// A batch-64 forward pass of a 64-wide MLP: 64×64×64 products through autodiff's GEMM.
fn first_product() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mlp = autodiff::Mlp::<f32>::new("m", autodiff::MlpConfig::relu(64, 64, 1, 64), &mut rng);
    let y = mlp.predict(&autodiff::Tensor::ones(&[64, 64]));
    assert!(y.all_finite());
}

/// Allocations during 20 steps (sample, update, two actions) after the warm-up.
fn steady_state_allocations() -> u64 {
    let (od, ad, b) = (11, 3, 128);
    let config = SacConfig {
        hidden_dim: 64,
        hidden_depth: 2,
        batch_size: b,
        ..SacConfig::default()
    };
    let mut agent = SacAgent::new(od, ad, config, 0).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut buf = ReplayBuffer::new(1000, od, ad).unwrap();
    for k in 0..1000 {
        let o = autodiff::Tensor::<f32>::randn(&[od], &mut rng);
        let a = autodiff::Tensor::<f32>::uniform(&[ad], -1.0, 1.0, &mut rng);
        buf.add(o.data(), a.data(), 0.1, o.data(), k % 100 == 99, false)
            .unwrap();
    }
    let mut batch = ReplayBatch::new(b, od, ad);
    let mut action = vec![0.0f32; ad];
    let obs = vec![0.1f32; od];
    let mut work = |step: u64| {
        buf.sample_into(&mut rng, &mut batch).unwrap();
        agent.update(&batch, step).unwrap();
        agent.act(&obs, ActMode::Sample, &mut rng, &mut action);
        agent.act(&obs, ActMode::Deterministic, &mut rng, &mut action);
    };
    for step in 0..WARMUP {
        work(step);
    }
    let before = ALLOCS.load(Ordering::SeqCst);
    REGION.store(true, Ordering::SeqCst);
    for step in WARMUP..WARMUP + 20 {
        work(step);
    }
    REGION.store(false, Ordering::SeqCst);
    ALLOCS.load(Ordering::SeqCst) - before
}
