//! The Walker2d model of gym's `walker2d.xml` (`docs/envs.md` §4.2), converted from its global
//! coordinates to body frames at the joints (every body unrotated at `qpos0`).

use super::planar::{Capsule, Link, Model};

/// Friction of the body geoms and the right foot (the ground's 0.7 is lower: max wins).
const MU: f32 = 0.9;
/// Friction of the left foot (gym v2–v4's asymmetric `foot_left` geom).
const MU_LEFT_FOOT: f32 = 1.9;
/// Joint armature of every hinge (kg·m²).
const ARMATURE: f32 = 0.01;
/// Joint damping of every hinge (N·m·s/rad).
const DAMPING: f32 = 0.1;
/// Actuator gear of every hinge (N·m).
const GEAR: f32 = 100.0;
/// Hip and knee range `[−150°, 0]` (rad).
const HIP_KNEE_RANGE: [f32; 2] = [-150.0 * std::f32::consts::PI / 180.0, 0.0];
/// Ankle range `[−45°, 45°]` (rad).
const ANKLE_RANGE: [f32; 2] = [-std::f32::consts::FRAC_PI_4, std::f32::consts::FRAC_PI_4];

const fn capsule(
    centre: [f32; 3],
    angle: f32,
    half_length: f32,
    radius: f32,
    friction: f32,
) -> Capsule {
    Capsule {
        centre,
        angle,
        half_length,
        radius,
        friction,
    }
}

/// A limb hinged about −y at its origin (the joint position), COM at its capsule's centre.
const fn limb(
    name: &'static str,
    parent: usize,
    pos: [f32; 3],
    range: [f32; 2],
    mass: f32,
    inertia: [f32; 2],
    capsules: &'static [Capsule],
) -> Link {
    Link {
        name,
        parent: Some(parent),
        pos,
        axis_sign: -1.0,
        range,
        stiffness: 0.0,
        damping: DAMPING,
        armature: ARMATURE,
        gear: GEAR,
        mass,
        com: capsules[0].centre,
        inertia: [inertia[0], inertia[0], inertia[1]],
        capsules,
    }
}

const H: f32 = std::f32::consts::FRAC_PI_2;
const THIGH: &[Capsule] = &[capsule([0.0, 0.0, -0.225], 0.0, 0.225, 0.05, MU)];
const LEG: &[Capsule] = &[capsule([0.0, 0.0, -0.25], 0.0, 0.25, 0.04, MU)];
const FOOT: &[Capsule] = &[capsule([0.1, 0.0, 0.0], H, 0.1, 0.06, MU)];
const FOOT_LEFT: &[Capsule] = &[capsule([0.1, 0.0, 0.0], H, 0.1, 0.06, MU_LEFT_FOOT)];

/// The seven bodies: torso, right thigh/leg/foot, left thigh/leg/foot (the actuator order).
/// Torso origin at the `rooty` pivot (0, 0, 1.25).
pub const LINKS: [Link; 7] = [
    Link {
        name: "torso",
        parent: None,
        pos: [0.0, 0.0, 1.25],
        axis_sign: 1.0,
        range: [0.0, 0.0],
        stiffness: 0.0,
        damping: 0.0,
        armature: 0.0,
        gear: 0.0,
        mass: 3.66519,
        com: [0.0, 0.0, 0.0],
        inertia: [0.06925, 0.06925, 0.00445],
        capsules: &[capsule([0.0, 0.0, 0.0], 0.0, 0.2, 0.05, MU)],
    },
    limb(
        "thigh",
        0,
        [0.0, 0.0, -0.2],
        HIP_KNEE_RANGE,
        4.05789,
        [0.0933, 0.00494],
        THIGH,
    ),
    limb(
        "leg",
        1,
        [0.0, 0.0, -0.45],
        HIP_KNEE_RANGE,
        2.78136,
        [0.0723, 0.00218],
        LEG,
    ),
    limb(
        "foot",
        2,
        [0.0, 0.0, -0.5],
        ANKLE_RANGE,
        3.16673,
        [0.024, 0.00537],
        FOOT,
    ),
    limb(
        "thigh_left",
        0,
        [0.0, 0.0, -0.2],
        HIP_KNEE_RANGE,
        4.05789,
        [0.0933, 0.00494],
        THIGH,
    ),
    limb(
        "leg_left",
        4,
        [0.0, 0.0, -0.45],
        HIP_KNEE_RANGE,
        2.78136,
        [0.0723, 0.00218],
        LEG,
    ),
    limb(
        "foot_left",
        5,
        [0.0, 0.0, -0.5],
        ANKLE_RANGE,
        3.16673,
        [0.024, 0.00537],
        FOOT_LEFT,
    ),
];

/// Walker2d: timestep 0.002 s, frame skip 4 (control dt 0.008 s; MuJoCo integrates with RK4,
/// rapier with semi-implicit Euler at the same step); limits `solreflimit (τ = 0.02, 1)`,
/// `solimplimit` d = 0.95 ⇒ 1/(2π·τ·√(d(1−d))) ≈ 36.5 Hz ([`Model::limit_frequency`]).
/// `rootz` has `ref` 1.25.
pub const MODEL: Model = Model {
    links: &LINKS,
    timestep: 0.002,
    frame_skip: 4,
    rootz_ref: 1.25,
    ground_friction: 0.7,
    limit_frequency: 36.51,
};

/// Forward-velocity reward weight.
pub const FORWARD_REWARD_WEIGHT: f64 = 1.0;
/// Control-cost weight on `Σ a²`.
pub const CTRL_COST_WEIGHT: f64 = 1e-3;
/// Reward for every step (with `terminate_when_unhealthy`, also the terminating one).
pub const HEALTHY_REWARD: f64 = 1.0;
/// Healthy torso height range `(0.8, 2.0)` (m), exclusive.
pub const HEALTHY_Z_RANGE: (f64, f64) = (0.8, 2.0);
/// Healthy torso angle range `(−1, 1)` (rad), exclusive.
pub const HEALTHY_ANGLE_RANGE: (f64, f64) = (-1.0, 1.0);
/// Reset noise scale: `qpos0 + U(−5e−3, 5e−3)`, `qvel = U(−5e−3, 5e−3)`.
pub const RESET_NOISE_SCALE: f64 = 5e-3;
/// Bound of the observed velocities: `clip(qvel, −10, 10)`.
pub const OBS_VELOCITY_BOUND: f64 = 10.0;
