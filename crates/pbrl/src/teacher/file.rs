//! [`FileTeacher`]: answers from a labels file that a person fills.

use super::pending::{FNV_OFFSET, fnv1a, pending_digests};
use super::{
    Teacher, TeacherContext, query_digest, read_labels, read_labels_lenient, write_pending_queries,
};
use crate::error::Result;
use crate::preference::{Answer, QueryBatch};
use rand_chacha::ChaCha8Rng;
use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

/// A teacher answering from a labels file that a person fills, re-read at every feedback round
/// (so answers can be added while a run goes on, or between runs); queries it does not answer
/// are answered [`Answer::Skip`] and appended to the pending file, if one is set (the CLI's
/// `file:PATH` uses `PATH.pending.jsonl`).
///
/// **Pending file**: one JSON object per line, per query asked and not answered:
/// `{"run_id": "pbrl-s0-3f9a1c2e", "query_id": 12, "digest": "9c1f…", "segment_0": {"start": 120,
/// "obs": [[..]..], "act": [[..]..]}, "segment_1": {..}, "round": 3}` (written by
/// [`write_pending_queries`]; `start` is the segment's first episode step, `round` the 0-based
/// feedback round).
/// `run_id` names the run ([`run_id`]: the run dir and the seed, the same across resumes); query
/// ids count from 0 in every run, so it is (`run_id`, `query_id`) that identifies a query in a
/// file several runs share. `digest` fingerprints the segments ([`query_digest`]): a run that
/// asks again a query it already listed (after a resume, or a rerun in the same dir with the
/// same seed) does not list it twice, and one that asks *other* segments under a listed id (it
/// took another course, e.g. because labels arrived in between) answers that query skip, with a
/// warning, rather than use a label given for the listed segments.
///
/// **Labels file**: one JSON object per non-blank line,
/// `{"run_id": "pbrl-s0-3f9a1c2e", "query_id": 12, "label": 0 | 1 | "equal" | "skip"}` (0: σ⁰
/// preferred, 1: σ¹ preferred, as B-Pref's y), no other field. `run_id` is optional: a line
/// with one answers only that run's query; a line without one (the original format) answers
/// the query with that id in every run reading the file, which is right for a file one run uses.
/// A run's own line wins over one without `run_id`.
///
/// The file must exist and parse when the teacher is made ([`read_labels`], strict: a typo is
/// caught before a run starts). At each round it is read leniently ([`read_labels_lenient`]): a
/// malformed line (bad JSON, unknown field, bad value, a repeated query with another answer) is
/// passed over with one warning on stderr naming the file, the line and the reason — once per
/// line, not at every round — and the valid lines are used. Only a file that cannot be read is an
/// error. It must be a regular file of at most [`MAX_LABELS_BYTES`].
///
/// [`run_id`]: super::run_id
/// [`MAX_LABELS_BYTES`]: super::MAX_LABELS_BYTES
#[derive(Clone, Debug)]
pub struct FileTeacher {
    labels_path: PathBuf,
    pending_path: Option<PathBuf>,
    run_id: Option<String>,
    missing: u64,
    /// Malformed lines reported: (line number, FNV-1a of the line).
    reported: HashSet<(usize, u64)>,
    /// Query ids reported as asked with other segments than their pending line.
    conflicts: HashSet<u64>,
    warnings: Vec<String>,
    /// The digests of this run's pending queries (read from the file at the first round).
    pending: Option<HashMap<u64, String>>,
    /// Whether (and how) a round waits for its labels.
    wait: Option<WaitForLabels>,
}

