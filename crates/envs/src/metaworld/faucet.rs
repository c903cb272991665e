//! The faucet scene of `faucet-open` and `faucet-close` (Meta-World v2 `faucet.xml`,
//! `sawyer_faucet_open_v2.py`, `sawyer_faucet_close_v2.py`): geometry, v2 rewards and the scripted
//! experts.

use rapier3d::prelude::*;

use super::reward_utils::{Sigmoid, tolerance};
use super::world::{JointKind, ObjectJoint, World, f64x3, vec3};
use super::{Evaluation, norm, sub};

/// Origin of the handle link `faucet_link2` (the hinge) relative to the base `P`.
pub const LINK_REST: [f32; 3] = [0.0, 0.0, 0.124];
/// Hinge range of `knob_Joint_1` about z (rad); at `q = 0` the handle points −y.
pub const HINGE_RANGE: [f64; 2] = [-1.57, 1.57];
/// How far the hinge may overshoot its soft range before the rigid stops (rad). Meta-World's
/// soft limit let its expert reach 1.76–2.09; success needs `q ∈ [1.374, 1.939]` (open) or
/// `[−2.053, −1.259]` (close), so the stops sit inside both success windows.
pub const HINGE_OVERSHOOT: [f64; 2] = [0.25, 0.25];
/// Mass of the handle link (kg).
pub const LINK_MASS: f32 = 0.2681;
/// Moment of inertia of the handle link about the hinge (kg·m²): its mass at the radius of its
/// centre of mass (0.0575 m) plus the spread of the 0.22 m arm, plus armature 0.001.
pub const LINK_INERTIA: f64 = 0.0024;
/// `handleStartOpen` relative to the link (faucet-open's observed object, minus 1 cm in z).
pub const OPEN_SITE: [f64; 3] = [-0.015, -0.175, 0.0];
/// `handleStartClose` relative to the link (faucet-close's observed object, minus 1 cm in z).
pub const CLOSE_SITE: [f64; 3] = [0.015, -0.175, 0.0];
/// Success / in-place radius (m).
pub const TARGET_RADIUS: f64 = 0.07;

/// Handles of the faucet bodies in the world.
#[derive(Debug, Clone, Copy)]
pub struct Faucet {
    /// The fixed `faucetBase` body at `P` with the faucet column.
    pub base: RigidBodyHandle,
    /// The rotating handle `faucet_link2`.
    pub link: RigidBodyHandle,
}

impl Faucet {
    /// Builds the faucet at `P = (0, 0.8, 0)`.
    pub fn build(world: &mut World) -> Self {
        let p = [0.0, 0.8, 0.0];
        let base = world.add_fixed_body(p, &[]);
        for (c, r, h) in [
            ([0.0, 0.0, 0.009], 0.046, 0.009),
            ([0.0, 0.0, 0.061], 0.017, 0.044),
        ] {
            world.add_static_collider(
                base,
                ColliderBuilder::cylinder(h, r)
                    .position(Pose::from_parts(Vector::from_array(c), ROT_Y_TO_Z)),
            );
        }
        let colliders = vec![
            ColliderBuilder::cylinder(0.021, 0.012)
                .translation(Vector::new(0.0, -0.05, 0.001))
                .density(0.0),
            ColliderBuilder::capsule_y(0.055, 0.017)
                .translation(Vector::new(0.0, -0.12, 0.001))
                .density(0.0),
            ColliderBuilder::cylinder(0.02, 0.032)
                .position(Pose::from_parts(Vector::new(0.0, 0.0, 0.001), ROT_Y_TO_Z))
                .density(0.0),
        ];
        let rest = Vector::from_array(LINK_REST);
        // The armature is folded into the body's inertia.
        let inertia = LINK_INERTIA as f32;
        let link = world.add_object_link(
            Vector::from_array(p) + rest,
            colliders,
            MassProperties::new(Vector::ZERO, LINK_MASS, Vector::splat(inertia)),
        );
        world.set_object_joint(ObjectJoint {
            link,
            base,
            kind: JointKind::Hinge,
            axis: Vector::Z,
            rest_offset: rest,
            range: HINGE_RANGE,
            overshoot: HINGE_OVERSHOOT,
            damping: 2.0,
            inertia: LINK_INERTIA,
        });
        Self { base, link }
    }

