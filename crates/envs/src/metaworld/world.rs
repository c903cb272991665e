//! The rapier bundle shared by the Meta-World tasks: static scene (table, retaining walls), the
//! mocap-driven hand with Meta-World's two-finger gripper, and soft-limited one-DoF object joints.
//!
//! Units m, kg, s; world z up, gravity `(0, 0, −9.81)`; rapier's math types (glam `f32`). All
//! numbers are from `docs/envs.md` §1 (Meta-World v2 `basic_scene.xml`, `xyz_base.xml`).

use rapier3d::prelude::*;

/// Physics time step (s), Meta-World's `timestep`.
pub const DT: f32 = 0.0025;
/// Physics steps per control step (`frame_skip`): control at 80 Hz.
pub const FRAME_SKIP: usize = 5;
/// Seconds of one control step, `DT · FRAME_SKIP` (exact in `f64`, unlike the `f32` product).
pub const CONTROL_DT: f64 = 0.0125;
/// Gravity along z (m/s²).
pub const GRAVITY: f32 = -9.81;
/// Stiffness of the hand's acceleration-level spring towards the mocap (s⁻²): MuJoCo's weld with
/// `solref (0.02, 1)` and impedance 0.95 realises `k ≈ 2500`.
pub const HAND_STIFFNESS: f32 = 2500.0;
/// Damping of the hand spring (s⁻¹): critically damped, `2√k = 100`.
pub const HAND_DAMPING: f32 = 100.0;
/// Mass of the dynamic hand body (kg); it sets how hard the hand pushes for a given lag
/// (`m·k` = 2500 N per metre of lag).
pub const HAND_MASS: f32 = 1.0;
/// Mocap displacement per unit action per control step (m), Meta-World's `action_scale`.
pub const ACTION_SCALE: f64 = 0.01;

/// Finger slide range `r_close` (m): `[0, 0.04]`.
pub const RIGHT_FINGER_RANGE: [f64; 2] = [0.0, 0.04];
/// Finger slide range `l_close` (m): `[−0.03, 0]` (asymmetric, as in Meta-World).
pub const LEFT_FINGER_RANGE: [f64; 2] = [-0.03, 0.0];
/// Finger inertia: armature 100 plus the claw mass 0.0162 (kg).
pub const FINGER_INERTIA: f64 = 100.0162;
/// Finger position-servo gain `kp` (N/m).
pub const FINGER_KP: f64 = 400.0;
/// Finger joint damping (N·s/m).
pub const FINGER_DAMPING: f64 = 1000.0;

/// Collision group of the gripper (hand base, claws): collides with everything else.
pub(crate) const GRIPPER: Group = Group::GROUP_1;
/// Collision group of static geometry (table, walls, object frames).
const STATIC: Group = Group::GROUP_2;
/// Collision group of moving object parts.
const OBJECT: Group = Group::GROUP_3;
/// Collision group of the probe sphere an object link carries to meet its end stops.
const STOP_PROBE: Group = Group::GROUP_4;
/// Collision group of the static end stops of object joints.
const END_STOP: Group = Group::GROUP_5;
/// Radius of the end-stop probe (m).
const PROBE_RADIUS: f32 = 0.005;
/// Half-size of an end-stop box (m).
const STOP_HALF: f32 = 0.01;
/// Distance of a hinge's end-stop probe from the hinge axis (m).
pub const HINGE_PROBE_RADIUS: f32 = 0.1;

/// Half-extents of one claw-plus-pad box in world axes (m): claw and pad are two 6 mm-thick boxes
/// side by side in MuJoCo; here one 9 mm box covers both.
pub const CLAW_HALF: [f32; 3] = [0.015, 0.0045, 0.045];
/// Centre of the gripper-base box relative to the hand (world axes, m).
pub const GRIPPER_BASE_OFFSET: [f32; 3] = [-0.005, 0.0, 0.066];
/// Half-extents of the gripper-base box (m), the AABB of Meta-World's `eGripperBase` mesh.
pub const GRIPPER_BASE_HALF: [f32; 3] = [0.045, 0.054, 0.036];

