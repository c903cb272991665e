//! An episode is a pure function of its reset seed and its actions: whatever ran before the reset
//! (contacts, solver warm starts, islands, the arm's IK state, another seed's episode) leaves no
//! trace. Checked bit for bit on every Sawyer task against a freshly built env.

use envs::metaworld::{MAX_EPISODE_STEPS, expert_policy};
use envs::{Env, Info, MetaWorld, Task};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Observation and reward bits of one episode from `reset(Some(seed))`: the task's scripted
/// expert for the first `expert_steps` steps (contacts with the object), then seeded random
/// actions.
fn episode_bits(env: &mut MetaWorld, task: Task, seed: u64, expert_steps: usize) -> Vec<u32> {
    let mut obs = [0.0_f32; 39];
    let mut info = Info::new();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
    let space = env.action_space().clone();
    let mut expert = expert_policy(task);
    let mut action = [0.0_f32; 4];
    env.reset(Some(seed), &mut obs, &mut info).unwrap();
    let mut bits: Vec<u32> = obs.iter().map(|v| v.to_bits()).collect();
    for t in 0..MAX_EPISODE_STEPS {
        if t < expert_steps {
            action = expert(&obs);
        } else {
            space.sample(&mut rng, &mut action).unwrap();
        }
        let s = env.step(&action, &mut obs, &mut info).unwrap();
        bits.extend(obs.iter().map(|v| v.to_bits()));
        bits.push(s.reward.to_bits() as u32);
        bits.push((s.reward.to_bits() >> 32) as u32);
    }
    bits
}

/// Episode `k` (seed 7) run first on a new env, and after two episodes of other seeds that end in
/// contact with the object, and after an episode of the same seed cut short mid-contact.
#[test]
fn an_episode_depends_on_its_seed_and_actions_alone() {
    for task in Task::ALL {
        let fresh = episode_bits(&mut MetaWorld::new(task, 0), task, 7, 120);

        let mut env = MetaWorld::new(task, 0);
        let _ = episode_bits(&mut env, task, 3, MAX_EPISODE_STEPS);
        let _ = episode_bits(&mut env, task, 4, 250);
        let after_others = episode_bits(&mut env, task, 7, 120);
        assert!(
            fresh == after_others,
            "{task:?}: episode differs after other episodes (first differing value {})",
            fresh
                .iter()
                .zip(&after_others)
                .position(|(a, b)| a != b)
                .unwrap_or(usize::MAX)
        );

        // Cut short while the expert pushes the object: the next reset must clear every contact.
        let mut env = MetaWorld::new(task, 1);
        let mut obs = [0.0_f32; 39];
        let mut info = Info::new();
        let mut expert = expert_policy(task);
        env.reset(Some(7), &mut obs, &mut info).unwrap();
        for _ in 0..90 {
            let a = expert(&obs);
            env.step(&a, &mut obs, &mut info).unwrap();
        }
        let after_cut = episode_bits(&mut env, task, 7, 120);
        assert!(
            fresh == after_cut,
            "{task:?}: episode differs after a cut episode"
        );
    }
}
