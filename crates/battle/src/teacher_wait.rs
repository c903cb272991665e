//! A `file:` teacher that waits for a person's labels (`teacher_wait = true`): each feedback
//! round of `battle pbrl` / `battle attack` lists its queries in `PATH.pending.jsonl` and waits
//! until the labels file `PATH` answers them all (`battle label` fills it), at most
//! `teacher_wait_timeout_s` seconds per round (0: no limit; then the open queries are answered
//! skip). The progress shows `waiting for labels n/N`. A signal (SIGTERM, SIGUSR1, SIGINT) ends
//! the wait: the run exits with [`crate::interrupt::INTERRUPTED_STATUS`], its dir as its last
//! checkpoint left it, and `--resume` asks the round again, answered at once from the labels
//! already given.

use crate::interrupt;
use crate::step_loop::StepLoop;
use anyhow::{Result, bail};
use indicatif::ProgressBar;
use pbrl::{PbrlError, Teacher, TeacherSpec, WaitForLabels, WaitObserver};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;

/// How often a waiting teacher reads the labels file again.
pub const POLL: Duration = Duration::from_millis(250);

/// A run's teacher keys (`teacher`, `teacher_wait`, `teacher_wait_timeout_s`) and its seed,
/// as `battle pbrl` and `battle attack` both have them.
#[derive(Clone, Copy, Debug)]
pub struct TeacherKeys<'a> {
    /// The teacher spec (`scripted`, `file:PATH`, …).
    pub spec: &'a str,
    /// Wait for a file teacher's labels.
    pub wait: bool,
    /// The longest wait of one round in seconds (0: no limit).
    pub timeout_s: u64,
    /// The run's seed (part of the run's id in the pending queries).
    pub seed: u64,
}

impl TeacherKeys<'_> {
    /// Checks the wait keys against the teacher: `teacher_wait` needs a `file:` teacher.
    pub fn check(&self) -> Result<()> {
        if self.wait && !matches!(TeacherSpec::parse(self.spec), Ok(TeacherSpec::File(_))) {
            bail!(
                "`teacher_wait = true` needs a `file:PATH` teacher (the teacher is `{}`): only a \
                 labels file can be waited for",
                self.spec
            );
        }
        Ok(())
    }

    /// The teacher of the run in `run_dir`; with `wait`, a file teacher that waits for its
    /// labels, reporting on `steps`' progress bar (or plain lines) as `command`.
    pub fn build(
        &self,
        command: &'static str,
        run_dir: &Path,
        steps: &StepLoop,
    ) -> Result<Box<dyn Teacher>> {
        let spec = TeacherSpec::parse(self.spec)?;
        let wait = match (&spec, self.wait) {
            (TeacherSpec::File(labels), true) => Some(WaitForLabels {
                timeout: (self.timeout_s > 0).then(|| Duration::from_secs(self.timeout_s)),
                poll: POLL,
                observer: Arc::new(Report {
                    command,
                    labels: labels.clone(),
                    run_dir: run_dir.to_path_buf(),
                    bar: steps.bar(),
                    plain: steps.plain(),
                }),
            }),
            _ => None,
        };
        let run_id = pbrl::run_id(run_dir, self.seed);
        Ok(spec.build_for_run_waiting(&run_id, wait)?)
    }
}

/// Reports the wait on the run's progress bar, or as plain lines on stderr.
struct Report {
    command: &'static str,
    labels: PathBuf,
    run_dir: PathBuf,
    bar: ProgressBar,
    plain: bool,
}

impl WaitObserver for Report {
    fn waiting(&self, round: usize, answered: usize, total: usize) {
        let status = format!("waiting for labels {answered}/{total} (round {round})");
        if answered == 0 || self.plain {
            let hint = if answered == 0 {
                format!(
                    " in `{}`: label them with `battle label --run {}`",
                    self.labels.display(),
                    self.run_dir.display()
                )
            } else {
                String::new()
            };
            self.bar
                .suspend(|| eprintln!("{}: {status}{hint}", self.command));
        }
        self.bar.set_message(status);
    }

    fn stop_requested(&self) -> Option<String> {
        interrupt::requested().map(|s| format!("SIG{s}"))
    }

    fn done(&self) {
        self.bar.set_message(String::new());
    }
}

/// A run that stopped on a signal while a feedback round waited for labels (not a failure: it
/// can be resumed from its last checkpoint; the labels given are kept in the labels file).
#[derive(Debug, thiserror::Error)]
#[error(
    "{command}: {cause}; nothing was written since {}: continue with `battle {command} --resume {}` \
     (the labels given are kept and answer the round again at once)",
    since(.checkpoint),
    .run_dir.display()
)]
pub struct StoppedWaiting {
    /// The command that stopped.
    pub command: &'static str,
    /// The teacher's error ("stopped by SIGTERM while waiting for labels …").
    pub cause: String,
    /// The step of the run dir's checkpoint, if it has one.
    pub checkpoint: Option<u64>,
    /// The run dir to resume.
    pub run_dir: PathBuf,
}

/// What the run dir holds, for [`StoppedWaiting`]'s message.
fn since(checkpoint: &Option<u64>) -> String {
    match checkpoint {
        Some(s) => format!("the checkpoint of step {s}"),
        None => "the start (no checkpoint yet: a resume starts from step 0)".into(),
    }
}

/// `err` as a [`StoppedWaiting`] if a waiting teacher was stopped, else unchanged.
pub fn stopped(
    err: anyhow::Error,
    command: &'static str,
    steps: &StepLoop,
    run_dir: &Path,
) -> anyhow::Error {
    let cause = err
        .chain()
        .find_map(|e| match e.downcast_ref::<PbrlError>() {
            Some(p @ PbrlError::LabelWaitStopped { .. }) => Some(p.to_string()),
            _ => None,
        });
    match cause {
        Some(cause) => {
            steps.finish();
            StoppedWaiting {
                command,
                cause,
                checkpoint: steps.last_checkpoint(),
                run_dir: run_dir.to_path_buf(),
            }
            .into()
        }
        None => err,
    }
}
