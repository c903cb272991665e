//! The door-lock scene of `door-lock` and `door-unlock` (Meta-World v2 `doorlockA.xml`,
//! `sawyer_door_lock_v2.py`, `sawyer_door_unlock_v2.py`; `docs/envs.md` §2.1): a fixed safe and door
//! with a lock lever on a hinge about y; geometry, v2 rewards and the scripted experts.
//!
//! Choices, where `docs/envs.md` leaves one:
//! * **Soft limits** (§1.8, §5.3): the lever hinge `[0, 1.57]` is soft-limited like MuJoCo's, with
//!   rigid stops [`HINGE_OVERSHOOT`] (0.1 rad) beyond. Neither success needs an overshoot:
//!   door-lock succeeds at `q ≥ 1.194`, door-unlock at `q ≤ 0.377`, both inside the range
//!   (MuJoCo's expert stays at `q ≤ 1.43`).
//! * **Contact parameters** (§1.1, §1.3, §5.7): rapier's defaults are sized for metre-scale
//!   bodies: contacts predicted 2 cm ahead and reused unrecomputed until a pair has moved 5 cm.
//!   Here the gripper passes the lock base and the door with 1–1.5 cm of clearance, and a contact
//!   with the lock base's top edge, predicted across the 1.45 cm gap and reused with its frozen
//!   normal, held the descending hand in place by friction (the draft door-unlock expert stalled
//!   there in 10 of 50 episodes; test `door_hand_drops_past_the_lock_base`). MuJoCo recomputes
//!   every contact each substep with a 1 mm margin on the gripper geoms, so the door scene
//!   predicts contacts
//!   [`PREDICTION_DISTANCE`] (5 mm, twice the hand's largest travel per 2.5 ms substep, so nothing
//!   tunnels) ahead and recycles a contact only while its pair moved less than
//!   [`CONTACT_RECYCLE_DISTANCE`] (1 mm). The smaller prediction distance also halves the solver
//!   contacts under random actions (5.3 → 2.5 per step), which keeps the scene above 10 000
//!   steps/s.
//! * **Contact stiffness** (§5.3): rapier's soft contacts give way in proportion to the inverse
//!   effective mass, and their natural frequencies (30 Hz, 60 Hz against fixed bodies) are tuned
//!   for 60 Hz steps. The 1 g lever (0.001 kg·m², the armature) is by far the lightest object of
//!   the eight tasks: a hand jammed against it under random actions pressed it 0.12 rad through its
//!   rigid stop. The door scene scales both frequencies by its step rate (400 Hz / 60 Hz), to
//!   [`CONTACT_FREQUENCY`] and [`STATIC_CONTACT_FREQUENCY`]; the stops then hold within 0.01 rad.
//! * **Experts**: the gripper-base box sits 3 cm above the hand and leads the claws by 2.5 cm in
//!   +x, and the open left claw hangs 4.5 cm below the hand at the lever's y. Both experts
//!   therefore first rise until the claws clear the lever (its top is the pivot, 1 cm above the
//!   observed site for a hanging lever) and only then move sideways: moving straight from the
//!   start pose swept the left claw into the lever, jamming it (door-lock) or swinging it the
//!   wrong way onto its stop (door-unlock). door-lock then presses the lever tip down with the left
//!   claw; door-unlock drops beside the hanging lever (−x side) and pushes it up towards +x.
//!   While the lever swings, the base's leading lower edge is nearer the lever than the claws
//!   for `q > 0.54` (the claws' corner is 2.5 cm behind and 1.5 cm above it), so the base does
//!   that push, as it would in MuJoCo with the same geometry. Over seeds 0..300 both experts
//!   succeed in every episode (first success at step ≈ 52 door-lock, ≈ 73 door-unlock;
//!   Meta-World's: 63–69 and ≈ 43).

use rapier3d::prelude::*;

use super::reward_utils::{Sigmoid, hamacher_product, tolerance};
use super::world::{JointKind, ObjectJoint, World, f64x3, vec3};
use super::{Evaluation, norm};