/// Box half-extents `(centre, half)` of the static scene: table top at z = 0 and the four
/// retaining walls (world frame, m).
pub const STATIC_BOXES: [([f32; 3], [f32; 3]); 5] = [
    ([0.0, 0.6, -0.46], [0.7, 0.4, 0.46]),
    ([0.0, 0.21, 0.06], [0.7, 0.01, 0.06]),
    ([0.0, 0.99, 0.06], [0.7, 0.01, 0.06]),
    ([-0.69, 0.6, 0.06], [0.01, 0.38, 0.06]),
    ([0.69, 0.6, 0.06], [0.01, 0.38, 0.06]),
];

/// Kind of a one-DoF object joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum JointKind {
    /// Prismatic along the axis; `q` in metres.
    Slide,
    /// Revolute about the axis through the link origin; `q` in radians. The link's centre of mass
    /// must be its origin (rapier rotates a body about its centre of mass).
    Hinge,
}

/// A one-DoF object joint (slide or hinge) along a world axis (x, y or z), realised with rapier's locked axes,
/// with MuJoCo-style viscous damping and soft limits: outside `range` an acceleration-level
/// spring-damper (`k = 2500 s⁻²`, `b = 100 s⁻¹`, MuJoCo's `solreflimit (0.02, 1)`) pushes the joint
/// back, so a strong push overshoots the nominal limit as in MuJoCo; rigid limits `overshoot`
/// further out bound the excursion. The rigid limits are contacts (solved with the gripper's
/// contacts, so a pinned object still stops the hand): a probe sphere on the link meets two static
/// end-stop boxes on the base.
#[derive(Debug, Clone, Copy)]
pub struct ObjectJoint {
    /// The moving link.
    pub link: RigidBodyHandle,
    /// The fixed body it is jointed to.
    pub base: RigidBodyHandle,
    /// Slide or hinge.
    pub kind: JointKind,
    /// Joint axis: a world unit axis (`Vector::X`, `Y` or `Z`); the base is never rotated.
    pub axis: Vector,
    /// Link origin relative to the base origin at `q = 0`.
    pub rest_offset: Vector,
    /// Nominal (soft) range `[lo, hi]`.
    pub range: [f64; 2],
    /// How far beyond the soft range `[lo, hi]` the rigid limits sit (below `lo`, above `hi`).
    pub overshoot: [f64; 2],
    /// Viscous joint damping (N·s/m or N·m·s/rad), applied as rapier body damping `c/inertia`.
    pub damping: f64,
    /// Inertia along the joint (kg or kg·m²) incl. armature, scaling the soft-limit spring and
    /// the damping; it should equal the link body's mass or inertia about the axis.
    pub inertia: f64,
}

impl ObjectJoint {
    /// Soft-limit stiffness (s⁻²).
    pub const LIMIT_STIFFNESS: f64 = 2500.0;
    /// Soft-limit damping (s⁻¹).
    pub const LIMIT_DAMPING: f64 = 100.0;

    /// Restricts the link's motion to the joint's one DoF with rapier's locked axes (cheaper than
    /// a joint constraint and drift-free).
    fn lock_axes(&self, bodies: &mut RigidBodySet) {
        let free = [self.axis.x != 0.0, self.axis.y != 0.0, self.axis.z != 0.0];
        // Joint damping as rapier's implicit body damping `v ← v/(1 + dt·c/m)`: an explicit
        // `−c·q̇` is unstable for light links (c·dt/I > 2; the faucet handle has 2.1).
        let rate = (self.damping / self.inertia) as f32;
        let link = &mut bodies[self.link];
        match self.kind {
            JointKind::Slide => {
                link.set_enabled_translations(free[0], free[1], free[2], true);
                link.set_enabled_rotations(false, false, false, true);
                link.set_linear_damping(rate);
            }
            JointKind::Hinge => {
                link.set_enabled_translations(false, false, false, true);
                link.set_enabled_rotations(free[0], free[1], free[2], true);
                link.set_angular_damping(rate);
            }
        }
    }

    fn set_coordinate(&self, bodies: &mut RigidBodySet, q: f64) {
        let base = bodies[self.base].translation() + self.rest_offset;
        let pose = match self.kind {
            JointKind::Slide => Pose::from_translation(base + self.axis * q as f32),
            JointKind::Hinge => {
                Pose::from_parts(base, Rotation::from_axis_angle(self.axis, q as f32))
            }
        };
        bodies[self.link].set_position(pose, true);
    }

