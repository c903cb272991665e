//! Labels files: one answer per line, read strictly or leniently, and written.

use crate::error::{PbrlError, Result};
use crate::preference::Answer;
use std::collections::HashMap;
use std::io::Write;
use std::path::Path;

/// One line of a labels file (the format is [`FileTeacher`]'s).
///
/// [`FileTeacher`]: super::FileTeacher
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LabelLine {
    /// The run the label is for (`None`: the query with this id in any run reading the file).
    pub run_id: Option<String>,
    /// The query id.
    pub query_id: u64,
    /// The answer.
    pub answer: Answer,
}

/// A line of a labels file that [`read_labels_lenient`] passed over.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct BadLine {
    /// 1-based line number.
    pub line: usize,
    /// What is wrong with it.
    pub reason: String,
    /// The line as read (invalid UTF-8 replaced by U+FFFD).
    pub text: String,
}

/// The most bytes a labels file may hold: 64 MiB, about a million labels.
pub const MAX_LABELS_BYTES: u64 = 64 << 20;

fn label_json(answer: Answer) -> serde_json::Value {
    match answer {
        Answer::Prefer0 => serde_json::json!(0),
        Answer::Prefer1 => serde_json::json!(1),
        Answer::Equal => serde_json::json!("equal"),
        Answer::Skip => serde_json::json!("skip"),
    }
}

/// What a file that is not a regular file is, for the error.
fn file_kind(t: std::fs::FileType) -> &'static str {
    if t.is_dir() {
        return "a directory";
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_fifo() {
            return "a FIFO";
        }
        if t.is_socket() {
            return "a socket";
        }
        if t.is_char_device() {
            return "a character device";
        }
        if t.is_block_device() {
            return "a block device";
        }
    }
    "not a regular file"
}

/// An [`PbrlError::Io`] of kind `InvalidInput` for `path`.
fn refused(path: &Path, reason: String) -> PbrlError {
    PbrlError::Io {
        path: path.to_path_buf(),
        source: std::io::Error::new(std::io::ErrorKind::InvalidInput, reason),
    }
}