/// Static boxes `(centre, half)` relative to the door body `P`: the safe's walls and, from
/// `door_link` at `P + (−0.185, −0.1, 0)`, the lock base, the handle and the door panel.
pub const STATIC_BOXES: [([f32; 3], [f32; 3]); 11] = [
    ([-0.204, 0.0, 0.0], [0.016, 0.106, 0.15]),
    ([0.204, 0.0, 0.0], [0.016, 0.106, 0.15]),
    ([0.0, 0.0, 0.138], [0.188, 0.106, 0.012]),
    ([0.0, 0.0, -0.138], [0.189, 0.106, 0.012]),
    ([0.0, 0.094, 0.0], [0.188, 0.012, 0.126]),
    ([0.0, -0.109, 0.061], [0.047, 0.013, 0.047]),
    ([0.14, -0.106, -0.05], [0.028, 0.012, 0.028]),
    ([0.14, -0.165, -0.05], [0.013, 0.047, 0.013]),
    ([0.196, -0.22, -0.05], [0.075, 0.019, 0.019]),
    ([0.21, -0.22, -0.05], [0.054, 0.023, 0.023]),
    ([0.0, -0.1, 0.0], [0.184, 0.01, 0.124]),
];
/// Origin of `lock_link` (the hinge) relative to `P`.
pub const LOCK_REST: [f32; 3] = [0.0, -0.118, 0.061];
/// The lever box `(centre, half)` relative to `lock_link`.
pub const LEVER_BOX: ([f32; 3], [f32; 3]) = ([0.042, -0.024, 0.0], [0.05, 0.019, 0.01]);
/// Hinge range of the lock about y (rad): 0 = lever horizontal (+x), π/2 = hanging down.
pub const HINGE_RANGE: [f64; 2] = [0.0, 1.57];
/// How far the lever may overshoot its soft range before the rigid stops (rad).
pub const HINGE_OVERSHOOT: [f64; 2] = [0.1, 0.1];
/// Lever inertia about the hinge (kg·m²): Meta-World's armature 0.001 dominates the 1 g lever.
pub const LEVER_INERTIA: f64 = 0.001;
/// Lever joint damping (N·m·s/rad), the `*_base` class default.
pub const LEVER_DAMPING: f64 = 2.0;
/// `lockStartLock` relative to `lock_link` (door-lock's observed object).
pub const LOCK_SITE: [f64; 3] = [0.09, -0.04, 0.01];
/// `lockStartUnlock` relative to `lock_link` (door-unlock's observed object).
pub const UNLOCK_SITE: [f64; 3] = [0.09, -0.04, -0.01];
/// Lock `q` at the start of a door-unlock episode (locked, lever down): Meta-World writes
/// `qpos[9] = 1.5708`, not π/2 (4 µrad beyond the 1.57 limit, like MuJoCo).
#[allow(clippy::approx_constant)]
pub const UNLOCK_INIT_Q: f64 = 1.5708;
/// Meta-World's constructor-time left pad position (`init_left_pad`, arm at `qpos0`), used by the
/// door-lock reward's margin.
pub const INIT_LEFT_PAD: [f64; 3] = [1.1355, 0.1521, 0.2707];
/// How far ahead the door scene predicts contacts (m; rapier's default 0.02), see the
/// [module docs](self).
pub const PREDICTION_DISTANCE: f32 = 0.005;
/// Largest drift of a contact pair for which rapier reuses its contacts unrecomputed (m; rapier's
/// default 0.05), see the [module docs](self).
pub const CONTACT_RECYCLE_DISTANCE: f32 = 0.001;

/// Natural frequency of the door scene's contacts between moving bodies (Hz; rapier's default
/// 30 Hz for 60 Hz steps), see the [module docs](self).
pub const CONTACT_FREQUENCY: f32 = 200.0;
/// Natural frequency of the door scene's contacts with fixed bodies, the lever's end stops
/// included (Hz; rapier's default 60 Hz), see the [module docs](self).
pub const STATIC_CONTACT_FREQUENCY: f32 = 400.0;

/// Handles of the door bodies in the world.
#[derive(Debug, Clone, Copy)]
pub struct Door {
    /// The fixed `door` body at `P` (safe, door, handle).
    pub base: RigidBodyHandle,
    /// The lock lever `lock_link`.
    pub lock: RigidBodyHandle,
}

