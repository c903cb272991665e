//! `teacher_wait = true`: a feedback round of `battle pbrl` waits for the labels file; a
//! SIGTERM while it waits stops the run (exit 75) with its run dir as its last checkpoint left
//! it, and `--resume`, once the labels are in the file, ends with the files of an uninterrupted
//! run given the same labels (byte for byte but the teacher's path). A wait without a `file:`
//! teacher is refused, and a timeout answers the round skip.

mod common;

use common::label::{Killed, pending_ids, wait_for, waiting_pbrl};
use std::process::Stdio;

/// Labels without `run_id` for queries 0..4 (they answer any run reading the file).
const LABELS: &str = "{\"query_id\": 0, \"label\": 1}\n{\"query_id\": 1, \"label\": 0}\n\
                      {\"query_id\": 2, \"label\": \"equal\"}\n{\"query_id\": 3, \"label\": 1}\n";

const ALLOWED: common::Allowed<'static> = common::Allowed {
    summary_keys: &["teacher"],
    config_lines: &["teacher = "],
};

fn stderr(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn a_sigterm_while_waiting_stops_the_run_and_resume_gives_the_uninterrupted_result() {
    let dir = tempfile::tempdir().unwrap();
    // The reference: the labels are there before the round asks.
    let (full, full_labels) = (dir.path().join("full"), dir.path().join("full.jsonl"));
    std::fs::write(&full_labels, LABELS).unwrap();
    let r = waiting_pbrl(&full, &full_labels, true).output().unwrap();
    assert!(r.status.success(), "{}", stderr(&r));
    assert!(!stderr(&r).contains("waiting for labels"), "{}", stderr(&r));
    // The waiting run: stopped by SIGTERM at its round.
    let (cut, labels) = (dir.path().join("cut"), dir.path().join("cut.jsonl"));
    std::fs::write(&labels, "").unwrap();
    let log = dir.path().join("cut.log");
    let mut child = Killed(
        waiting_pbrl(&cut, &labels, true)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&log).unwrap())
            .spawn()
            .unwrap(),
    );
    let pending = pbrl::pending_path(&labels);
    wait_for(300, "the round to wait", || {
        let text = std::fs::read_to_string(&log).unwrap_or_default();
        text.contains("waiting for labels 0/4").then_some(())
    });
    assert_eq!(pending_ids(&pending), [0, 1, 2, 3]);
    let before: Vec<_> = std::fs::read_dir(&cut)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    let killed = std::process::Command::new("kill")
        .args(["-TERM", &child.0.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let status = wait_for(60, "the run to stop", || child.0.try_wait().unwrap());
    let text = std::fs::read_to_string(&log).unwrap();
    assert_eq!(status.code(), Some(75), "{text}");
    assert!(
        text.contains("stopped by SIGTERM while waiting for labels (0/4 of round 0")
            && text.contains("--resume"),
        "{text}"
    );
    assert!(cut.join("checkpoint.safetensors").exists(), "{text}");
    assert!(!cut.join("summary.json").exists());
    let after: Vec<_> = std::fs::read_dir(&cut)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(before, after, "no file added or removed while it waited");
    // The person answers, the run resumes to the uninterrupted result.
    std::fs::write(&labels, LABELS).unwrap();
    let r = std::process::Command::new(env!("CARGO_BIN_EXE_battle"))
        .args(["pbrl", "--resume"])
        .arg(&cut)
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", stderr(&r));
    assert!(stderr(&r).contains("resuming from step"), "{}", stderr(&r));
    assert_eq!(pending_ids(&pending), [0, 1, 2, 3], "nothing listed twice");
    common::assert_same_run(&full, &cut, "SIGTERM while waiting", ALLOWED);
}

#[test]
fn a_wait_needs_a_file_teacher_and_a_timeout_answers_skip() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let r = std::process::Command::new(env!("CARGO_BIN_EXE_battle"))
        .args(["pbrl", "--set", "teacher_wait=true", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert_eq!(r.status.code(), Some(1));
    assert!(stderr(&r).contains("`teacher_wait = true` needs a `file:PATH` teacher"));
    assert!(!out.exists(), "refused before the run dir is made");
    let labels = dir.path().join("labels.jsonl");
    std::fs::write(&labels, "").unwrap();
    let r = waiting_pbrl(&out, &labels, true)
        .args(["--set", "teacher_wait_timeout_s=1"])
        .output()
        .unwrap();
    assert!(r.status.success(), "{}", stderr(&r));
    assert!(
        stderr(&r).contains("4 of 4 unanswered, answered skip"),
        "{}",
        stderr(&r)
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["labels_used"], 0);
}
