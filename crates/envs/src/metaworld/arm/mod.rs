//! The Sawyer arm of the Meta-World tasks: a URDF (written for this crate, embedded), its
//! kinematic tree, forward kinematics, the hand Jacobian and inverse kinematics solved as a
//! clarabel QP every control step (`docs/envs.md` §3, §1.3–1.4, §5.1).
//!
//! The arm is **kinematic and collision-free**, as Meta-World's arm links are (contype 0): the
//! hand stays the physical body of [`World`](super::world::World), pulled to the mocap by its
//! spring, and after every control step [`Arm::follow`] moves the seven joints so that the arm's
//! `hand` frame sits on the physical hand with Meta-World's commanded orientation
//! ([`hand_orientation`]: fingers down). The IK formulation and its cost are in [`ik`]. Where
//! that leaves the hand more than [`HAND_HOLD_RADIUS`] away, [`Arm::follow_position`] tracks the
//! position alone (tilting the hand frame), and where even that fails the env holds the hand
//! back onto the arm (the edge of the reach, see [`MetaWorld`](super::MetaWorld)).
//!
//! * [`SAWYER_URDF`]: the URDF text (`assets/sawyer.urdf`): joints `right_j0..right_j6` with the
//!   origins, axes and (MJCF) limits of §3, links with primitive visuals, ending at `hand`.
//! * [`ArmModel`]: the tree parsed with `urdf-rs` ([`ArmModel::from_urdf`]), FK and Jacobian.
//! * [`IkSolver`]: damped least squares with joint limits as a QP, reusing one clarabel solver.
//! * [`Arm`]: model, solver and current joint angles; what [`MetaWorld`](super::MetaWorld) holds.

pub(crate) mod env;
pub mod ik;
pub mod kinematics;
mod urdf;
mod visuals;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use thiserror::Error;

pub use env::{HAND_HOLD_RADIUS, HOLD_EXTRA_TRACKS};
pub use ik::{IkConfig, IkReport, IkSolver};
pub use kinematics::{ArmModel, DOF, JointLimits, JointVector, Link, LinkVisual};

/// The Sawyer URDF (`crates/envs/assets/sawyer.urdf`), embedded at compile time.
pub const SAWYER_URDF: &str = include_str!("../../../assets/sawyer.urdf");

/// Name of the link the IK drives: Meta-World's `hand` frame (§1.3).
pub const HAND_LINK: &str = "hand";

/// Rest posture of the IK's null-space pull (rad): the arm angles Meta-World's reset reaches for
/// `hand_init = (0, 0.6, 0.2)` (§1.5, MuJoCo sim).
pub const REST_POSTURE: [f64; DOF] = [1.883, -0.594, -0.960, 1.648, 0.923, 1.027, 2.323];

/// Further starting postures of a full IK solve ([`Arm::place`]) after the rest posture, for
/// targets the rest posture's basin misses: Meta-World's reset angles for `hand_init =
/// (0, 0.4, 0.2)` (§1.5), the URDF's named pose `neutral` (§3) and two elbow-swivel variants of
/// the rest posture.
pub const START_POSTURES: [[f64; DOF]; 4] = [
    [2.164, -0.563, -1.226, 2.174, 1.237, 1.003, 1.918],
    [0.0, -1.18, 0.0, 2.18, 0.0, 0.57, 3.3161],
    [1.883, -0.594, 0.5, 1.648, -0.5, 1.027, 2.323],
    [1.883, -1.2, -0.960, 1.0, 0.923, 1.027, 2.323],
];

/// Meta-World's commanded hand orientation, mocap quat `(1, 0, 1, 0)/√2` = +90° about world y
/// (§1.3): hand x → world −z (fingers down), hand y → world y, hand z → world +x.
pub fn hand_orientation() -> UnitQuaternion<f64> {
    UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2)
}

/// What can go wrong building the arm or solving its IK.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ArmError {
    /// The URDF text is not well-formed or its tree is unusable (two roots, a cycle, …).
    #[error("malformed URDF: {reason}")]
    Urdf {
        /// What is wrong.
        reason: String,
    },
    /// A joint or the hand names a link the URDF does not have.
    #[error("URDF has no link `{name}`")]
    UnknownLink {
        /// The missing link.
        name: String,
    },
    /// A joint type other than `fixed` and `revolute`.
    #[error("joint `{joint}` has unsupported type `{kind}` (only fixed and revolute)")]
    UnsupportedJoint {
        /// The joint.
        joint: String,
        /// Its type.
        kind: String,
    },
    /// A revolute joint whose limits are not finite with `lower ≤ upper`.
    #[error("joint `{joint}` has invalid limits [{lower}, {upper}]")]
    JointLimits {
        /// The joint.
        joint: String,
        /// Its lower limit.
        lower: f64,
        /// Its upper limit.
        upper: f64,
    },
    /// The URDF does not have exactly [`DOF`] revolute joints.
    #[error("URDF has {got} revolute joints, the arm needs {expected}")]
    JointCount {
        /// [`DOF`].
        expected: usize,
        /// The count found.
        got: usize,
    },
    /// A revolute joint does not move the hand.
    #[error("revolute joint `{joint}` is not on the chain from the root to `{hand}`")]
    JointOffChain {
        /// The joint.
        joint: String,
        /// The hand link.
        hand: String,
    },
    /// A visual geometry that is a mesh or has a non-positive size.
    #[error("link `{link}`: {reason}")]
    Geometry {
        /// The link.
        link: String,
        /// What is wrong.
        reason: String,
    },
    /// An IK configuration value out of its domain.
    #[error("invalid IK {what}: {reason}")]
    InvalidConfig {
        /// Which value.
        what: &'static str,
        /// Why it is rejected.
        reason: String,
    },
    /// The IK target has a NaN or infinite component.
    #[error("IK target is not finite")]
    NonFiniteTarget,
    /// The QP solver failed (set-up, data update or a solve that did not end solved).
    #[error("IK solver failed: {reason}")]
    Solver {
        /// What happened.
        reason: String,
    },
}

