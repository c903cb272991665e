//! [`PhaseClock`]: the wall-clock seconds a training loop spends in each of its phases (acting,
//! environment steps, updates, feedback rounds, evaluations), for the `time/<phase>_s` columns of
//! a run's telemetry and the breakdown rows of the benchmarks.
//!
//! Wall time is not part of a run's state: a clock is never saved in a checkpoint and never
//! compared between runs. Reading the clock (`Instant::now`, tens of nanoseconds) is all it costs;
//! it allocates only when a phase is timed for the first time.

use std::time::Instant;

/// Seconds per named phase since the last [`take`](PhaseClock::take), in the order the phases
/// were first timed.
#[derive(Clone, Debug, Default)]
pub struct PhaseClock {
    totals: Vec<(&'static str, f64)>,
}

impl PhaseClock {
    /// A clock with no phases.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds `seconds` to `phase`.
    pub fn add(&mut self, phase: &'static str, seconds: f64) {
        match self.totals.iter_mut().find(|(p, _)| *p == phase) {
            Some((_, s)) => *s += seconds,
            None => self.totals.push((phase, seconds)),
        }
    }

    /// Runs `f`, adding its wall time to `phase`.
    pub fn time<R>(&mut self, phase: &'static str, f: impl FnOnce() -> R) -> R {
        let t = Instant::now();
        let r = f();
        self.add(phase, t.elapsed().as_secs_f64());
        r
    }

    /// Adds the time since `*since` to `phase` and moves `*since` to now: consecutive calls
    /// split a stretch of code into phases without nesting closures.
    pub fn lap(&mut self, phase: &'static str, since: &mut Instant) {
        let now = Instant::now();
        self.add(phase, now.duration_since(*since).as_secs_f64());
        *since = now;
    }

    /// Seconds per phase so far.
    pub fn totals(&self) -> &[(&'static str, f64)] {
        &self.totals
    }

    /// The seconds of one phase (0 if it was never timed).
    pub fn seconds(&self, phase: &str) -> f64 {
        self.totals
            .iter()
            .find(|(p, _)| *p == phase)
            .map_or(0.0, |(_, s)| *s)
    }

    /// The sum over all phases.
    pub fn total(&self) -> f64 {
        self.totals.iter().map(|(_, s)| s).sum()
    }

    /// Seconds per phase since the last call; the clock starts again from zero (the phases stay
    /// listed, at zero, so every telemetry row has the same columns once a phase has run).
    pub fn take(&mut self) -> Vec<(&'static str, f64)> {
        let out = self.totals.clone();
        for (_, s) in &mut self.totals {
            *s = 0.0;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn phases_accumulate_in_first_use_order_and_take_restarts_them() {
        let mut c = PhaseClock::new();
        c.add("update", 0.5);
        c.add("env", 0.25);
        c.add("update", 1.0);
        assert_eq!(c.totals(), &[("update", 1.5), ("env", 0.25)]);
        assert_eq!(c.seconds("env"), 0.25);
        assert_eq!(c.seconds("never"), 0.0);
        assert_eq!(c.total(), 1.75);
        assert_eq!(c.take(), vec![("update", 1.5), ("env", 0.25)]);
        assert_eq!(c.totals(), &[("update", 0.0), ("env", 0.0)]);
    }

    #[test]
    fn time_and_lap_measure_the_wall_clock() {
        let mut c = PhaseClock::new();
        let v = c.time("sleep", || {
            std::thread::sleep(Duration::from_millis(20));
            7
        });
        assert_eq!(v, 7);
        let mut since = Instant::now();
        std::thread::sleep(Duration::from_millis(10));
        c.lap("lap", &mut since);
        assert!(c.seconds("sleep") >= 0.020, "{:?}", c.totals());
        assert!(c.seconds("lap") >= 0.010, "{:?}", c.totals());
    }
}
