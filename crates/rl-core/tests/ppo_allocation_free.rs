//! Steady-state PPO work touches no heap: after warm-up, a rollout step (sample + value), a full
//! update (shuffles, minibatch gathers, tape, Adam) and acting as a [`Policy`] allocate nothing.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rl_core::{ActMode, Policy, PpoConfig, PpoLearner, StepEnd};
use std::sync::atomic::Ordering;

mod common;

use common::{ALLOCS, REGION};

#[global_allocator]
static GLOBAL: common::Counting = common::Counting;

#[test]
fn ppo_rollout_update_and_acting_allocate_nothing_in_steady_state() {
    common::in_started_pool(steady_state);
}

fn steady_state() {
    let (od, ad) = (6, 2);
    let config = PpoConfig {
        num_steps: 256,
        num_minibatches: 8,
        update_epochs: 2,
        max_grad_norm: Some(0.5),
        ..PpoConfig::default()
    };
    let mut learner = PpoLearner::new(od, ad, &config, 0).unwrap();
    let mut buffer = learner.new_buffer();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut agent = learner.to_agent(None, &envs::BoxSpace::uniform(ad, -1.0, 1.0).unwrap());
    let mut obs = vec![0.0f32; od];
    let mut action = vec![0.0f32; ad];
    let mut iteration = |learner: &mut PpoLearner| {
        buffer.clear();
        for t in 0..256 {
            obs.iter_mut()
                .enumerate()
                .for_each(|(j, o)| *o = ((t * (j + 1)) % 7) as f32 / 7.0);
            let (log_prob, value) = learner.sample_action(&obs, &mut rng, &mut action);
            let end = match t % 100 {
                99 => StepEnd::Truncated {
                    final_value: learner.value(&obs),
                },
                49 => StepEnd::Terminated,
                _ => StepEnd::Continue,
            };
            buffer.push(&obs, &action, log_prob, -action[0].abs(), value, end);
        }
        learner.finish_rollout(&mut buffer, &obs);
        learner.update(&buffer).unwrap();
        agent.act(&obs, ActMode::Sample, &mut rng, &mut action);
        agent.act(&obs, ActMode::Deterministic, &mut rng, &mut action);
        agent.value(&obs);
    };
    iteration(&mut learner);
    REGION.store(true, Ordering::SeqCst);
    for _ in 0..3 {
        iteration(&mut learner);
    }
    REGION.store(false, Ordering::SeqCst);
    assert_eq!(
        ALLOCS.load(Ordering::SeqCst),
        0,
        "allocations in 3 steady-state iterations"
    );
}
