//! Teachers that label segment pairs: the scripted teacher of \[RAT\] App. E (prefer the larger
//! ground-truth return), the B-Pref noise models of Lee et al. 2021 ("B-Pref", `reward_model.py`
//! `get_label`, `:376-425`: rationality β, myopia γ, mistake ε, skip and equal thresholds), and a
//! teacher that answers from a JSONL labels file so that a person's answers can be used.

use crate::error::{PbrlError, Result};
use crate::preference::{Answer, QueryBatch};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::{HashMap, HashSet};
use std::io::Write;
use std::path::{Path, PathBuf};

/// What a teacher knows about the run when it is asked (for B-Pref's relative thresholds).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct TeacherContext {
    /// 0-based feedback round.
    pub round: usize,
    /// B-Pref's `margin` = mean(last 10 true episode returns) · T / H (`train_PEBBLE.py`).
    pub margin: f64,
}

/// A source of preference labels.
pub trait Teacher: Send {
    /// One answer per pair of `batch`, in order. Any teacher may answer [`Answer::Skip`] or
    /// [`Answer::Equal`].
    fn answer(
        &mut self,
        batch: &QueryBatch,
        ctx: &TeacherContext,
        rng: &mut ChaCha8Rng,
    ) -> Result<Vec<Answer>>;
}

/// How the skip/equal thresholds evolve across rounds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ThresholdSchedule {
    /// thres = margin · ε in every round (B-Pref's intent).
    #[default]
    Fixed,
    /// As coded: margin · ε in round 0, margin · ε² afterwards (docs/algorithm.md §9.9,
    /// `train_RAT_mani.py:556-557` with `reward_model.py:145-149`).
    AsCoded,
}

/// The B-Pref simulated teacher's parameters. The default is the perfectly rational scripted
/// teacher of \[RAT\] App. E (RAT config: β = −1, γ = 1, every ε = 0).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TeacherConfig {
    /// Rationality β: if > 0, y ∼ Bernoulli(σ(β·(R̃¹ − R̃⁰))) (`teacher_beta`; ≤ 0 is deterministic).
    pub beta: f64,
    /// Myopia γ: step t of T weighted γ^(T−1−t), later steps weigh more (`teacher_gamma`).
    pub gamma: f64,
    /// Mistake ε: each label flipped with this probability (`teacher_eps_mistake`).
    pub eps_mistake: f64,
    /// Skip ε: pairs with max(R⁰, R¹) ≤ thres = margin·ε are skipped (`teacher_eps_skip`). As in
    /// B-Pref the filter only runs when thres > 0, so it is inert on tasks whose mean return (and
    /// hence `margin`) is negative, e.g. pendulum.
    pub eps_skip: f64,
    /// Equal ε: pairs with |R⁰ − R¹| < thres = margin·ε are answered "equal"
    /// (`teacher_eps_equal`); inert, as in B-Pref, when thres ≤ 0.
    pub eps_equal: f64,
    /// Threshold schedule across rounds.
    pub threshold_schedule: ThresholdSchedule,
}

impl Default for TeacherConfig {
    fn default() -> Self {
        // RAT config: teacher_beta −1, teacher_gamma 1, all eps 0 (docs/algorithm.md §3, §8).
        TeacherConfig {
            beta: -1.0,
            gamma: 1.0,
            eps_mistake: 0.0,
            eps_skip: 0.0,
            eps_equal: 0.0,
            threshold_schedule: ThresholdSchedule::Fixed,
        }
    }
}

/// The B-Pref named noise models and their default parameters (B-Pref scripts, docs/algorithm.md §3).
pub const NOISE_MODELS: &[(&str, &str)] = &[
    ("oracle", "perfectly rational (no parameter)"),
    ("stoc", "Boltzmann rationality beta = 1"),
    ("myopic", "myopia gamma = 0.9"),
    ("mistake", "mistake eps = 0.1"),
    ("skip", "skip eps = 0.1"),
    ("equal", "equal eps = 0.1"),
];

impl TeacherConfig {
    /// The scripted teacher (the default).
    pub fn scripted() -> Self {
        Self::default()
    }

