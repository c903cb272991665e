//! The HalfCheetah model of gym's `half_cheetah.xml` (`docs/envs.md` §4.1), masses already
//! rescaled by `settotalmass = 14`.

use super::planar::{Capsule, Link, Model};

/// Capsule radius of every geom (m).
const R: f32 = 0.046;
/// Geom friction (the ground's is the same).
const MU: f32 = 0.4;
/// Joint armature of every hinge (kg·m²).
const ARMATURE: f32 = 0.1;

const fn capsule(centre: [f32; 3], angle: f32, half_length: f32) -> Capsule {
    Capsule {
        centre,
        angle,
        half_length,
        radius: R,
        friction: MU,
    }
}

/// A limb: hinge about +y at the body origin, COM at its single geom's centre.
#[allow(clippy::too_many_arguments)]
const fn limb(
    name: &'static str,
    parent: usize,
    pos: [f32; 3],
    range: [f32; 2],
    stiffness: f32,
    damping: f32,
    gear: f32,
    mass: f32,
    inertia: [f32; 2],
    capsules: &'static [Capsule],
) -> Link {
    Link {
        name,
        parent: Some(parent),
        pos,
        axis_sign: 1.0,
        range,
        stiffness,
        damping,
        armature: ARMATURE,
        gear,
        mass,
        com: capsules[0].centre,
        inertia: [inertia[0], inertia[0], inertia[1]],
        capsules,
    }
}

const TORSO: &[Capsule] = &[
    capsule([0.0, 0.0, 0.0], std::f32::consts::FRAC_PI_2, 0.5),
    capsule([0.6, 0.0, 0.1], 0.87, 0.15),
];

/// The seven bodies: torso, then back thigh/shin/foot, then front thigh/shin/foot (the
/// actuator order `bthigh, bshin, bfoot, fthigh, fshin, ffoot`).
pub const LINKS: [Link; 7] = [
    Link {
        name: "torso",
        parent: None,
        pos: [0.0, 0.0, 0.7],
        axis_sign: 1.0,
        range: [0.0, 0.0],
        stiffness: 0.0,
        damping: 0.0,
        armature: 0.0,
        gear: 0.0,
        mass: 6.25021,
        com: [0.15239, 0.0, 0.0254],
        inertia: [0.01796, 0.89712, 0.88566],
        capsules: TORSO,
    },
    limb(
        "bthigh",
        0,
        [-0.5, 0.0, 0.0],
        [-0.52, 1.05],
        240.0,
        6.0,
        120.0,
        1.54351,
        [0.01684, 0.00158],
        &[capsule([0.1, 0.0, -0.13], -3.8, 0.145)],
    ),
    limb(
        "bshin",
        1,
        [0.16, 0.0, -0.25],
        [-0.785, 0.785],
        180.0,
        4.5,
        90.0,
        1.58745,
        [0.01827, 0.00162],
        &[capsule([-0.14, 0.0, -0.07], -2.03, 0.15)],
    ),
    limb(
        "bfoot",
        2,
        [-0.28, 0.0, -0.14],
        [-0.4, 0.785],
        120.0,
        3.0,
        60.0,
        1.09540,
        [0.00635, 0.00110],
        &[capsule([0.03, 0.0, -0.097], -0.27, 0.094)],
    ),
    limb(
        "fthigh",
        0,
        [0.5, 0.0, 0.0],
        [-1.0, 0.7],
        180.0,
        4.5,
        120.0,
        1.43808,
        [0.01374, 0.00146],
        &[capsule([-0.07, 0.0, -0.12], 0.52, 0.133)],
    ),
    limb(
        "fshin",
        4,
        [-0.14, 0.0, -0.24],
        [-1.2, 0.87],
        120.0,
        3.0,
        60.0,
        1.20084,
        [0.00822, 0.00121],
        &[capsule([0.065, 0.0, -0.09], -0.6, 0.106)],
    ),
    limb(
        "ffoot",
        5,
        [0.13, 0.0, -0.18],
        [-0.5, 0.5],
        60.0,
        1.5,
        30.0,
        0.88452,
        [0.00353, 0.00088],
        &[capsule([0.045, 0.0, -0.07], -0.6, 0.07)],
    ),
];

/// HalfCheetah: timestep 0.01 s, frame skip 5 (control dt 0.05 s); limits `solreflimit
/// (τ = 0.02, 1)`, `solimplimit` d = 0.8 ⇒ 1/(2π·τ·√(d(1−d))) ≈ 19.9 Hz
/// ([`Model::limit_frequency`]).
pub const MODEL: Model = Model {
    links: &LINKS,
    timestep: 0.01,
    frame_skip: 5,
    rootz_ref: 0.0,
    ground_friction: MU,
    limit_frequency: 19.894,
};

/// Forward-velocity reward weight.
pub const FORWARD_REWARD_WEIGHT: f64 = 1.0;
/// Control-cost weight on `Σ a²`.
pub const CTRL_COST_WEIGHT: f64 = 0.1;
/// Reset noise scale: `qpos0 + U(−0.1, 0.1)`, `qvel = 0.1·N(0, 1)`.
pub const RESET_NOISE_SCALE: f64 = 0.1;