    /// Where the end-stop probe sits on the link at `q` relative to the link's rest origin:
    /// the link origin for a slide, [`HINGE_PROBE_RADIUS`] off the axis for a hinge.
    fn probe_offset(&self, q: f64) -> Vector {
        match self.kind {
            JointKind::Slide => self.axis * q as f32,
            JointKind::Hinge => {
                let arm = self.axis.any_orthonormal_vector() * HINGE_PROBE_RADIUS;
                Rotation::from_axis_angle(self.axis, q as f32) * arm
            }
        }
    }

    /// Joint coordinate `q`.
    pub fn q(&self, bodies: &RigidBodySet) -> f64 {
        let link = &bodies[self.link];
        let base = &bodies[self.base];
        match self.kind {
            JointKind::Slide => {
                let d = link.translation() - base.translation() - self.rest_offset;
                f64::from(d.dot(self.axis))
            }
            JointKind::Hinge => {
                let r = *link.rotation();
                let s = Vector::new(r.x, r.y, r.z).dot(self.axis);
                2.0 * f64::from(s).atan2(f64::from(r.w))
            }
        }
    }

    /// Joint velocity `q̇`.
    pub fn qdot(&self, bodies: &RigidBodySet) -> f64 {
        let link = &bodies[self.link];
        match self.kind {
            JointKind::Slide => f64::from(link.linvel().dot(self.axis)),
            JointKind::Hinge => f64::from(link.angvel().dot(self.axis)),
        }
    }

    /// Generalised force of the soft limit at `(q, q̇)` (zero inside the range). The viscous
    /// damping is not part of it: it is applied implicitly by rapier's body damping.
    pub fn generalized_force(&self, q: f64, qdot: f64) -> f64 {
        let mut f = 0.0;
        let [lo, hi] = self.range;
        if q < lo {
            let a = Self::LIMIT_STIFFNESS * (lo - q) - Self::LIMIT_DAMPING * qdot;
            f += self.inertia * a.max(0.0);
        } else if q > hi {
            let a = Self::LIMIT_STIFFNESS * (hi - q) - Self::LIMIT_DAMPING * qdot;
            f += self.inertia * a.min(0.0);
        }
        f
    }

    /// Applies the soft-limit force for the coming substep (replaces the link's forces).
    fn apply(&self, bodies: &mut RigidBodySet) {
        let f = self.generalized_force(self.q(bodies), self.qdot(bodies)) as f32;
        let link = &mut bodies[self.link];
        link.reset_forces(false);
        link.reset_torques(false);
        match self.kind {
            JointKind::Slide => link.add_force(self.axis * f, true),
            JointKind::Hinge => link.add_torque(self.axis * f, true),
        }
    }

    /// Puts the link at coordinate `q` at rest (the base must already be placed).
    pub fn place(&self, bodies: &mut RigidBodySet, q: f64) {
        self.set_coordinate(bodies, q);
        let link = &mut bodies[self.link];
        link.set_linvel(Vector::ZERO, true);
        link.set_angvel(Vector::ZERO, true);
        link.reset_forces(false);
        link.reset_torques(false);
    }
}

/// The physics of one Meta-World scene: rapier sets, the hand and its fingers, and the task's
/// object joint.
pub struct World {
    /// The rapier bodies, colliders, joints and pipeline.
    pub physics: PhysicsWorld,
    /// The hand: a dynamic body with locked rotation pulled towards the mocap.
    pub hand: RigidBodyHandle,
    right_claw: ColliderHandle,
    left_claw: ColliderHandle,
    /// The mocap target of the hand (world, m).
    pub mocap: [f64; 3],
    /// Finger coordinates `(r_close, l_close)` (m).
    pub fingers: [f64; 2],
    finger_vel: [f64; 2],
    /// The task's object joint, if registered with [`World::set_object_joint`].
    pub object: Option<ObjectJoint>,
    /// The rapier state captured by [`World::seal`], restored by [`World::restore`].
    sealed: Option<Box<PhysicsState>>,
}

