//! Rolls out uniformly random torques on `pendulum` and prints each episode's return.
//!
//! `cargo run -p envs --release --example pendulum`

use envs::{EnvError, EnvOptions, Info, make};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const EPISODES: u64 = 5;

fn main() -> Result<(), EnvError> {
    let mut env = make("pendulum", &EnvOptions::default())?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut obs = vec![0.0; env.observation_dim()];
    let mut action = vec![0.0; env.action_dim()];
    let mut info = Info::new();
    let mut total = 0.0;
    for episode in 0..EPISODES {
        env.reset(Some(episode), &mut obs, &mut info)?;
        let (mut ret, mut len) = (0.0, 0);
        loop {
            env.action_space().sample(&mut rng, &mut action)?;
            let step = env.step(&action, &mut obs, &mut info)?;
            ret += step.reward;
            len += 1;
            if step.done() {
                break;
            }
        }
        println!("episode {episode}: return {ret:9.2} over {len} steps");
        total += ret;
    }
    println!(
        "mean return of random torques: {:.2}",
        total / EPISODES as f64
    );
    Ok(())
}
