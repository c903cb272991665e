//! Whether a run fits this machine: the memory its buffers will take, estimated from the
//! resolved config before anything is allocated or any run dir is touched.

use anyhow::{Result, bail};

/// Fraction of the available memory a run may plan to use.
const USABLE_FRACTION: f64 = 0.9;

/// Largest evaluation episode count a command accepts (more would run for days).
pub const MAX_EVAL_EPISODES: usize = 100_000;

/// Memory available to a new process (bytes): `MemAvailable` of `/proc/meminfo`, or 64 GiB
/// where that cannot be read.
pub fn available_memory() -> u64 {
    std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|text| {
            text.lines()
                .find_map(|l| l.strip_prefix("MemAvailable:"))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        })
        .map_or(64 << 30, |kib| kib * 1024)
}

/// Refuses a run whose parts (`(what, bytes)`) add up to more than the usable memory, naming
/// the largest part and the setting it comes from.
pub fn ensure_fits(parts: &[(&str, u128)]) -> Result<()> {
    let total: u128 = parts.iter().map(|p| p.1).sum();
    let usable = (available_memory() as f64 * USABLE_FRACTION) as u128;
    if total > usable {
        let (what, bytes) = parts
            .iter()
            .max_by_key(|p| p.1)
            .copied()
            .unwrap_or(("the run", total));
        bail!(
            "the run needs about {} of memory ({what}: {}), more than the {} this machine has available: reduce it",
            gib(total),
            gib(bytes),
            gib(usable)
        );
    }
    Ok(())
}

/// Refuses an evaluation episode count above [`MAX_EVAL_EPISODES`].
pub fn ensure_eval_episodes(key: &str, n: usize) -> Result<()> {
    if n > MAX_EVAL_EPISODES {
        bail!("`{key}` = {n}: at most {MAX_EVAL_EPISODES} evaluation episodes");
    }
    Ok(())
}

fn gib(bytes: u128) -> String {
    format!("{:.1} GiB", bytes as f64 / (1u64 << 30) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_runs_fit_and_huge_ones_are_refused_by_name() {
        assert!(available_memory() > 0);
        ensure_fits(&[("replay buffer", 1 << 20)]).unwrap();
        let err = ensure_fits(&[("replay buffer", 1 << 60), ("batch", 1)]).unwrap_err();
        let msg = err.to_string();
        assert!(
            msg.contains("replay buffer") && msg.contains("GiB"),
            "{msg}"
        );
        assert!(ensure_eval_episodes("eval_episodes", 10).is_ok());
        assert!(ensure_eval_episodes("eval_episodes", 1 << 40).is_err());
    }
}
