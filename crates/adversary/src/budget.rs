//! The threat model's budget set: perturbations δ with ‖δ ⊘ s‖_p ≤ ε for a norm p ∈ {∞, 2, 1},
//! radius ε and an optional per-dimension scale s (e.g. the observation std).
//!
//! The attacker outputs a direction d (a tanh-squashed vector); [`Budget`] maps it into the set,
//! the same way when acting, when collecting data and inside every loss (\[RAT\] §3: "within a
//! budget ε"). Each mapping is exact — its result always lies in the set — and differentiable
//! on the tape, in both autodiff modes.

use autodiff::{Float, Tape, Tensor, Var};
use serde::{Deserialize, Serialize};

/// The norm of the budget set.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Norm {
    /// max_i |δ_i / s_i| ≤ ε.
    Linf,
    /// ‖δ ⊘ s‖₂ ≤ ε.
    L2,
    /// Σ_i |δ_i / s_i| ≤ ε.
    L1,
}

/// How a direction outside the unit ball is brought onto it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mapping {
    /// The Euclidean projection onto the unit ball: clamping for ℓ∞, radial scaling for ℓ2,
    /// the sort-and-threshold projection of Duchi et al. (2008) for ℓ1.
    Project,
    /// Radial rescaling d / max(1, ‖d‖_p): the official code's ℓ1 treatment
    /// (`train_RAT_mani.py:492-494`); for ℓ2 it equals the projection.
    Rescale,
}

/// A budget set and the map from attacker directions into it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Budget {
    /// Radius ε (≥ 0).
    pub eps: f64,
    /// The norm.
    pub norm: Norm,
    /// How directions outside the unit ball are mapped onto it.
    pub mapping: Mapping,
    /// Per-dimension scale s (all ones when absent).
    pub scale: Option<Vec<f64>>,
}

