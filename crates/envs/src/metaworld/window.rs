//! The sliding-window scene of `window-open` and `window-close` (Meta-World v2
//! `window_horiz.xml`, `sawyer_window_open_v2.py`, `sawyer_window_close_v2.py`): geometry, v2
//! rewards and the scripted experts.

use rapier3d::prelude::*;

use super::reward_utils::{Sigmoid, hamacher_product, tolerance};
use super::world::{JointKind, ObjectJoint, World, f64x3, vec3};
use super::{Evaluation, norm, sub};

/// Static boxes `(centre, half)` relative to the window body `P`: the frame (two posts, sill,
/// top and bottom rails) and the fixed pane `windowb_b` at `P + (0.1, 0.013, 0)`.
pub const FRAME_BOXES: [([f32; 3], [f32; 3]); 11] = [
    ([-0.216, 0.0, 0.0], [0.015, 0.03, 0.181]),
    ([0.216, 0.0, 0.0], [0.015, 0.03, 0.181]),
    ([0.0, 0.0, -0.192], [0.25, 0.06, 0.01]),
    ([0.0, 0.0, 0.166], [0.201, 0.03, 0.015]),
    ([0.0, 0.0, -0.166], [0.201, 0.03, 0.015]),
    ([0.1, 0.013, 0.14], [0.08, 0.012, 0.01]),
    ([0.1, 0.013, -0.14], [0.08, 0.012, 0.01]),
    ([0.1, 0.008, 0.0], [0.08, 0.001, 0.13]),
    ([0.1, 0.004, 0.0], [0.08, 0.003, 0.005]),
    ([0.19, 0.013, 0.0], [0.01, 0.012, 0.15]),
    ([0.01, 0.013, 0.0], [0.01, 0.012, 0.15]),
];
/// Boxes `(centre, half)` of the sliding pane `windowb_a`, relative to `P` at `q = 0`.
pub const PANE_BOXES: [([f32; 3], [f32; 3]); 6] = [
    ([-0.014, -0.013, 0.0], [0.014, 0.012, 0.15]),
    ([-0.19, -0.013, 0.0], [0.01, 0.012, 0.15]),
    ([-0.104, -0.013, 0.14], [0.076, 0.012, 0.01]),
    ([-0.104, -0.013, -0.14], [0.076, 0.012, 0.01]),
    ([-0.104, -0.018, 0.0], [0.076, 0.001, 0.13]),
    ([-0.104, -0.022, 0.0], [0.076, 0.003, 0.005]),
];
/// The vertical handle bar of the pane: centre relative to `P` at `q = 0`, half-length, radius.
pub const HANDLE_BAR: ([f32; 3], f32, f32) = ([-0.014, -0.095, 0.0], 0.045, 0.008);
/// The two handle arms along y (centres at `z = ±0.045`), half-length 0.035, radius 0.008.
pub const HANDLE_ARMS: [[f32; 3]; 2] = [[-0.014, -0.06, 0.045], [-0.014, -0.06, -0.045]];
/// Slide range of `window_slide` along x (m).
pub const SLIDE_RANGE: [f64; 2] = [0.0, 0.2];
/// How far the slide may overshoot its soft range before the rigid stops (m).
pub const SLIDE_OVERSHOOT: [f64; 2] = [0.01, 0.01];
/// Mass of the sliding pane (kg).
pub const PANE_MASS: f32 = 0.6378;
/// `handleOpenStart` relative to `P` at `q = 0` (window-open's observed object).
pub const OPEN_SITE: [f64; 3] = [-0.04, -0.095, 0.0];
/// `handleCloseStart` relative to `P` at `q = 0` (window-close's observed object).
pub const CLOSE_SITE: [f64; 3] = [0.01, -0.095, 0.0];
/// Slide `q` at the start of a window-close episode (fully open).
pub const CLOSE_INIT_Q: f64 = 0.2;

/// Handles of the window bodies in the world.
#[derive(Debug, Clone, Copy)]
pub struct Window {
    /// The fixed `window` body at `P` carrying the frame and the fixed pane.
    pub base: RigidBodyHandle,
    /// The sliding pane.
    pub pane: RigidBodyHandle,
}

impl Window {
    /// Builds the window at its XML default position `P = (−0.1, 0.785, 0.202)`.
    pub fn build(world: &mut World) -> Self {
        let p = [-0.1, 0.785, 0.202];
        let base = world.add_fixed_body(p, &FRAME_BOXES);
        let mut colliders: Vec<ColliderBuilder> = PANE_BOXES
            .iter()
            .map(|&(c, h)| {
                ColliderBuilder::cuboid(h[0], h[1], h[2])
                    .translation(Vector::from_array(c))
                    .density(0.0)
            })
            .collect();
        let (c, half, r) = HANDLE_BAR;
        colliders.push(
            ColliderBuilder::capsule_z(half, r)
                .translation(Vector::from_array(c))
                .density(0.0),
        );
        for c in HANDLE_ARMS {
            colliders.push(
                ColliderBuilder::capsule_y(0.035, 0.008)
                    .translation(Vector::from_array(c))
                    .density(0.0),
            );
        }
        let pane = world.add_object_link(
            Vector::from_array(p),
            colliders,
            MassProperties::new(Vector::ZERO, PANE_MASS, Vector::splat(0.005)),
        );
        world.set_object_joint(ObjectJoint {
            link: pane,
            base,
            kind: JointKind::Slide,
            axis: Vector::X,
            rest_offset: Vector::ZERO,
            range: SLIDE_RANGE,
            overshoot: SLIDE_OVERSHOOT,
            damping: 2.0,
            inertia: f64::from(PANE_MASS) + 0.001,
        });
        Self { base, pane }
    }

