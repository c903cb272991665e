//! The drawer scene of `drawer-open` and `drawer-close` (Meta-World v2 `drawer.xml`,
//! `sawyer_drawer_open_v2.py`, `sawyer_drawer_close_v2.py`): geometry, v2 rewards and the scripted
//! experts.

use rapier3d::prelude::*;

use super::reward_utils::{Sigmoid, hamacher_product, tolerance};
use super::world::{JointKind, ObjectJoint, World};
use super::{Evaluation, norm, sub};

/// Collision boxes `(centre, half)` of the fixed drawer case, relative to the drawer body `P`
/// (the case link sits at `P + (0, 0, 0.084)`).
pub const CASE_BOXES: [([f32; 3], [f32; 3]); 5] = [
    ([-0.11, 0.0, 0.084], [0.008, 0.1, 0.084]),
    ([0.11, 0.0, 0.084], [0.008, 0.1, 0.084]),
    ([0.0, 0.092, 0.076], [0.102, 0.008, 0.076]),
    ([0.0, -0.008, 0.014], [0.102, 0.092, 0.014]),
    ([0.0, 0.0, 0.16], [0.102, 0.1, 0.008]),
];
/// Origin of `drawer_link` relative to `P` at `q = 0`.
pub const LINK_REST: [f32; 3] = [0.0, -0.01, 0.09];
/// Collision boxes `(centre, half)` of the sliding box, relative to `drawer_link` (0.04 kg each).
pub const LINK_BOXES: [([f32; 3], [f32; 3]); 5] = [
    ([0.0, -0.082, 0.008], [0.1, 0.008, 0.052]),
    ([0.0, 0.082, 0.008], [0.1, 0.008, 0.052]),
    ([-0.092, 0.0, 0.008], [0.008, 0.074, 0.052]),
    ([0.092, 0.0, 0.008], [0.008, 0.074, 0.052]),
    ([0.0, 0.0, -0.052], [0.1, 0.09, 0.008]),
];
/// Handle capsules `(centre, half-length, along x?)` relative to `drawer_link`, radius
/// [`HANDLE_RADIUS`], 0.06 kg each: the bar along x and its two arms along y.
pub const HANDLE_CAPSULES: [([f32; 3], f32, bool); 3] = [
    ([0.0, -0.15, 0.0], 0.05, true),
    ([-0.05, -0.12, 0.0], 0.03, false),
    ([0.05, -0.12, 0.0], 0.03, false),
];
/// Radius of the handle capsules (m).
pub const HANDLE_RADIUS: f32 = 0.009;
/// Slide range of `goal_slidey` (m): negative is open (towards the robot).
pub const SLIDE_RANGE: [f64; 2] = [-0.16, 0.0];
/// How far the slide may overshoot its soft range before the rigid limit (open side, closed
/// side). MuJoCo's soft limit let Meta-World's expert reach −0.2026; drawer-open's success needs
/// `q ≤ −0.16`, i.e. at or beyond the nominal limit.
pub const SLIDE_OVERSHOOT: [f64; 2] = [0.05, 0.01];
/// Mass of `drawer_link` (kg).
pub const LINK_MASS: f32 = 0.38;
/// Slide `q` at the start of a drawer-close episode (15 cm open).
pub const CLOSE_INIT_Q: f64 = -0.15;

/// Handles of the drawer bodies in the world.
#[derive(Debug, Clone, Copy)]
pub struct Drawer {
    /// The fixed `drawer` body at `P` carrying the case.
    pub base: RigidBodyHandle,
    /// The sliding `drawer_link`.
    pub link: RigidBodyHandle,
}

impl Drawer {
    /// Builds the drawer at its XML default position `P = (0, 0.9, 0)`.
    pub fn build(world: &mut World) -> Self {
        let p = [0.0, 0.9, 0.0];
        let base = world.add_fixed_body(p, &CASE_BOXES);
        let mut colliders: Vec<ColliderBuilder> = LINK_BOXES
            .iter()
            .map(|&(c, h)| {
                ColliderBuilder::cuboid(h[0], h[1], h[2])
                    .translation(Vector::from_array(c))
                    .mass(0.04)
            })
            .collect();
        for (c, half, along_x) in HANDLE_CAPSULES {
            let b = if along_x {
                ColliderBuilder::capsule_x(half, HANDLE_RADIUS)
            } else {
                ColliderBuilder::capsule_y(half, HANDLE_RADIUS)
            };
            colliders.push(b.translation(Vector::from_array(c)).mass(0.06));
        }
        let rest = Vector::from_array(LINK_REST);
        let link = world.add_object_link(
            Vector::from_array(p) + rest,
            colliders,
            MassProperties::new(Vector::ZERO, 0.0, Vector::ZERO),
        );
        world.set_object_joint(ObjectJoint {
            link,
            base,
            kind: JointKind::Slide,
            axis: Vector::Y,
            rest_offset: rest,
            range: SLIDE_RANGE,
            overshoot: SLIDE_OVERSHOOT,
            damping: 2.0,
            inertia: f64::from(LINK_MASS) + 0.001,
        });
        Self { base, link }
    }

    /// Moves the drawer body to `p` with the slide at `q`, at rest.
    pub fn place(&self, world: &mut World, p: [f64; 3], q: f64) {
        let bodies = &mut world.physics.bodies;
        bodies[self.base].set_position(Pose::from_translation(super::world::vec3(p)), true);
        let joint = world.object.expect("the drawer registers its joint");
        joint.place(&mut world.physics.bodies, q);
    }