/// Budget errors (bad configuration).
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum BudgetError {
    /// ε is negative or not finite.
    #[error("budget eps must be a finite number ≥ 0, got {0}")]
    Eps(f64),
    /// A scale entry is not positive and finite.
    #[error("budget scale[{index}] must be finite and > 0, got {value}")]
    Scale {
        /// The dimension.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// The scale has another length than the observation.
    #[error("budget scale has {found} entries, the observation has {expected}")]
    ScaleLength {
        /// Scale length.
        found: usize,
        /// Observation length.
        expected: usize,
    },
}

impl Default for Budget {
    /// ε = 0.1 in ℓ∞ (the paper's default budget), projected, unscaled.
    fn default() -> Self {
        Budget {
            eps: 0.1,
            norm: Norm::Linf,
            mapping: Mapping::Project,
            scale: None,
        }
    }
}

/// Squared norms below this are treated as zero (the value only matters where a row is mapped).
const TINY: f64 = 1e-30;

impl Budget {
    /// A projected budget of radius `eps` in `norm`.
    pub fn new(eps: f64, norm: Norm) -> Budget {
        Budget {
            eps,
            norm,
            ..Budget::default()
        }
    }

    /// Checks ε and the scale for observations of `dim` entries.
    pub fn validate(&self, dim: usize) -> Result<(), BudgetError> {
        if !(self.eps.is_finite() && self.eps >= 0.0) {
            return Err(BudgetError::Eps(self.eps));
        }
        if let Some(s) = &self.scale {
            if s.len() != dim {
                return Err(BudgetError::ScaleLength {
                    found: s.len(),
                    expected: dim,
                });
            }
            if let Some((index, &value)) = s
                .iter()
                .enumerate()
                .find(|(_, v)| !(v.is_finite() && **v > 0.0))
            {
                return Err(BudgetError::Scale { index, value });
            }
        }
        Ok(())
    }

    fn scale_at(&self, i: usize) -> f64 {
        self.scale.as_ref().map_or(1.0, |s| s[i])
    }

    /// ‖δ ⊘ s‖_p of one perturbation.
    pub fn norm_of<T: Float>(&self, delta: &[T]) -> f64 {
        let it = delta
            .iter()
            .enumerate()
            .map(|(i, v)| (v.to_f64() / self.scale_at(i)).abs());
        match self.norm {
            Norm::Linf => it.fold(0.0, f64::max),
            Norm::L2 => it.map(|v| v * v).sum::<f64>().sqrt(),
            Norm::L1 => it.sum(),
        }
    }

    /// True if ‖δ ⊘ s‖_p ≤ ε·(1 + rel_tol) (+ a tiny absolute slack for rounding).
    pub fn contains<T: Float>(&self, delta: &[T], rel_tol: f64) -> bool {
        self.norm_of(delta) <= self.eps * (1.0 + rel_tol) + 1e-12
    }

    /// Maps one direction into the budget set: δ = ε·s ⊙ m(d), m onto the unit ball.
    pub fn apply<T: Float>(&self, direction: &[T], delta: &mut [T]) {
        let d = |i: usize| direction[i].to_f64();
        // Every map but the ℓ1 projection is a clip or a division by max(‖d‖, 1): computed in
        // place, with no allocation (this runs at every attacked step).
        let divisor = match (self.norm, self.mapping) {
            (Norm::Linf, Mapping::Project) => None,
            (Norm::Linf, Mapping::Rescale) => Some(
                direction
                    .iter()
                    .fold(0.0f64, |m, v| m.max(v.to_f64().abs())),
            ),
            (Norm::L2, _) => Some(
                direction
                    .iter()
                    .map(|v| v.to_f64() * v.to_f64())
                    .sum::<f64>()
                    .sqrt(),
            ),
            (Norm::L1, Mapping::Rescale) => Some(direction.iter().map(|v| v.to_f64().abs()).sum()),
            (Norm::L1, Mapping::Project) => {
                let all: Vec<f64> = direction.iter().map(|v| v.to_f64()).collect();
                let lambda = l1_active_set(&all).map(|(lambda, _)| lambda);
                for (i, (o, v)) in delta.iter_mut().zip(all).enumerate() {
                    // Soft thresholding at λ; inside the ball, the identity.
                    let u = lambda.map_or(v, |l| v.signum() * (v.abs() - l).max(0.0));
                    *o = T::from_f64(self.eps * self.scale_at(i) * u);
                }
                return;
            }
        };
        for (i, o) in delta.iter_mut().enumerate().take(direction.len()) {
            let u = match divisor {
                None => d(i).clamp(-1.0, 1.0),
                Some(n) => d(i) / n.max(1.0),
            };
            *o = T::from_f64(self.eps * self.scale_at(i) * u);
        }
    }

    /// The same map on the tape for a batch of directions `[N, n]`: differentiable in both modes
    /// (which rows are mapped, and the ℓ1 projection's active set, are held fixed: the map is
    /// piecewise smooth and these are its pieces).
    pub fn map<'t, T: Float>(&self, tape: &'t Tape<T>, direction: Var<'t, T>) -> Var<'t, T> {
        let (rows, n) = direction.shape().as_rows();
        let unit = match (self.norm, self.mapping) {
            (Norm::Linf, Mapping::Project) => direction.clamp(-T::ONE, T::ONE),
            (Norm::Linf, Mapping::Rescale) => {
                let norms = direction.abs().max_axis(1, true);
                self.radial(tape, direction, norms)
            }
            (Norm::L2, _) => {
                let sq = direction.square().sum_axis(1, true);
                let norms = sq.maximum(tape.scalar(T::from_f64(TINY))).sqrt();
                self.radial(tape, direction, norms)
            }
            (Norm::L1, Mapping::Rescale) => {
                let norms = direction.abs().sum_axis(1, true);
                self.radial(tape, direction, norms)
            }
            (Norm::L1, Mapping::Project) => self.l1_project(tape, direction, rows, n),
        };
        unit * tape.constant_fn(&[n], |i| T::from_f64(self.eps * self.scale_at(i)))
    }

    /// d · (1 + m·(1/‖d‖ − 1)) with m = [‖d‖ > 1] per row: d / max(1, ‖d‖) with exact derivatives.
    fn radial<'t, T: Float>(
        &self,
        tape: &'t Tape<T>,
        d: Var<'t, T>,
        norms: Var<'t, T>,
    ) -> Var<'t, T> {
        let m = tape.constant_map(norms, |v| if v > T::ONE { T::ONE } else { T::ZERO });
        let safe = norms.maximum(tape.scalar(T::from_f64(TINY)));
        let factor = (m * (safe.powf(-T::ONE) - T::ONE)) + T::ONE;
        d * factor
    }

    /// Duchi et al.'s ℓ1-ball projection with the active set A and the row mask P held fixed:
    /// δ = d + P·(A⊙d − A⊙sign(d)·λ − d), λ = (Σ A|d| − 1)/|A|.
    fn l1_project<'t, T: Float>(
        &self,
        tape: &'t Tape<T>,
        d: Var<'t, T>,
        rows: usize,
        n: usize,
    ) -> Var<'t, T> {
        let values: Vec<f64> = d.data().iter().map(|v| v.to_f64()).collect();
        let mut active = vec![T::ZERO; rows * n];
        let mut signed_active = vec![T::ZERO; rows * n];
        let mut row_mask = vec![T::ZERO; rows];
        let mut inv_count = vec![T::ONE; rows];
        for r in 0..rows {
            let row = &values[r * n..(r + 1) * n];
            if let Some((_, set)) = l1_active_set(row) {
                row_mask[r] = T::ONE;
                inv_count[r] = T::from_f64(1.0 / set.len() as f64);
                for i in set {
                    active[r * n + i] = T::ONE;
                    signed_active[r * n + i] = T::from_f64(row[i].signum());
                }
            }
        }
        let a = tape.constant_slice(&active, &[rows, n]);
        let sa = tape.constant_slice(&signed_active, &[rows, n]);
        let p = tape.constant_slice(&row_mask, &[rows, 1]);
        let inv = tape.constant_slice(&inv_count, &[rows, 1]);
        let lambda = ((d.abs() * a).sum_axis(1, true) - T::ONE) * inv;
        let projected = d * a - sa * lambda;
        d + p * (projected - d)
    }

    /// The perturbed observations s + δ for a batch of observations and directions.
    pub fn perturb<'t, T: Float>(
        &self,
        tape: &'t Tape<T>,
        obs: Var<'t, T>,
        direction: Var<'t, T>,
    ) -> Var<'t, T> {
        obs + self.map(tape, direction)
    }

    /// Applies the map to every row of a `[N, n]` tensor of directions (for tests and data).
    pub fn apply_rows<T: Float>(&self, directions: &Tensor<T>) -> Tensor<T> {
        let (rows, n) = directions.shape().as_rows();
        let mut out = Tensor::zeros(&[rows, n]);
        for r in 0..rows {
            let mut row = vec![T::ZERO; n];
            self.apply(directions.row(r), &mut row);
            out.data_mut()[r * n..(r + 1) * n].copy_from_slice(&row);
        }
        out
    }
}