impl FileTeacher {
    /// A teacher reading `labels_path` (which must exist and parse) and writing unanswered
    /// queries to `pending_path`, with no run id (see [`FileTeacher::with_run_id`]).
    pub fn new(
        labels_path: impl Into<PathBuf>,
        pending_path: Option<PathBuf>,
    ) -> Result<FileTeacher> {
        let labels_path = labels_path.into();
        read_labels(&labels_path)?;
        Ok(FileTeacher {
            labels_path,
            pending_path,
            run_id: None,
            missing: 0,
            reported: HashSet::new(),
            conflicts: HashSet::new(),
            warnings: Vec::new(),
            pending: None,
            wait: None,
        })
    }

    /// The same teacher for the run `run_id`: its pending lines carry the id and it takes only
    /// labels with this `run_id` or none.
    pub fn with_run_id(mut self, run_id: impl Into<String>) -> FileTeacher {
        self.run_id = Some(run_id.into());
        self
    }

    /// The same teacher waiting for labels: a round whose queries the file does not all answer
    /// lists the open ones in the pending file (as without waiting), then reads the labels file
    /// again every `wait.poll` until it answers them all, `wait.timeout` passes (the rest are
    /// answered skip, with a warning) or `wait.observer` asks to stop (an error:
    /// [`PbrlError::LabelWaitStopped`](crate::PbrlError::LabelWaitStopped)).
    pub fn with_wait(mut self, wait: WaitForLabels) -> FileTeacher {
        self.wait = Some(wait);
        self
    }

    /// The run id, if set.
    pub fn run_id(&self) -> Option<&str> {
        self.run_id.as_deref()
    }

    /// Queries asked so far that the file did not answer.
    pub fn missing(&self) -> u64 {
        self.missing
    }

    /// Every warning printed so far (malformed lines, queries asked with other segments).
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    fn warn(&mut self, message: String) {
        eprintln!("pbrl: warning: {message}");
        self.warnings.push(message);
    }
}

impl Teacher for FileTeacher {
    fn answer(
        &mut self,
        batch: &QueryBatch,
        ctx: &TeacherContext,
        _rng: &mut ChaCha8Rng,
    ) -> Result<Vec<Answer>> {
        let (own, any) = self.read_answers()?;
        if let (Some(p), None) = (&self.pending_path, &self.pending) {
            self.pending = Some(pending_digests(p, self.run_id.as_deref())?);
        }
        let mut answers = Vec::with_capacity(batch.len());
        // Queries the file does not answer (indices), and those of them not listed yet.
        let (mut open, mut new_pending) = (Vec::new(), Vec::new());
        for i in 0..batch.len() {
            let id = batch.ids[i];
            let digest = query_digest(batch, i);
            let listed = self.pending.as_ref().and_then(|m| m.get(&id));
            if listed.is_some_and(|d| *d != digest) {
                answers.push(Answer::Skip);
                self.missing += 1;
                if self.conflicts.insert(id) {
                    let pending = self.pending_path.as_deref().unwrap_or(Path::new(""));
                    self.warn(format!(
                        "query {id}{} is asked with other segments than `{}` lists for it (a \
                         resumed or repeated run that took another course): answered skip, a label \
                         given for it is not used",
                        self.run_id
                            .as_ref()
                            .map(|r| format!(" of run `{r}`"))
                            .unwrap_or_default(),
                        pending.display()
                    ));
                }
                continue;
            }
            match own.get(&id).or_else(|| any.get(&id)) {
                Some(a) => answers.push(*a),
                None => {
                    answers.push(Answer::Skip);
                    open.push(i);
                    if listed.is_none() {
                        new_pending.push(i);
                    }
                }
            }
        }
        if let (Some(p), false) = (&self.pending_path, new_pending.is_empty()) {
            write_pending_queries(
                p,
                self.run_id.as_deref(),
                Some(ctx.round),
                batch,
                &new_pending,
            )?;
            let listed = self.pending.get_or_insert_default();
            for &i in &new_pending {
                listed.insert(batch.ids[i], query_digest(batch, i));
            }
        }
        if let (Some(wait), false) = (self.wait.clone(), open.is_empty()) {
            self.wait_for(&wait, batch, ctx.round, &mut answers, &mut open)?;
        }
        self.missing += open.len() as u64;
        Ok(answers)
    }
}

