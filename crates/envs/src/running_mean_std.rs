//! `RunningMeanStd`: per-dimension running mean and variance, merged in parallel (Chan et al.).

use serde::{Deserialize, Serialize};

use crate::EnvError;

/// Running per-dimension mean and (population) variance of a stream of vectors, Gymnasium's and
/// Stable-Baselines3's `RunningMeanStd`.
///
/// Batches are merged with the parallel algorithm of Chan, Golub & LeVeque (1979), of which
/// Welford's update is the one-sample case: for the current `(μ_a, σ²_a, n_a)` and a batch
/// `(μ_b, σ²_b, n_b)`, with `δ = μ_b − μ_a` and `n = n_a + n_b`,
/// `μ = μ_a + δ·n_b/n` and `σ² = (σ²_a n_a + σ²_b n_b + δ² n_a n_b / n) / n`.
/// Statistics are kept in `f64` whatever the input type.
///
/// [`new`](Self::new) starts from no data (`n = 0`; the reported variance is `1` until the first
/// sample), so the statistics equal the exact two-pass ones. [`with_prior`](Self::with_prior)
/// reproduces Gymnasium's start of `μ = 0, σ² = 1` weighted as `n = 1e-4` pseudo-samples
/// ([`GYMNASIUM_PRIOR_COUNT`](Self::GYMNASIUM_PRIOR_COUNT)).
///
/// ```
/// use envs::RunningMeanStd;
/// let mut rms = RunningMeanStd::new(2);
/// rms.update(&[1.0, 10.0]).unwrap();
/// rms.update(&[3.0, 10.0]).unwrap();
/// assert_eq!(rms.mean(), &[2.0, 10.0]);
/// assert_eq!(rms.var(), &[1.0, 0.0]);
/// assert_eq!(rms.count(), 2.0);
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct RunningMeanStd {
    mean: Vec<f64>,
    var: Vec<f64>,
    count: f64,
}

/// The checkpointable contents of a [`RunningMeanStd`] (serde-serialisable).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunningMeanStdState {
    /// Per-dimension mean `μ`.
    pub mean: Vec<f64>,
    /// Per-dimension population variance `σ²`.
    pub var: Vec<f64>,
    /// Number of samples seen `n` (fractional with a prior).
    pub count: f64,
}

impl RunningMeanStd {
    /// Gymnasium's prior weight `epsilon = 1e-4` on `μ = 0, σ² = 1`.
    pub const GYMNASIUM_PRIOR_COUNT: f64 = 1e-4;

    /// Statistics of dimension `dim` with no data yet.
    pub fn new(dim: usize) -> Self {
        Self {
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            count: 0.0,
        }
    }

    /// Statistics starting from `μ = 0, σ² = 1` with weight `prior_count` (Gymnasium:
    /// [`GYMNASIUM_PRIOR_COUNT`](Self::GYMNASIUM_PRIOR_COUNT)). Fails unless `prior_count` is
    /// finite and non-negative.
    pub fn with_prior(dim: usize, prior_count: f64) -> Result<Self, EnvError> {
        if !(prior_count.is_finite() && prior_count >= 0.0) {
            return Err(EnvError::InvalidArgument {
                what: "prior count",
                reason: format!("must be finite and ≥ 0, got {prior_count}"),
            });
        }
        Ok(Self {
            count: prior_count,
            ..Self::new(dim)
        })
    }

    /// Number of dimensions.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Per-dimension mean `μ`.
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// Per-dimension population variance `σ²` (`1` before any data).
    pub fn var(&self) -> &[f64] {
        &self.var
    }

    /// Number of samples merged so far (plus the prior weight).
    pub fn count(&self) -> f64 {
        self.count
    }

    /// Merges one sample (Welford's update).
    pub fn update(&mut self, x: &[f32]) -> Result<(), EnvError> {
        self.check_dim("sample", x.len())?;
        let n = self.count + 1.0;
        for ((m, v), &xi) in self.mean.iter_mut().zip(&mut self.var).zip(x) {
            let delta = f64::from(xi) - *m;
            *m += delta / n;
            *v = (*v * self.count + delta * delta * self.count / n) / n;
        }
        self.count = n;
        Ok(())
    }

    /// Merges a row-major batch `[rows, dim]` (`batch.len()` must be a multiple of `dim`):
    /// its two-pass mean and variance, then one parallel merge. An empty batch changes nothing.
    pub fn update_batch(&mut self, batch: &[f32]) -> Result<(), EnvError> {
        let dim = self.dim();
        if dim == 0 || !batch.len().is_multiple_of(dim) {
            return Err(EnvError::DimensionMismatch {
                what: "batch length (a multiple of the dimension)",
                expected: dim,
                got: batch.len(),
            });
        }
        let rows = batch.len() / dim;
        if rows == 0 {
            return Ok(());
        }
        let nb = rows as f64;
        let count = self.count;
        let tot = count + nb;
        for j in 0..dim {
            let column = batch.iter().skip(j).step_by(dim).map(|&v| f64::from(v));
            let mean_b = column.clone().sum::<f64>() / nb;
            let var_b = column.map(|v| (v - mean_b) * (v - mean_b)).sum::<f64>() / nb;
            let (m, v) = (&mut self.mean[j], &mut self.var[j]);
            let delta = mean_b - *m;
            *m += delta * nb / tot;
            *v = (*v * count + var_b * nb + delta * delta * count * nb / tot) / tot;
        }
        self.count = tot;
        Ok(())
    }

