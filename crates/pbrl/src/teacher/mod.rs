//! Teachers that label segment pairs: the scripted teacher of \[RAT\] App. E (prefer the larger
//! ground-truth return), the B-Pref noise models of Lee et al. 2021 ("B-Pref", `reward_model.py`
//! `get_label`, `:376-425`: rationality β, myopia γ, mistake ε, skip and equal thresholds), and a
//! teacher that answers from a JSONL labels file so that a person's answers can be used.

mod file;
mod labels;
mod pending;
mod scripted;

pub use file::{FileTeacher, SilentWait, WaitForLabels, WaitObserver};
pub use labels::{
    BadLine, LabelLine, MAX_LABELS_BYTES, append_label, read_labels, read_labels_lenient,
    remove_label, write_labels,
};
pub use pending::{
    MAX_PENDING_LINE_BYTES, PendingQuery, PendingSegmentData, query_digest, read_pending_queries,
    run_id, write_pending_queries,
};
pub use scripted::ScriptedTeacher;

use crate::error::{PbrlError, Result};
use crate::preference::{Answer, QueryBatch};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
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
        self.build_with(None, None)
    }

    /// The teacher this spec names, for the run `run_id` (see [`run_id`]): a file teacher writes
    /// the id into its pending lines and takes only labels with this `run_id` or none.
    pub fn build_for_run(&self, run_id: &str) -> Result<Box<dyn Teacher>> {
        self.build_with(Some(run_id), None)
    }

    /// [`TeacherSpec::build_for_run`], and a file teacher waits for its labels as `wait` says
    /// ([`FileTeacher::with_wait`]; a simulated teacher never waits).
    pub fn build_for_run_waiting(
        &self,
        run_id: &str,
        wait: Option<WaitForLabels>,
    ) -> Result<Box<dyn Teacher>> {
        self.build_with(Some(run_id), wait)
    }

    fn build_with(
        &self,
        run_id: Option<&str>,
        wait: Option<WaitForLabels>,
    ) -> Result<Box<dyn Teacher>> {
        Ok(match self {
            TeacherSpec::Simulated(c) => Box::new(ScriptedTeacher::new(c.clone())?),
            TeacherSpec::File(p) => {
                let mut teacher = FileTeacher::new(p.clone(), Some(pending_path(p)))?;
                if let Some(r) = run_id {
                    teacher = teacher.with_run_id(r);
                }
                if let Some(w) = wait {
                    teacher = teacher.with_wait(w);
                }
                Box::new(teacher)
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

/// Opens `path` for [`append_lines`], creating it if missing.
fn open_for_append(path: &std::path::Path) -> std::io::Result<std::fs::File> {
    std::fs::OpenOptions::new()
        .create(true)
        .read(true)
        .append(true)
        .open(path)
}

/// Appends `buf` (whole lines) to `file` (open for reading and appending), after a newline if
/// the file's last byte is not one, so that a line cut short by a crash stays a line of its own.
fn append_lines(file: &mut std::fs::File, mut buf: Vec<u8>) -> std::io::Result<()> {
    use std::io::{Read, Seek, SeekFrom, Write};
    if file.metadata()?.len() > 0 {
        let mut last = [0u8];
        file.seek(SeekFrom::End(-1))?;
        file.read_exact(&mut last)?;
        if last[0] != b'\n' {
            buf.insert(0, b'\n');
        }
    }
    file.write_all(&buf)
}

/// Query batches shared by the teachers' tests.
#[cfg(test)]
mod test_util {
    use super::*;
    use rand::RngExt;

    /// Synthetic queries with uniform per-step rewards in (−scale, scale).
    pub(super) fn batch_from_returns<R: rand::Rng + ?Sized>(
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

    /// `n` queries of 3 steps whose observations are `base + i` (distinct segments per query),
    /// with ids `0..n`.
    pub(super) fn distinct_batch(n: usize, base: f32) -> QueryBatch {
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
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
