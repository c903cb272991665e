//! Training telemetry of a run: every `telemetry.every` steps one row of scalars — the window
//! means of π_θ's SAC losses and temperature, the reward model's loss and accuracy, the attack's
//! losses, the combined policy's victim fraction, the labels used and the speed — appended to
//! `scalars.jsonl` and, as TensorBoard scalar events, to `events.out.tfevents.battle`, so that
//! `tensorboard --logdir RUNS` shows every run.
//!
//! A row also has the wall seconds the loop spent in each of its phases since the previous row,
//! `time/<phase>_s` ([`pbrl::Pebble::take_phase_times`]): where a run's time goes.
//!
//! Both files are append-only while a run goes; a resumed run first cuts them back to the rows of
//! steps its checkpoint covers, so its files equal an uninterrupted run's but for the wall-clock
//! columns ([`is_wall_clock`]: `unix_s`, `steps_per_s`, `time/…`; and the event wall times).

mod tfevents;

pub use tfevents::{EventRecord, encode_event, read_events};

use crate::RunDir;
use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use serde_json::{Map, Value};
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Instant, SystemTime, UNIX_EPOCH};

/// The scalar rows of a run, one JSON object per line.
pub const SCALARS_JSONL: &str = "scalars.jsonl";
/// The run's TensorBoard event file (TensorBoard reads any file whose name holds `tfevents`).
pub const EVENTS_FILE: &str = "events.out.tfevents.battle";
/// Columns of a row that measure wall-clock time (they differ between otherwise equal runs),
/// besides the phase times ([`PHASE_TIME_PREFIX`]).
pub const WALL_CLOCK_KEYS: [&str; 2] = ["unix_s", "steps_per_s"];
/// The prefix of the phase-time columns: `time/<phase>_s`, the wall seconds spent in the phase
/// since the previous row.
pub const PHASE_TIME_PREFIX: &str = "time/";

/// Whether a column measures wall-clock time: [`WALL_CLOCK_KEYS`] and the phase times.
pub fn is_wall_clock(key: &str) -> bool {
    WALL_CLOCK_KEYS.contains(&key) || key.starts_with(PHASE_TIME_PREFIX)
}

/// The phase-time columns of a loop's phase times (`time/<phase>_s`).
pub fn phase_time_columns(times: Vec<(&'static str, f64)>) -> impl Iterator<Item = (String, f64)> {
    times
        .into_iter()
        .map(|(phase, s)| (format!("{PHASE_TIME_PREFIX}{phase}_s"), s))
}

/// The `[telemetry]` section of `battle attack` and `battle pbrl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TelemetryConfig {
    /// Write a row every this many environment steps (0: no telemetry files).
    pub every: u64,
    /// Also write the rows as TensorBoard events.
    pub tensorboard: bool,
}

impl Default for TelemetryConfig {
    fn default() -> Self {
        TelemetryConfig {
            every: 1000,
            tensorboard: true,
        }
    }
}

/// The writer of a run's telemetry files.
pub struct Telemetry {
    every: u64,
    jsonl: Option<File>,
    events: Option<File>,
    last: Option<(Instant, u64)>,
    dir: PathBuf,
}

impl Telemetry {
    /// Opens the files of `run` for appending. A fresh run (`resumed_at` `None`) starts them
    /// empty; a run resumed at step k keeps the rows of steps ≤ k and drops the rest (written
    /// after the checkpoint by the process that stopped), rewriting both files atomically.
    pub fn open(run: &RunDir, config: &TelemetryConfig, resumed_at: Option<u64>) -> Result<Self> {
        let dir = run.path().to_path_buf();
        let mut t = Telemetry {
            every: config.every,
            jsonl: None,
            events: None,
            last: None,
            dir: dir.clone(),
        };
        if config.every == 0 {
            return Ok(t);
        }
        let rows = match resumed_at {
            Some(k) => kept_rows(&dir.join(SCALARS_JSONL), k)?,
            None => Vec::new(),
        };
        let mut jsonl = String::new();
        let mut events = Vec::new();
        if config.tensorboard {
            events.extend(encode_event(&EventRecord::file_version(now_s())));
        }
        for row in &rows {
            jsonl.push_str(&serde_json::to_string(row)?);
            jsonl.push('\n');
            if config.tensorboard {
                events.extend(encode_event(&EventRecord::from_row(row)?));
            }
        }
        run.write_atomic(SCALARS_JSONL, jsonl.as_bytes())
            .context("writing the scalar rows")?;
        t.jsonl = Some(append(&dir.join(SCALARS_JSONL))?);
        if config.tensorboard {
            run.write_atomic(EVENTS_FILE, &events)
                .context("writing the TensorBoard events")?;
            t.events = Some(append(&dir.join(EVENTS_FILE))?);
        }
        Ok(t)
    }

