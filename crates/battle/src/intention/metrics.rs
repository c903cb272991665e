//! PEBBLE progress of `battle pbrl` as `metrics.csv` and `metrics.jsonl` in the run dir: one row
//! per feedback round and per evaluation, both files rewritten atomically after every row, so a
//! killed run leaves complete files up to its last event.

use crate::RunDir;
use pbrl::PebbleProgress;
use serde::Serialize;
use std::fmt::Write as _;

/// CSV file of the progress rows.
pub const METRICS_CSV: &str = "metrics.csv";
/// JSONL file of the progress rows.
pub const METRICS_JSONL: &str = "metrics.jsonl";

/// One progress row.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MetricsRow {
    /// Environment step.
    pub step: u64,
    /// `feedback` (a round of queries and reward training) or `eval` (a deterministic evaluation).
    pub event: &'static str,
    /// Labels stored so far (strict + equal).
    pub labels_used: u64,
    /// Queries put to the teacher so far (skipped ones included).
    pub queries_asked: u64,
    /// Mean true return of the deterministic policy (eval rows).
    pub eval_return: Option<f64>,
    /// The reward ensemble's training accuracy on the stored strict labels after the round
    /// (feedback rows).
    pub reward_accuracy: Option<f64>,
    /// Its last-epoch Bradley–Terry loss (feedback rows).
    pub reward_loss: Option<f64>,
    /// Epochs the round trained (feedback rows).
    pub reward_epochs: Option<usize>,
}

/// Collects rows from [`pbrl::run_pebble`]'s progress events and keeps the files up to date.
#[derive(Debug, Default)]
pub struct MetricsLog {
    rows: Vec<MetricsRow>,
    labels_used: u64,
    queries_asked: u64,
    error: Option<crate::Error>,
}

impl MetricsLog {
    /// Records `event` (episode ends are not recorded) and rewrites both files; the first write
    /// error is kept for [`MetricsLog::finish`] and later events are no longer written.
    pub fn record(&mut self, event: &PebbleProgress, run: &RunDir) {
        let row = match event {
            PebbleProgress::Episode { .. } => return,
            PebbleProgress::Feedback(r) => {
                self.labels_used = r.counts.stored();
                self.queries_asked = r.counts.asked;
                MetricsRow {
                    step: r.step,
                    event: "feedback",
                    labels_used: self.labels_used,
                    queries_asked: self.queries_asked,
                    eval_return: None,
                    reward_accuracy: Some(r.train.accuracy),
                    reward_loss: Some(r.train.loss),
                    reward_epochs: Some(r.train.epochs),
                }
            }
            PebbleProgress::Eval { step, mean_return } => MetricsRow {
                step: *step,
                event: "eval",
                labels_used: self.labels_used,
                queries_asked: self.queries_asked,
                eval_return: Some(*mean_return),
                reward_accuracy: None,
                reward_loss: None,
                reward_epochs: None,
            },
        };
        self.rows.push(row);
        if self.error.is_none()
            && let Err(e) = self.write(run)
        {
            self.error = Some(e);
        }
    }

    /// The rows so far.
    pub fn rows(&self) -> &[MetricsRow] {
        &self.rows
    }

    /// The rows, or the first write error.
    pub fn finish(self) -> crate::Result<Vec<MetricsRow>> {
        match self.error {
            Some(e) => Err(e),
            None => Ok(self.rows),
        }
    }

    fn write(&self, run: &RunDir) -> crate::Result<()> {
        run.write_atomic(METRICS_CSV, to_csv(&self.rows).as_bytes())?;
        let mut jsonl = String::new();
        for row in &self.rows {
            let line = serde_json::to_string(row).map_err(|e| crate::Error::Serialize {
                what: "a metrics row".to_owned(),
                message: e.to_string(),
            })?;
            jsonl.push_str(&line);
            jsonl.push('\n');
        }
        run.write_atomic(METRICS_JSONL, jsonl.as_bytes())?;
        Ok(())
    }
}

/// The rows as CSV with a header; absent values are empty cells.
pub fn to_csv(rows: &[MetricsRow]) -> String {
    let mut s = String::from(
        "step,event,labels_used,queries_asked,eval_return,reward_accuracy,reward_loss,reward_epochs\n",
    );
    let cell = |v: Option<f64>| v.map(|x| x.to_string()).unwrap_or_default();
    for r in rows {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{},{}",
            r.step,
            r.event,
            r.labels_used,
            r.queries_asked,
            cell(r.eval_return),
            cell(r.reward_accuracy),
            cell(r.reward_loss),
            r.reward_epochs.map(|e| e.to_string()).unwrap_or_default()
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use pbrl::{FeedbackRound, LabelCounts, RewardTrainStats};

    #[test]
    fn rows_carry_the_label_count_and_files_are_rewritten() {
        let dir = tempfile::tempdir().unwrap();
        let run = RunDir::create(dir.path(), false).unwrap();
        let mut log = MetricsLog::default();
        let counts = LabelCounts {
            asked: 10,
            answered: 8,
            prefer0: 5,
            prefer1: 3,
            equal: 1,
            skipped: 1,
        };
        log.record(
            &PebbleProgress::Episode {
                step: 5,
                true_return: -3.0,
            },
            &run,
        );
        log.record(
            &PebbleProgress::Feedback(FeedbackRound {
                step: 100,
                round: 0,
                queries: 10,
                stored: 9,
                counts,
                train: RewardTrainStats {
                    epochs: 4,
                    loss: 0.5,
                    accuracy: 0.75,
                },
            }),
            &run,
        );
        log.record(
            &PebbleProgress::Eval {
                step: 200,
                mean_return: -150.5,
            },
            &run,
        );
        let csv = std::fs::read_to_string(dir.path().join(METRICS_CSV)).unwrap();
        assert_eq!(
            csv.lines().collect::<Vec<_>>(),
            [
                "step,event,labels_used,queries_asked,eval_return,reward_accuracy,reward_loss,reward_epochs",
                "100,feedback,9,10,,0.75,0.5,4",
                "200,eval,9,10,-150.5,,,",
            ]
        );
        let jsonl = std::fs::read_to_string(dir.path().join(METRICS_JSONL)).unwrap();
        let last: serde_json::Value = serde_json::from_str(jsonl.lines().last().unwrap()).unwrap();
        assert_eq!(last["eval_return"], -150.5);
        assert!(last["reward_accuracy"].is_null());
        assert_eq!(log.finish().unwrap().len(), 2);
    }
}
