//! Inverse kinematics of the hand frame as a small QP solved with clarabel (`docs/envs.md` §3, §5.1).
//!
//! One iteration linearises the hand pose at the current joint angles `q` and solves
//!
//! ```text
//! minimise_Δq   ‖J_w Δq − r‖² + λ‖Δq‖² + μ‖N (q + Δq − q_rest)‖²
//! subject to    max(q_lo − q, −δ) ≤ Δq ≤ min(q_hi − q, δ)
//! ```
//!
//! with `r = (x* − x(q), w·log(R* R(q)ᵀ))` the weighted position and orientation error of the
//! hand, `J_w` the correspondingly weighted geometric Jacobian (6 × 7), `λ` the damping of damped
//! least squares, `N = I − J_w⁺ J_w` the projector onto the task's null space (the elbow's
//! swivel: 7 joints, 6 task coordinates), `q_rest` a rest posture and `δ` a trust region per
//! iteration. The null-space term does not bias the task: at a solution it only picks the elbow
//! swivel. Joint limits are hard constraints, so `q` never leaves them.
//!
//! The orientation weight is small (`w = 0.02 m/rad`): position comes first, and where the
//! joint limits forbid fingers-down the hand tilts rather than missing its position.
//!
//! Solving (cost measured on the 2-core dev machine under load, one thread): the QP is strictly
//! convex, so if its unconstrained minimiser (a 7 × 7 Cholesky solve) lies inside the bounds it
//! is the solution; otherwise the violated joints are fixed at their bounds and the rest
//! re-solved, and the result is accepted only if it satisfies the KKT conditions. Only when that
//! guess fails does the QP go to clarabel. An iteration costs ≈ 2–3 µs in closed form and
//! ≈ 40–90 µs in clarabel (5–10 interior-point iterations, each a sparse LDLᵀ factorisation with
//! iterative refinement); clarabel on every iteration would cost 90–140 µs per control step,
//! more than the physics (40–75 µs) and the 100 µs/step budget. [`IkConfig::always_clarabel`]
//! forces it (tests check both give the same steps).
//!
//! The QP (7 variables, 14 inequality rows) is set up once; each iteration overwrites `P`, `q`
//! and `b` in the same clarabel solver (`update_P/q/b`: no new symbolic factorisation, no
//! allocation). An interior-point solver cannot be warm-started from a previous solution; the
//! warm start is at the level of the IK: each control step linearises at the previous step's
//! joint angles, so one or two iterations suffice.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT,
    SolverStatus,
};
use nalgebra::{Isometry3, Matrix6, SMatrix, Vector6};

use super::ArmError;
use super::kinematics::{ArmModel, DOF, Jacobian, JointVector};

/// Number of stored entries of the QP's Hessian: the upper triangle of a dense 7 × 7.
const P_NNZ: usize = DOF * (DOF + 1) / 2;

/// Weights, limits and tolerances of the IK (see the [module docs](self)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkConfig {
    /// Damping `λ` of damped least squares (m², like `J_wᵀJ_w`).
    pub damping: f64,
    /// Weight `w` of the orientation error (m/rad): 1 rad of orientation error counts as much
    /// as `w` metres of position error.
    pub orientation_weight: f64,
    /// Weight `μ` of the null-space pull toward the rest posture.
    pub rest_weight: f64,
    /// Trust region `δ`: the largest change of one joint per iteration (rad).
    pub max_step: f64,
    /// Iterations per control step ([`IkSolver::track`]).
    pub track_iterations: usize,
    /// Iterations of a full solve from the rest posture ([`IkSolver::solve`], at reset).
    pub solve_iterations: usize,
    /// Position error below which iterating stops (m).
    pub position_tolerance: f64,
    /// Orientation error below which iterating stops (rad).
    pub orientation_tolerance: f64,
    /// Hand every iteration's QP to clarabel, even when its unconstrained minimiser already
    /// satisfies the bounds (for measurements and tests; same solution, higher cost).
    pub always_clarabel: bool,
}

impl Default for IkConfig {
    fn default() -> Self {
        Self {
            damping: 1e-6,
            orientation_weight: 0.02,
            rest_weight: 1e-3,
            max_step: 0.3,
            track_iterations: 2,
            solve_iterations: 200,
            position_tolerance: 5e-5,
            orientation_tolerance: 1e-3,
            always_clarabel: false,
        }
    }
}

