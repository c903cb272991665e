//! SAC on `pendulum` (Gymnasium Pendulum-v1, torque rescaled to [-1, 1]): trains for 15 000
//! steps with a pendulum-sized configuration, prints each evaluation, saves the agent and loads
//! it back.
//!
//! `cargo run -p rl-core --release --example sac_pendulum [seed]`

use envs::{Env, EnvOptions, RescaleAction, make};
use rl_core::{ActMode, SacConfig, SacTrainConfig, evaluate, load_agent, save_agent, train_sac};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let seed: u64 = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(0);
    let mut env = RescaleAction::new(make("pendulum", &EnvOptions::default())?)?;
    // Pendulum-sized SAC: 2×64 networks, batch 256, lr 1e-3; the rest is the victim's config.
    let config = SacTrainConfig {
        sac: SacConfig {
            hidden_dim: 64,
            hidden_depth: 2,
            batch_size: 256,
            actor_lr: 1e-3,
            critic_lr: 1e-3,
            temp_lr: 1e-3,
            ..SacConfig::victim()
        },
        task: "pendulum".into(),
        num_train_steps: 15_000,
        num_seed_steps: 1000,
        learning_starts: 1000,
        replay_buffer_capacity: 15_000,
        eval_frequency: 3000,
        num_eval_episodes: 10,
        ..SacTrainConfig::default()
    };
    println!("{}", serde_json::to_string_pretty(&config)?);
    let (mut agent, report) = train_sac(&mut env, &config, seed, &mut |p| {
        if let Some(e) = p.eval {
            let update = p
                .update
                .map(|u| format!("critic loss {:.3}, temp {:.4}", u.critic_loss, u.temp));
            println!(
                "step {:>6}: eval return {:8.1} ± {:5.1}  ({}, {:.1} s)",
                p.step,
                e.return_mean,
                e.return_std,
                update.unwrap_or_default(),
                p.wall_s
            );
        }
    })?;
    println!(
        "{} steps, {} episodes, {} updates in {:.1} s; last training return {:.1}",
        report.steps,
        report.episodes,
        report.updates,
        report.wall_s,
        report.episode_returns.last().copied().unwrap_or(f64::NAN)
    );
    let final_eval = evaluate(&mut env, &mut agent, 10, ActMode::Deterministic, 12345)?;
    println!(
        "final: return {:.1} ± {:.1} over 10 episodes",
        final_eval.return_mean, final_eval.return_std
    );

    let dir = std::env::temp_dir().join(format!("sac_pendulum_seed{seed}"));
    save_agent(&agent, &dir, "pendulum")?;
    let mut loaded = load_agent(&dir, env.observation_dim(), env.action_dim())?;
    let again = evaluate(&mut env, &mut loaded, 10, ActMode::Deterministic, 12345)?;
    assert_eq!(again.returns, final_eval.returns);
    println!(
        "saved to {} and reloaded: identical evaluation",
        dir.display()
    );
    Ok(())
}
