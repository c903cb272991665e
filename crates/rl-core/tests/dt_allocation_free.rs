//! The Decision Transformer's batch-1 action allocates nothing once its scratch buffers have
//! grown: a full K = 20 context of the paper's configuration, acted on repeatedly, as in the
//! inference loop of docs/baselines.md §5.3.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rl_core::{DecisionTransformer, DtConfig, DtContext, DtScratch};
use std::sync::atomic::Ordering;

mod common;

use common::{ALLOCS, REGION};

#[global_allocator]
static GLOBAL: common::Counting = common::Counting;

#[test]
fn batch1_action_allocates_nothing_in_steady_state() {
    common::in_started_pool(steady_state);
}

fn steady_state() {
    let config = DtConfig::gym_expert();
    let (k, sd, ad) = (config.context_len, config.state_dim, config.act_dim);
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let model = DecisionTransformer::<f32>::new(config, &mut rng);
    let states: Vec<f32> = (0..k * sd).map(|i| (i as f32 * 0.37).sin()).collect();
    let actions: Vec<f32> = (0..k * ad).map(|i| (i as f32 * 0.11).cos()).collect();
    let rtg: Vec<f32> = (0..k).map(|i| 6.0 - 0.01 * i as f32).collect();
    let steps: Vec<usize> = (100..100 + k).collect();
    let mut scratch = DtScratch::default();
    let mut action = vec![0f32; ad];
    // Warm-up: the longest context grows the buffers (and faer's thread-local workspace).
    model
        .predict_action_into(&states, &actions, &rtg, &steps, &mut action, &mut scratch)
        .unwrap();
    let first = action.clone();
    let mut ctx = DtContext::new(&model, k);
    let mut a = vec![0f32; ad];
    REGION.store(true, Ordering::SeqCst);
    for len in [1, 7, k, k] {
        let s = k - len;
        model
            .predict_action_into(
                &states[s * sd..],
                &actions[s * ad..],
                &rtg[s..],
                &steps[s..],
                &mut action,
                &mut scratch,
            )
            .unwrap();
    }
    // The inference loop's rolling context, past K steps.
    ctx.reset(&states[..sd], 6.0).unwrap();
    for t in 0..k + 5 {
        ctx.act(&model, &mut a, &mut scratch).unwrap();
        let s = (t + 1) % k;
        ctx.advance(&a, 0.01, &states[s * sd..(s + 1) * sd])
            .unwrap();
    }
    REGION.store(false, Ordering::SeqCst);
    assert_eq!(ctx.len(), k);
    assert_eq!(
        ALLOCS.load(Ordering::SeqCst),
        0,
        "allocations in steady state"
    );
    assert_eq!(action, first, "the same context gives the same action");
    assert!(action.iter().all(|a| a.is_finite() && a.abs() < 1.0));
}