impl Door {
    /// Builds the door at its XML default position `P = (0, 0.9, 0.15)` and sets the scene's
    /// contact parameters ([`PREDICTION_DISTANCE`], [`CONTACT_RECYCLE_DISTANCE`],
    /// [`CONTACT_FREQUENCY`], [`STATIC_CONTACT_FREQUENCY`]).
    pub fn build(world: &mut World) -> Self {
        let params = &mut world.physics.integration_parameters;
        // `length_unit` is 1 (metres), so the normalised distances are the distances.
        params.normalized_prediction_distance = PREDICTION_DISTANCE;
        params.normalized_contact_recycle_distance = CONTACT_RECYCLE_DISTANCE;
        params.contact_softness.natural_frequency = CONTACT_FREQUENCY;
        params.static_contact_softness.natural_frequency = STATIC_CONTACT_FREQUENCY;
        let p = [0.0, 0.9, 0.15];
        let base = world.add_fixed_body(p, &STATIC_BOXES);
        let (c, h) = LEVER_BOX;
        let lever = ColliderBuilder::cuboid(h[0], h[1], h[2])
            .translation(Vector::from_array(c))
            .density(0.0);
        let rest = Vector::from_array(LOCK_REST);
        let inertia = LEVER_INERTIA as f32;
        // Centre of mass on the hinge axis (rapier rotates a body about it); the lever's own
        // gravity torque (1 g at 4 cm, 4e-4 N·m) is negligible next to its damping.
        let lock = world.add_object_link(
            Vector::from_array(p) + rest,
            vec![lever],
            MassProperties::new(Vector::ZERO, 0.001, Vector::splat(inertia)),
        );
        world.set_object_joint(ObjectJoint {
            link: lock,
            base,
            kind: JointKind::Hinge,
            axis: Vector::Y,
            rest_offset: rest,
            range: HINGE_RANGE,
            overshoot: HINGE_OVERSHOOT,
            damping: LEVER_DAMPING,
            inertia: LEVER_INERTIA,
        });
        Self { base, lock }
    }

    /// Moves the door to `p` with the lock at `q`, at rest.
    pub fn place(&self, world: &mut World, p: [f64; 3], q: f64) {
        world.physics.bodies[self.base].set_position(Pose::from_translation(vec3(p)), true);
        let joint = world.object.expect("Door::build registers the lock joint");
        joint.place(&mut world.physics.bodies, q);
    }

    /// World position of the lock-frame point `site` (`L + R_y(q)·site`).
    pub fn site(&self, world: &World, site: [f64; 3]) -> [f64; 3] {
        f64x3(world.body_pose(self.lock).transform_point(vec3(site)))
    }
}

/// `‖(a − b) ∘ s‖`.
fn scaled_norm(a: [f64; 3], b: [f64; 3], s: [f64; 3]) -> f64 {
    norm([
        (a[0] - b[0]) * s[0],
        (a[1] - b[1]) * s[1],
        (a[2] - b[2]) * s[2],
    ])
}

/// door-lock v2 reward (§2.1): `obj` = observed lock site, `left_pad` = `xpos(leftpad)`,
/// `opening` = `obs[3]`.
pub fn lock_reward(
    obj: [f64; 3],
    left_pad: [f64; 3],
    opening: f64,
    target: [f64; 3],
) -> Evaluation {
    let s = [0.25, 1.0, 0.5];
    let tcp_to_obj = scaled_norm(obj, left_pad, s);
    let tcp_to_obj_init = scaled_norm(obj, INIT_LEFT_PAD, s);
    let obj_to_target = (target[2] - obj[2]).abs();
    let near_lock = tolerance(tcp_to_obj, 0.0, 0.01, tcp_to_obj_init, Sigmoid::LongTail);
    let lock_pressed = tolerance(obj_to_target, 0.0, 0.005, 0.1, Sigmoid::LongTail);
    Evaluation {
        reward: 2.0 * hamacher_product(opening.max(0.0), near_lock) + 8.0 * lock_pressed,
        success: obj_to_target <= 0.02,
        near_object: tcp_to_obj <= 0.05,
        grasp_success: false,
        grasp_reward: near_lock,
        in_place_reward: lock_pressed,
        obj_to_target,
    }
}