impl IkConfig {
    fn validate(&self) -> Result<(), ArmError> {
        let checks = [
            ("damping", self.damping, self.damping > 0.0),
            (
                "orientation_weight",
                self.orientation_weight,
                self.orientation_weight >= 0.0,
            ),
            ("rest_weight", self.rest_weight, self.rest_weight >= 0.0),
            ("max_step", self.max_step, self.max_step > 0.0),
            (
                "position_tolerance",
                self.position_tolerance,
                self.position_tolerance >= 0.0,
            ),
            (
                "orientation_tolerance",
                self.orientation_tolerance,
                self.orientation_tolerance >= 0.0,
            ),
        ];
        for (what, value, ok) in checks {
            if !(ok && value.is_finite()) {
                return Err(ArmError::InvalidConfig {
                    what,
                    reason: format!("{value} is out of range"),
                });
            }
        }
        if self.track_iterations == 0 || self.solve_iterations == 0 {
            return Err(ArmError::InvalidConfig {
                what: "iterations",
                reason: "track_iterations and solve_iterations must be at least 1".into(),
            });
        }
        Ok(())
    }
}

/// How the last IK call ended.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct IkReport {
    /// QP iterations run.
    pub iterations: usize,
    /// Distance of the arm's hand frame from the target position (m).
    pub position_error: f64,
    /// Angle between the arm's hand frame and the target orientation (rad).
    pub orientation_error: f64,
    /// How many of the iterations' QPs went to clarabel (the others had inactive bounds).
    pub clarabel_solves: usize,
}

/// The IK solver: its configuration, the rest posture and a reusable clarabel QP.
pub struct IkSolver {
    config: IkConfig,
    rest: JointVector,
    qp: DefaultSolver<f64>,
    p_values: Vec<f64>,
    q_values: Vec<f64>,
    b_values: Vec<f64>,
    poses: Vec<Isometry3<f64>>,
    qp_solves: usize,
}

impl std::fmt::Debug for IkSolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IkSolver")
            .field("config", &self.config)
            .field("rest", &self.rest)
            .finish_non_exhaustive()
    }
}