/// Refuses anything at `path` but a regular file (symbolic links followed): reading a FIFO
/// blocks until someone writes, a device such as `/dev/zero` never ends.
pub(super) fn check_regular(path: &Path, what: &str) -> Result<std::fs::Metadata> {
    let meta = std::fs::metadata(path).map_err(|source| PbrlError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    if !meta.is_file() {
        return Err(refused(
            path,
            format!(
                "{} is {}, not a regular file",
                what,
                file_kind(meta.file_type())
            ),
        ));
    }
    Ok(meta)
}

/// The whole of the labels file `path`, which must be a regular file of at most
/// [`MAX_LABELS_BYTES`]; anything else is an [`PbrlError::Io`] naming what it is.
fn read_labels_bytes(path: &Path) -> Result<Vec<u8>> {
    use std::io::Read;
    let io = |source| PbrlError::Io {
        path: path.to_path_buf(),
        source,
    };
    let too_big = || {
        refused(
            path,
            format!(
                "the labels file is larger than {} MiB",
                MAX_LABELS_BYTES >> 20
            ),
        )
    };
    let meta = check_regular(path, "the labels file")?;
    if meta.len() > MAX_LABELS_BYTES {
        return Err(too_big());
    }
    let file = std::fs::File::open(path).map_err(io)?;
    // It may have been replaced between the two looks, and may grow while it is read.
    if !file.metadata().map_err(io)?.is_file() {
        return Err(refused(
            path,
            "the labels file is not a regular file".into(),
        ));
    }
    let mut bytes = Vec::with_capacity(meta.len() as usize);
    file.take(MAX_LABELS_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(io)?;
    if bytes.len() as u64 > MAX_LABELS_BYTES {
        return Err(too_big());
    }
    Ok(bytes)
}

/// One non-blank line of a labels file.
fn parse_label_line(line: &str) -> std::result::Result<LabelLine, String> {
    let v: serde_json::Value = serde_json::from_str(line).map_err(|e| format!("not JSON: {e}"))?;
    let obj = v.as_object().ok_or("not a JSON object")?;
    if let Some(k) = obj
        .keys()
        .find(|k| !matches!(k.as_str(), "query_id" | "label" | "run_id"))
    {
        return Err(format!(
            "unknown field `{k}` (expected query_id, label and optionally run_id)"
        ));
    }
    let query_id = obj
        .get("query_id")
        .ok_or("missing `query_id`")?
        .as_u64()
        .ok_or("`query_id` must be a non-negative integer")?;
    let answer = match obj.get("label").ok_or("missing `label`")? {
        serde_json::Value::Number(x) if x.as_u64() == Some(0) => Answer::Prefer0,
        serde_json::Value::Number(x) if x.as_u64() == Some(1) => Answer::Prefer1,
        serde_json::Value::String(s) if s == "equal" => Answer::Equal,
        serde_json::Value::String(s) if s == "skip" => Answer::Skip,
        other => {
            return Err(format!(
                "`label` must be 0, 1, \"equal\" or \"skip\", got {other}"
            ));
        }
    };
    let run_id = match obj.get("run_id") {
        None => None,
        Some(serde_json::Value::String(s)) if !s.is_empty() => Some(s.clone()),
        Some(other) => return Err(format!("`run_id` must be a non-empty string, got {other}")),
    };
    Ok(LabelLine {
        run_id,
        query_id,
        answer,
    })
}

/// The labels of a labels file and its wrong lines, in file order. A key (`run_id`, `query_id`)
/// seen before is wrong with another answer (the first line is kept) and ignored with the same
/// one. With `strict`, parsing stops at the first wrong line, and any repeated key is wrong.
fn parse_labels(bytes: &[u8], strict: bool) -> (Vec<LabelLine>, Vec<BadLine>) {
    let (mut out, mut bad) = (Vec::new(), Vec::new());
    let mut seen: HashMap<(Option<String>, u64), (usize, Answer)> = HashMap::new();
    let segments: Vec<&[u8]> = bytes.split(|&b| b == b'\n').collect();
    let unterminated = segments.len() - 1;
    for (n, raw) in segments.iter().enumerate() {
        let raw = raw.strip_suffix(b"\r").unwrap_or(raw);
        let text = String::from_utf8_lossy(raw);
        if text.trim().is_empty() {
            continue;
        }
        let parsed = match std::str::from_utf8(raw) {
            Ok(s) => parse_label_line(s),
            Err(e) => Err(format!("not UTF-8 ({e})")),
        };
        let mut reason = match parsed {
            Ok(l) => {
                let key = (l.run_id.clone(), l.query_id);
                let of_run = match &l.run_id {
                    Some(r) => format!(" of run `{r}`"),
                    None => String::new(),
                };
                match seen.get(&key) {
                    None => {
                        seen.insert(key, (n + 1, l.answer));
                        out.push(l);
                        continue;
                    }
                    Some(&(_, a)) if a == l.answer && !strict => continue,
                    Some(&(first, a)) if a == l.answer => format!(
                        "duplicate query_id {}{of_run} (first on line {first})",
                        l.query_id
                    ),
                    Some(&(first, _)) => format!(
                        "duplicate query_id {}{of_run} with another label than on line {first}, \
                         which is kept",
                        l.query_id
                    ),
                }
            }
            Err(r) => r,
        };
        if n == unterminated && reason.starts_with("not JSON") {
            reason.push_str(" (the last line has no newline: is it still being written?)");
        }
        bad.push(BadLine {
            line: n + 1,
            reason,
            text: text.into_owned(),
        });
        if strict {
            break;
        }
    }
    (out, bad)
}

/// Parses a labels file strictly (the format is [`FileTeacher`]'s): the first malformed line is
/// a [`PbrlError::MalformedLabel`] naming it, and a repeated (`run_id`, `query_id`) is refused.
/// The file must be a regular file of at most [`MAX_LABELS_BYTES`] (a FIFO, a directory or a
/// device is an [`PbrlError::Io`] saying so).
///
/// [`FileTeacher`]: super::FileTeacher
pub fn read_labels(path: &Path) -> Result<Vec<LabelLine>> {
    let (labels, bad) = parse_labels(&read_labels_bytes(path)?, true);
    match bad.into_iter().next() {
        Some(b) => Err(PbrlError::MalformedLabel {
            path: path.to_path_buf(),
            line: b.line,
            reason: b.reason,
        }),
        None => Ok(labels),
    }
}

/// Parses a labels file leniently: the valid labels and the lines passed over (bad JSON, an
/// unknown field, a bad value, a repeated (`run_id`, `query_id`) with another answer than its
/// first line — a repeat with the same answer is ignored). Only a file that cannot be read (or
/// is not a regular file of at most [`MAX_LABELS_BYTES`]) is an error.
pub fn read_labels_lenient(path: &Path) -> Result<(Vec<LabelLine>, Vec<BadLine>)> {
    Ok(parse_labels(&read_labels_bytes(path)?, false))
}

/// Writes a labels file (the format [`read_labels`] reads; `run_id` only where set).
pub fn write_labels(path: &Path, labels: &[LabelLine]) -> Result<()> {
    let io = |source| PbrlError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).map_err(io)?);
    for l in labels {
        writeln!(f, "{}", label_line_text(l)).map_err(io)?;
    }
    f.flush().map_err(io)
}