    /// Sets one named noise model (`value` overrides its B-Pref default).
    fn with_model(mut self, model: &str, value: Option<f64>) -> std::result::Result<Self, String> {
        match model {
            "oracle" if value.is_none() => {}
            "stoc" => self.beta = value.unwrap_or(1.0),
            "myopic" => self.gamma = value.unwrap_or(0.9),
            "mistake" => self.eps_mistake = value.unwrap_or(0.1),
            "skip" => self.eps_skip = value.unwrap_or(0.1),
            "equal" => self.eps_equal = value.unwrap_or(0.1),
            "oracle" => return Err("`oracle` takes no value".into()),
            _ => {
                let names: Vec<&str> = NOISE_MODELS.iter().map(|m| m.0).collect();
                return Err(format!(
                    "unknown noise model `{model}` (valid: {})",
                    names.join(", ")
                ));
            }
        }
        Ok(self)
    }

    /// Checks every value's domain.
    pub fn validate(&self) -> Result<()> {
        let prob = |key: &str, v: f64| {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(PbrlError::config(key, format!("{v} is not in [0, 1]")))
            }
        };
        prob("eps_mistake", self.eps_mistake)?;
        if !(self.gamma > 0.0 && self.gamma <= 1.0) {
            return Err(PbrlError::config(
                "gamma",
                format!("{} is not in (0, 1]", self.gamma),
            ));
        }
        for (k, v) in [
            ("beta", self.beta),
            ("eps_skip", self.eps_skip),
            ("eps_equal", self.eps_equal),
        ] {
            if !v.is_finite() {
                return Err(PbrlError::config(k, "must be finite"));
            }
        }
        if self.eps_skip < 0.0 || self.eps_equal < 0.0 {
            return Err(PbrlError::config("eps_skip/eps_equal", "must be ≥ 0"));
        }
        Ok(())
    }

    /// The (skip, equal) thresholds of a round.
    pub fn thresholds(&self, ctx: &TeacherContext) -> (f64, f64) {
        let t = |eps: f64| match (self.threshold_schedule, ctx.round) {
            (ThresholdSchedule::AsCoded, r) if r > 0 => ctx.margin * eps * eps,
            _ => ctx.margin * eps,
        };
        (t(self.eps_skip), t(self.eps_equal))
    }
}

/// The B-Pref simulated teacher (scripted when its config is the default).
#[derive(Clone, Debug, PartialEq)]
pub struct ScriptedTeacher {
    config: TeacherConfig,
}

impl ScriptedTeacher {
    /// A teacher with `config` (validated).
    pub fn new(config: TeacherConfig) -> Result<ScriptedTeacher> {
        config.validate()?;
        Ok(ScriptedTeacher { config })
    }

    /// The configuration.
    pub fn config(&self) -> &TeacherConfig {
        &self.config
    }

    /// The myopic return Σ_t γ^(T−1−t)·r_t of a segment (γ = 1: the plain sum).
    pub fn discounted_return(&self, rewards: &[f64]) -> f64 {
        let t = rewards.len();
        rewards
            .iter()
            .enumerate()
            .map(|(i, r)| r * self.config.gamma.powi((t - 1 - i) as i32))
            .sum()
    }
}

