//! Pending-queries files, and the keys that identify a query in them: the run id and the
//! query digest.

use super::labels::check_regular;
use crate::error::{PbrlError, Result};
use crate::preference::QueryBatch;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::io::Write;
use std::path::Path;

pub(super) const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

/// 64-bit FNV-1a of `bytes`, continuing from `h` (start with `FNV_OFFSET`).
pub(super) fn fnv1a(mut h: u64, bytes: &[u8]) -> u64 {
    for &b in bytes {
        h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
    }
    h
}

/// The fingerprint of query `i` of `batch`: 16 hex digits of the FNV-1a of its shape and of the
/// f32 bits of both segments' observations and actions.
pub fn query_digest(batch: &QueryBatch, i: usize) -> String {
    let q = batch.query(i);
    let mut h = FNV_OFFSET;
    for d in [batch.segment_len, batch.obs_dim, batch.act_dim] {
        h = fnv1a(h, &(d as u64).to_le_bytes());
    }
    for s in 0..2 {
        for x in q.obs[s].iter().chain(q.act[s]) {
            h = fnv1a(h, &x.to_bits().to_le_bytes());
        }
    }
    format!("{h:016x}")
}

/// The id a run writes into its pending lines: the run dir's name, the seed and 8 hex digits of
/// a hash of the dir's canonical path and the seed, e.g. `pbrl-s0-3f9a1c2e`. It is the same for
/// every resume of the run (from any working directory) and differs between run dirs and seeds.
pub fn run_id(run_dir: &Path, seed: u64) -> String {
    let dir = std::fs::canonicalize(run_dir)
        .or_else(|_| std::path::absolute(run_dir))
        .unwrap_or_else(|_| run_dir.to_path_buf());
    let name = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "run".into());
    let h = fnv1a(
        fnv1a(FNV_OFFSET, dir.as_os_str().as_encoded_bytes()),
        &seed.to_le_bytes(),
    );
    format!("{name}-s{seed}-{:08x}", h >> 32)
}

/// One segment of a pending line.
#[derive(Serialize)]
struct PendingSegment<'a> {
    #[serde(skip_serializing_if = "Option::is_none")]
    start: Option<usize>,
    obs: Vec<&'a [f32]>,
    act: Vec<&'a [f32]>,
}

/// One line of a pending file (see [`FileTeacher`]).
#[derive(Serialize)]
struct PendingLine<'a> {
    #[serde(skip_serializing_if = "Option::is_none")]
    run_id: Option<&'a str>,
    query_id: u64,
    digest: String,
    segment_0: PendingSegment<'a>,
    segment_1: PendingSegment<'a>,
    #[serde(skip_serializing_if = "Option::is_none")]
    round: Option<usize>,
}

/// What [`pending_digests`] reads of a pending line.
#[derive(Deserialize)]
struct PendingKey {
    #[serde(default)]
    run_id: Option<String>,
    query_id: u64,
    #[serde(default)]
    digest: Option<String>,
}

/// Appends the pairs of `batch` whose index is in `which` to a pending-queries JSONL file, one
/// line per query: `{"run_id": "…", "query_id": 12, "digest": "…", "segment_0": {"obs":
/// [[..]..], "act": [[..]..]}, "segment_1": {..}, "round": 3}` (`run_id` and the 0-based
/// feedback `round` only if given; a segment's `"start": t`, the episode step it starts at, where
/// the batch knows it; no rewards: the
/// person labelling must not see them; see [`FileTeacher`]). The lines go in with one write, so
/// runs appending to the same file do not interleave them; a last line left without its newline
/// (a killed run) is ended first. Anything but a regular file at `path` is refused.
///
/// [`FileTeacher`]: super::FileTeacher
pub fn write_pending_queries(
    path: &Path,
    run_id: Option<&str>,
    round: Option<usize>,
    batch: &QueryBatch,
    which: &[usize],
) -> Result<()> {
    let io = |source| PbrlError::Io {
        path: path.to_path_buf(),
        source,
    };
    if path.exists() {
        check_regular(path, "the pending file")?;
    }
    let mut buf = Vec::new();
    for &i in which {
        let q = batch.query(i);
        let seg = |s: usize| PendingSegment {
            start: q.start[s],
            obs: q.obs[s].chunks(batch.obs_dim.max(1)).collect(),
            act: q.act[s].chunks(batch.act_dim.max(1)).collect(),
        };
        let line = PendingLine {
            run_id,
            query_id: q.id,
            digest: query_digest(batch, i),
            segment_0: seg(0),
            segment_1: seg(1),
            round,
        };
        serde_json::to_writer(&mut buf, &line)
            .map_err(|e| io(std::io::Error::other(e.to_string())))?;
        buf.push(b'\n');
    }
    let mut file = super::open_for_append(path).map_err(io)?;
    super::append_lines(&mut file, buf).map_err(io)?;
    file.flush().map_err(io)
}