impl FileTeacher {
    /// This run's answers in the labels file (its own lines, lines without `run_id`), with
    /// newly seen malformed lines reported.
    fn read_answers(&mut self) -> Result<(HashMap<u64, Answer>, HashMap<u64, Answer>)> {
        let (lines, bad) = read_labels_lenient(&self.labels_path)?;
        for b in bad {
            if self
                .reported
                .insert((b.line, fnv1a(FNV_OFFSET, b.text.as_bytes())))
            {
                self.warn(format!(
                    "{}:{}: skipped a malformed label: {}",
                    self.labels_path.display(),
                    b.line,
                    b.reason
                ));
            }
        }
        let (mut own, mut any) = (HashMap::new(), HashMap::new());
        for l in lines {
            match &l.run_id {
                None => any.insert(l.query_id, l.answer),
                Some(r) if Some(r.as_str()) == self.run_id.as_deref() => {
                    own.insert(l.query_id, l.answer)
                }
                Some(_) => None,
            };
        }
        Ok((own, any))
    }

    /// Polls the labels file until it answers every query of `open` (indices into `batch`,
    /// answered skip so far), the timeout passes or the observer asks to stop.
    fn wait_for(
        &mut self,
        wait: &WaitForLabels,
        batch: &QueryBatch,
        round: usize,
        answers: &mut [Answer],
        open: &mut Vec<usize>,
    ) -> Result<()> {
        let total = batch.len();
        let start = std::time::Instant::now();
        let mut reported = usize::MAX;
        loop {
            let answered = total - open.len();
            if answered != reported {
                wait.observer.waiting(round, answered, total);
                reported = answered;
            }
            if open.is_empty() {
                break;
            }
            if let Some(reason) = wait.observer.stop_requested() {
                return Err(crate::error::PbrlError::LabelWaitStopped {
                    reason,
                    answered,
                    total,
                    round,
                    labels: self.labels_path.clone(),
                });
            }
            if wait.timeout.is_some_and(|t| start.elapsed() >= t) {
                self.warn(format!(
                    "waited {:.0} s for the labels of round {round} in `{}`: {} of {total} \
                     unanswered, answered skip",
                    start.elapsed().as_secs_f64(),
                    self.labels_path.display(),
                    open.len()
                ));
                break;
            }
            std::thread::sleep(wait.poll);
            let (own, any) = self.read_answers()?;
            open.retain(|&i| {
                let id = batch.ids[i];
                match own.get(&id).or_else(|| any.get(&id)) {
                    Some(a) => {
                        answers[i] = *a;
                        false
                    }
                    None => true,
                }
            });
        }
        wait.observer.done();
        Ok(())
    }
}

/// What a [`FileTeacher`] that waits for labels tells, and asks, its run while it waits.
pub trait WaitObserver: Send + Sync {
    /// Called when the wait starts and whenever the number of answered queries of the round
    /// changes.
    fn waiting(&self, round: usize, answered: usize, total: usize);
    /// Checked at every poll: `Some(reason)` ends the wait with
    /// [`PbrlError::LabelWaitStopped`](crate::PbrlError::LabelWaitStopped).
    fn stop_requested(&self) -> Option<String>;
    /// Called when the round's wait is over (answered or timed out).
    fn done(&self) {}
}

/// An observer that reports nothing and never stops the wait.
#[derive(Clone, Copy, Debug, Default)]
pub struct SilentWait;

impl WaitObserver for SilentWait {
    fn waiting(&self, _: usize, _: usize, _: usize) {}
    fn stop_requested(&self) -> Option<String> {
        None
    }
}