    /// Merges statistics gathered elsewhere (another worker's stream) into these.
    pub fn merge(&mut self, other: &RunningMeanStd) -> Result<(), EnvError> {
        self.check_dim("merged statistics", other.dim())?;
        let tot = self.count + other.count;
        if other.count == 0.0 {
            return Ok(());
        }
        for j in 0..self.dim() {
            let (m, v) = (&mut self.mean[j], &mut self.var[j]);
            let delta = other.mean[j] - *m;
            *m += delta * other.count / tot;
            *v = (*v * self.count
                + other.var[j] * other.count
                + delta * delta * self.count * other.count / tot)
                / tot;
        }
        self.count = tot;
        Ok(())
    }

    /// Normalises `x` in place: `x ← (x − μ)/√(σ² + epsilon)`, then clips to `[−clip, clip]`
    /// if `clip` is given.
    pub fn normalize(
        &self,
        x: &mut [f32],
        epsilon: f64,
        clip: Option<f64>,
    ) -> Result<(), EnvError> {
        self.check_dim("normalised vector", x.len())?;
        let bound = clip.unwrap_or(f64::INFINITY);
        for ((xi, &m), &v) in x.iter_mut().zip(&self.mean).zip(&self.var) {
            let z = (f64::from(*xi) - m) / (v + epsilon).sqrt();
            *xi = z.clamp(-bound, bound) as f32;
        }
        Ok(())
    }

    /// A copy of the statistics for checkpointing.
    pub fn state(&self) -> RunningMeanStdState {
        RunningMeanStdState {
            mean: self.mean.clone(),
            var: self.var.clone(),
            count: self.count,
        }
    }

    /// Restores statistics from a checkpoint. Fails if the lengths differ, a value is not finite,
    /// a variance or the count is negative.
    pub fn from_state(state: RunningMeanStdState) -> Result<Self, EnvError> {
        if state.mean.len() != state.var.len() {
            return Err(EnvError::DimensionMismatch {
                what: "variance of the restored statistics",
                expected: state.mean.len(),
                got: state.var.len(),
            });
        }
        let finite = state.mean.iter().all(|m| m.is_finite())
            && state.var.iter().all(|v| v.is_finite() && *v >= 0.0)
            && state.count.is_finite()
            && state.count >= 0.0;
        if !finite {
            return Err(EnvError::InvalidArgument {
                what: "running mean/std state",
                reason: "means must be finite, variances and count finite and ≥ 0".into(),
            });
        }
        Ok(Self {
            mean: state.mean,
            var: state.var,
            count: state.count,
        })
    }