    /// Whether a row is due at `step`.
    pub fn due(&self, step: u64) -> bool {
        self.every > 0 && step > 0 && step.is_multiple_of(self.every)
    }

    /// The next step at or after which a row is due, after `step` (`None` without telemetry).
    pub fn next_due(&self, step: u64) -> Option<u64> {
        (self.every > 0).then(|| (step / self.every + 1) * self.every)
    }

    /// Appends the row of `step`: `labels_used`, the speed since the previous row of this process,
    /// and `scalars` (name, window mean), in that order after `step` and `unix_s`.
    pub fn write(&mut self, step: u64, labels_used: u64, scalars: &[(String, f64)]) -> Result<()> {
        let Some(jsonl) = self.jsonl.as_mut() else {
            return Ok(());
        };
        let now = Instant::now();
        let mut row = Map::new();
        row.insert("step".into(), step.into());
        row.insert("unix_s".into(), number(now_s()));
        let speed = self
            .last
            .filter(|&(_, s)| step > s)
            .map(|(t, s)| (step - s) as f64 / now.duration_since(t).as_secs_f64().max(1e-9));
        row.insert("steps_per_s".into(), speed.map_or(Value::Null, number));
        row.insert("labels_used".into(), labels_used.into());
        for (name, v) in scalars {
            row.insert(name.clone(), number(*v));
        }
        self.last = Some((now, step));
        let mut line = serde_json::to_string(&row)?;
        line.push('\n');
        // One write per row: a killed process leaves at most a partial last line, which the
        // resume cuts away with the rows past its checkpoint.
        jsonl.write_all(line.as_bytes()).with_context(|| {
            format!("appending to `{}`", self.dir.join(SCALARS_JSONL).display())
        })?;
        if let Some(events) = self.events.as_mut() {
            let e = encode_event(&EventRecord::from_row(&row)?);
            events.write_all(&e).with_context(|| {
                format!("appending to `{}`", self.dir.join(EVENTS_FILE).display())
            })?;
        }
        Ok(())
    }
}

fn append(path: &Path) -> Result<File> {
    OpenOptions::new()
        .append(true)
        .open(path)
        .with_context(|| format!("opening `{}` for appending", path.display()))
}

fn now_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// A JSON number, or null for a non-finite value (JSON has no NaN).
fn number(v: f64) -> Value {
    serde_json::Number::from_f64(v).map_or(Value::Null, Value::Number)
}

