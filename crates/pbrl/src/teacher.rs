//! Teachers that label segment pairs: the scripted teacher of \[RAT\] App. E (prefer the larger
//! ground-truth return), the B-Pref noise models of Lee et al. 2021 ("B-Pref", `reward_model.py`
//! `get_label`, `:376-425`: rationality β, myopia γ, mistake ε, skip and equal thresholds), and a
//! teacher that answers from a JSONL labels file so that a person's answers can be used.

use crate::error::{PbrlError, Result};
use crate::preference::{Answer, QueryBatch};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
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
    /// As coded: margin · ε in round 0, margin · ε² afterwards (algorithm.md §9.9,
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
        // RAT config: teacher_beta −1, teacher_gamma 1, all eps 0 (algorithm.md §3, §8).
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

/// The B-Pref named noise models and their default parameters (B-Pref scripts, algorithm.md §3).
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

/// One line of a labels file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LabelLine {
    /// The query id.
    pub query_id: u64,
    /// The answer.
    pub answer: Answer,
}

fn label_json(answer: Answer) -> serde_json::Value {
    match answer {
        Answer::Prefer0 => serde_json::json!(0),
        Answer::Prefer1 => serde_json::json!(1),
        Answer::Equal => serde_json::json!("equal"),
        Answer::Skip => serde_json::json!("skip"),
    }
}

