//! The resumable step loop of `battle attack` and `battle pbrl`: a run advances in pieces cut at
//! its checkpoints, telemetry rows and progress reports; after each piece [`StepLoop::after_piece`]
//! writes the telemetry row, the checkpoint and the progress line that are due, in that order.
//!
//! * **Checkpoints.** `checkpoint.safetensors` ([`StateDict`]) holds the run's config and its
//!   components' states. [`StepLoop::open`] with `resume` checks the config and restores them.
//! * **Telemetry.** A row's scalars are taken (their windows emptied) before a checkpoint at the
//!   same step is written, so a resumed run starts with empty windows, as an uninterrupted one.
//! * **Progress.** A bar on a terminal; otherwise (a log file, `cargo xtask reproduce`) a plain
//!   line at most every [`PLAIN_PROGRESS_S`] seconds.
//! * **Signals.** [`StepLoop::open`] installs [`crate::interrupt`]'s handlers: a SIGTERM, SIGUSR1 or SIGINT ends the loop
//!   at the next piece: its checkpoint is written there, whatever `checkpoint.every`, and the
//!   loop returns an [`Interrupted`] error (exit status [`crate::interrupt::INTERRUPTED_STATUS`]).
//! * **Test stops.** With `BATTLE_TEST_EXIT_AT_STEP=k` the loop ends at step k with a
//!   [`TestExit`] error, which the binary turns into the exit status [`TEST_EXIT_STATUS`]; with
//!   `BATTLE_TEST_RAISE=SIG@k` it raises SIG in the process at step k.

use crate::RunDir;
use crate::interrupt::{self, Interrupted};
use crate::telemetry::{Telemetry, TelemetryConfig};
use anyhow::{Context, Result, bail};
use autodiff::StateDict;
use indicatif::{ProgressBar, ProgressStyle};
use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// The file of a run's resumable checkpoint.
pub const CHECKPOINT_FILE: &str = "checkpoint.safetensors";
/// Test hook: stop after the piece that ends at this step (checkpoints due there are written).
pub const TEST_EXIT_VAR: &str = "BATTLE_TEST_EXIT_AT_STEP";
/// The exit status of a [`TEST_EXIT_VAR`] stop.
pub const TEST_EXIT_STATUS: u8 = 86;
/// Seconds between two plain progress lines when stderr is not a terminal.
pub const PLAIN_PROGRESS_S: u64 = 30;
/// Steps per piece between the due points (evaluations found in a piece are logged after it).
const PIECE: u64 = 250;

/// A stop asked for by [`TEST_EXIT_VAR`] (not a failure: the run can be resumed).
#[derive(Debug, thiserror::Error)]
#[error("{command}: {TEST_EXIT_VAR}: exiting at step {step}")]
pub struct TestExit {
    /// The command that stopped.
    pub command: &'static str,
    /// The step it stopped at.
    pub step: u64,
}

/// One run's loop bookkeeping (see the module docs).
pub struct StepLoop {
    command: &'static str,
    total: u64,
    checkpoint_every: u64,
    exit_at: Option<u64>,
    raise_at: Option<(i32, u64)>,
    checkpoint: PathBuf,
    config_value: serde_json::Value,
    telemetry: Telemetry,
    bar: ProgressBar,
    plain: Option<PlainProgress>,
    /// The step of the checkpoint in the run dir (restored or last written), if any.
    last_checkpoint: Option<u64>,
}

struct PlainProgress {
    last: Instant,
    from: (Instant, u64),
}

impl StepLoop {
    /// The loop of `command` on `run`, `total` steps long. With `resume` and a checkpoint in the
    /// run dir, checks that it was written for `config_value` and calls `restore` on its state
    /// (which returns the step it restored); without a checkpoint it starts from step 0.
    /// Returns the loop and the restored step.
    #[allow(clippy::too_many_arguments)]
    pub fn open(
        command: &'static str,
        run: &RunDir,
        config_value: serde_json::Value,
        total: u64,
        checkpoint_every: u64,
        telemetry: &TelemetryConfig,
        resume: bool,
        restore: impl FnOnce(&mut StateDict) -> Result<u64>,
    ) -> Result<(StepLoop, Option<u64>)> {
        // From here on a signal stops the run at a checkpoint (`crate::interrupt`).
        interrupt::install()?;
        let checkpoint = run.path().join(CHECKPOINT_FILE);
        let mut resumed_at = None;
        if resume && checkpoint.is_file() {
            let mut state = StateDict::load(&checkpoint)
                .with_context(|| format!("reading the checkpoint `{}`", checkpoint.display()))?;
            let check_and_restore = |state: &mut StateDict| -> Result<u64> {
                let saved: serde_json::Value = state.value("config")?;
                if saved != config_value {
                    bail!("it was written by a run of another config than `config.toml`'s");
                }
                restore(state)
            };
            let step = check_and_restore(&mut state)
                .with_context(|| format!("restoring the checkpoint `{}`", checkpoint.display()))?;
            eprintln!("{command}: resuming from step {step}");
            resumed_at = Some(step);
        } else if resume {
            eprintln!(
                "{command}: no checkpoint in `{}`: starting from step 0",
                run.path().display()
            );
        }
        if resume {
            crate::attack::remove_temporaries(run.path())?;
        }
        // A resume without a checkpoint starts over: its telemetry too.
        let telemetry = Telemetry::open(run, telemetry, resumed_at)?;
        let exit_at = std::env::var(TEST_EXIT_VAR)
            .ok()
            .and_then(|v| v.parse().ok());
        let start = resumed_at.unwrap_or(0);
        let bar = ProgressBar::new(total);
        bar.set_position(start);
        bar.set_style(
            ProgressStyle::with_template(
                "{elapsed_precise} [{wide_bar}] {pos}/{len} steps, {per_sec}, ETA {eta} {msg}",
            )
            .expect("a valid template"),
        );
        let now = Instant::now();
        let plain = (!std::io::stderr().is_terminal()).then_some(PlainProgress {
            last: now,
            from: (now, start),
        });
        let l = StepLoop {
            command,
            total,
            checkpoint_every,
            exit_at,
            raise_at: interrupt::test_raise(),
            checkpoint,
            config_value,
            telemetry,
            bar,
            plain,
            last_checkpoint: resumed_at,
        };
        Ok((l, resumed_at))
    }