/// For ‖d‖₁ > 1: the threshold λ and the active set {i : |d_i| > λ} of the ℓ1 projection
/// (Duchi et al. 2008, Fig. 1); `None` when d is already in the unit ball.
fn l1_active_set(d: &[f64]) -> Option<(f64, Vec<usize>)> {
    let total: f64 = d.iter().map(|v| v.abs()).sum();
    if total <= 1.0 {
        return None;
    }
    let mut order: Vec<usize> = (0..d.len()).collect();
    order.sort_by(|&a, &b| d[b].abs().total_cmp(&d[a].abs()));
    let (mut cumsum, mut rho, mut rho_sum) = (0.0, 0, 0.0);
    for (j, &i) in order.iter().enumerate() {
        cumsum += d[i].abs();
        if d[i].abs() - (cumsum - 1.0) / (j + 1) as f64 > 0.0 {
            rho = j + 1;
            rho_sum = cumsum;
        }
    }
    let lambda = (rho_sum - 1.0) / rho as f64;
    Some((lambda, order[..rho].to_vec()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use autodiff::check::{check_gradients, check_jvp};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn all_budgets() -> Vec<Budget> {
        let mut v = Vec::new();
        for norm in [Norm::Linf, Norm::L2, Norm::L1] {
            for mapping in [Mapping::Project, Mapping::Rescale] {
                for scale in [None, Some(vec![0.5, 1.0, 2.0, 1.5, 0.25])] {
                    v.push(Budget {
                        eps: 0.3,
                        norm,
                        mapping,
                        scale,
                    });
                }
            }
        }
        v
    }

    #[test]
    fn every_mapped_direction_is_inside_the_set_and_tape_matches_reference() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        for b in all_budgets() {
            b.validate(5).unwrap();
            // Directions from tiny to far outside the unit ball.
            let mut d = Tensor::<f64>::randn(&[200, 5], &mut rng);
            for (r, chunk) in d.data_mut().chunks_mut(5).enumerate() {
                let s = 10f64.powf(r as f64 / 50.0 - 2.0);
                chunk.iter_mut().for_each(|v| *v *= s);
            }
            let reference = b.apply_rows(&d);
            for r in 0..200 {
                assert!(
                    b.contains(reference.row(r), 1e-12),
                    "{b:?} row {r}: norm {}",
                    b.norm_of(reference.row(r))
                );
            }
            let tape = Tape::new();
            let mapped = b.map(&tape, tape.constant(&d)).value();
            assert!(
                mapped.max_abs_diff(&reference) < 1e-12,
                "{b:?}: tape vs reference"
            );
            // Inside the unit ball a projection is the identity.
            if b.mapping == Mapping::Project {
                let small =
                    Tensor::<f64>::from_vec(vec![0.1, -0.05, 0.02, 0.0, 0.01], &[1, 5]).unwrap();
                let out = b.apply_rows(&small);
                for i in 0..5 {
                    assert!((out.data()[i] - 0.3 * b.scale_at(i) * small.data()[i]).abs() < 1e-15);
                }
            }
        }
    }

    #[test]
    fn l1_projection_is_the_euclidean_projection() {
        // Against a brute-force check of optimality: no feasible point on a fine set is closer.
        let b = Budget {
            eps: 1.0,
            norm: Norm::L1,
            mapping: Mapping::Project,
            scale: None,
        };
        let d = [0.9, -0.6, 0.3];
        let mut p = [0.0; 3];
        b.apply(&d, &mut p);
        assert!((p.iter().map(|v: &f64| v.abs()).sum::<f64>() - 1.0).abs() < 1e-12);
        let dist = |q: &[f64]| {
            q.iter()
                .zip(&d)
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>()
        };
        let best = dist(&p);
        let steps = 60;
        for i in 0..=steps {
            for j in 0..=steps {
                let x = -1.0 + 2.0 * i as f64 / steps as f64;
                let y = -1.0 + 2.0 * j as f64 / steps as f64;
                let rest = 1.0 - x.abs() - y.abs();
                if rest < 0.0 {
                    continue;
                }
                for z in [rest, -rest, 0.0] {
                    assert!(dist(&[x, y, z]) >= best - 1e-12);
                }
            }
        }
        // By hand: all three stay active (0.3 − (1.8 − 1)/3 > 0), λ = 0.8/3.
        let l = 0.8 / 3.0;
        assert!(
            (p[0] - (0.9 - l)).abs() < 1e-12
                && (p[1] + (0.6 - l)).abs() < 1e-12
                && (p[2] - (0.3 - l)).abs() < 1e-12
        );
        // A sparser case: d = (0.9, −0.6, 0.05): the third drops out, λ = (1.5 − 1)/2 = 0.25.
        b.apply(&[0.9, -0.6, 0.05], &mut p);
        assert!((p[0] - 0.65).abs() < 1e-12 && (p[1] + 0.35).abs() < 1e-12 && p[2] == 0.0);
    }

    #[test]
    fn maps_are_differentiable_in_both_modes() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for b in all_budgets() {
            // Rows inside and outside the ball, away from the pieces' boundaries.
            let mut d = Tensor::<f64>::randn(&[4, 5], &mut rng);
            for (r, chunk) in d.data_mut().chunks_mut(5).enumerate() {
                let s = [0.05, 0.4, 2.0, 5.0][r];
                chunk.iter_mut().for_each(|v| *v *= s);
            }
            let w = Tensor::<f64>::randn(&[4, 5], &mut rng);
            let bb = b.clone();
            check_gradients(
                move |tape, v| (bb.map(tape, v[0]) * tape.constant(&w)).sum(),
                std::slice::from_ref(&d),
                1e-7,
            )
            .assert_within(1e-6, &format!("{b:?} gradient"));
            let t = Tensor::<f64>::randn(&[4, 5], &mut rng);
            let bb = b.clone();
            let (fd, dot) = check_jvp(
                move |tape, v| bb.map(tape, v[0]),
                std::slice::from_ref(&d),
                &[t],
                1e-7,
                &mut rng,
            );
            fd.assert_within(1e-6, &format!("{b:?} jvp"));
            dot.assert_within(1e-10, &format!("{b:?} jvp vs vjp"));
        }
    }

    #[test]
    fn bad_budgets_are_refused() {
        assert_eq!(
            Budget::new(-0.1, Norm::L2).validate(3),
            Err(BudgetError::Eps(-0.1))
        );
        assert!(Budget::new(f64::NAN, Norm::L2).validate(3).is_err());
        let mut b = Budget::new(0.1, Norm::L1);
        b.scale = Some(vec![1.0, 0.0, 1.0]);
        assert!(matches!(
            b.validate(3),
            Err(BudgetError::Scale { index: 1, .. })
        ));
        assert!(matches!(
            b.validate(4),
            Err(BudgetError::ScaleLength {
                found: 3,
                expected: 4
            })
        ));
    }
}