/// Every piece of rapier state that carries from one step to the next (bodies and colliders with
/// their poses, velocities and forces; contact manifolds with their warm-start impulses; the
/// broad phase's tree; islands; joints; the CCD cache), as captured by [`World::seal`].
#[derive(Clone)]
struct PhysicsState {
    islands: IslandManager,
    broad_phase: BroadPhaseBvh,
    narrow_phase: NarrowPhase,
    bodies: RigidBodySet,
    colliders: ColliderSet,
    impulse_joints: ImpulseJointSet,
    multibody_joints: MultibodyJointSet,
    soft_bodies: SoftBodySet,
    ccd_solver: CCDSolver,
}

impl World {
    /// An empty scene (table, walls) with the hand at `hand_pos`, fingers open.
    pub fn new(hand_pos: [f64; 3]) -> Self {
        let mut physics = PhysicsWorld::new();
        physics.gravity = Vector::new(0.0, 0.0, GRAVITY);
        physics.integration_parameters.dt = DT;
        for (c, h) in STATIC_BOXES {
            let collider = static_box(c, h);
            physics.colliders.insert(collider);
        }
        let hand_body = RigidBodyBuilder::dynamic()
            .translation(vec3(hand_pos))
            .lock_rotations()
            .additional_mass(HAND_MASS)
            .can_sleep(false)
            .build();
        let hand = physics.bodies.insert(hand_body);
        let groups = InteractionGroups::new(GRIPPER, STATIC | OBJECT, InteractionTestMode::And);
        let gripper = |b: ColliderBuilder| {
            b.density(0.0)
                .friction(2.0)
                .friction_combine_rule(CoefficientCombineRule::Max)
                .collision_groups(groups)
                .build()
        };
        let base = ColliderBuilder::cuboid(
            GRIPPER_BASE_HALF[0],
            GRIPPER_BASE_HALF[1],
            GRIPPER_BASE_HALF[2],
        )
        .translation(Vector::from_array(GRIPPER_BASE_OFFSET));
        let PhysicsWorld {
            colliders, bodies, ..
        } = &mut physics;
        colliders.insert_with_parent(gripper(base), hand, bodies);
        let claw = || ColliderBuilder::cuboid(CLAW_HALF[0], CLAW_HALF[1], CLAW_HALF[2]);
        let right_claw = colliders.insert_with_parent(gripper(claw()), hand, bodies);
        let left_claw = colliders.insert_with_parent(gripper(claw()), hand, bodies);
        let mut world = Self {
            physics,
            hand,
            right_claw,
            left_claw,
            mocap: hand_pos,
            fingers: [0.0; 2],
            finger_vel: [0.0; 2],
            object: None,
            sealed: None,
        };
        world.place_claws();
        world
    }

    /// Adds a fixed body at `pos` with static colliders `(centre, half)` (relative to the body).
    pub fn add_fixed_body(
        &mut self,
        pos: [f32; 3],
        boxes: &[([f32; 3], [f32; 3])],
    ) -> RigidBodyHandle {
        let body = self.physics.bodies.insert(
            RigidBodyBuilder::fixed()
                .translation(Vector::from_array(pos))
                .build(),
        );
        for &(c, h) in boxes {
            let PhysicsWorld {
                colliders, bodies, ..
            } = &mut self.physics;
            colliders.insert_with_parent(static_box(c, h), body, bodies);
        }
        body
    }

    /// Adds a static collider (static collision group, friction combined by max) to `body`.
    pub fn add_static_collider(&mut self, body: RigidBodyHandle, collider: ColliderBuilder) {
        let c = collider
            .friction_combine_rule(CoefficientCombineRule::Max)
            .collision_groups(InteractionGroups::new(
                STATIC,
                GRIPPER | OBJECT,
                InteractionTestMode::And,
            ))
            .build();
        let PhysicsWorld {
            colliders, bodies, ..
        } = &mut self.physics;
        colliders.insert_with_parent(c, body, bodies);
    }

