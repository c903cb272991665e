//! The PPO run of `battle train-victim` (`algo = "ppo"`): whole PPO iterations
//! ([`rl_core::PpoTrainer`]). A checkpoint goes into `RUN_DIR/checkpoint` at the first iteration
//! boundary at or past each multiple of `checkpoint_every` steps, and at the next boundary after a
//! signal; `--resume` continues from it to the result of an uninterrupted run, bit for bit.

use super::TrainVictimConfig;
use super::sac_run::{CHECKPOINT_DIR, LoopState, read_loop_state, write_loop_state};
use crate::interrupt;
use anyhow::{Context, Result, bail};
use envs::Env;
use rl_core::{PpoAgent, PpoTrainer};
use std::path::Path;
use std::time::Instant;

/// A trained PPO victim, before its final evaluation.
pub(super) struct TrainedPpo {
    pub(super) agent: PpoAgent,
    /// Wall-clock seconds before this process (a resumed run's earlier part).
    pub(super) wall_before: f64,
}

/// PPO on `env` for `config.steps` steps (rounded up to whole iterations), fresh or, with
/// `resume`, from the run's checkpoint.
pub(super) fn train_ppo(
    config: &TrainVictimConfig,
    env: &mut dyn Env,
    run_dir: &Path,
    resume: bool,
    start: Instant,
    command: &str,
) -> Result<TrainedPpo> {
    // From here on a signal stops the run at its next iteration (`crate::interrupt`).
    interrupt::install()?;
    let steps = usize::try_from(config.steps).context("steps")?;
    let ckpt = run_dir.join(CHECKPOINT_DIR);
    let saved = if resume {
        read_loop_state(&ckpt)?
    } else {
        None
    };
    let (mut trainer, wall_before, command) = match saved {
        Some(s) => {
            let trainer = PpoTrainer::load(&ckpt, env).context("loading the PPO checkpoint")?;
            if trainer.step() as u64 != s.step {
                bail!(
                    "`{}` belongs to step {}, the PPO checkpoint to step {}: the checkpoint is damaged",
                    ckpt.display(),
                    s.step,
                    trainer.step()
                );
            }
            eprintln!("train-victim: resuming from step {}", s.step);
            (trainer, s.wall_s, s.command)
        }
        None => (
            PpoTrainer::new(&*env, &config.ppo, steps, config.seed).context("building PPO")?,
            0.0,
            command.to_owned(),
        ),
    };
    let wall_s = |start: Instant| wall_before + start.elapsed().as_secs_f64();
    let exit_at: Option<u64> = std::env::var(crate::attack::TEST_EXIT_VAR)
        .ok()
        .and_then(|v| v.parse().ok());
    let mut raise_at = interrupt::test_raise();
    let every = config.checkpoint_every;
    let mut last_checkpoint = trainer.step() as u64;
    let mut log = |p: &rl_core::PpoProgress| {
        if let Some(r) = p.mean_return {
            eprintln!(
                "train-victim: step {} iteration {}/{} return {r:.1}",
                p.global_step, p.iteration, p.num_iterations
            );
        }
    };
    loop {
        let before = trainer.step();
        trainer
            .run_until(env, before + 1, &mut log)
            .context("training PPO")?;
        let step = trainer.step();
        if step == before || step >= steps {
            break;
        }
        // The test hook raises its signal at the first boundary at or past its step.
        if let Some((signal, _)) = raise_at.take_if(|(_, k)| step as u64 >= *k) {
            interrupt::raise(signal)?;
        }
        let signal = interrupt::requested();
        let due = every > 0 && step as u64 / every > last_checkpoint / every;
        if due || signal.is_some() {
            trainer.save(&ckpt).context("writing the PPO checkpoint")?;
            let state = LoopState::plain(step as u64, wall_s(start), &command);
            write_loop_state(&ckpt, &state)?;
            last_checkpoint = step as u64;
            if let Some(signal) = signal {
                return Err(interrupt::Interrupted {
                    command: "train-victim",
                    step: step as u64,
                    signal,
                    run_dir: run_dir.to_path_buf(),
                }
                .into());
            }
            if exit_at.is_some_and(|k| step as u64 >= k) {
                return Err(crate::step_loop::TestExit {
                    command: "train-victim",
                    step: step as u64,
                }
                .into());
            }
        }
    }
    let (agent, _report) = trainer.finish();
    Ok(TrainedPpo { agent, wall_before })
}