/// The digests of the queries of run `run_id` in the pending file `path`, by query id (lines of
/// other runs, lines without a digest — an older format — and unreadable lines are passed over;
/// an absent file holds none).
pub(super) fn pending_digests(path: &Path, run_id: Option<&str>) -> Result<HashMap<u64, String>> {
    use std::io::BufRead;
    let io = |source| PbrlError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut out = HashMap::new();
    if !path.exists() {
        return Ok(out);
    }
    check_regular(path, "the pending file")?;
    let mut reader = std::io::BufReader::new(std::fs::File::open(path).map_err(io)?);
    let mut line = Vec::new();
    loop {
        line.clear();
        if reader.read_until(b'\n', &mut line).map_err(io)? == 0 {
            break;
        }
        if let Ok(PendingKey {
            run_id: r,
            query_id,
            digest: Some(d),
        }) = serde_json::from_slice::<PendingKey>(&line)
            && r.as_deref() == run_id
        {
            out.entry(query_id).or_insert(d);
        }
    }
    Ok(out)
}

/// One segment of a pending query as [`read_pending_queries`] reads it.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PendingSegmentData {
    /// The episode step the segment starts at, if the line says.
    #[serde(default)]
    pub start: Option<usize>,
    /// The observations, one row per step.
    pub obs: Vec<Vec<f32>>,
    /// The actions, one row per step.
    pub act: Vec<Vec<f32>>,
}

/// A query of a pending file (see [`FileTeacher`]), as [`read_pending_queries`] reads it.
///
/// [`FileTeacher`]: super::FileTeacher
#[derive(Clone, Debug, PartialEq)]
pub struct PendingQuery {
    /// The run that asked it (`None`: a line without `run_id`).
    pub run_id: Option<String>,
    /// The query id.
    pub query_id: u64,
    /// The segments' fingerprint ([`query_digest`]), if the line has one.
    pub digest: Option<String>,
    /// The 0-based feedback round, if the line has one.
    pub round: Option<usize>,
    /// σ⁰ and σ¹.
    pub segments: [PendingSegmentData; 2],
}

#[derive(Deserialize)]
struct PendingLineIn {
    #[serde(default)]
    run_id: Option<String>,
    query_id: u64,
    #[serde(default)]
    digest: Option<String>,
    #[serde(default)]
    round: Option<usize>,
    segment_0: PendingSegmentData,
    segment_1: PendingSegmentData,
}

/// The most bytes of one pending line [`read_pending_queries`] reads (64 MiB); a longer line is
/// passed over.
pub const MAX_PENDING_LINE_BYTES: usize = 64 << 20;