/// One labels-file line (no newline) for `l`: `{"run_id": …, "query_id": …, "label": …}`.
fn label_line_text(l: &LabelLine) -> String {
    let mut v = serde_json::json!({"query_id": l.query_id, "label": label_json(l.answer)});
    if let Some(r) = &l.run_id {
        v["run_id"] = serde_json::json!(r);
    }
    v.to_string()
}

/// Appends `label` to the labels file `path` (created if absent) as one line, with one write in
/// append mode, then syncs it: a reader (a run's [`FileTeacher`]) sees the whole line or none
/// of it. A last line left without its newline is ended first. Anything but a regular file at
/// `path` is refused, as is a file that would grow past [`MAX_LABELS_BYTES`].
///
/// [`FileTeacher`]: super::FileTeacher
pub fn append_label(path: &Path, label: &LabelLine) -> Result<()> {
    let io = |source| PbrlError::Io {
        path: path.to_path_buf(),
        source,
    };
    if path.exists() {
        check_regular(path, "the labels file")?;
    }
    let mut buf = label_line_text(label).into_bytes();
    buf.push(b'\n');
    let mut file = super::open_for_append(path).map_err(io)?;
    let len = file.metadata().map_err(io)?.len();
    if len + buf.len() as u64 + 1 > MAX_LABELS_BYTES {
        return Err(refused(
            path,
            format!(
                "the labels file would grow past {} MiB",
                MAX_LABELS_BYTES >> 20
            ),
        ));
    }
    super::append_lines(&mut file, buf).map_err(io)?;
    file.sync_data().map_err(io)
}

/// Takes `label` back: removes the last line of the labels file `path` that reads as exactly
/// this label (other lines, blank or malformed ones included, are kept byte for byte) by
/// writing the file anew beside it and renaming it over the old one, so a reader sees the old
/// file or the new one. Returns whether a line was removed. A run that already read the label
/// has used it: taking it back changes only later reads.
pub fn remove_label(path: &Path, label: &LabelLine) -> Result<bool> {
    let io = |source| PbrlError::Io {
        path: path.to_path_buf(),
        source,
    };
    let bytes = read_labels_bytes(path)?;
    let mut starts = vec![0usize];
    for (i, b) in bytes.iter().enumerate() {
        if *b == b'\n' {
            starts.push(i + 1);
        }
    }
    let found = starts.windows(2).rev().find_map(|w| {
        let text = std::str::from_utf8(&bytes[w[0]..w[1]]).ok()?;
        (parse_label_line(text.trim()).ok()? == *label).then_some((w[0], w[1]))
    });
    let found = found.or_else(|| {
        // A last line without a newline.
        let from = *starts.last()?;
        let text = std::str::from_utf8(&bytes[from..]).ok()?;
        let trimmed = text.trim();
        (!trimmed.is_empty() && parse_label_line(trimmed).ok()? == *label)
            .then_some((from, bytes.len()))
    });
    let Some((from, to)) = found else {
        return Ok(false);
    };
    let mut kept = Vec::with_capacity(bytes.len());
    kept.extend_from_slice(&bytes[..from]);
    kept.extend_from_slice(&bytes[to..]);
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "labels".into());
    let tmp = path.with_file_name(format!(".{name}.{}.undo.tmp", std::process::id()));
    let write = || -> std::io::Result<()> {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(&kept)?;
        f.sync_all()?;
        if let Ok(meta) = std::fs::metadata(path) {
            std::fs::set_permissions(&tmp, meta.permissions())?;
        }
        std::fs::rename(&tmp, path)
    };
    if let Err(e) = write() {
        let _ = std::fs::remove_file(&tmp);
        return Err(io(e));
    }
    Ok(true)
}

#[cfg(test)]
mod tests {
    use super::super::FileTeacher;
    use super::*;