    /// Adds a dynamic object link at `pos` carrying `colliders` (moving-object collision group:
    /// contacts with the gripper only; friction combined by max), with `extra` mass properties
    /// (local frame) added to the colliders' own.
    pub fn add_object_link(
        &mut self,
        pos: Vector,
        colliders: Vec<ColliderBuilder>,
        extra: MassProperties,
    ) -> RigidBodyHandle {
        let body = self.physics.bodies.insert(
            RigidBodyBuilder::dynamic()
                .translation(pos)
                .additional_mass_properties(extra)
                .can_sleep(false)
                .build(),
        );
        // Object links touch only the gripper: their joint keeps them off the static scene, and
        // skipping those pairs (a drawer sits inside its case) halves the narrow phase.
        let groups = InteractionGroups::new(OBJECT, GRIPPER, InteractionTestMode::And);
        for c in colliders {
            let c = c
                .friction_combine_rule(CoefficientCombineRule::Max)
                .collision_groups(groups)
                .build();
            let PhysicsWorld {
                colliders, bodies, ..
            } = &mut self.physics;
            colliders.insert_with_parent(c, body, bodies);
        }
        body
    }

    /// Registers the scene's object joint, locks the link's other degrees of freedom
    /// and adds its end stops.
    pub fn set_object_joint(&mut self, joint: ObjectJoint) {
        joint.lock_axes(&mut self.physics.bodies);
        let PhysicsWorld {
            colliders, bodies, ..
        } = &mut self.physics;
        let probe = ColliderBuilder::ball(PROBE_RADIUS)
            .density(0.0)
            .collision_groups(InteractionGroups::new(
                STOP_PROBE,
                END_STOP,
                InteractionTestMode::And,
            ))
            .build();
        let probe = colliders.insert_with_parent(probe, joint.link, bodies);
        let probe_local = match joint.kind {
            JointKind::Slide => Vector::ZERO,
            JointKind::Hinge => joint.probe_offset(0.0),
        };
        colliders[probe].set_position_wrt_parent(Pose::from_translation(probe_local));
        // Clearance of probe and stop centres, as a joint coordinate.
        let reach = f64::from(PROBE_RADIUS + STOP_HALF)
            / match joint.kind {
                JointKind::Slide => 1.0,
                JointKind::Hinge => f64::from(HINGE_PROBE_RADIUS),
            };
        for q in [
            joint.range[0] - joint.overshoot[0] - reach,
            joint.range[1] + joint.overshoot[1] + reach,
        ] {
            let stop = ColliderBuilder::cuboid(STOP_HALF, STOP_HALF, STOP_HALF)
                .translation(joint.rest_offset + joint.probe_offset(q))
                .collision_groups(InteractionGroups::new(
                    END_STOP,
                    STOP_PROBE,
                    InteractionTestMode::And,
                ))
                .build();
            colliders.insert_with_parent(stop, joint.base, bodies);
        }
        self.object = Some(joint);
    }

    /// Captures the whole rapier state of the built scene (before any step): every
    /// [`restore`](Self::restore) returns to it. An episode is then a function of its reset and
    /// its actions alone: contacts, warm-start impulses, the broad phase's tree and the islands
    /// of an earlier episode would otherwise carry into the next one and change its bits.
    pub fn seal(&mut self) {
        let p = &self.physics;
        self.sealed = Some(Box::new(PhysicsState {
            islands: p.islands.clone(),
            broad_phase: p.broad_phase.clone(),
            narrow_phase: p.narrow_phase.clone(),
            bodies: p.bodies.clone(),
            colliders: p.colliders.clone(),
            impulse_joints: p.impulse_joints.clone(),
            multibody_joints: p.multibody_joints.clone(),
            soft_bodies: p.soft_bodies.clone(),
            ccd_solver: p.ccd_solver.clone(),
        }));
    }

    /// Puts the rapier state back to what [`seal`](Self::seal) captured (nothing without a
    /// seal), with fresh pipelines (their workspaces and memos start empty, as at build time).
    /// The hand, fingers and mocap are left to [`reset_hand`](Self::reset_hand).
    pub fn restore(&mut self) {
        let Some(s) = &self.sealed else { return };
        let p = &mut self.physics;
        p.islands.clone_from(&s.islands);
        p.broad_phase.clone_from(&s.broad_phase);
        p.narrow_phase.clone_from(&s.narrow_phase);
        p.bodies.clone_from(&s.bodies);
        p.colliders.clone_from(&s.colliders);
        p.impulse_joints.clone_from(&s.impulse_joints);
        p.multibody_joints.clone_from(&s.multibody_joints);
        p.soft_bodies.clone_from(&s.soft_bodies);
        p.ccd_solver.clone_from(&s.ccd_solver);
        p.physics_pipeline = PhysicsPipeline::new();
        p.collision_pipeline = CollisionPipeline::new();
    }