/// Parses a labels file: one JSON object per non-blank line,
/// `{"query_id": <u64>, "label": 0 | 1 | "equal" | "skip"}` (0: σ⁰ preferred, 1: σ¹ preferred, as
/// B-Pref's y). Errors name the line; a repeated query id is refused.
pub fn read_labels(path: &Path) -> Result<Vec<LabelLine>> {
    let text = std::fs::read_to_string(path).map_err(|source| PbrlError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let mut out = Vec::new();
    let mut seen: HashMap<u64, usize> = HashMap::new();
    for (n, line) in text.lines().enumerate() {
        let bad = |reason: String| PbrlError::MalformedLabel {
            path: path.to_path_buf(),
            line: n + 1,
            reason,
        };
        if line.trim().is_empty() {
            continue;
        }
        let v: serde_json::Value =
            serde_json::from_str(line).map_err(|e| bad(format!("not JSON: {e}")))?;
        let obj = v
            .as_object()
            .ok_or_else(|| bad("not a JSON object".into()))?;
        if let Some(k) = obj.keys().find(|k| *k != "query_id" && *k != "label") {
            return Err(bad(format!(
                "unknown field `{k}` (expected query_id, label)"
            )));
        }
        let query_id = obj
            .get("query_id")
            .ok_or_else(|| bad("missing `query_id`".into()))?
            .as_u64()
            .ok_or_else(|| bad("`query_id` must be a non-negative integer".into()))?;
        let label = obj
            .get("label")
            .ok_or_else(|| bad("missing `label`".into()))?;
        let answer = match label {
            serde_json::Value::Number(x) if x.as_u64() == Some(0) => Answer::Prefer0,
            serde_json::Value::Number(x) if x.as_u64() == Some(1) => Answer::Prefer1,
            serde_json::Value::String(s) if s == "equal" => Answer::Equal,
            serde_json::Value::String(s) if s == "skip" => Answer::Skip,
            other => {
                return Err(bad(format!(
                    "`label` must be 0, 1, \"equal\" or \"skip\", got {other}"
                )));
            }
        };
        if let Some(first) = seen.insert(query_id, n + 1) {
            return Err(bad(format!(
                "duplicate query_id {query_id} (first on line {first})"
            )));
        }
        out.push(LabelLine { query_id, answer });
    }
    Ok(out)
}

/// Writes a labels file (the format [`read_labels`] reads).
pub fn write_labels(path: &Path, labels: &[LabelLine]) -> Result<()> {
    let io = |source| PbrlError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut f = std::io::BufWriter::new(std::fs::File::create(path).map_err(io)?);
    for l in labels {
        let v = serde_json::json!({"query_id": l.query_id, "label": label_json(l.answer)});
        writeln!(f, "{v}").map_err(io)?;
    }
    f.flush().map_err(io)
}

/// Appends the pairs of `batch` whose index is in `which` to a pending-queries JSONL file, one
/// object per query: `{"query_id", "segment_0": {"obs": [[..]..], "act": [[..]..]}, "segment_1": ..}`
/// (no rewards: the person labelling must not see them).
pub fn write_pending_queries(path: &Path, batch: &QueryBatch, which: &[usize]) -> Result<()> {
    let io = |source| PbrlError::Io {
        path: path.to_path_buf(),
        source,
    };
    let file = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(io)?;
    let mut f = std::io::BufWriter::new(file);
    for &i in which {
        let q = batch.query(i);
        let seg = |s: usize| {
            let obs: Vec<&[f32]> = q.obs[s].chunks(batch.obs_dim.max(1)).collect();
            let act: Vec<&[f32]> = q.act[s].chunks(batch.act_dim.max(1)).collect();
            serde_json::json!({"obs": obs, "act": act})
        };
        let v = serde_json::json!({"query_id": q.id, "segment_0": seg(0), "segment_1": seg(1)});
        writeln!(f, "{v}").map_err(io)?;
    }
    f.flush().map_err(io)
}

/// A teacher answering from a labels file (re-read at every round, so a person can add answers
/// while a run waits or between runs). Queries without a label are answered [`Answer::Skip`] and
/// appended to the pending file, if one is set.
#[derive(Clone, Debug)]
pub struct FileTeacher {
    labels_path: PathBuf,
    pending_path: Option<PathBuf>,
    missing: u64,
}

impl FileTeacher {
    /// A teacher reading `labels_path` (which must exist and parse) and writing unanswered
    /// queries to `pending_path`.
    pub fn new(
        labels_path: impl Into<PathBuf>,
        pending_path: Option<PathBuf>,
    ) -> Result<FileTeacher> {
        let labels_path = labels_path.into();
        read_labels(&labels_path)?;
        Ok(FileTeacher {
            labels_path,
            pending_path,
            missing: 0,
        })
    }

    /// Queries asked so far that the file did not answer.
    pub fn missing(&self) -> u64 {
        self.missing
    }
}

impl Teacher for FileTeacher {
    fn answer(
        &mut self,
        batch: &QueryBatch,
        _ctx: &TeacherContext,
        _rng: &mut ChaCha8Rng,
    ) -> Result<Vec<Answer>> {
        let labels: HashMap<u64, Answer> = read_labels(&self.labels_path)?
            .into_iter()
            .map(|l| (l.query_id, l.answer))
            .collect();
        let mut pending = Vec::new();
        let answers = (0..batch.len())
            .map(|i| match labels.get(&batch.ids[i]) {
                Some(a) => *a,
                None => {
                    pending.push(i);
                    Answer::Skip
                }
            })
            .collect();
        self.missing += pending.len() as u64;
        if let (Some(p), false) = (&self.pending_path, pending.is_empty()) {
            write_pending_queries(p, batch, &pending)?;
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

    /// The teacher this spec names.
    pub fn build(&self) -> Result<Box<dyn Teacher>> {
        Ok(match self {
            TeacherSpec::Simulated(c) => Box::new(ScriptedTeacher::new(c.clone())?),
            TeacherSpec::File(p) => {
                let mut pending = p.clone().into_os_string();
                pending.push(".pending.jsonl");
                Box::new(FileTeacher::new(p.clone(), Some(PathBuf::from(pending)))?)
            }
        })
    }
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
                query_id: 0,
                answer: Answer::Prefer1,
            },
            LabelLine {
                query_id: 2,
                answer: Answer::Equal,
            },
            LabelLine {
                query_id: 3,
                answer: Answer::Skip,
            },
            LabelLine {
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
}
