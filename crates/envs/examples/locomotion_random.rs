//! Random-policy statistics of `half-cheetah` and `walker2d`: return and episode length of a
//! uniform random policy over seeded episodes (through the registry, 1000-step time limit), and
//! the steps per second of that loop (one thread, resets included).
//!
//! `cargo run -p envs --release --example locomotion_random [-- EPISODES]` (default 100).
//! Episode `k` resets with seed `k`; actions come from a ChaCha8 generator seeded with `1000 + k`.

use std::time::Instant;

use envs::{Env, EnvOptions, Info, Robot, make};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn mean_std(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let episodes: u64 = match std::env::args().nth(1) {
        Some(a) => a.parse()?,
        None => 100,
    };
    println!(
        "task          episodes  return mean ± std      length mean ± std  (min..max)  steps/s"
    );
    for robot in Robot::ALL {
        let mut env = make(robot.name(), &EnvOptions::default())?;
        let (mut obs, mut info) = (vec![0.0_f32; env.observation_dim()], Info::new());
        let mut action = vec![0.0_f32; env.action_dim()];
        let space = env.action_space().clone();
        let (mut returns, mut lengths) = (Vec::new(), Vec::new());
        let mut steps = 0_u64;
        let t0 = Instant::now();
        for k in 0..episodes {
            let mut rng = ChaCha8Rng::seed_from_u64(1000 + k);
            env.reset(Some(k), &mut obs, &mut info)?;
            let (mut ret, mut len) = (0.0, 0_u64);
            loop {
                space.sample(&mut rng, &mut action)?;
                let step = env.step(&action, &mut obs, &mut info)?;
                ret += step.reward;
                len += 1;
                if step.done() {
                    break;
                }
            }
            steps += len;
            returns.push(ret);
            lengths.push(len as f64);
        }
        let secs = t0.elapsed().as_secs_f64();
        let (rm, rs) = mean_std(&returns);
        let (lm, ls) = mean_std(&lengths);
        let lmin = lengths.iter().copied().fold(f64::INFINITY, f64::min);
        let lmax = lengths.iter().copied().fold(0.0, f64::max);
        println!(
            "{:<13} {episodes:>8}  {rm:>9.1} ± {rs:<9.1}  {lm:>7.1} ± {ls:<6.1} ({lmin}..{lmax})  {:.0}",
            robot.name(),
            steps as f64 / secs
        );
    }
    Ok(())
}