    /// Moves the window body to `p` with the slide at `q`, at rest.
    pub fn place(&self, world: &mut World, p: [f64; 3], q: f64) {
        world.physics.bodies[self.base].set_position(Pose::from_translation(vec3(p)), true);
        let joint = world.object.expect("the window registers its joint");
        joint.place(&mut world.physics.bodies, q);
    }

    /// Position of the pane body (`P + (q, 0, 0)`).
    pub fn pane_pos(&self, world: &World) -> [f64; 3] {
        f64x3(world.physics.bodies[self.pane].translation())
    }
}

/// A handle site of the pane at `pane` (`OPEN_SITE` or `CLOSE_SITE` offset).
pub fn site(pane: [f64; 3], offset: [f64; 3]) -> [f64; 3] {
    [
        pane[0] + offset[0],
        pane[1] + offset[1],
        pane[2] + offset[2],
    ]
}

/// Shared v2 window reward: `10·hamacher(reach, in_place)` on the x distance of the handle site to
/// the target; `reach_sigmoid` is long-tail for open, Gaussian for close.
pub fn reward(
    handle: [f64; 3],
    tcp: [f64; 3],
    target: [f64; 3],
    handle_init: [f64; 3],
    init_tcp: [f64; 3],
    in_place_margin: f64,
    reach_sigmoid: Sigmoid,
) -> Evaluation {
    const TARGET_RADIUS: f64 = 0.05;
    const HANDLE_RADIUS: f64 = 0.02;
    let target_to_obj = (handle[0] - target[0]).abs();
    let in_place = tolerance(
        target_to_obj,
        0.0,
        TARGET_RADIUS,
        in_place_margin,
        Sigmoid::LongTail,
    );
    let handle_to_tcp = norm(sub(handle, tcp));
    let reach_margin = (norm(sub(handle_init, init_tcp)) - HANDLE_RADIUS).abs();
    let reach = tolerance(
        handle_to_tcp,
        0.0,
        HANDLE_RADIUS,
        reach_margin,
        reach_sigmoid,
    );
    Evaluation {
        reward: 10.0 * hamacher_product(reach, in_place),
        success: target_to_obj <= TARGET_RADIUS,
        near_object: handle_to_tcp <= 0.05,
        grasp_success: true,
        grasp_reward: reach,
        in_place_reward: in_place,
        obj_to_target: target_to_obj,
    }
}

fn towards(from: [f64; 3], to: [f64; 3], gain: f64) -> [f32; 4] {
    let d = sub(to, from);
    [
        (d[0] * gain).clamp(-1.0, 1.0) as f32,
        (d[1] * gain).clamp(-1.0, 1.0) as f32,
        (d[2] * gain).clamp(-1.0, 1.0) as f32,
        -1.0,
    ]
}

fn obs3(obs: &[f32], at: usize) -> [f64; 3] {
    [
        f64::from(obs[at]),
        f64::from(obs[at + 1]),
        f64::from(obs[at + 2]),
    ]
}

/// Scripted window expert, gripper open: line the left claw up with the handle bar's y on the
/// side it must be pushed from (staying in front of the window while crossing over), drop to the
/// bar's height, then push along x at full speed. `dir` is `+1` (open) or `−1` (close); `bar_dx`
/// is the bar's x offset from the observed site.
fn expert(obs: &[f32], dir: f64, bar_dx: f64) -> [f32; 4] {
    let hand = obs3(obs, 0);
    let o = obs3(obs, 4);
    let bar = [o[0] + bar_dx, o[1], o[2]];
    let side = if dir > 0.0 { 0.06 } else { 0.07 };
    let pre = [bar[0] - dir * side, bar[1] - 0.045, bar[2] - 0.02];
    let behind = dir * (bar[0] - hand[0]);
    let lined_up = (hand[1] - pre[1]).abs() < 0.01 && (hand[2] - pre[2]).abs() < 0.02;
    if lined_up && behind > 0.02 {
        return towards(hand, [bar[0] + dir * 0.2, pre[1], pre[2]], 10.0);
    }
    if behind < 0.04 && (hand[1] - pre[1]).abs() > 0.01 {
        return towards(hand, [pre[0], hand[1].min(bar[1] - 0.12), pre[2]], 10.0);
    }
    towards(hand, pre, 10.0)
}

/// Scripted window-open expert (push the handle towards +x).
pub fn open_expert(obs: &[f32]) -> [f32; 4] {
    expert(obs, 1.0, f64::from(HANDLE_BAR.0[0]) - OPEN_SITE[0])
}

/// Scripted window-close expert (push the handle towards −x).
pub fn close_expert(obs: &[f32]) -> [f32; 4] {
    expert(obs, -1.0, f64::from(HANDLE_BAR.0[0]) - CLOSE_SITE[0])
}