    #[test]
    fn malformed_labels_file_is_refused_with_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.jsonl");
        for (text, line, needle) in [
            (
                "{\"query_id\": 0, \"label\": 1}\n{\"query_id\": 1, \"label\": 2}\n",
                2,
                "label",
            ),
            ("\n{\"query_id\": -3, \"label\": 0}\n", 2, "query_id"),
            ("{\"query_id\": 0, \"label\": 1}\nnot json\n", 2, "not JSON"),
            ("{\"query_id\": 0}\n", 1, "missing `label`"),
            (
                "{\"query_id\": 4, \"label\": 0}\n{\"query_id\": 4, \"label\": 1}\n",
                2,
                "duplicate",
            ),
            (
                "{\"query_id\": 4, \"label\": 0, \"x\": 1}\n",
                1,
                "unknown field",
            ),
        ] {
            std::fs::write(&path, text).unwrap();
            match read_labels(&path) {
                Err(PbrlError::MalformedLabel {
                    line: l, reason, ..
                }) => {
                    assert_eq!(l, line, "{text}");
                    assert!(reason.contains(needle), "{reason}");
                }
                other => panic!("{text}: {other:?}"),
            }
            assert!(FileTeacher::new(&path, None).is_err());
        }
    }

    #[test]
    fn the_lenient_reader_passes_over_every_kind_of_bad_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("labels.jsonl");
        let mut bytes = b"{\"query_id\": 0, \"label\": 1}\n\
            not json\n\
            [1, 2]\n\
            {\"query_id\": 1, \"label\": 2}\n\
            {\"query_id\": -1, \"label\": 0}\n\
            {\"label\": 0}\n\
            {\"query_id\": 3, \"label\": 0, \"run_id\": 7}\n\
            {\"query_id\": 0, \"label\": 1}\n\
            {\"query_id\": 0, \"label\": \"equal\"}\n\
            {\"query_id\": 0, \"label\": \"skip\", \"run_id\": \"r\"}\n\
            \n"
        .to_vec();
        bytes.extend_from_slice(
            b"\xff\xfe\n{\"query_id\": 5, \"label\": \"equal\"}\r\n{\"query_id\": 6, \"la",
        );
        std::fs::write(&path, &bytes).unwrap();
        let (labels, bad) = read_labels_lenient(&path).unwrap();
        let got: Vec<(Option<&str>, u64, Answer)> = labels
            .iter()
            .map(|l| (l.run_id.as_deref(), l.query_id, l.answer))
            .collect();
        assert_eq!(
            got,
            [
                (None, 0, Answer::Prefer1),
                (Some("r"), 0, Answer::Skip),
                (None, 5, Answer::Equal),
            ]
        );
        let lines: Vec<usize> = bad.iter().map(|b| b.line).collect();
        assert_eq!(lines, [2, 3, 4, 5, 6, 7, 9, 12, 14], "{bad:?}");
        for (b, needle) in bad.iter().zip([
            "not JSON",
            "not a JSON object",
            "`label` must be",
            "`query_id` must be",
            "missing `query_id`",
            "`run_id` must be",
            "another label",
            "not UTF-8",
            "no newline",
        ]) {
            assert!(b.reason.contains(needle), "line {}: {}", b.line, b.reason);
        }
    }

    #[test]
    fn appended_labels_are_read_back_and_taken_back_line_by_line() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("labels.jsonl");
        std::fs::write(
            &path,
            "{\"query_id\": 9, \"label\": 1}\nnot json\n{\"query_id\": 8, \"label\": 0}",
        )
        .unwrap();
        let l = |q, a| LabelLine {
            run_id: Some("r".into()),
            query_id: q,
            answer: a,
        };
        append_label(&path, &l(0, Answer::Prefer1)).unwrap();
        append_label(&path, &l(1, Answer::Skip)).unwrap();
        append_label(&path, &l(0, Answer::Prefer1)).unwrap();
        let (lines, bad) = read_labels_lenient(&path).unwrap();
        assert_eq!(bad.len(), 1);
        assert_eq!(lines.len(), 4, "{lines:?}");
        assert_eq!(lines[3], l(1, Answer::Skip));
        // The last matching line goes; the others stay byte for byte.
        assert!(remove_label(&path, &l(0, Answer::Prefer1)).unwrap());
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(
            text,
            "{\"query_id\": 9, \"label\": 1}\nnot json\n{\"query_id\": 8, \"label\": 0}\n\
             {\"label\":1,\"query_id\":0,\"run_id\":\"r\"}\n{\"label\":\"skip\",\"query_id\":1,\"run_id\":\"r\"}\n"
        );
        assert!(!remove_label(&path, &l(5, Answer::Equal)).unwrap());
        assert!(remove_label(&path, &l(1, Answer::Skip)).unwrap());
        assert!(remove_label(&path, &l(0, Answer::Prefer1)).unwrap());
        assert_eq!(read_labels_lenient(&path).unwrap().0.len(), 2);
        assert!(
            std::fs::read_dir(dir.path()).unwrap().count() == 1,
            "no temporary left"
        );
        // Not a regular file: refused.
        assert!(append_label(dir.path(), &l(0, Answer::Equal)).is_err());
    }
}