    /// Moves the faucet base to `p` with the handle at `q`, at rest.
    pub fn place(&self, world: &mut World, p: [f64; 3], q: f64) {
        world.physics.bodies[self.base].set_position(Pose::from_translation(vec3(p)), true);
        let joint = world.object.expect("the faucet registers its joint");
        joint.place(&mut world.physics.bodies, q);
    }

    /// World position of the link-frame point `site` (handle sites), minus 1 cm in z as
    /// Meta-World's observation reports it.
    pub fn observed_site(&self, world: &World, site: [f64; 3]) -> [f64; 3] {
        let pose = world.body_pose(self.link);
        let w = f64x3(pose.transform_point(vec3(site)));
        [w[0], w[1], w[2] - 0.01]
    }
}

/// Rotation taking rapier's y-axis cylinders to z-axis ones.
const ROT_Y_TO_Z: Rotation = Rotation::from_xyzw(
    std::f32::consts::FRAC_1_SQRT_2,
    0.0,
    0.0,
    std::f32::consts::FRAC_1_SQRT_2,
);

/// faucet v2 reward (both tasks). `obj` = the handle point the task rewards (open: obs object +
/// (−0.04, 0, 0.03); close: obs object), `obj_init` = the base `P`.
pub fn reward(
    obj: [f64; 3],
    tcp: [f64; 3],
    target: [f64; 3],
    obj_init: [f64; 3],
    init_tcp: [f64; 3],
) -> Evaluation {
    let target_to_obj = norm(sub(obj, target));
    let init = norm(sub(obj_init, target));
    let in_place = tolerance(
        target_to_obj,
        0.0,
        TARGET_RADIUS,
        (init - TARGET_RADIUS).abs(),
        Sigmoid::LongTail,
    );
    let tcp_to_obj = norm(sub(obj, tcp));
    let tcp_init = norm(sub(obj_init, init_tcp));
    let reach = tolerance(
        tcp_to_obj,
        0.0,
        0.01,
        (tcp_init - 0.01).abs(),
        Sigmoid::Gaussian,
    );
    let success = target_to_obj <= TARGET_RADIUS;
    Evaluation {
        reward: if success {
            10.0
        } else {
            2.0 * (2.0 * reach + 3.0 * in_place)
        },
        success,
        near_object: tcp_to_obj <= 0.01,
        grasp_success: false,
        grasp_reward: reach,
        in_place_reward: in_place,
        obj_to_target: target_to_obj,
    }
}

fn expert(obs: &[f32], dir: f64) -> [f32; 4] {
    let hand = [f64::from(obs[0]), f64::from(obs[1]), f64::from(obs[2])];
    let o = [f64::from(obs[4]), f64::from(obs[5]), f64::from(obs[6])];
    // Stand beside the handle tip on the side it is pushed from, 3 cm above it.
    let faucet = [o[0] - dir * 0.04, o[1], o[2] + 0.03];
    let to = if (hand[0] - faucet[0]).hypot(hand[1] - faucet[1]) > 0.04 {
        [faucet[0], faucet[1], faucet[2] + 0.1]
    } else if (hand[2] - faucet[2]).abs() > 0.04 {
        faucet
    } else {
        [faucet[0] + dir * 0.1, faucet[1] + 0.05, faucet[2]]
    };
    let d = sub(to, hand);
    [
        (d[0] * 25.0).clamp(-1.0, 1.0) as f32,
        (d[1] * 25.0).clamp(-1.0, 1.0) as f32,
        (d[2] * 25.0).clamp(-1.0, 1.0) as f32,
        -1.0,
    ]
}

/// Scripted faucet-open expert (Meta-World's `SawyerFaucetOpenV2Policy`): above the handle tip's
/// left side, drop, then push towards +x (and +y) as the handle turns.
pub fn open_expert(obs: &[f32]) -> [f32; 4] {
    expert(obs, 1.0)
}

/// Scripted faucet-close expert (the mirror image): push the tip towards −x.
pub fn close_expert(obs: &[f32]) -> [f32; 4] {
    expert(obs, -1.0)
}