    /// Current object joint coordinate (`0` without an object).
    pub fn object_q(&self) -> f64 {
        self.object.map_or(0.0, |j| j.q(&self.physics.bodies))
    }

    /// Puts the hand at rest at `hand_init` minus its static gravity sag `g/k`, the mocap at
    /// `hand_init` and the fingers open, as after Meta-World's `_reset_hand`.
    pub fn reset_hand(&mut self, hand_init: [f64; 3]) {
        self.mocap = hand_init;
        let sag = f64::from(-GRAVITY / HAND_STIFFNESS);
        let pos = [hand_init[0], hand_init[1], hand_init[2] - sag];
        let hand = &mut self.physics.bodies[self.hand];
        hand.set_translation(vec3(pos), true);
        hand.set_linvel(Vector::ZERO, true);
        hand.reset_forces(false);
        self.fingers = [0.0; 2];
        self.finger_vel = [0.0; 2];
        self.place_claws();
    }

    /// One control step: moves the mocap by `clip(a_xyz, −1, 1)·0.01` within `[low, high]`, then
    /// runs [`FRAME_SKIP`] physics steps with the hand spring, the finger servo (`grip` = `a3`,
    /// `+1` closes) and the object joint forces.
    pub fn control_step(&mut self, a: [f64; 4], low: [f64; 3], high: [f64; 3]) {
        for i in 0..3 {
            let d = a[i].clamp(-1.0, 1.0) * ACTION_SCALE;
            self.mocap[i] = (self.mocap[i] + d).clamp(low[i], high[i]);
        }
        let c = a[3].clamp(-1.0, 1.0);
        for _ in 0..FRAME_SKIP {
            self.substep([c, -c]);
        }
    }

    /// Holds the hand back within `radius` of `anchor` (the arm's hand point), as a frictionless
    /// wall would: if the hand is further than `radius`, it is moved onto the sphere of that
    /// radius towards its current position, the velocity component pointing away from `anchor`
    /// is removed, and so is the part of the mocap's lead (mocap minus the held hand's rest
    /// point `hand + g/k`) pointing away: the spring then no longer pulls the hand out, while
    /// the lead along the wall and back inward is kept. The mocap stays within `[low, high]`.
    /// The fingers' colliders ride on the hand. Returns whether the hand was moved; non-finite
    /// input moves nothing.
    pub fn hold_hand(
        &mut self,
        anchor: [f64; 3],
        radius: f64,
        low: [f64; 3],
        high: [f64; 3],
    ) -> bool {
        let hand = self.hand_pos();
        let d = super::sub(hand, anchor);
        let dist = super::norm(d);
        if !(dist.is_finite() && radius.is_finite() && radius >= 0.0) || dist <= radius {
            return false;
        }
        let n = d.map(|v| v / dist);
        let held: [f64; 3] = std::array::from_fn(|i| anchor[i] + n[i] * radius);
        let body = &mut self.physics.bodies[self.hand];
        body.set_translation(vec3(held), true);
        let normal = vec3(n);
        let v = body.linvel();
        let out = v.dot(normal);
        if out > 0.0 {
            body.set_linvel(v - normal * out, true);
        }
        let sag = f64::from(-GRAVITY / HAND_STIFFNESS);
        let rest = [held[0], held[1], held[2] + sag];
        let lead = super::sub(self.mocap, rest);
        let lead_out = (0..3).map(|i| lead[i] * n[i]).sum::<f64>().max(0.0);
        for i in 0..3 {
            self.mocap[i] = (self.mocap[i] - lead_out * n[i]).clamp(low[i], high[i]);
        }
        true
    }

