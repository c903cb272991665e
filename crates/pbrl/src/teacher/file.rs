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
/// `{"run_id": "pbrl-s0-3f9a1c2e", "query_id": 12, "digest": "9c1f…", "segment_0": {"obs":
/// [[..]..], "act": [[..]..]}, "segment_1": {..}}` (written by [`write_pending_queries`]).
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
        })
    }

    /// The same teacher for the run `run_id`: its pending lines carry the id and it takes only
    /// labels with this `run_id` or none.
    pub fn with_run_id(mut self, run_id: impl Into<String>) -> FileTeacher {
        self.run_id = Some(run_id.into());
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
        _ctx: &TeacherContext,
        _rng: &mut ChaCha8Rng,
    ) -> Result<Vec<Answer>> {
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
        if let (Some(p), None) = (&self.pending_path, &self.pending) {
            self.pending = Some(pending_digests(p, self.run_id.as_deref())?);
        }
        let mut answers = Vec::with_capacity(batch.len());
        let mut new_pending = Vec::new();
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
                    self.missing += 1;
                    if listed.is_none() {
                        new_pending.push(i);
                    }
                }
            }
        }
        if let (Some(p), false) = (&self.pending_path, new_pending.is_empty()) {
            write_pending_queries(p, self.run_id.as_deref(), batch, &new_pending)?;
            let listed = self.pending.get_or_insert_default();
            for &i in &new_pending {
                listed.insert(batch.ids[i], query_digest(batch, i));
            }
        }
        Ok(answers)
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
}