/// The queries of run `run_id` (`None`: lines without `run_id`) in the pending file `path` from
/// byte `offset` on, and the offset after the last complete line read: call it again with that
/// offset to read only what was appended since. Lines of other runs, unreadable lines and lines
/// longer than [`MAX_PENDING_LINE_BYTES`] are passed over; a last line without its newline (one
/// being written) is left for the next call. An absent file holds none; anything but a regular
/// file is refused.
pub fn read_pending_queries(
    path: &Path,
    offset: u64,
    run_id: Option<&str>,
) -> Result<(Vec<PendingQuery>, u64)> {
    use std::io::{BufRead, Read, Seek, SeekFrom};
    let io = |source| PbrlError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut out = Vec::new();
    if !path.exists() {
        return Ok((out, 0));
    }
    let meta = check_regular(path, "the pending file")?;
    // A file that shrank (replaced) is read again from the start.
    let offset = if meta.len() < offset { 0 } else { offset };
    let mut file = std::fs::File::open(path).map_err(io)?;
    file.seek(SeekFrom::Start(offset)).map_err(io)?;
    let mut reader = std::io::BufReader::new(file);
    let mut pos = offset;
    let mut line = Vec::new();
    loop {
        line.clear();
        let n = (&mut reader)
            .take(MAX_PENDING_LINE_BYTES as u64 + 1)
            .read_until(b'\n', &mut line)
            .map_err(io)?;
        if n == 0 {
            break;
        }
        if line.last() != Some(&b'\n') {
            if n > MAX_PENDING_LINE_BYTES {
                // Too long: skip to its end.
                let mut rest = Vec::new();
                let m = reader.read_until(b'\n', &mut rest).map_err(io)?;
                if rest.last() != Some(&b'\n') {
                    break;
                }
                pos += (n + m) as u64;
                continue;
            }
            break;
        }
        pos += n as u64;
        if let Ok(l) = serde_json::from_slice::<PendingLineIn>(&line)
            && l.run_id.as_deref() == run_id
        {
            out.push(PendingQuery {
                run_id: l.run_id,
                query_id: l.query_id,
                digest: l.digest,
                round: l.round,
                segments: [l.segment_0, l.segment_1],
            });
        }
    }
    Ok((out, pos))
}

#[cfg(test)]
mod tests {
    use super::super::test_util::distinct_batch;
    use super::*;

    #[test]
    fn a_cut_last_pending_line_is_ended_before_appending() {
        let dir = tempfile::tempdir().unwrap();
        let pending = dir.path().join("p.jsonl");
        std::fs::write(&pending, "{\"query_id\": 9, \"segm").unwrap();
        let b = distinct_batch(1, 0.0);
        write_pending_queries(&pending, Some("r"), Some(2), &b, &[0]).unwrap();
        let text = std::fs::read_to_string(&pending).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 2);
        let v: serde_json::Value = serde_json::from_str(lines[1]).unwrap();
        assert_eq!(
            (v["run_id"].as_str(), v["query_id"].as_u64()),
            (Some("r"), Some(0))
        );
        assert!(
            lines[1].starts_with("{\"run_id\":\"r\",\"query_id\":0,\"digest\":"),
            "{}",
            lines[1]
        );
        assert!(lines[1].ends_with(",\"round\":2}"), "{}", lines[1]);
        let (read, end) = read_pending_queries(&pending, 0, Some("r")).unwrap();
        assert_eq!(end, text.len() as u64);
        assert_eq!(read.len(), 1, "the cut line is passed over");
        let q = &read[0];
        assert_eq!(
            (q.query_id, q.round, q.run_id.as_deref()),
            (0, Some(2), Some("r"))
        );
        assert_eq!(q.segments[0].obs.len(), 3);
        assert_eq!(q.segments[1].act[2], vec![0.5]);
        assert!(
            read_pending_queries(&pending, 0, Some("other"))
                .unwrap()
                .0
                .is_empty()
        );
        // A line still being written (no newline yet) is left for the next read.
        std::fs::OpenOptions::new()
            .append(true)
            .open(&pending)
            .unwrap()
            .write_all(b"{\"query_id\": 5")
            .unwrap();
        let (again, end2) = read_pending_queries(&pending, end, Some("r")).unwrap();
        assert!(again.is_empty() && end2 == end);
    }

    #[test]
    fn run_ids_are_stable_per_dir_and_seed() {
        let dir = tempfile::tempdir().unwrap();
        let (a, b) = (dir.path().join("run-a"), dir.path().join("run-b"));
        std::fs::create_dir(&a).unwrap();
        std::fs::create_dir(&b).unwrap();
        let id = run_id(&a, 0);
        assert!(
            id.starts_with("run-a-s0-") && id.len() == "run-a-s0-".len() + 8,
            "{id}"
        );
        assert_eq!(
            run_id(&a.join("..").join("run-a"), 0),
            id,
            "same dir, other spelling"
        );
        assert_ne!(run_id(&a, 1), id);
        assert_ne!(run_id(&b, 0)[6..], id[6..]);
    }
}