    fn substep(&mut self, finger_targets: [f64; 2]) {
        let dt = f64::from(DT);
        let ranges = [RIGHT_FINGER_RANGE, LEFT_FINGER_RANGE];
        for i in 0..2 {
            // Semi-implicit in the (large) damping: stable for any dt.
            let force = FINGER_KP * (finger_targets[i] - self.fingers[i]);
            let v = (self.finger_vel[i] + dt * force / FINGER_INERTIA)
                / (1.0 + dt * FINGER_DAMPING / FINGER_INERTIA);
            let q = self.fingers[i] + dt * v;
            let [lo, hi] = ranges[i];
            self.fingers[i] = q.clamp(lo, hi);
            self.finger_vel[i] = if q == self.fingers[i] { v } else { 0.0 };
        }
        self.place_claws();
        let hand = &mut self.physics.bodies[self.hand];
        let err = vec3(self.mocap) - hand.translation();
        let accel = err * HAND_STIFFNESS - hand.linvel() * HAND_DAMPING;
        hand.reset_forces(false);
        hand.add_force(accel * HAND_MASS, true);
        if let Some(joint) = self.object {
            joint.apply(&mut self.physics.bodies);
        }
        self.physics.step();
    }

    fn place_claws(&mut self) {
        let [qr, ql] = self.fingers;
        // Claw + pad box: claw centre ±0.05 + q, shifted 1.5 mm towards the pad side.
        let right = Vector::new(0.0, (-0.05 + qr + 0.0015) as f32, 0.0);
        let left = Vector::new(0.0, (0.05 + ql - 0.0015) as f32, 0.0);
        let colliders = &mut self.physics.colliders;
        colliders[self.right_claw].set_position_wrt_parent(Pose::from_translation(right));
        colliders[self.left_claw].set_position_wrt_parent(Pose::from_translation(left));
    }

    /// Hand position (the `hand` body origin, Meta-World's `obs[0:3]`).
    pub fn hand_pos(&self) -> [f64; 3] {
        f64x3(self.physics.bodies[self.hand].translation())
    }

    /// Tool centre point: midpoint of the two fingertip sites, `hand + (0, (q_r + q_l)/2, −0.045)`.
    pub fn tcp_center(&self) -> [f64; 3] {
        let h = self.hand_pos();
        [
            h[0],
            h[1] + 0.5 * (self.fingers[0] + self.fingers[1]),
            h[2] - 0.045,
        ]
    }

    /// Gripper opening `clip(‖rightEE − leftEE‖ / 0.1, 0, 1)`: 1 open, ≈ 0.3 closed.
    pub fn gripper_opening(&self) -> f64 {
        ((0.1 + self.fingers[1] - self.fingers[0]) / 0.1).clamp(0.0, 1.0)
    }

    /// Left pad position (`xpos(leftpad)`): left claw centre offset 3 mm towards the right.
    pub fn left_pad(&self) -> [f64; 3] {
        let h = self.hand_pos();
        [h[0], h[1] + 0.05 + self.fingers[1] - 0.003, h[2]]
    }

    /// World pose of a body.
    pub fn body_pose(&self, body: RigidBodyHandle) -> Pose {
        *self.physics.bodies[body].position()
    }
}

fn static_box(c: [f32; 3], h: [f32; 3]) -> Collider {
    ColliderBuilder::cuboid(h[0], h[1], h[2])
        .translation(Vector::from_array(c))
        .friction_combine_rule(CoefficientCombineRule::Max)
        .collision_groups(InteractionGroups::new(
            STATIC,
            GRIPPER | OBJECT,
            InteractionTestMode::And,
        ))
        .build()
}

/// `[f64; 3]` → rapier vector.
pub fn vec3(v: [f64; 3]) -> Vector {
    Vector::new(v[0] as f32, v[1] as f32, v[2] as f32)
}

/// Rapier vector → `[f64; 3]`.
pub fn f64x3(v: Vector) -> [f64; 3] {
    [f64::from(v.x), f64::from(v.y), f64::from(v.z)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn control_dt_is_the_physics_step_times_the_frame_skip() {
        assert!((f64::from(DT) * FRAME_SKIP as f64 - CONTROL_DT).abs() < 1e-9);
    }
}