/// The complete rows of `path` with `step ≤ k` (a missing file has none; a torn last line is
/// dropped; any other unreadable line is an error naming it).
fn kept_rows(path: &Path, k: u64) -> Result<Vec<Map<String, Value>>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(e).with_context(|| format!("reading `{}`", path.display())),
    };
    let complete = match text.rfind('\n') {
        Some(i) => &text[..=i],
        None => "",
    };
    let mut rows = Vec::new();
    for (i, line) in complete.lines().enumerate() {
        let row: Map<String, Value> = serde_json::from_str(line)
            .with_context(|| format!("`{}` line {}: not a JSON object", path.display(), i + 1))?;
        let Some(step) = row.get("step").and_then(Value::as_u64) else {
            bail!("`{}` line {}: no `step`", path.display(), i + 1);
        };
        if step <= k {
            rows.push(row);
        }
    }
    Ok(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(every: u64) -> TelemetryConfig {
        TelemetryConfig {
            every,
            tensorboard: true,
        }
    }

    fn scalars(v: f64) -> Vec<(String, f64)> {
        vec![
            ("sac/critic_loss".into(), v),
            ("reward/accuracy".into(), f64::NAN),
        ]
    }

    fn lines(dir: &Path) -> Vec<String> {
        std::fs::read_to_string(dir.join(SCALARS_JSONL))
            .unwrap()
            .lines()
            .map(str::to_owned)
            .collect()
    }

    #[test]
    fn rows_are_appended_and_mirrored_as_events() {
        let dir = tempfile::tempdir().unwrap();
        let run = RunDir::create(dir.path().join("r"), false).unwrap();
        let mut t = Telemetry::open(&run, &config(10), None).unwrap();
        assert!(!t.due(0) && t.due(10) && !t.due(15));
        assert_eq!(t.next_due(10), Some(20));
        t.write(10, 3, &scalars(0.5)).unwrap();
        t.write(20, 7, &scalars(0.25)).unwrap();
        let l = lines(run.path());
        assert_eq!(l.len(), 2);
        let row: Map<String, Value> = serde_json::from_str(&l[1]).unwrap();
        assert_eq!(row["step"], 20);
        assert_eq!(row["labels_used"], 7);
        assert_eq!(row["sac/critic_loss"], 0.25);
        assert!(row["reward/accuracy"].is_null(), "NaN is written as null");
        assert!(row["steps_per_s"].as_f64().unwrap() > 0.0);
        let first: Map<String, Value> = serde_json::from_str(&l[0]).unwrap();
        assert!(
            first["steps_per_s"].is_null(),
            "no speed before a second row"
        );
        let events = read_events(&run.path().join(EVENTS_FILE)).unwrap();
        assert_eq!(events.len(), 3, "file version + one event per row");
        assert_eq!(events[0].file_version.as_deref(), Some("brain.Event:2"));
        assert_eq!(events[2].step, 20);
        let critic = events[2]
            .values
            .iter()
            .find(|(n, _)| n == "sac/critic_loss");
        assert_eq!(critic, Some(&("sac/critic_loss".to_owned(), 0.25f32)));
        assert!(events[2].values.iter().any(|(n, _)| n == "labels_used"));
    }

    #[test]
    fn a_resume_cuts_both_files_back_to_its_checkpoint() {
        let dir = tempfile::tempdir().unwrap();
        let run = RunDir::create(dir.path().join("r"), false).unwrap();
        let mut t = Telemetry::open(&run, &config(10), None).unwrap();
        for k in 1..=4 {
            t.write(10 * k, k, &scalars(k as f64)).unwrap();
        }
        drop(t);
        // A torn last line, as a kill in the middle of a write leaves it.
        let mut f = append(&run.path().join(SCALARS_JSONL)).unwrap();
        f.write_all(b"{\"step\": 50, \"sac/cri").unwrap();
        drop(f);
        let mut t = Telemetry::open(&run, &config(10), Some(20)).unwrap();
        let l = lines(run.path());
        assert_eq!(l.len(), 2, "{l:?}");
        t.write(30, 9, &scalars(9.0)).unwrap();
        let steps: Vec<i64> = read_events(&run.path().join(EVENTS_FILE))
            .unwrap()
            .iter()
            .skip(1)
            .map(|e| e.step)
            .collect();
        assert_eq!(steps, [10, 20, 30]);
        assert_eq!(lines(run.path()).len(), 3);
    }

    #[test]
    fn every_zero_writes_nothing() {
        let dir = tempfile::tempdir().unwrap();
        let run = RunDir::create(dir.path().join("r"), false).unwrap();
        let mut t = Telemetry::open(&run, &config(0), None).unwrap();
        assert!(!t.due(1000) && t.next_due(5).is_none());
        t.write(1000, 0, &scalars(1.0)).unwrap();
        assert!(!run.path().join(SCALARS_JSONL).exists());
        assert!(!run.path().join(EVENTS_FILE).exists());
    }

    #[test]
    fn a_damaged_row_before_the_end_is_an_error_naming_the_line() {
        let dir = tempfile::tempdir().unwrap();
        let run = RunDir::create(dir.path().join("r"), false).unwrap();
        run.write_atomic(SCALARS_JSONL, b"{\"step\": 10}\nnot json\n{\"step\": 30}\n")
            .unwrap();
        let e = Telemetry::open(&run, &config(10), Some(30)).err().unwrap();
        assert!(format!("{e:#}").contains("line 2"), "{e:#}");
    }
}