/// The arm: its model, IK solver and current joint angles.
#[derive(Debug)]
pub struct Arm {
    model: ArmModel,
    ik: IkSolver,
    q: JointVector,
    report: IkReport,
    failures: u64,
    last_error: Option<ArmError>,
}

impl Arm {
    /// The Sawyer from [`SAWYER_URDF`] with the default [`IkConfig`] and [`REST_POSTURE`], at
    /// the rest posture.
    pub fn sawyer() -> Result<Self, ArmError> {
        let model = ArmModel::from_urdf(SAWYER_URDF, HAND_LINK)?;
        Self::new(model, IkConfig::default(), JointVector::from(REST_POSTURE))
    }

    /// An arm of `model` with IK `config`, pulling toward `rest`, at the rest posture.
    pub fn new(model: ArmModel, config: IkConfig, rest: JointVector) -> Result<Self, ArmError> {
        let ik = IkSolver::new(&model, config, rest)?;
        let mut arm = Self {
            q: *ik.rest(),
            model,
            ik,
            report: IkReport::default(),
            failures: 0,
            last_error: None,
        };
        arm.set_joint_positions(arm.q.into());
        Ok(arm)
    }

    /// The kinematic model.
    pub fn model(&self) -> &ArmModel {
        &self.model
    }

    /// Current joint angles `right_j0..right_j6` (rad).
    pub fn joint_positions(&self) -> [f64; DOF] {
        self.q.into()
    }

    /// World poses of the links at the current angles, indexed like
    /// [`ArmModel::links`](ArmModel::links).
    pub fn link_poses(&self) -> &[Isometry3<f64>] {
        self.ik.link_poses()
    }

    /// World pose of the arm's hand frame.
    pub fn hand_pose(&self) -> Isometry3<f64> {
        self.link_poses()[self.model.hand_index()]
    }

    /// Puts the joints at `q` (clamped into the limits) and updates the link poses.
    pub fn set_joint_positions(&mut self, q: [f64; DOF]) {
        self.q = self.model.clamp(&JointVector::from(q));
        self.ik.refresh(&self.model, &self.q);
    }

    /// One control step: a few IK iterations from the current angles toward the hand at
    /// `hand_pos` with [`hand_orientation`]. On failure the arm keeps its last pose, the error
    /// is returned, counted in [`failures`](Self::failures) and kept in
    /// [`last_error`](Self::last_error).
    pub fn follow(&mut self, hand_pos: [f64; 3]) -> Result<IkReport, ArmError> {
        let target = hand_target(hand_pos);
        let result = self.ik.track(&self.model, &mut self.q, &target);
        self.record(result)
    }

    /// Like [`follow`](Self::follow) on the hand's position alone
    /// ([`IkSolver::track_position`]): where the weighted IK trades position for orientation,
    /// this reaches the position with whatever orientation the joint limits allow.
    pub fn follow_position(&mut self, hand_pos: [f64; 3]) -> Result<IkReport, ArmError> {
        let target = hand_target(hand_pos);
        let result = self.ik.track_position(&self.model, &mut self.q, &target);
        self.record(result)
    }

    /// A full IK solve for the hand at `hand_pos` (reset, teleports): from the rest posture,
    /// then from [`START_POSTURES`], keeping the first that converges (or the closest).
    pub fn place(&mut self, hand_pos: [f64; 3]) -> Result<IkReport, ArmError> {
        let target = hand_target(hand_pos);
        let starts = START_POSTURES.map(JointVector::from);
        let result = self
            .ik
            .solve(&self.model, &target, &starts)
            .map(|(q, report)| {
                self.q = q;
                report
            });
        if result.is_err() {
            // The failed solve left the link poses at its last iterate: back to the kept pose.
            self.ik.refresh(&self.model, &self.q);
        }
        self.record(result)
    }

    fn record(&mut self, result: Result<IkReport, ArmError>) -> Result<IkReport, ArmError> {
        match &result {
            Ok(report) => self.report = *report,
            Err(e) => {
                self.failures += 1;
                self.last_error = Some(e.clone());
            }
        }
        result
    }

    /// The report of the last successful IK call.
    pub fn last_report(&self) -> IkReport {
        self.report
    }

    /// How many IK calls failed since construction.
    pub fn failures(&self) -> u64 {
        self.failures
    }

    /// The last IK failure, if any.
    pub fn last_error(&self) -> Option<&ArmError> {
        self.last_error.as_ref()
    }
}

/// The hand frame's IK target: `hand_pos` with [`hand_orientation`].
pub fn hand_target(hand_pos: [f64; 3]) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(hand_pos[0], hand_pos[1], hand_pos[2]),
        hand_orientation(),
    )
}