impl Teacher for ScriptedTeacher {
    fn answer(
        &mut self,
        batch: &QueryBatch,
        ctx: &TeacherContext,
        rng: &mut ChaCha8Rng,
    ) -> Result<Vec<Answer>> {
        let c = &self.config;
        let (thres_skip, thres_equal) = c.thresholds(ctx);
        let mut out = Vec::with_capacity(batch.len());
        for i in 0..batch.len() {
            let q = batch.query(i);
            let [r0, r1] = batch.returns(i);
            // 1. skip: only pairs where some segment is good enough get a label.
            // As coded, the filter runs only when the threshold is positive (`if thres_skip > 0`).
            if thres_skip > 0.0 && r0.max(r1) <= thres_skip {
                out.push(Answer::Skip);
                continue;
            }
            // 2. equal, on the undiscounted sums.
            let equal = (r0 - r1).abs() < thres_equal;
            // 3. myopia.
            let (d0, d1) = (
                self.discounted_return(q.reward[0]),
                self.discounted_return(q.reward[1]),
            );
            // 4.-5. rational label y = 1[R̃⁰ < R̃¹] (ties → σ⁰), or Boltzmann-rational.
            let mut prefer1 = if c.beta > 0.0 {
                let p1 = 1.0 / (1.0 + (-c.beta * (d1 - d0)).exp());
                rng.random::<f64>() < p1
            } else {
                d0 < d1
            };
            // 6. mistake: flip with probability ε (`rand <= eps`).
            if c.eps_mistake > 0.0 && rng.random::<f64>() <= c.eps_mistake {
                prefer1 = !prefer1;
            }
            // 7. equal overrides.
            out.push(if equal {
                Answer::Equal
            } else if prefer1 {
                Answer::Prefer1
            } else {
                Answer::Prefer0
            });
        }
        Ok(out)
    }
}

/// One line of a labels file (the format is [`FileTeacher`]'s).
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
fn check_regular(path: &Path, what: &str) -> Result<std::fs::Metadata> {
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
        let mut v = serde_json::json!({"query_id": l.query_id, "label": label_json(l.answer)});
        if let Some(r) = &l.run_id {
            v["run_id"] = serde_json::json!(r);
        }
        writeln!(f, "{v}").map_err(io)?;
    }
    f.flush().map_err(io)
}

const FNV_OFFSET: u64 = 0xcbf2_9ce4_8422_2325;

/// 64-bit FNV-1a of `bytes`, continuing from `h` (start with `FNV_OFFSET`).
fn fnv1a(mut h: u64, bytes: &[u8]) -> u64 {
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
/// [[..]..], "act": [[..]..]}, "segment_1": {..}}` (`run_id` only if given; no rewards: the
/// person labelling must not see them; see [`FileTeacher`]). The lines go in with one write, so
/// runs appending to the same file do not interleave them; a last line left without its newline
/// (a killed run) is ended first. Anything but a regular file at `path` is refused.
pub fn write_pending_queries(
    path: &Path,
    run_id: Option<&str>,
    batch: &QueryBatch,
    which: &[usize],
) -> Result<()> {
    use std::io::{Read, Seek, SeekFrom};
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
            obs: q.obs[s].chunks(batch.obs_dim.max(1)).collect(),
            act: q.act[s].chunks(batch.act_dim.max(1)).collect(),
        };
        let line = PendingLine {
            run_id,
            query_id: q.id,
            digest: query_digest(batch, i),
            segment_0: seg(0),
            segment_1: seg(1),
        };
        serde_json::to_writer(&mut buf, &line)
            .map_err(|e| io(std::io::Error::other(e.to_string())))?;
        buf.push(b'\n');
    }
    let mut file = std::fs::OpenOptions::new()
        .create(true)
        .read(true)
        .append(true)
        .open(path)
        .map_err(io)?;
    if file.metadata().map_err(io)?.len() > 0 {
        let mut last = [0u8];
        file.seek(SeekFrom::End(-1)).map_err(io)?;
        file.read_exact(&mut last).map_err(io)?;
        if last[0] != b'\n' {
            buf.insert(0, b'\n');
        }
    }
    file.write_all(&buf).map_err(io)?;
    file.flush().map_err(io)
}