    /// The step the next piece from `step` ends at: the next piece boundary, checkpoint,
    /// telemetry row or test stop, at most the run's end.
    pub fn next_stop(&self, step: u64) -> u64 {
        let next = |period: u64| (period > 0).then(|| (step / period + 1) * period);
        [
            next(PIECE),
            next(self.checkpoint_every),
            self.telemetry.next_due(step),
            self.exit_at.filter(|&k| k > step),
            self.raise_at.map(|(_, k)| k).filter(|&k| k > step),
        ]
        .into_iter()
        .flatten()
        .fold(self.total, u64::min)
    }

    /// Prints `line` on stderr (above the progress bar, if one is drawn).
    pub fn println(&self, line: &str) {
        self.bar.suspend(|| eprintln!("{line}"));
    }

    /// Whether a telemetry row is due at `step` (take the components' scalars for
    /// [`StepLoop::after_piece`] only then: taking them empties their windows).
    pub fn row_due(&self, step: u64) -> bool {
        self.telemetry.due(step)
    }

    /// After a piece that ended at `step`: the telemetry row if one is due (`labels_used` and the
    /// components' `scalars`, taken where [`StepLoop::row_due`]), then the checkpoint if one is
    /// due or a signal asked the run to stop (`save` writes the components' states beside the
    /// config and the step), then the progress (`status`: labels, success, …), then the stop:
    /// [`Interrupted`] on a signal, [`TestExit`] at the test step.
    pub fn after_piece(
        &mut self,
        step: u64,
        labels_used: u64,
        status: &str,
        scalars: Option<Vec<(String, f64)>>,
        save: impl FnOnce(&mut StateDict) -> Result<()>,
    ) -> Result<()> {
        if let Some(scalars) = scalars {
            self.telemetry
                .write(step, labels_used, &scalars)
                .context("writing the telemetry row")?;
        }
        if let Some((signal, k)) = self.raise_at
            && k == step
        {
            interrupt::raise(signal)?;
        }
        // At the last step the run finishes instead (its final evaluation is short).
        let signal = interrupt::requested().filter(|_| step < self.total);
        let every = self.checkpoint_every;
        let due = every > 0 && step.is_multiple_of(every) && step < self.total;
        if due || signal.is_some() {
            let mut state = StateDict::new();
            state.put_value("config", &self.config_value)?;
            state.put_value("step", &step)?;
            save(&mut state)?;
            state.save(&self.checkpoint).with_context(|| {
                format!("writing the checkpoint `{}`", self.checkpoint.display())
            })?;
            self.last_checkpoint = Some(step);
        }
        self.bar.set_position(step);
        self.bar.set_message(status.to_owned());
        if let Some(p) = self.plain.as_mut()
            && (p.last.elapsed() >= Duration::from_secs(PLAIN_PROGRESS_S) || step == self.total)
        {
            let now = Instant::now();
            let (t, s) = p.from;
            let rate =
                step.saturating_sub(s) as f64 / now.duration_since(t).as_secs_f64().max(1e-9);
            let eta = if rate > 0.0 {
                format_secs(self.total.saturating_sub(step) as f64 / rate)
            } else {
                "?".into()
            };
            eprintln!(
                "{}: step {step}/{} ({:.1} %), {rate:.1} steps/s, ETA {eta}, {status}",
                self.command,
                self.total,
                100.0 * step as f64 / self.total.max(1) as f64,
            );
            p.last = now;
        }
        if let Some(signal) = signal {
            self.bar.finish_and_clear();
            return Err(Interrupted {
                command: self.command,
                step,
                signal,
                run_dir: self
                    .checkpoint
                    .parent()
                    .map(PathBuf::from)
                    .unwrap_or_default(),
            }
            .into());
        }
        if self.exit_at == Some(step) {
            self.bar.finish_and_clear();
            return Err(TestExit {
                command: self.command,
                step,
            }
            .into());
        }
        Ok(())
    }

    /// The step of the checkpoint in the run dir (the one restored or last written), if any.
    pub fn last_checkpoint(&self) -> Option<u64> {
        self.last_checkpoint
    }

    /// The progress bar (a handle: clones draw on the same bar), hidden when stderr is not a
    /// terminal.
    pub fn bar(&self) -> ProgressBar {
        self.bar.clone()
    }

    /// Whether progress goes out as plain lines (stderr is not a terminal).
    pub fn plain(&self) -> bool {
        self.plain.is_some()
    }

    /// Clears the progress bar (the loop is over).
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}

/// `1h02m03s`, `4m05s` or `6s`.
fn format_secs(s: f64) -> String {
    let s = s.max(0.0).round() as u64;
    match (s / 3600, s / 60 % 60, s % 60) {
        (0, 0, sec) => format!("{sec}s"),
        (0, m, sec) => format!("{m}m{sec:02}s"),
        (h, m, sec) => format!("{h}h{m:02}m{sec:02}s"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_read_as_hours_minutes_seconds() {
        assert_eq!(format_secs(6.4), "6s");
        assert_eq!(format_secs(245.0), "4m05s");
        assert_eq!(format_secs(3723.0), "1h02m03s");
    }
}
