//! Compares uniformly random forces with a proportional-derivative controller on `point-reach`.
//!
//! `cargo run -p envs --release --example point_reach`

use envs::{Env, EnvError, EnvOptions, Info, make};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const EPISODES: u64 = 100;

/// Mean return and final-step success rate of `policy` over `EPISODES` seeded episodes.
fn evaluate(
    env: &mut dyn Env,
    mut policy: impl FnMut(&[f32], &mut [f32]) -> Result<(), EnvError>,
) -> Result<(f64, f64), EnvError> {
    let mut obs = vec![0.0; env.observation_dim()];
    let mut action = vec![0.0; env.action_dim()];
    let mut info = Info::new();
    let (mut ret, mut success) = (0.0, 0.0);
    for episode in 0..EPISODES {
        env.reset(Some(episode), &mut obs, &mut info)?;
        loop {
            policy(&obs, &mut action)?;
            let step = env.step(&action, &mut obs, &mut info)?;
            ret += step.reward;
            if step.done() {
                success += info.get(Info::SUCCESS).unwrap_or(0.0);
                break;
            }
        }
    }
    Ok((ret / EPISODES as f64, success / EPISODES as f64))
}

fn main() -> Result<(), EnvError> {
    let mut env = make("point-reach", &EnvOptions::default())?;
    let space = env.action_space().clone();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let (ret, success) = evaluate(env.as_mut(), |_, a| space.sample(&mut rng, a))?;
    println!(
        "random: mean return {ret:7.2}, final success {:5.1} %",
        100.0 * success
    );
    // obs = [p, v, g − p]: push towards the goal, brake with the velocity.
    let (ret, success) = evaluate(env.as_mut(), |o, a| {
        a[0] = (3.0 * o[4] - o[2]).clamp(-1.0, 1.0);
        a[1] = (3.0 * o[5] - o[3]).clamp(-1.0, 1.0);
        Ok(())
    })?;
    println!(
        "PD:     mean return {ret:7.2}, final success {:5.1} %",
        100.0 * success
    );
    Ok(())
}