impl IkSolver {
    /// A solver for `model` pulling toward `rest` (clamped into the limits) in the null space.
    pub fn new(model: &ArmModel, config: IkConfig, rest: JointVector) -> Result<Self, ArmError> {
        config.validate()?;
        if rest.iter().any(|v| !v.is_finite()) {
            return Err(ArmError::InvalidConfig {
                what: "rest posture",
                reason: "not finite".into(),
            });
        }
        // Hessian pattern: dense upper triangle, identity values for the set-up.
        let mut colptr = Vec::with_capacity(DOF + 1);
        let mut rowval = Vec::with_capacity(P_NNZ);
        let mut nzval = Vec::with_capacity(P_NNZ);
        colptr.push(0);
        for j in 0..DOF {
            for i in 0..=j {
                rowval.push(i);
                nzval.push(if i == j { 1.0 } else { 0.0 });
            }
            colptr.push(rowval.len());
        }
        let p = CscMatrix::new(DOF, DOF, colptr, rowval, nzval);
        // A = [I; −I]: rows 0..7 are Δq ≤ ub, rows 7..14 are −Δq ≤ −lb.
        let mut a_col = Vec::with_capacity(DOF + 1);
        let mut a_row = Vec::with_capacity(2 * DOF);
        let mut a_val = Vec::with_capacity(2 * DOF);
        a_col.push(0);
        for j in 0..DOF {
            a_row.extend([j, DOF + j]);
            a_val.extend([1.0, -1.0]);
            a_col.push(a_row.len());
        }
        let a = CscMatrix::new(2 * DOF, DOF, a_col, a_row, a_val);
        let q = vec![0.0; DOF];
        let b = vec![1.0; 2 * DOF];
        let setup = |reason: String| ArmError::Solver {
            reason: format!("setting up the QP: {reason}"),
        };
        let settings = settings().map_err(setup)?;
        let qp = DefaultSolver::new(&p, &q, &a, &b, &[NonnegativeConeT(2 * DOF)], settings)
            .map_err(|e| setup(e.to_string()))?;
        Ok(Self {
            config,
            rest: model.clamp(&rest),
            qp,
            p_values: vec![0.0; P_NNZ],
            q_values: q,
            b_values: b,
            poses: Vec::with_capacity(model.links().len()),
            qp_solves: 0,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &IkConfig {
        &self.config
    }

    /// The rest posture.
    pub fn rest(&self) -> &JointVector {
        &self.rest
    }

    /// World poses of the links at the joint angles of the last call (empty before any call).
    pub fn link_poses(&self) -> &[Isometry3<f64>] {
        &self.poses
    }

    /// The step `Δq` of one IK iteration at `q` toward `target` (the QP of the
    /// [module docs](self)), without applying it; the link poses are left at `q`.
    pub fn qp_step(
        &mut self,
        model: &ArmModel,
        q: &JointVector,
        target: &Isometry3<f64>,
    ) -> Result<JointVector, ArmError> {
        let q = model.clamp(q);
        model.forward(&q, &mut self.poses);
        let c = self.config;
        self.step(model, &q, target, c.orientation_weight, c.rest_weight)
    }

    /// Recomputes the link poses at `q` (no iteration).
    pub fn refresh(&mut self, model: &ArmModel, q: &JointVector) {
        model.forward(q, &mut self.poses);
    }

    /// One control step's IK: up to [`IkConfig::track_iterations`] iterations from `q`
    /// (the previous step's angles) toward `target`, updating `q` in place. On error `q` keeps
    /// the angles of the last successful iteration, which are within the joint limits.
    pub fn track(
        &mut self,
        model: &ArmModel,
        q: &mut JointVector,
        target: &Isometry3<f64>,
    ) -> Result<IkReport, ArmError> {
        self.run(model, q, target, self.config.track_iterations, false)
    }

    /// Like [`track`](Self::track), on the hand's position alone: the orientation and rest
    /// weights are zero (the steps are damped least squares on the position, leaving the
    /// orientation where the previous angles had it; a rest pull would bias the position
    /// wherever a joint sits on its limit), and iterating stops at
    /// [`IkConfig::position_tolerance`]. Where fingers-down is out of reach this reaches
    /// positions the weighted IK trades away (its residual there is the distance to the
    /// position workspace).
    pub fn track_position(
        &mut self,
        model: &ArmModel,
        q: &mut JointVector,
        target: &Isometry3<f64>,
    ) -> Result<IkReport, ArmError> {
        self.run(model, q, target, self.config.track_iterations, true)
    }

    /// A full solve (at reset, or when the hand is teleported): up to
    /// [`IkConfig::solve_iterations`] iterations from each of `starts` in turn, stopping at the
    /// first that meets the tolerances; otherwise the start with the smallest weighted error
    /// wins (a target outside the workspace gets the closest pose found). The link poses are
    /// left at the returned angles.
    pub fn solve(
        &mut self,
        model: &ArmModel,
        target: &Isometry3<f64>,
        starts: &[JointVector],
    ) -> Result<(JointVector, IkReport), ArmError> {
        let c = self.config;
        let cost = |r: &IkReport| {
            r.position_error.powi(2) + (c.orientation_weight * r.orientation_error).powi(2)
        };
        let mut best: Option<(JointVector, IkReport)> = None;
        let rest = self.rest;
        for start in std::iter::once(&rest).chain(starts) {
            let mut q = *start;
            let report = self.run(model, &mut q, target, c.solve_iterations, false)?;
            let converged = report.position_error <= c.position_tolerance
                && report.orientation_error <= c.orientation_tolerance;
            if best.as_ref().is_none_or(|(_, b)| cost(&report) < cost(b)) {
                best = Some((q, report));
            }
            if converged {
                break;
            }
        }
        let (q, report) = best.unwrap_or((self.rest, IkReport::default()));
        model.forward(&q, &mut self.poses);
        Ok((q, report))
    }

    fn run(
        &mut self,
        model: &ArmModel,
        q: &mut JointVector,
        target: &Isometry3<f64>,
        max_iterations: usize,
        position_only: bool,
    ) -> Result<IkReport, ArmError> {
        let t = target.translation.vector;
        if t.iter()
            .chain(target.rotation.coords.iter())
            .any(|v| !v.is_finite())
        {
            return Err(ArmError::NonFiniteTarget);
        }
        *q = model.clamp(q);
        self.qp_solves = 0;
        model.forward(q, &mut self.poses);
        let mut report = self.report(model, target, 0);
        let (weight, rest_weight) = if position_only {
            (0.0, 0.0)
        } else {
            (self.config.orientation_weight, self.config.rest_weight)
        };
        while report.iterations < max_iterations
            && (report.position_error > self.config.position_tolerance
                || (!position_only && report.orientation_error > self.config.orientation_tolerance))
        {
            let dq = self.step(model, q, target, weight, rest_weight)?;
            *q = model.clamp(&(*q + dq));
            model.forward(q, &mut self.poses);
            report = self.report(model, target, report.iterations + 1);
        }
        report.clarabel_solves = self.qp_solves;
        Ok(report)
    }

    fn report(&self, model: &ArmModel, target: &Isometry3<f64>, iterations: usize) -> IkReport {
        let hand = &self.poses[model.hand_index()];
        IkReport {
            iterations,
            position_error: (target.translation.vector - hand.translation.vector).norm(),
            orientation_error: hand.rotation.angle_to(&target.rotation),
            clarabel_solves: 0,
        }
    }

    /// One QP iteration at `q` with orientation weight `w` and rest weight `mu` (link poses in
    /// `self.poses` are at `q`).
    fn step(
        &mut self,
        model: &ArmModel,
        q: &JointVector,
        target: &Isometry3<f64>,
        w: f64,
        mu: f64,
    ) -> Result<JointVector, ArmError> {
        let c = self.config;
        let hand = &self.poses[model.hand_index()];
        let dp = target.translation.vector - hand.translation.vector;
        let dr = (target.rotation * hand.rotation.inverse()).scaled_axis() * w;
        let r = Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z);
        let mut jac: Jacobian = model.jacobian(&self.poses);
        for row in 3..6 {
            for col in 0..DOF {
                jac[(row, col)] *= w;
            }
        }
        // Null-space projector N = I − J⁺J, J⁺ = Jᵀ(JJᵀ + εI)⁻¹ (ε keeps it defined at
        // singularities, where N then keeps a little of the task directions).
        let jjt: Matrix6<f64> = jac * jac.transpose() + Matrix6::identity() * 1e-9;
        let chol = jjt.cholesky().ok_or_else(|| ArmError::Solver {
            reason: "J Jᵀ is not positive definite (non-finite Jacobian)".into(),
        })?;
        let pinv_j: SMatrix<f64, DOF, DOF> = jac.transpose() * chol.solve(&jac);
        let null: SMatrix<f64, DOF, DOF> = SMatrix::<f64, DOF, DOF>::identity() - pinv_j;
        let hessian: SMatrix<f64, DOF, DOF> =
            jac.transpose() * jac + SMatrix::<f64, DOF, DOF>::identity() * c.damping + null * mu;
        let gradient: JointVector = -(jac.transpose() * r) + null * (q - self.rest) * mu;

        let (lo, hi) = (model.lower(), model.upper());
        let lb = JointVector::from_fn(|i, _| (lo[i] - q[i]).max(-c.max_step));
        let ub = JointVector::from_fn(|i, _| (hi[i] - q[i]).min(c.max_step));
        if !c.always_clarabel {
            // The QP is strictly convex (λ > 0): if its unconstrained minimiser satisfies the
            // bounds, it is the QP's solution (KKT with zero multipliers), no solver needed.
            let chol = hessian.cholesky().ok_or_else(|| ArmError::Solver {
                reason: "the QP's Hessian is not positive definite (non-finite data)".into(),
            })?;
            let dq = chol.solve(&(-gradient));
            if (0..DOF).all(|i| lb[i] <= dq[i] && dq[i] <= ub[i]) {
                return Ok(dq);
            }
            if let Some(dq) = active_set_guess(&hessian, &gradient, &lb, &ub, &dq) {
                return Ok(dq);
            }
        }
        self.qp_solves += 1;
        let mut k = 0;
        for j in 0..DOF {
            for i in 0..=j {
                // Symmetrise: N is symmetric only up to rounding.
                self.p_values[k] = 0.5 * (hessian[(i, j)] + hessian[(j, i)]);
                k += 1;
            }
        }
        self.q_values.copy_from_slice(gradient.as_slice());
        for i in 0..DOF {
            self.b_values[i] = ub[i];
            self.b_values[DOF + i] = -lb[i];
        }
        let update = |e: clarabel::solver::DataUpdateError| ArmError::Solver {
            reason: format!("updating the QP: {e}"),
        };
        self.qp.update_P(&self.p_values).map_err(update)?;
        self.qp.update_q(&self.q_values).map_err(update)?;
        self.qp.update_b(&self.b_values).map_err(update)?;
        self.qp.solve();
        match self.qp.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {}
            status => {
                return Err(ArmError::Solver {
                    reason: format!("clarabel ended with {status:?}"),
                });
            }
        }
        let x = &self.qp.solution.x;
        let dq = JointVector::from_fn(|i, _| x[i]);
        if dq.iter().any(|v| !v.is_finite()) {
            return Err(ArmError::Solver {
                reason: "clarabel returned a non-finite step".into(),
            });
        }
        Ok(dq)
    }
}

/// The box-constrained QP `min ½ΔqᵀHΔq + gᵀΔq, lb ≤ Δq ≤ ub` solved on a guessed active set:
/// the joints whose unconstrained step `dq` leaves the box are fixed at the bound they cross
/// (growing the set for at most [`DOF`] rounds while the reduced solution still leaves it), the
/// rest solved exactly. Returned only if it satisfies the QP's KKT conditions (feasible, and
/// each fixed joint's multiplier `(HΔq + g)_i` has the sign that pins it to its bound), so it is
/// then the QP's unique solution; `None` hands the QP to clarabel.
fn active_set_guess(
    h: &SMatrix<f64, DOF, DOF>,
    g: &JointVector,
    lb: &JointVector,
    ub: &JointVector,
    dq: &JointVector,
) -> Option<JointVector> {
    // fixed[i]: None free, Some(bound) fixed there.
    let mut fixed: [Option<f64>; DOF] = [None; DOF];
    let mut x = *dq;
    for _ in 0..DOF {
        let mut grew = false;
        for i in 0..DOF {
            if fixed[i].is_none() && (x[i] < lb[i] || x[i] > ub[i]) {
                fixed[i] = Some(if x[i] < lb[i] { lb[i] } else { ub[i] });
                grew = true;
            }
        }
        if !grew {
            break;
        }
        // Reduced system: fixed rows/columns become identity rows pinning x_i.
        let fixed_part = JointVector::from_fn(|i, _| fixed[i].unwrap_or(0.0));
        let rhs0 = -(g + h * fixed_part);
        let mut hr = *h;
        let mut rhs = rhs0;
        for i in 0..DOF {
            if let Some(v) = fixed[i] {
                for k in 0..DOF {
                    hr[(i, k)] = 0.0;
                    hr[(k, i)] = 0.0;
                }
                hr[(i, i)] = 1.0;
                rhs[i] = v;
            }
        }
        x = hr.cholesky()?.solve(&rhs);
    }
    let grad = h * x + g;
    let tol = 1e-12 * (1.0 + g.amax());
    let kkt = (0..DOF).all(|i| match fixed[i] {
        None => lb[i] <= x[i] && x[i] <= ub[i],
        Some(v) if v == lb[i] => grad[i] >= -tol,
        Some(_) => grad[i] <= tol,
    });
    kkt.then_some(x)
}

/// Clarabel settings for the IK's QP: quiet, no presolve or zero dropping (so the data can be
/// updated in place), no equilibration (the problem is well scaled, and equilibration would be
/// frozen at the set-up data), tolerances far below the IK's.
fn settings() -> Result<DefaultSettings<f64>, String> {
    DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .input_sparse_dropzeros(false)
        .equilibrate_enable(false)
        .max_iter(50)
        .tol_gap_abs(1e-14)
        .tol_gap_rel(1e-12)
        .tol_feas(1e-12)
        .build()
        .map_err(|e| e.to_string())
}