    /// Position of `drawer_link` (`xpos`).
    pub fn link_pos(&self, world: &World) -> [f64; 3] {
        super::world::f64x3(world.physics.bodies[self.link].translation())
    }
}

/// Observed object position of drawer-open: `xpos(drawer_link) + (0, −0.16, 0)` = the handle.
pub fn open_obj_pos(link: [f64; 3]) -> [f64; 3] {
    [link[0], link[1] - 0.16, link[2]]
}

/// Observed object position of drawer-close: `xpos(drawer_link) + (0, −0.16, 0.05)`.
pub fn close_obj_pos(link: [f64; 3]) -> [f64; 3] {
    [link[0], link[1] - 0.16, link[2] + 0.05]
}

/// drawer-open v2 reward. `obj` = obs handle, `hand` = obs hand, `target = P + (0, −0.36, 0.09)`.
pub fn open_reward(
    obj: [f64; 3],
    hand: [f64; 3],
    target: [f64; 3],
    init_tcp: [f64; 3],
) -> Evaluation {
    let handle_error = norm(sub(obj, target));
    let opening = tolerance(handle_error, 0.0, 0.02, 0.2, Sigmoid::LongTail);
    let handle_pos_init = [target[0], target[1] + 0.2, target[2]];
    let sc = [3.0, 3.0, 1.0];
    let scaled = |v: [f64; 3]| [v[0] * sc[0], v[1] * sc[1], v[2] * sc[2]];
    let gripper_error = norm(scaled(sub(obj, hand)));
    let init = norm(scaled(sub(handle_pos_init, init_tcp)));
    let caging = tolerance(gripper_error, 0.0, 0.01, init, Sigmoid::LongTail);
    Evaluation {
        reward: 5.0 * (caging + opening),
        success: handle_error <= 0.03,
        near_object: norm(sub(obj, hand)) <= 0.03,
        grasp_success: false,
        grasp_reward: caging,
        in_place_reward: opening,
        obj_to_target: handle_error,
    }
}

/// drawer-close v2 reward. `obj` = obs object, `tcp` = tcp centre, `target = P + (0, −0.16, 0.09)`,
/// `obj_init` = the obs object at reset, `grip` = the raw action `a3`.
pub fn close_reward(
    obj: [f64; 3],
    tcp: [f64; 3],
    target: [f64; 3],
    obj_init: [f64; 3],
    init_tcp: [f64; 3],
    grip: f64,
) -> Evaluation {
    const TARGET_RADIUS: f64 = 0.05;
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
        0.005,
        (tcp_init - 0.005).abs(),
        Sigmoid::Gaussian,
    );
    let reach = hamacher_product(reach, grip.clamp(0.0, 1.0));
    let success = target_to_obj <= TARGET_RADIUS + 0.015;
    let reward = if success {
        1.0
    } else {
        hamacher_product(reach, in_place)
    } * 10.0;
    Evaluation {
        reward,
        success,
        near_object: tcp_to_obj <= 0.01,
        grasp_success: true,
        grasp_reward: reach,
        in_place_reward: in_place,
        obj_to_target: target_to_obj,
    }
}

fn towards(from: [f64; 3], to: [f64; 3], gain: f64) -> [f32; 3] {
    let d = sub(to, from);
    [
        (d[0] * gain).clamp(-1.0, 1.0) as f32,
        (d[1] * gain).clamp(-1.0, 1.0) as f32,
        (d[2] * gain).clamp(-1.0, 1.0) as f32,
    ]
}

fn obs3(obs: &[f32], at: usize) -> [f64; 3] {
    [
        f64::from(obs[at]),
        f64::from(obs[at + 1]),
        f64::from(obs[at + 2]),
    ]
}

/// Scripted drawer-open expert (Meta-World's `SawyerDrawerOpenV2Policy`): above the handle, drop
/// with the bar between the open fingers, then pull towards the robot at full speed.
pub fn open_expert(obs: &[f32]) -> [f32; 4] {
    let hand = obs3(obs, 0);
    let o = obs3(obs, 4);
    let drawer = [o[0], o[1], o[2] - 0.02];
    let d = if (hand[0] - drawer[0]).hypot(hand[1] - drawer[1]) > 0.06 {
        towards(hand, [drawer[0], drawer[1], drawer[2] + 0.3], 4.0)
    } else if (hand[2] - drawer[2]).abs() > 0.04 {
        towards(hand, drawer, 4.0)
    } else {
        towards(hand, [drawer[0], drawer[1] - 0.06, drawer[2]], 50.0)
    };
    [d[0], d[1], d[2], -1.0]
}

/// Scripted drawer-close expert: rise and move in front of the handle, drop to the handle's
/// height, then push the drawer shut at full speed, gripper closed (which the reach term asks for).
pub fn close_expert(obs: &[f32]) -> [f32; 4] {
    let hand = obs3(obs, 0);
    let o = obs3(obs, 4);
    // The bar's front surface is at y ≈ o_y; its centre is 5 cm below the observed point.
    let front = [o[0], o[1] - 0.09, 0.09];
    let d = if hand[1] > o[1] - 0.03 {
        if hand[2] < 0.25 {
            towards(hand, [hand[0], hand[1], 0.3], 10.0)
        } else {
            towards(hand, [front[0], front[1], 0.3], 10.0)
        }
    } else if hand[1] > o[1] - 0.075 && hand[2] > 0.13 {
        towards(hand, [front[0], front[1], hand[2].max(0.2)], 10.0)
    } else if hand[2] > 0.13 {
        towards(hand, front, 10.0)
    } else {
        towards(hand, [o[0], o[1] + 0.2, 0.09], 10.0)
    };
    [d[0], d[1], d[2], 1.0]
}
