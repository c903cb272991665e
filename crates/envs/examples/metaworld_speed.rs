//! Speed and expert check of the Meta-World tasks: random-action steps/s (one thread), reset time,
//! and the scripted experts' success over 50 seeded episodes.
//!
//! `cargo run -p envs --release --example metaworld_speed`

use std::time::Instant;

use envs::metaworld::{MAX_EPISODE_STEPS, expert_policy};
use envs::{Env, Info, MetaWorld, Task};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn main() {
    for task in Task::ALL {
        let mut env = MetaWorld::new(task, 0);
        let mut obs = vec![0.0_f32; env.observation_dim()];
        let mut action = [0.0_f32; 4];
        let mut info = Info::new();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let space = env.action_space().clone();
        env.reset(Some(0), &mut obs, &mut info).unwrap();
        let steps: u32 = 10_000;
        let mut reset_time = 0.0;
        let mut resets = 0;
        let t0 = Instant::now();
        for i in 1..=steps {
            space.sample(&mut rng, &mut action).unwrap();
            env.step(&action, &mut obs, &mut info).unwrap();
            if (i as usize).is_multiple_of(MAX_EPISODE_STEPS) {
                let r0 = Instant::now();
                env.reset(None, &mut obs, &mut info).unwrap();
                reset_time += r0.elapsed().as_secs_f64();
                resets += 1;
            }
        }
        let total = t0.elapsed().as_secs_f64() - reset_time;
        let mut successes = 0;
        let mut first = 0.0;
        let mut ret = 0.0;
        for seed in 0..50 {
            let mut policy = expert_policy(task);
            env.reset(Some(seed), &mut obs, &mut info).unwrap();
            let mut solved = None;
            for t in 0..MAX_EPISODE_STEPS {
                let a = policy(&obs);
                let s = env.step(&a, &mut obs, &mut info).unwrap();
                ret += s.reward;
                if solved.is_none() && info.get(Info::SUCCESS) == Some(1.0) {
                    solved = Some(t + 1);
                }
            }
            if let Some(t) = solved {
                successes += 1;
                first += t as f64;
            }
        }
        println!(
            "{:<14} {:>8.0} steps/s  reset {:.3} ms  expert {}/50 (first success step {:.1}, return {:.0})",
            task.name(),
            f64::from(steps) / total,
            1e3 * reset_time / f64::from(resets),
            successes,
            first / f64::from(successes.max(1)),
            ret / 50.0
        );
    }
}
