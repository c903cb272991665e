//! Stopping a long run cleanly on a signal, so that no work is lost.
//!
//! After [`install`], the first SIGTERM (`kill`, Slurm's requeue or preemption), SIGUSR1 (sbatch's
//! pre-timeout `--signal`) or SIGINT (Ctrl-C) only sets a flag. The run's loop sees it at its next
//! piece boundary (at most a few hundred steps later), writes a checkpoint there and ends with an
//! [`Interrupted`] error, which the binary turns into the exit status [`INTERRUPTED_STATUS`];
//! `--resume RUN_DIR` then continues the run to the numbers an uninterrupted one gives. A second
//! Ctrl-C exits at once (status 130); repeated SIGTERMs do not (Slurm sends SIGKILL after its
//! `KillWait` anyway). A signal that arrives after the last step lets the run finish.
//!
//! Only the commands with run dirs install the handlers (`battle attack`, `battle pbrl`,
//! `battle robust-train`, `battle train-victim`, `battle train-dt`), before they create the run dir,
//! so that a signal from the first moment on ends at a checkpoint; the other commands keep the
//! default actions. PPO's `train-victim` stops at its next iteration (its checkpoint at an
//! iteration boundary).

use anyhow::{Context, Result};
use signal_hook::consts::{SIGINT, SIGTERM, SIGUSR1};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, OnceLock};

/// The exit status of a run that stopped on a signal after writing its checkpoint (`EX_TEMPFAIL`:
/// try again, with `--resume`).
pub const INTERRUPTED_STATUS: u8 = 75;

/// Test hook: `SIGNAL@STEP` (`TERM`, `USR1` or `INT`) raises that signal in the process when the
/// run's loop reaches STEP, as if it came from outside.
pub const TEST_RAISE_VAR: &str = "BATTLE_TEST_RAISE";

/// The number of the first signal received (0: none).
static RECEIVED: OnceLock<Arc<AtomicUsize>> = OnceLock::new();

/// A run that stopped on a signal, its checkpoint written (not a failure: it can be resumed).
#[derive(Debug, thiserror::Error)]
#[error(
    "{command}: stopped by SIG{signal} at step {step}; checkpoint written: continue with `battle {command} --resume {}`",
    run_dir.display()
)]
pub struct Interrupted {
    /// The command that stopped.
    pub command: &'static str,
    /// The step its checkpoint holds.
    pub step: u64,
    /// The signal's name without `SIG`.
    pub signal: &'static str,
    /// The run dir to resume.
    pub run_dir: PathBuf,
}

/// Installs the handlers (see the module docs); calling it again does nothing.
pub fn install() -> Result<()> {
    if RECEIVED.get().is_some() {
        return Ok(());
    }
    let received = Arc::new(AtomicUsize::new(0));
    let int_seen = Arc::new(AtomicBool::new(false));
    // Registered before the flag that arms it, so only a second Ctrl-C exits.
    signal_hook::flag::register_conditional_shutdown(SIGINT, 130, Arc::clone(&int_seen))
        .context("installing the SIGINT handler")?;
    signal_hook::flag::register(SIGINT, int_seen).context("installing the SIGINT handler")?;
    for signal in [SIGTERM, SIGUSR1, SIGINT] {
        // Keeps the first signal: a later one does not overwrite it.
        let first = Arc::clone(&received);
        // SAFETY: the action is one atomic compare-exchange, which is async-signal-safe.
        unsafe {
            signal_hook::low_level::register(signal, move || {
                let _ =
                    first.compare_exchange(0, signal as usize, Ordering::SeqCst, Ordering::SeqCst);
            })
        }
        .with_context(|| format!("installing the handler of signal {signal}"))?;
    }
    let _ = RECEIVED.set(received);
    Ok(())
}

/// The name (without `SIG`) of the first signal received since [`install`], if any.
pub fn requested() -> Option<&'static str> {
    let n = RECEIVED.get()?.load(Ordering::SeqCst) as i32;
    match n {
        0 => None,
        SIGTERM => Some("TERM"),
        SIGUSR1 => Some("USR1"),
        SIGINT => Some("INT"),
        _ => Some("?"),
    }
}

/// The signal and step of [`TEST_RAISE_VAR`], if set and well formed.
pub fn test_raise() -> Option<(i32, u64)> {
    parse_raise(&std::env::var(TEST_RAISE_VAR).ok()?)
}

/// `TERM@1250` → (SIGTERM, 1250).
fn parse_raise(value: &str) -> Option<(i32, u64)> {
    let (name, step) = value.split_once('@')?;
    let signal = match name {
        "TERM" => SIGTERM,
        "USR1" => SIGUSR1,
        "INT" => SIGINT,
        _ => return None,
    };
    Some((signal, step.parse().ok()?))
}

/// Raises `signal` in this process (the [`TEST_RAISE_VAR`] hook); its handler has run when this
/// returns.
pub fn raise(signal: i32) -> Result<()> {
    signal_hook::low_level::raise(signal).with_context(|| format!("raising signal {signal}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn test_raise_reads_signal_at_step() {
        assert_eq!(parse_raise("USR1@1250"), Some((SIGUSR1, 1250)));
        assert_eq!(parse_raise("TERM@0"), Some((SIGTERM, 0)));
        assert_eq!(parse_raise("HUP@3"), None);
        assert_eq!(parse_raise("TERM@x"), None);
        assert_eq!(parse_raise("TERM"), None);
    }
}
