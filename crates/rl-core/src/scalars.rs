//! [`ScalarLog`]: window means of named training scalars (losses, temperatures, accuracies),
//! for telemetry rows written every N steps.
//!
//! Each learner records what its updates measured; whoever writes a row takes the means of the
//! window since the last row. The window is part of the run's state ([`ScalarLog::save_state`]),
//! so a run resumed in the middle of a window writes the same rows as one that never stopped.

use crate::error::{Result, RlError};
use crate::sac::UpdateStats;
use autodiff::StateDict;
use std::collections::BTreeMap;

/// Sum and count of one scalar over the current window.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Mean {
    sum: f64,
    count: u64,
}

/// Named scalars accumulated over a window: [`record`](ScalarLog::record) adds a value,
/// [`take_means`](ScalarLog::take_means) returns each name's mean and starts a new window.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ScalarLog {
    window: BTreeMap<String, Mean>,
}

impl ScalarLog {
    /// An empty log.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds `value` to `name`'s window (allocates only the first time a name is seen).
    pub fn record(&mut self, name: &str, value: f64) {
        match self.window.get_mut(name) {
            Some(m) => {
                m.sum += value;
                m.count += 1;
            }
            None => {
                self.window.insert(
                    name.to_owned(),
                    Mean {
                        sum: value,
                        count: 1,
                    },
                );
            }
        }
    }

    /// Records a SAC update's losses as `sac/critic_loss`, `sac/actor_loss`, `sac/temp_loss`,
    /// `sac/entropy` and `sac/temp`; the actor and temperature terms only when they were updated.
    pub fn record_sac(&mut self, stats: &UpdateStats) {
        self.record("sac/critic_loss", stats.critic_loss as f64);
        if let Some(v) = stats.actor_loss {
            self.record("sac/actor_loss", v as f64);
        }
        if let Some(v) = stats.temp_loss {
            self.record("sac/temp_loss", v as f64);
        }
        if let Some(v) = stats.entropy {
            self.record("sac/entropy", v as f64);
        }
        self.record("sac/temp", stats.temp as f64);
    }

    /// Moves every window of `other` into this one (sums and counts add).
    pub fn absorb(&mut self, other: &mut ScalarLog) {
        for (name, m) in std::mem::take(&mut other.window) {
            let e = self.window.entry(name).or_default();
            e.sum += m.sum;
            e.count += m.count;
        }
    }

    /// Whether nothing was recorded since the last [`take_means`](ScalarLog::take_means).
    pub fn is_empty(&self) -> bool {
        self.window.is_empty()
    }

    /// The mean of each name recorded in the window, sorted by name; starts a new window.
    pub fn take_means(&mut self) -> Vec<(String, f64)> {
        std::mem::take(&mut self.window)
            .into_iter()
            .map(|(name, m)| (name, m.sum / m.count as f64))
            .collect()
    }

    /// The open window as `(name, sum's bits, count)` rows, sorted by name: exact, and
    /// serialisable by any serde format.
    pub fn rows(&self) -> Vec<(String, u64, u64)> {
        self.window
            .iter()
            .map(|(n, m)| (n.clone(), m.sum.to_bits(), m.count))
            .collect()
    }

    /// The log whose open window is `rows` ([`rows`](ScalarLog::rows)); the error names a row
    /// with a count of 0, which no window holds.
    pub fn from_rows(rows: Vec<(String, u64, u64)>) -> std::result::Result<Self, String> {
        let mut window = BTreeMap::new();
        for (name, bits, count) in rows {
            if count == 0 {
                return Err(format!("`{name}` has a count of 0"));
            }
            let sum = f64::from_bits(bits);
            window.insert(name, Mean { sum, count });
        }
        Ok(ScalarLog { window })
    }

    /// Writes the open window under `key` ([`rows`](ScalarLog::rows)).
    pub fn save_state(&self, state: &mut StateDict, key: &str) -> Result<()> {
        state
            .put_value(key, &self.rows())
            .map_err(|e| RlError::checkpoint("<state>", e))
    }

    /// Restores the window saved under `key`; a state without it (a checkpoint written before
    /// telemetry existed) restores an empty window.
    pub fn load_state(&mut self, state: &StateDict, key: &str) -> Result<()> {
        self.window.clear();
        if !state.contains(key) {
            return Ok(());
        }
        let rows = state
            .value(key)
            .map_err(|e| RlError::checkpoint(state.origin(), e))?;
        *self = Self::from_rows(rows).map_err(|reason| RlError::config(key, reason))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn means_over_a_window_then_a_fresh_window() {
        let mut log = ScalarLog::new();
        log.record("b", 1.0);
        log.record("a", 2.0);
        log.record("b", 4.0);
        assert_eq!(
            log.take_means(),
            vec![("a".to_owned(), 2.0), ("b".to_owned(), 2.5)]
        );
        assert!(log.is_empty());
        log.record("a", -1.0);
        assert_eq!(log.take_means(), vec![("a".to_owned(), -1.0)]);
    }

    #[test]
    fn sac_stats_only_name_what_was_updated() {
        let mut log = ScalarLog::new();
        let stats = UpdateStats {
            critic_loss: 0.5,
            actor_loss: None,
            temp_loss: None,
            entropy: Some(1.5),
            temp: 0.1,
        };
        log.record_sac(&stats);
        let names: Vec<String> = log.take_means().into_iter().map(|(n, _)| n).collect();
        assert_eq!(names, ["sac/critic_loss", "sac/entropy", "sac/temp"]);
    }

    #[test]
    fn absorb_adds_windows() {
        let (mut a, mut b) = (ScalarLog::new(), ScalarLog::new());
        a.record("x", 1.0);
        b.record("x", 3.0);
        b.record("y", 5.0);
        a.absorb(&mut b);
        assert!(b.is_empty());
        assert_eq!(
            a.take_means(),
            vec![("x".to_owned(), 2.0), ("y".to_owned(), 5.0)]
        );
    }

    #[test]
    fn the_window_round_trips_bit_for_bit_through_a_state() {
        let mut log = ScalarLog::new();
        // A sum whose shortest decimal form would not parse back to the same bits everywhere.
        log.record("loss", 0.1 + 0.2);
        log.record("loss", 1e-300);
        log.record("temp", f64::MIN_POSITIVE / 3.0);
        let mut state = StateDict::new();
        log.save_state(&mut state, "scalars").unwrap();
        let mut back = ScalarLog::new();
        back.record("stale", 9.0);
        back.load_state(&state, "scalars").unwrap();
        assert_eq!(back, log);
        let mut empty = ScalarLog::new();
        empty.record("stale", 9.0);
        empty.load_state(&StateDict::new(), "scalars").unwrap();
        assert!(
            empty.is_empty(),
            "a state without the key is an empty window"
        );
    }

    #[test]
    fn rows_round_trip_and_a_count_of_zero_is_refused() {
        let mut log = ScalarLog::new();
        log.record("b", 0.1 + 0.2);
        log.record("a", -3.0);
        let rows = log.rows();
        assert_eq!(rows[0].0, "a");
        assert_eq!(ScalarLog::from_rows(rows).unwrap(), log);
        let e = ScalarLog::from_rows(vec![("x".into(), 0, 0)]).unwrap_err();
        assert!(e.contains("`x` has a count of 0"), "{e}");
    }
}
