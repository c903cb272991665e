//! Compares uniformly random forces with a linear feedback controller on `cartpole-continuous`.
//!
//! `cargo run -p envs --release --example cartpole_continuous`

use envs::{Env, EnvError, EnvOptions, Info, make};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const EPISODES: u64 = 100;

/// Mean return of `policy` over `EPISODES` seeded episodes.
fn mean_return(
    env: &mut dyn Env,
    mut policy: impl FnMut(&[f32], &mut [f32]) -> Result<(), EnvError>,
) -> Result<f64, EnvError> {
    let mut obs = vec![0.0; env.observation_dim()];
    let mut action = vec![0.0; env.action_dim()];
    let mut info = Info::new();
    let mut ret = 0.0;
    for episode in 0..EPISODES {
        env.reset(Some(episode), &mut obs, &mut info)?;
        loop {
            policy(&obs, &mut action)?;
            let step = env.step(&action, &mut obs, &mut info)?;
            ret += step.reward;
            if step.done() {
                break;
            }
        }
    }
    Ok(ret / EPISODES as f64)
}

fn main() -> Result<(), EnvError> {
    let mut env = make("cartpole-continuous", &EnvOptions::default())?;
    let space = env.action_space().clone();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let random = mean_return(env.as_mut(), |_, a| space.sample(&mut rng, a))?;
    println!("random:   mean return {random:6.1} (solved: ≥ 475)");
    // obs = [x, ẋ, θ, θ̇]: push the cart under the falling pole.
    let feedback = mean_return(env.as_mut(), |o, a| {
        a[0] = (0.1 * (o[0] + 1.5 * o[1] + 18.0 * o[2] + 3.0 * o[3])).clamp(-1.0, 1.0);
        Ok(())
    })?;
    println!("feedback: mean return {feedback:6.1}");
    Ok(())
}