/// How a [`FileTeacher`] waits for the labels of a round ([`FileTeacher::with_wait`]).
#[derive(Clone)]
pub struct WaitForLabels {
    /// The longest wait per round (`None`: no limit); then the open queries are answered skip.
    pub timeout: Option<std::time::Duration>,
    /// How often the labels file is read again.
    pub poll: std::time::Duration,
    /// Told of the progress, asked whether to stop.
    pub observer: std::sync::Arc<dyn WaitObserver>,
}

impl std::fmt::Debug for WaitForLabels {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WaitForLabels")
            .field("timeout", &self.timeout)
            .field("poll", &self.poll)
            .finish_non_exhaustive()
    }
}

#[cfg(test)]
mod tests {
    use super::super::test_util::{batch_from_returns, distinct_batch};
    use super::super::{LabelLine, MAX_LABELS_BYTES, pending_path, write_labels};
    use super::*;
    use crate::error::PbrlError;
    use rand::SeedableRng;
    use std::io::Write;

    #[test]
    fn labels_file_round_trips_and_answers() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("labels.jsonl");
        let labels = vec![
            LabelLine {
                run_id: None,
                query_id: 0,
                answer: Answer::Prefer1,
            },
            LabelLine {
                run_id: None,
                query_id: 2,
                answer: Answer::Equal,
            },
            LabelLine {
                run_id: None,
                query_id: 3,
                answer: Answer::Skip,
            },
            LabelLine {
                run_id: None,
                query_id: 7,
                answer: Answer::Prefer0,
            },
        ];
        write_labels(&path, &labels).unwrap();
        assert_eq!(read_labels(&path).unwrap(), labels);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let b = batch_from_returns(&mut rng, 4, 3, 1.0);
        let pending = dir.path().join("pending.jsonl");
        let mut t = FileTeacher::new(&path, Some(pending.clone())).unwrap();
        let a = t.answer(&b, &TeacherContext::default(), &mut rng).unwrap();
        assert_eq!(
            a,
            vec![Answer::Prefer1, Answer::Skip, Answer::Equal, Answer::Skip]
        );
        assert_eq!(t.missing(), 1);
        let text = std::fs::read_to_string(&pending).unwrap();
        let v: serde_json::Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
        assert_eq!(v["query_id"], 1);
        assert_eq!(v["segment_0"]["obs"].as_array().unwrap().len(), 3);
        assert!(v.get("run_id").is_none(), "no run id set");
        assert_eq!(v["digest"], query_digest(&b, 1));
    }

    fn ask(t: &mut FileTeacher, b: &QueryBatch) -> Vec<Answer> {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        t.answer(b, &TeacherContext::default(), &mut rng).unwrap()
    }

    fn append(path: &Path, text: &str) {
        let mut f = std::fs::OpenOptions::new().append(true).open(path).unwrap();
        f.write_all(text.as_bytes()).unwrap();
    }

    /// (run_id, query_id) of every line of a pending file.
    fn pending_keys(path: &Path) -> Vec<(Option<String>, u64)> {
        std::fs::read_to_string(path)
            .unwrap()
            .lines()
            .map(|l| {
                let v: serde_json::Value = serde_json::from_str(l).unwrap();
                (
                    v["run_id"].as_str().map(str::to_owned),
                    v["query_id"].as_u64().unwrap(),
                )
            })
            .collect()
    }

    #[test]
    fn a_malformed_line_appended_mid_run_is_skipped_with_one_warning() {
        let dir = tempfile::tempdir().unwrap();
        let labels = dir.path().join("labels.jsonl");
        std::fs::write(&labels, "{\"query_id\": 0, \"label\": 1}\n").unwrap();
        let mut t = FileTeacher::new(&labels, Some(pending_path(&labels)))
            .unwrap()
            .with_run_id("run-a");
        let b = distinct_batch(3, 0.0);
        assert_eq!(
            ask(&mut t, &b),
            [Answer::Prefer1, Answer::Skip, Answer::Skip]
        );
        assert!(t.warnings().is_empty());
        // While the run goes on, a person appends a broken line, then valid labels after it.
        append(
            &labels,
            "{\"query_id\": 1, \"label\": \n{\"query_id\": 2, \"label\": \"equal\"}\n\
             {\"query_id\": 1, \"label\": 0, \"comment\": \"x\"}\n",
        );
        assert_eq!(
            ask(&mut t, &b),
            [Answer::Prefer1, Answer::Skip, Answer::Equal]
        );
        assert_eq!(t.warnings().len(), 2, "{:?}", t.warnings());
        let w = &t.warnings()[0];
        assert!(
            w.contains("labels.jsonl:2:") && w.contains("not JSON"),
            "names the file, the line and the reason: {w}"
        );
        assert!(t.warnings()[1].contains(":4:") && t.warnings()[1].contains("unknown field"));
        // Re-read at the next round: the same bad lines are not reported again.
        append(&labels, "{\"query_id\": 1, \"label\": 0}\n");
        assert_eq!(
            ask(&mut t, &b),
            [Answer::Prefer1, Answer::Prefer0, Answer::Equal]
        );
        assert_eq!(t.warnings().len(), 2, "{:?}", t.warnings());
        // A conflicting repeat is passed over (the first answer is kept) and reported once.
        append(
            &labels,
            "{\"query_id\": 0, \"label\": 0}\n{\"query_id\": 0, \"label\": 1}\n",
        );
        assert_eq!(ask(&mut t, &b)[0], Answer::Prefer1);
        assert_eq!(t.warnings().len(), 3, "{:?}", t.warnings());
        assert!(t.warnings()[2].contains(":6:") && t.warnings()[2].contains("duplicate"));
        // The strict reader still refuses the file, naming the first bad line.
        match read_labels(&labels) {
            Err(PbrlError::MalformedLabel { line: 2, .. }) => {}
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn two_runs_sharing_a_pending_file_get_distinct_keys_and_take_only_their_labels() {
        let dir = tempfile::tempdir().unwrap();
        let labels = dir.path().join("labels.jsonl");
        std::fs::write(&labels, "").unwrap();
        let pending = pending_path(&labels);
        let new = |run: &str| {
            FileTeacher::new(&labels, Some(pending.clone()))
                .unwrap()
                .with_run_id(run)
        };
        let (mut a, mut b) = (new("run-a"), new("run-b"));
        // Both runs count their query ids from 0; their segments differ.
        let (qa, qb) = (distinct_batch(3, 0.0), distinct_batch(3, 100.0));
        assert_eq!(ask(&mut a, &qa), [Answer::Skip; 3]);
        assert_eq!(ask(&mut b, &qb), [Answer::Skip; 3]);
        let keys = pending_keys(&pending);
        assert_eq!(keys.len(), 6);
        let distinct: HashSet<_> = keys.iter().collect();
        assert_eq!(
            distinct.len(),
            6,
            "every pending line has its own key: {keys:?}"
        );
        assert!(keys.iter().all(|(r, _)| r.is_some()));
        // Labels keyed by run answer only that run; one without run_id (the old format) answers
        // every run; a run's own line wins over it; another run's id is ignored.
        std::fs::write(
            &labels,
            "{\"run_id\": \"run-a\", \"query_id\": 0, \"label\": 1}\n\
             {\"run_id\": \"run-b\", \"query_id\": 0, \"label\": 0}\n\
             {\"query_id\": 1, \"label\": \"equal\"}\n\
             {\"run_id\": \"run-b\", \"query_id\": 1, \"label\": 1}\n\
             {\"run_id\": \"run-c\", \"query_id\": 2, \"label\": 1}\n",
        )
        .unwrap();
        let (mut a, mut b) = (new("run-a"), new("run-b"));
        assert_eq!(
            ask(&mut a, &qa),
            [Answer::Prefer1, Answer::Equal, Answer::Skip]
        );
        assert_eq!(
            ask(&mut b, &qb),
            [Answer::Prefer0, Answer::Prefer1, Answer::Skip]
        );
        assert!(a.warnings().is_empty() && b.warnings().is_empty());
        // Asked again (a resumed run), listed queries are not listed twice.
        assert_eq!(pending_keys(&pending).len(), 6);
    }

    #[test]
    fn a_resumed_run_that_asks_other_segments_under_a_listed_id_does_not_use_its_label() {
        let dir = tempfile::tempdir().unwrap();
        let labels = dir.path().join("labels.jsonl");
        std::fs::write(&labels, "").unwrap();
        let pending = pending_path(&labels);
        let mut first = FileTeacher::new(&labels, Some(pending.clone()))
            .unwrap()
            .with_run_id("r");
        let listed = distinct_batch(2, 0.0);
        ask(&mut first, &listed);
        // Labels for the listed queries, then the run resumes and goes another way: query 1 is
        // asked with other segments.
        std::fs::write(
            &labels,
            "{\"run_id\": \"r\", \"query_id\": 0, \"label\": 1}\n\
             {\"query_id\": 1, \"label\": 1}\n",
        )
        .unwrap();
        let mut resumed = FileTeacher::new(&labels, Some(pending.clone()))
            .unwrap()
            .with_run_id("r");
        let mut other = distinct_batch(2, 0.0);
        for s in 0..2 {
            for t in 0..3 {
                other.obs[s][3 + t] = -7.0;
            }
        }
        assert_eq!(ask(&mut resumed, &other), [Answer::Prefer1, Answer::Skip]);
        assert_eq!(resumed.warnings().len(), 1, "{:?}", resumed.warnings());
        assert!(resumed.warnings()[0].contains("query 1 of run `r`"));
        assert_eq!(pending_keys(&pending).len(), 2, "nothing listed twice");
        ask(&mut resumed, &other);
        assert_eq!(resumed.warnings().len(), 1, "reported once");
    }

    #[cfg(unix)]
    #[test]
    fn a_fifo_a_directory_a_device_or_a_huge_file_as_labels_file_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("labels.fifo");
        let made = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap();
        assert!(made.success());
        let huge = dir.path().join("huge.jsonl");
        std::fs::File::create(&huge)
            .unwrap()
            .set_len(MAX_LABELS_BYTES + 1)
            .unwrap();
        let mut cases = vec![
            (fifo.clone(), "is a FIFO, not a regular file"),
            (
                dir.path().to_path_buf(),
                "is a directory, not a regular file",
            ),
            (huge, "larger than 64 MiB"),
        ];
        if Path::new("/dev/zero").exists() {
            cases.push(("/dev/zero".into(), "is a character device"));
        }
        for (path, needle) in cases {
            for result in [
                read_labels(&path).map(|_| ()),
                read_labels_lenient(&path).map(|_| ()),
                FileTeacher::new(&path, None).map(|_| ()),
            ] {
                match result {
                    Err(e @ PbrlError::Io { .. }) => {
                        let msg = e.to_string();
                        assert!(
                            msg.contains(needle) && msg.contains(&*path.to_string_lossy()),
                            "{msg}"
                        );
                    }
                    other => panic!("{}: {other:?}", path.display()),
                }
            }
        }
        // A FIFO as pending file is refused too, instead of blocking on the open.
        let labels = dir.path().join("ok.jsonl");
        std::fs::write(&labels, "").unwrap();
        let mut t = FileTeacher::new(&labels, Some(fifo)).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let e = t
            .answer(
                &distinct_batch(1, 0.0),
                &TeacherContext::default(),
                &mut rng,
            )
            .unwrap_err();
        assert!(e.to_string().contains("is a FIFO"), "{e}");
    }

    /// A waiting teacher: answers arriving while it waits are used, the progress is reported,
    /// a stop request ends the wait with an error, a timeout answers the rest skip.
    #[test]
    fn a_waiting_teacher_takes_labels_written_while_it_waits() {
        use super::super::{WaitForLabels, WaitObserver, append_label};
        use std::sync::{Arc, Mutex};
        #[derive(Default)]
        struct Log {
            seen: Mutex<Vec<(usize, usize, usize)>>,
            stop: Mutex<Option<String>>,
        }
        impl WaitObserver for Log {
            fn waiting(&self, round: usize, answered: usize, total: usize) {
                self.seen.lock().unwrap().push((round, answered, total));
            }
            fn stop_requested(&self) -> Option<String> {
                self.stop.lock().unwrap().clone()
            }
        }
        let dir = tempfile::tempdir().unwrap();
        let labels = dir.path().join("labels.jsonl");
        std::fs::write(&labels, "{\"query_id\": 1, \"label\": 0}\n").unwrap();
        let pending = pending_path(&labels);
        let log = Arc::new(Log::default());
        let wait = |timeout| WaitForLabels {
            timeout,
            poll: std::time::Duration::from_millis(20),
            observer: log.clone(),
        };
        let mut t = FileTeacher::new(&labels, Some(pending.clone()))
            .unwrap()
            .with_run_id("r")
            .with_wait(wait(None));
        let b = distinct_batch(3, 0.0);
        let writer = {
            let labels = labels.clone();
            let pending = pending.clone();
            std::thread::spawn(move || {
                // The open queries are listed before the teacher waits.
                let listed = || {
                    std::fs::read_to_string(&pending)
                        .map(|t| t.matches('\n').count())
                        .unwrap_or(0)
                };
                while listed() < 2 {
                    std::thread::sleep(std::time::Duration::from_millis(5));
                }
                for (q, a) in [(0, Answer::Prefer1), (2, Answer::Equal)] {
                    std::thread::sleep(std::time::Duration::from_millis(60));
                    let line = LabelLine {
                        run_id: Some("r".into()),
                        query_id: q,
                        answer: a,
                    };
                    append_label(&labels, &line).unwrap();
                }
            })
        };
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let ctx = TeacherContext {
            round: 4,
            margin: 0.0,
        };
        let a = t.answer(&b, &ctx, &mut rng).unwrap();
        writer.join().unwrap();
        assert_eq!(a, [Answer::Prefer1, Answer::Prefer0, Answer::Equal]);
        assert_eq!(t.missing(), 0);
        let seen = log.seen.lock().unwrap().clone();
        assert_eq!(seen.first(), Some(&(4, 1, 3)));
        assert_eq!(seen.last(), Some(&(4, 3, 3)));
        let text = std::fs::read_to_string(&pending).unwrap();
        assert!(text.lines().all(|l| l.ends_with(",\"round\":4}")), "{text}");
        // A stop request ends the wait with an error naming the reason and the count.
        let mut b2 = distinct_batch(5, 50.0);
        b2.ids = vec![10, 11, 12, 13, 14];
        *log.stop.lock().unwrap() = Some("SIGTERM".into());
        match t.answer(&b2, &ctx, &mut rng) {
            Err(
                e @ PbrlError::LabelWaitStopped {
                    answered: 0,
                    total: 5,
                    ..
                },
            ) => {
                assert!(e.to_string().contains("stopped by SIGTERM"), "{e}");
            }
            other => panic!("{other:?}"),
        }
        // A timeout answers the open queries skip.
        *log.stop.lock().unwrap() = None;
        let mut t = FileTeacher::new(&labels, Some(pending.clone()))
            .unwrap()
            .with_run_id("r")
            .with_wait(wait(Some(std::time::Duration::from_millis(50))));
        assert_eq!(t.answer(&b2, &ctx, &mut rng).unwrap(), [Answer::Skip; 5]);
        assert_eq!(t.missing(), 5);
        assert!(t.warnings().iter().any(|w| w.contains("5 of 5 unanswered")));
    }
}