    fn check_dim(&self, what: &'static str, got: usize) -> Result<(), EnvError> {
        if got == self.dim() {
            Ok(())
        } else {
            Err(EnvError::DimensionMismatch {
                what,
                expected: self.dim(),
                got,
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Two-pass population mean and variance of the columns of a row-major `[rows, dim]` batch.
    fn two_pass(data: &[f32], dim: usize) -> (Vec<f64>, Vec<f64>) {
        let rows = (data.len() / dim) as f64;
        let mean: Vec<f64> = (0..dim)
            .map(|j| {
                data.iter()
                    .skip(j)
                    .step_by(dim)
                    .map(|&v| f64::from(v))
                    .sum::<f64>()
                    / rows
            })
            .collect();
        let var = (0..dim)
            .map(|j| {
                data.iter()
                    .skip(j)
                    .step_by(dim)
                    .map(|&v| (f64::from(v) - mean[j]).powi(2))
                    .sum::<f64>()
                    / rows
            })
            .collect();
        (mean, var)
    }

    fn data(seed: u64, rows: usize, dim: usize) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        // Offset and scale per dimension, so a wrong merge shows.
        (0..rows * dim)
            .map(|i| 100.0 * (i % dim) as f32 + (1 + i % dim) as f32 * rng.random_range(-1.0..1.0))
            .collect()
    }

    fn assert_close(a: &[f64], b: &[f64], tol: f64) {
        for (x, y) in a.iter().zip(b) {
            assert!((x - y).abs() <= tol * (1.0 + y.abs()), "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn welford_matches_two_pass() {
        let (rows, dim) = (1000, 3);
        let d = data(1, rows, dim);
        let mut rms = RunningMeanStd::new(dim);
        for row in d.chunks(dim) {
            rms.update(row).unwrap();
        }
        let (mean, var) = two_pass(&d, dim);
        assert_eq!(rms.count(), 1000.0);
        assert_close(rms.mean(), &mean, 1e-12);
        assert_close(rms.var(), &var, 1e-10);
        // Sanity: dimension 2 is U(−3, 3) around 200, variance 3.
        assert!((rms.mean()[2] - 200.0).abs() < 0.3);
        assert!((rms.var()[2] - 3.0).abs() < 0.4);
    }

    #[test]
    fn batches_and_merges_match_two_pass() {
        let dim = 4;
        let d = data(2, 999, dim);
        let (mean, var) = two_pass(&d, dim);
        // Uneven batches.
        let mut batched = RunningMeanStd::new(dim);
        let mut rest = &d[..];
        for rows in [1, 7, 100, 0, 391, 500] {
            let (head, tail) = rest.split_at(rows * dim);
            batched.update_batch(head).unwrap();
            rest = tail;
        }
        assert!(rest.is_empty());
        assert_close(batched.mean(), &mean, 1e-12);
        assert_close(batched.var(), &var, 1e-10);
        // Three workers merged.
        let mut parts: Vec<RunningMeanStd> = d
            .chunks(333 * dim)
            .map(|c| {
                let mut r = RunningMeanStd::new(dim);
                r.update_batch(c).unwrap();
                r
            })
            .collect();
        let mut total = parts.remove(0);
        for p in &parts {
            total.merge(p).unwrap();
        }
        assert_eq!(total.count(), 999.0);
        assert_close(total.mean(), &mean, 1e-12);
        assert_close(total.var(), &var, 1e-10);
        // Merging empty statistics changes nothing; into empty copies.
        let before = total.clone();
        total.merge(&RunningMeanStd::new(dim)).unwrap();
        assert_eq!(total, before);
        let mut empty = RunningMeanStd::new(dim);
        empty.merge(&before).unwrap();
        assert_close(empty.mean(), before.mean(), 1e-15);
        assert_close(empty.var(), before.var(), 1e-15);
    }

    #[test]
    fn gymnasium_prior() {
        // One sample x = 2 after the prior (μ 0, σ² 1, n 1e-4):
        // n = 1.0001, μ = 2/1.0001, σ² = (1·1e-4 + 4·1e-4·1/1.0001)/1.0001.
        let mut rms = RunningMeanStd::with_prior(1, RunningMeanStd::GYMNASIUM_PRIOR_COUNT).unwrap();
        assert_eq!(rms.var(), &[1.0]);
        rms.update(&[2.0]).unwrap();
        assert!((rms.mean()[0] - 2.0 / 1.0001).abs() < 1e-15);
        let var = (1e-4 + 4.0 * 1e-4 / 1.0001) / 1.0001;
        assert!((rms.var()[0] - var).abs() < 1e-15);
        assert!(RunningMeanStd::with_prior(1, -1.0).is_err());
        assert!(RunningMeanStd::with_prior(1, f64::NAN).is_err());
    }

    #[test]
    fn normalize_and_clip() {
        let mut rms = RunningMeanStd::new(2);
        rms.update_batch(&[0.0, 10.0, 2.0, 10.0]).unwrap(); // μ = (1, 10), σ² = (1, 0)
        let mut x = [3.0, 10.5];
        rms.normalize(&mut x, 0.0, Some(5.0)).unwrap();
        assert_eq!(x[0], 2.0);
        assert_eq!(x[1], 5.0, "0.5/√0 = ∞, clipped");
        let mut x = [3.0, 10.0 + 1e-4];
        rms.normalize(&mut x, 1e-8, None).unwrap();
        assert!((x[0] - 2.0).abs() < 1e-6);
        assert!((f64::from(x[1]) - 1e-4 / 1e-4).abs() < 1e-2);
        assert!(rms.normalize(&mut [0.0], 1e-8, None).is_err());
    }

    #[test]
    fn state_roundtrip_and_validation() {
        let mut rms = RunningMeanStd::new(2);
        rms.update_batch(&data(3, 10, 2)).unwrap();
        let restored = RunningMeanStd::from_state(rms.state()).unwrap();
        assert_eq!(restored, rms);
        let bad = |mean: Vec<f64>, var: Vec<f64>, count| {
            RunningMeanStd::from_state(RunningMeanStdState { mean, var, count }).is_err()
        };
        assert!(bad(vec![0.0], vec![1.0, 1.0], 1.0));
        assert!(bad(vec![f64::NAN], vec![1.0], 1.0));
        assert!(bad(vec![0.0], vec![-1.0], 1.0));
        assert!(bad(vec![0.0], vec![1.0], -2.0));
        assert!(!bad(vec![0.0], vec![1.0], 0.0));
    }

    #[test]
    fn dimension_errors() {
        let mut rms = RunningMeanStd::new(3);
        assert!(rms.update(&[1.0]).is_err());
        assert!(rms.update_batch(&[1.0; 4]).is_err());
        assert!(rms.merge(&RunningMeanStd::new(2)).is_err());
        assert!(RunningMeanStd::new(0).update_batch(&[]).is_err());
        assert_eq!(rms.count(), 0.0, "failed updates change nothing");
    }
}