/// door-unlock v2 reward (§2.1): `hand` = `obs[0:3]`, `lock` = observed unlock site, `obj_init` =
/// the lock origin at reset.
pub fn unlock_reward(
    hand: [f64; 3],
    lock: [f64; 3],
    target: [f64; 3],
    obj_init: [f64; 3],
    init_tcp: [f64; 3],
) -> Evaluation {
    let off = [0.0, 0.055, 0.07];
    let s = [0.25, 1.0, 0.5];
    let shoulder = [hand[0] + off[0], hand[1] + off[1], hand[2] + off[2]];
    let shoulder_init = [
        init_tcp[0] + off[0],
        init_tcp[1] + off[1],
        init_tcp[2] + off[2],
    ];
    let shoulder_to_lock = scaled_norm(shoulder, lock, s);
    let init = scaled_norm(shoulder_init, obj_init, s);
    let ready = tolerance(shoulder_to_lock, 0.0, 0.02, init, Sigmoid::LongTail);
    let obj_to_target = (target[0] - lock[0]).abs();
    let pushed = tolerance(obj_to_target, 0.0, 0.005, 0.1, Sigmoid::LongTail);
    Evaluation {
        reward: 2.0 * ready + 8.0 * pushed,
        success: obj_to_target <= 0.02,
        near_object: shoulder_to_lock <= 0.05,
        grasp_success: false,
        grasp_reward: ready,
        in_place_reward: pushed,
        obj_to_target,
    }
}

/// Action towards `to` with proportional gain `gain`, fingers open.
fn towards(from: [f64; 3], to: [f64; 3], gain: f64) -> [f32; 4] {
    [
        ((to[0] - from[0]) * gain).clamp(-1.0, 1.0) as f32,
        ((to[1] - from[1]) * gain).clamp(-1.0, 1.0) as f32,
        ((to[2] - from[2]) * gain).clamp(-1.0, 1.0) as f32,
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

/// The hand y that puts the (open) left claw on the lever: the lever's mid-plane is 1.6 cm
/// behind the observed sites, the left claw 4.85 cm left of the hand.
fn claw_y(site: [f64; 3]) -> f64 {
    site[1] + 0.016 - 0.0485
}

/// Gain of the experts' proportional moves (1/m).
const GAIN: f64 = 10.0;
/// Horizontal distance (m) within which an expert counts as above / beside its waypoint.
const XY_TOLERANCE: f64 = 0.015;

/// Scripted door-lock expert: rise until the claws clear the lever, move above the lever tip with
/// the left claw over the lever, then press down, following the tip as the lever swings down.
pub fn lock_expert(obs: &[f32]) -> [f32; 4] {
    let hand = obs3(obs, 0);
    let site = obs3(obs, 4);
    let over = [site[0] - 0.02, claw_y(site), site[2] + 0.06];
    if (hand[0] - over[0]).hypot(hand[1] - over[1]) > XY_TOLERANCE {
        let travel_z = over[2] + 0.05;
        // Claws (4.5 cm below the hand) 3.5 cm above the horizontal lever's top.
        if hand[2] < site[2] + 0.08 {
            return towards(hand, [hand[0], hand[1], travel_z], GAIN);
        }
        return towards(hand, [over[0], over[1], travel_z], GAIN);
    }
    towards(hand, [site[0] - 0.03, over[1], site[2] - 0.05], GAIN)
}

/// Scripted door-unlock expert: rise until the claws clear the hanging lever's pivot, move beside
/// the lever (−x side) with the left claw at the lever's y, drop until the gripper base is level
/// with the lever's lower half, then push towards +x, following the tip up as the lever swings.
pub fn unlock_expert(obs: &[f32]) -> [f32; 4] {
    let hand = obs3(obs, 0);
    let site = obs3(obs, 4);
    let beside = [site[0] - 0.07, claw_y(site), site[2] - 0.03];
    let pushing =
        (hand[1] - beside[1]).abs() < 0.01 && hand[2] < site[2] - 0.01 && hand[0] < site[0] + 0.03;
    if pushing {
        return towards(hand, [site[0] + 0.1, beside[1], site[2] - 0.03], GAIN);
    }
    if (hand[0] - beside[0]).hypot(hand[1] - beside[1]) > XY_TOLERANCE {
        // The hanging lever's top (its pivot) is 9.8 cm above the site: claws 0.7 cm above it
        // before any sideways move, travelling 3 cm higher still.
        let travel_z = site[2] + 0.18;
        if hand[2] < site[2] + 0.15 {
            return towards(hand, [hand[0], hand[1], travel_z], GAIN);
        }
        return towards(hand, [beside[0], beside[1], travel_z], GAIN);
    }
    towards(hand, beside, GAIN)
}
