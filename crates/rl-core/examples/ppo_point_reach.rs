//! PPO ([PPO] Schulman et al. 2017, as the ATLA code runs it) on `point-reach`: train, evaluate
//! the deterministic policy, save and reload it.
//!
//! `cargo run -p rl-core --release --example ppo_point_reach -- [total_steps] [seed]`
//! (defaults 100 000 steps, seed 1). Prints one line per iteration, then the evaluation over 100
//! episodes (return and final-step success, which the random policy's −80 / 0 % and the PD
//! controller's −6 / 100 % bracket).

use envs::{EnvOptions, make};
use rl_core::{ActMode, PpoAgent, PpoConfig, SuccessMeasure, evaluate_with, train_ppo};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let total_steps: usize = args.next().map_or(Ok(100_000), |s| s.parse())?;
    let seed: u64 = args.next().map_or(Ok(1), |s| s.parse())?;
    let mut env = make(
        "point-reach",
        &EnvOptions {
            seed,
            ..EnvOptions::default()
        },
    )?;
    let config = PpoConfig::default();
    println!("{}", serde_json::to_string(&config)?);

    let (mut agent, report) = train_ppo(env.as_mut(), &config, total_steps, seed, &mut |p| {
        println!(
            "iter {:>3}/{} step {:>7}  return {:>8.2}  success {:>5.2}  v_loss {:.4}  kl {:.5}  clipfrac {:.3}  std {:.3}  ev {:.3}  {:.0} sps",
            p.iteration,
            p.num_iterations,
            p.global_step,
            p.mean_return.unwrap_or(f64::NAN),
            p.success_rate.unwrap_or(f64::NAN),
            p.stats.value_loss,
            p.stats.approx_kl,
            p.stats.clip_fraction,
            p.stats.mean_std,
            p.stats.explained_variance,
            p.steps_per_second
        );
    })?;
    println!(
        "trained {} steps in {:.1} s",
        report.global_steps, report.wall_seconds
    );

    let mut eval_env = make("point-reach", &EnvOptions::default())?;
    let eval = evaluate_with(
        eval_env.as_mut(),
        &mut agent,
        100,
        ActMode::Deterministic,
        seed + 1000,
        SuccessMeasure::FinalStep,
    )?;
    println!(
        "deterministic eval (100 episodes): return {:.2} ± {:.2}, final-step success {:.0} %",
        eval.return_mean,
        eval.return_std,
        100.0 * eval.success_rate
    );

    let dir = std::env::temp_dir().join(format!("ppo_point_reach_{seed}"));
    agent.save(&dir, "point-reach")?;
    let mut loaded = PpoAgent::load(&dir, eval_env.observation_dim(), eval_env.action_dim())?;
    let again = evaluate_with(
        eval_env.as_mut(),
        &mut loaded,
        100,
        ActMode::Deterministic,
        seed + 1000,
        SuccessMeasure::FinalStep,
    )?;
    assert_eq!(
        again.returns, eval.returns,
        "a reloaded agent acts identically"
    );
    println!("saved and reloaded {}", dir.display());
    Ok(())
}