/// The digests of the queries of run `run_id` in the pending file `path`, by query id (lines of
/// other runs, lines without a digest — an older format — and unreadable lines are passed over;
/// an absent file holds none).
fn pending_digests(path: &Path, run_id: Option<&str>) -> Result<HashMap<u64, String>> {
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

/// A parsed teacher spec (the CLI's `--teacher`).
#[derive(Clone, Debug, PartialEq)]
pub enum TeacherSpec {
    /// `scripted` or `noisy:<model>[=v][,<model>[=v]…]`: a B-Pref simulated teacher.
    Simulated(TeacherConfig),
    /// `file:PATH`: answers from a labels file; pending queries go to `PATH.pending.jsonl`.
    File(PathBuf),
}

impl TeacherSpec {
    /// Parses `scripted`, `noisy:<model>[=value]` (models: oracle, stoc, myopic, mistake, skip,
    /// equal; several joined by `,`, e.g. `noisy:mistake=0.2,myopic`) or `file:PATH`.
    pub fn parse(spec: &str) -> Result<TeacherSpec> {
        let err = |reason: String| PbrlError::UnknownTeacher {
            spec: spec.to_owned(),
            reason,
        };
        let models = || {
            NOISE_MODELS
                .iter()
                .map(|m| m.0)
                .collect::<Vec<_>>()
                .join(", ")
        };
        if spec == "scripted" {
            return Ok(TeacherSpec::Simulated(TeacherConfig::scripted()));
        }
        if let Some(path) = spec.strip_prefix("file:") {
            if path.is_empty() {
                return Err(err("`file:` needs a path".into()));
            }
            return Ok(TeacherSpec::File(PathBuf::from(path)));
        }
        if let Some(rest) = spec.strip_prefix("noisy:") {
            if rest.is_empty() {
                return Err(err(format!("`noisy:` needs a model (valid: {})", models())));
            }
            let mut config = TeacherConfig::scripted();
            for part in rest.split(',') {
                let (name, value) = match part.split_once('=') {
                    Some((n, v)) => {
                        let v: f64 = v
                            .parse()
                            .map_err(|_| err(format!("`{v}` is not a number (in `{part}`)")))?;
                        (n, Some(v))
                    }
                    None => (part, None),
                };
                config = config.with_model(name, value).map_err(err)?;
            }
            config.validate().map_err(|e| err(e.to_string()))?;
            return Ok(TeacherSpec::Simulated(config));
        }
        Err(err(format!(
            "expected `scripted`, `noisy:<model>[=value]` (models: {}) or `file:PATH`",
            models()
        )))
    }

    /// The teacher this spec names; a file teacher has no run id (its pending lines carry
    /// none, and it takes only labels without `run_id`): for a single run, or to check a spec.
    pub fn build(&self) -> Result<Box<dyn Teacher>> {
        self.build_with(None)
    }

    /// The teacher this spec names, for the run `run_id` (see [`run_id`]): a file teacher writes
    /// the id into its pending lines and takes only labels with this `run_id` or none.
    pub fn build_for_run(&self, run_id: &str) -> Result<Box<dyn Teacher>> {
        self.build_with(Some(run_id))
    }

    fn build_with(&self, run_id: Option<&str>) -> Result<Box<dyn Teacher>> {
        Ok(match self {
            TeacherSpec::Simulated(c) => Box::new(ScriptedTeacher::new(c.clone())?),
            TeacherSpec::File(p) => {
                let teacher = FileTeacher::new(p.clone(), Some(pending_path(p)))?;
                Box::new(match run_id {
                    Some(r) => teacher.with_run_id(r),
                    None => teacher,
                })
            }
        })
    }
}

/// The pending file of the labels file `labels`: `labels` + `.pending.jsonl`.
pub fn pending_path(labels: &Path) -> PathBuf {
    let mut pending = labels.to_path_buf().into_os_string();
    pending.push(".pending.jsonl");
    PathBuf::from(pending)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// Synthetic queries with uniform per-step rewards in (−scale, scale).
    fn batch_from_returns<R: rand::Rng + ?Sized>(
        rng: &mut R,
        n: usize,
        t: usize,
        scale: f64,
    ) -> QueryBatch {
        let mut b = QueryBatch::new(t, 1, 1);
        for i in 0..n {
            for s in 0..2 {
                for _ in 0..t {
                    b.obs[s].push(0.0);
                    b.act[s].push(0.0);
                    b.reward[s].push(rng.random_range(-scale..scale));
                }
            }
            b.ids.push(i as u64);
        }
        b
    }

    fn run(config: TeacherConfig, b: &QueryBatch, ctx: TeacherContext, seed: u64) -> Vec<Answer> {
        let mut t = ScriptedTeacher::new(config).unwrap();
        t.answer(b, &ctx, &mut ChaCha8Rng::seed_from_u64(seed))
            .unwrap()
    }

    fn rational(b: &QueryBatch, i: usize) -> Answer {
        let [r0, r1] = b.returns(i);
        if r0 < r1 {
            Answer::Prefer1
        } else {
            Answer::Prefer0
        }
    }

    #[test]
    fn scripted_prefers_larger_return() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let b = batch_from_returns(&mut rng, 500, 10, 1.0);
        let a = run(TeacherConfig::scripted(), &b, TeacherContext::default(), 0);
        for (i, ai) in a.iter().enumerate() {
            assert_eq!(*ai, rational(&b, i));
        }
    }

    #[test]
    fn mistake_rate_is_eps_within_3_sigma() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let n = 20_000;
        let b = batch_from_returns(&mut rng, n, 5, 1.0);
        let eps = 0.1;
        let a = run(
            TeacherConfig {
                eps_mistake: eps,
                ..TeacherConfig::default()
            },
            &b,
            TeacherContext::default(),
            2,
        );
        let flips = (0..n).filter(|&i| a[i] != rational(&b, i)).count() as f64;
        let sigma = (n as f64 * eps * (1.0 - eps)).sqrt();
        assert!(
            (flips - n as f64 * eps).abs() < 3.0 * sigma,
            "flips {flips}"
        );
    }

    #[test]
    fn boltzmann_matches_sigmoid_of_beta_delta() {
        // Pairs in bins of ΔR; the empirical P[σ¹] in each bin must match σ(β·ΔR) within 3σ.
        let beta = 2.0;
        let n_per = 4000;
        let mut b = QueryBatch::new(1, 1, 1);
        let deltas = [-2.0, -0.5, 0.0, 0.3, 1.0, 2.5];
        for (k, &d) in deltas.iter().enumerate() {
            for j in 0..n_per {
                b.obs[0].push(0.0);
                b.obs[1].push(0.0);
                b.act[0].push(0.0);
                b.act[1].push(0.0);
                b.reward[0].push(0.1);
                b.reward[1].push(0.1 + d);
                b.ids.push((k * n_per + j) as u64);
            }
        }
        let a = run(
            TeacherConfig {
                beta,
                ..TeacherConfig::default()
            },
            &b,
            TeacherContext::default(),
            3,
        );
        for (k, &d) in deltas.iter().enumerate() {
            let p = 1.0 / (1.0 + (-beta * d).exp());
            let got = a[k * n_per..(k + 1) * n_per]
                .iter()
                .filter(|&&x| x == Answer::Prefer1)
                .count() as f64;
            let sigma = (n_per as f64 * p * (1.0 - p)).sqrt();
            assert!(
                (got - n_per as f64 * p).abs() < 3.0 * sigma + 1.0,
                "Δ={d}: {got} vs {}",
                n_per as f64 * p
            );
        }
    }

    #[test]
    fn myopic_weights_later_steps() {
        // σ⁰ is good early, σ¹ good late: equal sums, so γ < 1 must prefer σ¹ and γ = 1 σ⁰ (tie).
        let mut b = QueryBatch::new(4, 1, 1);
        b.obs = [vec![0.0; 4], vec![0.0; 4]];
        b.act = [vec![0.0; 4], vec![0.0; 4]];
        b.reward = [vec![1.0, 0.0, 0.0, 0.0], vec![0.0, 0.0, 0.0, 1.0]];
        b.ids = vec![0];
        let t = ScriptedTeacher::new(TeacherConfig {
            gamma: 0.9,
            ..TeacherConfig::default()
        })
        .unwrap();
        assert!((t.discounted_return(&b.reward[0]) - 0.9f64.powi(3)).abs() < 1e-12);
        assert_eq!(
            run(t.config().clone(), &b, TeacherContext::default(), 0),
            vec![Answer::Prefer1]
        );
        assert_eq!(
            run(TeacherConfig::default(), &b, TeacherContext::default(), 0),
            vec![Answer::Prefer0]
        );
    }

    #[test]
    fn skip_and_equal_thresholds() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let b = batch_from_returns(&mut rng, 2000, 4, 1.0);
        let ctx = TeacherContext {
            round: 0,
            margin: 10.0,
        };
        let (es, ee) = (0.1, 0.05);
        let config = TeacherConfig {
            eps_skip: es,
            eps_equal: ee,
            ..TeacherConfig::default()
        };
        let a = run(config.clone(), &b, ctx, 5);
        let (mut skipped, mut equal) = (0, 0);
        for (i, ai) in a.iter().enumerate() {
            let [r0, r1] = b.returns(i);
            let expect = if r0.max(r1) <= 10.0 * es {
                skipped += 1;
                Answer::Skip
            } else if (r0 - r1).abs() < 10.0 * ee {
                equal += 1;
                Answer::Equal
            } else {
                rational(&b, i)
            };
            assert_eq!(*ai, expect, "pair {i}");
        }
        assert!(skipped > 100 && equal > 20, "{skipped} {equal}");
        // As coded, later rounds square ε.
        let coded = TeacherConfig {
            threshold_schedule: ThresholdSchedule::AsCoded,
            ..config
        };
        assert_eq!(
            coded.thresholds(&TeacherContext {
                round: 1,
                margin: 10.0
            }),
            (10.0 * es * es, 10.0 * ee * ee)
        );
        assert_eq!(coded.thresholds(&ctx), (10.0 * es, 10.0 * ee));
    }

    #[test]
    fn spec_parsing() {
        assert_eq!(
            TeacherSpec::parse("scripted").unwrap(),
            TeacherSpec::Simulated(TeacherConfig::default())
        );
        let TeacherSpec::Simulated(c) = TeacherSpec::parse("noisy:mistake").unwrap() else {
            panic!()
        };
        assert_eq!(c.eps_mistake, 0.1);
        let TeacherSpec::Simulated(c) = TeacherSpec::parse("noisy:mistake=0.25,myopic").unwrap()
        else {
            panic!()
        };
        assert_eq!((c.eps_mistake, c.gamma), (0.25, 0.9));
        let TeacherSpec::Simulated(c) = TeacherSpec::parse("noisy:stoc").unwrap() else {
            panic!()
        };
        assert_eq!(c.beta, 1.0);
        assert_eq!(
            TeacherSpec::parse("file:/x/y.jsonl").unwrap(),
            TeacherSpec::File("/x/y.jsonl".into())
        );
        for bad in [
            "noisy:typo",
            "noisy:",
            "human",
            "noisy:mistake=abc",
            "noisy:mistake=2",
            "file:",
        ] {
            let e = TeacherSpec::parse(bad).unwrap_err();
            assert!(matches!(e, PbrlError::UnknownTeacher { .. }), "{bad}: {e}");
        }
        let msg = TeacherSpec::parse("noisy:typo").unwrap_err().to_string();
        assert!(
            msg.contains("mistake") && msg.contains("myopic") && msg.contains("stoc"),
            "{msg}"
        );
    }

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

    /// `n` queries of 3 steps whose observations are `base + i` (distinct segments per query),
    /// with ids `0..n`.
    fn distinct_batch(n: usize, base: f32) -> QueryBatch {
        let mut b = QueryBatch::new(3, 1, 1);
        for i in 0..n {
            for s in 0..2 {
                for t in 0..3 {
                    b.obs[s].push(base + i as f32 + 0.1 * s as f32 + 0.01 * t as f32);
                    b.act[s].push(0.5);
                    b.reward[s].push(0.0);
                }
            }
            b.ids.push(i as u64);
        }
        b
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

    #[test]
    fn a_cut_last_pending_line_is_ended_before_appending() {
        let dir = tempfile::tempdir().unwrap();
        let pending = dir.path().join("p.jsonl");
        std::fs::write(&pending, "{\"query_id\": 9, \"segm").unwrap();
        let b = distinct_batch(1, 0.0);
        write_pending_queries(&pending, Some("r"), &b, &[0]).unwrap();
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
