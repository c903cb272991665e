//! A planar MuJoCo robot (`rootx`, `rootz`, `rooty` plus a tree of hinges about ±y) as one rapier
//! multibody on a fixed anchor, with MuJoCo's joint armature, damping, springs, soft limits and
//! `motor` actuators, over a ground half-space (`docs/envs.md` §4, §5.4–§5.8).
//!
//! Units m, kg, s, rad; world z up, gravity `(0, 0, −9.81)`. Generalised coordinates are in
//! MuJoCo's order: `qpos = (rootx, rootz, rooty, joints…)`, `qvel` likewise.

use rapier3d::prelude::*;

use super::ground_friction::{FrictionGeom, GroundFriction, LinkInertia};

/// Gravity along z (m/s²).
pub const GRAVITY: f32 = -9.81;
/// Projected Gauss–Seidel sweeps per physics step over the contacts and joint limits.
pub const PGS_ITERATIONS: usize = 4;
/// Root degrees of freedom: `rootx`, `rootz`, `rooty`.
pub const ROOT_DOFS: usize = 3;

/// Collision group of the robot's capsules: they touch the ground only (MuJoCo's
/// `contype 1, conaffinity 0`: no self-collision).
const ROBOT: Group = Group::GROUP_1;
/// Collision group of the ground plane (`conaffinity 1`).
const GROUND: Group = Group::GROUP_2;

/// One capsule geom in its body's frame: centre, rotation `angle` about y (the capsule axis is
/// `(sin a, 0, cos a)`, MuJoCo's local z turned about y), half-length of the cylindrical part.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Capsule {
    /// Centre in the body frame (m).
    pub centre: [f32; 3],
    /// Rotation of the capsule's axis about y from +z (rad).
    pub angle: f32,
    /// Half-length of the cylinder part (MuJoCo's `size[1]`, m).
    pub half_length: f32,
    /// Radius (m).
    pub radius: f32,
    /// Sliding friction coefficient, combined with the ground's by max as MuJoCo does.
    pub friction: f32,
}

/// One body of the robot: its joint to the parent (a hinge about `axis_sign·y` at the body
/// origin; the torso's is the 3-DoF root), mass properties and geoms.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Link {
    /// Body and joint name, as in the MuJoCo XML.
    pub name: &'static str,
    /// Parent link index (`None` for the torso, the root).
    pub parent: Option<usize>,
    /// Body origin (= joint position) in the parent's frame at `qpos0` (m); for the torso, in
    /// the world.
    pub pos: [f32; 3],
    /// Hinge axis `(0, axis_sign, 0)`.
    pub axis_sign: f32,
    /// Joint range `[lo, hi]` (rad); the torso's is unused.
    pub range: [f32; 2],
    /// Joint spring stiffness towards `q = 0` (N·m/rad).
    pub stiffness: f32,
    /// Joint damping (N·m·s/rad), implicit as in MuJoCo.
    pub damping: f32,
    /// Joint armature (kg·m²), added to the joint's diagonal of the mass matrix.
    pub armature: f32,
    /// Actuator gear: torque = `gear · clip(ctrl, −1, 1)` (N·m); 0 for an unactuated joint.
    pub gear: f32,
    /// Mass (kg).
    pub mass: f32,
    /// Centre of mass in the body frame (m).
    pub com: [f32; 3],
    /// Principal inertia about the centre of mass, `(a, I_yy, b)` (kg·m²). Only `I_yy` acts:
    /// y is a principal axis of every body and all rotation is about y.
    pub inertia: [f32; 3],
    /// The body's capsules.
    pub capsules: &'static [Capsule],
}

/// A planar robot: its links (the torso first, then every child after its parent) and
/// simulation options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Model {
    /// The links; index 0 is the torso.
    pub links: &'static [Link],
    /// Physics time step (s), MuJoCo's `timestep`.
    pub timestep: f64,
    /// Physics steps per control step (`frame_skip`).
    pub frame_skip: usize,
    /// `qpos0[1]`: the `rootz` coordinate at the reference pose (MuJoCo's `ref`).
    pub rootz_ref: f64,
    /// Ground friction coefficient.
    pub ground_friction: f32,
    /// Natural frequency (Hz) of the soft joint limits (critically damped). MuJoCo's limit
    /// with `solreflimit` time constant τ and `solimplimit` impedance d yields to a constant
    /// push `a` (rad/s²) by `(1−d)/d · a·(dτ)²`; rapier's soft constraint of angular
    /// frequency ω by `a/ω²`. Equal give: `ω = 1/(τ·√(d(1−d)))`.
    pub limit_frequency: f32,
}

impl Model {
    /// Degrees of freedom: the root's 3 and one per hinge.
    pub fn dofs(&self) -> usize {
        ROOT_DOFS + self.links.len() - 1
    }

    /// Actuated joints (those with a non-zero gear), in link order.
    pub fn actuators(&self) -> usize {
        self.links.iter().filter(|l| l.gear != 0.0).count()
    }
}

/// Every piece of rapier state that carries from one step to the next, as sealed after build.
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

/// The simulated robot: a rapier world holding one multibody (fixed anchor → torso on the 3-DoF
/// root → hinged limbs) and the ground.
pub struct PlanarRobot {
    model: Model,
    physics: PhysicsWorld,
    /// Rigid body of each link, in model order.
    bodies: Vec<RigidBodyHandle>,
    /// Multibody joint of each link (the torso's is the root joint).
    joints: Vec<MultibodyJointHandle>,
    /// Rapier's generalised index of each MuJoCo DoF.
    index: Vec<usize>,
    /// Scratch generalised vector (length `dofs`).
    scratch: Vec<f32>,
    /// Each link's id in the multibody, in model order.
    link_ids: Vec<usize>,
    /// The capsules' ground friction, solved after every rapier step.
    friction: GroundFriction,
    sealed: Box<PhysicsState>,
}

impl PlanarRobot {
    /// Builds the robot at `qpos0` at rest and seals that state for [`reset`](Self::reset).
    pub fn new(model: Model) -> Self {
        let mut physics = PhysicsWorld::new();
        physics.gravity = Vector::new(0.0, 0.0, GRAVITY);
        physics.integration_parameters.dt = model.timestep as f32;
        // One solver substep per physics step, as MuJoCo takes one Euler step per `timestep`
        // (rapier rebuilds the multibody mass matrix every substep: its default 4 substeps
        // cost 3× the time); more PGS sweeps instead converge the contacts and limits.
        physics.integration_parameters.num_solver_iterations = 1;
        physics.integration_parameters.num_internal_pgs_iterations = PGS_ITERATIONS;
        let ground = physics.bodies.insert(RigidBodyBuilder::fixed().build());
        // rapier solves the normal impulses only; `GroundFriction` the friction.
        let ground_collider = ColliderBuilder::halfspace(nalgebra::Unit::new_unchecked(Vector::Z))
            .friction(0.0)
            .friction_combine_rule(CoefficientCombineRule::Max)
            .collision_groups(InteractionGroups::new(
                GROUND,
                ROBOT,
                InteractionTestMode::And,
            ))
            .build();
        let PhysicsWorld {
            colliders, bodies, ..
        } = &mut physics;
        let ground_handle = colliders.insert_with_parent(ground_collider, ground, bodies);
        let mut geoms = Vec::new();
        let anchor = physics.bodies.insert(RigidBodyBuilder::fixed().build());
        let mut world_pos: Vec<Vector> = Vec::with_capacity(model.links.len());
        let mut handles = Vec::with_capacity(model.links.len());
        let mut joints = Vec::with_capacity(model.links.len());
        for link in model.links {
            let (parent_body, parent_pos) = match link.parent {
                Some(p) => (handles[p], world_pos[p]),
                None => (anchor, Vector::ZERO),
            };
            let pos = parent_pos + Vector::from_array(link.pos);
            world_pos.push(pos);
            let body = insert_link_body(&mut physics, link, pos);
            let mu = |c: &Capsule| f64::from(c.friction.max(model.ground_friction));
            let link_index = handles.len();
            geoms.extend(
                physics.bodies[body]
                    .colliders()
                    .iter()
                    .zip(link.capsules)
                    .map(|(&collider, c)| FrictionGeom {
                        collider,
                        link: link_index,
                        mu: mu(c),
                    }),
            );
            let joint = match link.parent {
                None => root_joint(Vector::from_array(link.pos)),
                Some(_) => hinge_joint(link, model.limit_frequency),
            };
            let handle = physics
                .multibody_joints
                .insert(parent_body, body, joint, true)
                .expect("each link joins the tree once");
            handles.push(body);
            joints.push(handle);
        }
        let inertias = model
            .links
            .iter()
            .map(|l| LinkInertia {
                mass: f64::from(l.mass),
                com: l.com,
                inertia: l.inertia.map(f64::from),
            })
            .collect();
        let mut robot = Self {
            model,
            scratch: vec![0.0; model.dofs()],
            index: Vec::new(),
            link_ids: Vec::new(),
            friction: GroundFriction::new(geoms, ground_handle, inertias),
            bodies: handles,
            joints,
            sealed: Box::new(snapshot(&physics)),
            physics,
        };
        robot.settle_root_and_set_joint_dynamics();
        robot.sealed = Box::new(snapshot(&robot.physics));
        robot
    }

    /// The model simulated.
    pub fn model(&self) -> &Model {
        &self.model
    }

    /// Collapses the fixed anchor's free root to 0 DoFs (rapier does it on the first step), then
    /// writes MuJoCo's per-DoF armature, damping and springs (the root's are zero).
    fn settle_root_and_set_joint_dynamics(&mut self) {
        let PhysicsWorld {
            bodies,
            multibody_joints,
            ..
        } = &mut self.physics;
        let (mb, _) = multibody_joints
            .get_mut(self.joints[0])
            .expect("the root joint exists");
        mb.forward_kinematics(bodies, true);
        mb.update_rigid_bodies(bodies, true);
        assert_eq!(mb.ndofs(), self.model.dofs(), "planar robot DoFs");
        mb.damping_mut().fill(0.0);
        mb.armature_mut().fill(0.0);
        self.index.clear();
        self.link_ids.clear();
        for (i, link) in self.model.links.iter().enumerate() {
            let (mb, id) = multibody_joints
                .get_mut(self.joints[i])
                .expect("every link joint exists");
            self.link_ids.push(id);
            let dof = mb.link(id).expect("link id is valid").assembly_id();
            if link.parent.is_none() {
                self.index.extend(dof..dof + ROOT_DOFS);
            }
            if link.parent.is_some() {
                self.index.push(dof);
                mb.damping_mut()[dof] = link.damping;
                mb.armature_mut()[dof] = link.armature;
                let l = mb.link_mut(id).expect("link id is valid");
                l.joint.set_spring(HINGE_AXIS, link.stiffness, 0.0);
            }
        }
    }

    /// Puts the robot back to the sealed `qpos0` state, then at `qpos0 + dq` with velocity
    /// `qvel` (MuJoCo's order, length [`Model::dofs`]).
    pub fn reset(&mut self, dq: &[f64], qvel: &[f64]) {
        restore(&mut self.physics, &self.sealed);
        self.friction.reset();
        let PhysicsWorld {
            bodies,
            multibody_joints,
            ..
        } = &mut self.physics;
        let (mb, _) = multibody_joints
            .get_mut(self.joints[0])
            .expect("the root joint exists");
        // Root DoFs in rapier's order (x, z, θy) are MuJoCo's (rootx, rootz, rooty).
        for (j, &r) in self.index.iter().enumerate() {
            self.scratch[r] = dq[j] as f32;
        }
        mb.apply_displacements(&self.scratch);
        let mut v = mb.generalized_velocity_mut();
        for (j, &r) in self.index.iter().enumerate() {
            v[r] = qvel[j] as f32;
        }
        mb.forward_kinematics(bodies, false);
        mb.update_rigid_bodies(bodies, true);
    }

    /// Sets the actuator torques `gear · clip(ctrl, −1, 1)` (N·m) held for the coming steps:
    /// `+τ` about the joint axis on the child, `−τ` on the parent, which is exactly the
    /// generalised force `τ` on the hinge. `ctrl` has one entry per actuated joint.
    pub fn set_controls(&mut self, ctrl: &[f64]) {
        for &b in &self.bodies {
            self.physics.bodies[b].reset_torques(true);
        }
        let mut k = 0;
        for (i, link) in self.model.links.iter().enumerate() {
            let Some(parent) = link.parent else { continue };
            if link.gear == 0.0 {
                continue;
            }
            let tau = link.gear * ctrl[k].clamp(-1.0, 1.0) as f32;
            k += 1;
            let torque = Vector::new(0.0, link.axis_sign * tau, 0.0);
            self.physics.bodies[self.bodies[i]].add_torque(torque, true);
            self.physics.bodies[self.bodies[parent]].add_torque(-torque, true);
        }
    }

    /// Runs [`Model::frame_skip`] physics steps.
    pub fn step_frames(&mut self) {
        for _ in 0..self.model.frame_skip {
            self.step_once();
        }
    }

    /// Runs one physics step: the ground friction of the current contacts, then rapier's step
    /// (dynamics, joint limits, the contacts' normal impulses).
    pub fn step_once(&mut self) {
        self.apply_ground_friction();
        self.physics.step();
        let (mb, _) = self
            .physics
            .multibody_joints
            .get(self.joints[0])
            .expect("the root joint exists");
        self.friction.record_step(mb);
    }

    /// `(Σ λₜ, Σ μ λₙ)` of the last physics step's ground friction (N·s): the x impulse it gave
    /// the robot and the largest Coulomb's law allowed.
    pub fn last_friction_impulse(&self) -> (f64, f64) {
        self.friction.last_impulse()
    }

    /// The friction impulses of the current contacts (the first half of [`Self::step_once`]).
    fn apply_ground_friction(&mut self) {
        let PhysicsWorld {
            narrow_phase,
            colliders,
            multibody_joints,
            ..
        } = &mut self.physics;
        let (mb, _) = multibody_joints
            .get_mut(self.joints[0])
            .expect("the root joint exists");
        self.friction
            .apply(narrow_phase, colliders, mb, &self.link_ids);
    }

    /// Generalised positions `qpos` in MuJoCo's order and conventions (`rootz` includes its
    /// `ref`; hinge angles about the MuJoCo axis), into `out` (length [`Model::dofs`]).
    pub fn qpos(&self, out: &mut [f64]) {
        let mbs = &self.physics.multibody_joints;
        for (i, &j) in self.joints.iter().enumerate() {
            let (mb, id) = mbs.get(j).expect("every link joint exists");
            let c = mb.link(id).expect("link id is valid").joint().coords();
            if i == 0 {
                out[0] = f64::from(c[0]);
                out[1] = f64::from(c[2]) + self.model.rootz_ref;
                out[2] = f64::from(c[4]);
            } else {
                out[ROOT_DOFS + i - 1] = f64::from(c[HINGE_AXIS]);
            }
        }
    }

    /// Generalised velocities `qvel` in MuJoCo's order, into `out` (length [`Model::dofs`]).
    pub fn qvel(&self, out: &mut [f64]) {
        let (mb, _) = self
            .physics
            .multibody_joints
            .get(self.joints[0])
            .expect("the root joint exists");
        let v = mb.generalized_velocity();
        for (o, &r) in out.iter_mut().zip(&self.index) {
            *o = f64::from(v[r]);
        }
    }

    /// World pose of link `i`'s body frame.
    pub fn link_pose(&self, i: usize) -> Pose {
        *self.physics.bodies[self.bodies[i]].position()
    }

    /// World centre of mass of link `i` (m).
    pub fn link_com(&self, i: usize) -> [f64; 3] {
        let c = self.link_pose(i) * Vector::from_array(self.model.links[i].com);
        [f64::from(c.x), f64::from(c.y), f64::from(c.z)]
    }

    /// Velocity of link `i` at its centre of mass and its angular velocity, `J_i · qvel` with
    /// the multibody's body Jacobian of the current state (m/s, rad/s).
    pub fn link_velocity(&self, i: usize) -> ([f64; 3], [f64; 3]) {
        let (mb, id) = self
            .physics
            .multibody_joints
            .get(self.joints[i])
            .expect("every link joint exists");
        let v = mb.body_jacobian(id) * mb.generalized_velocity();
        let f = |k: usize| f64::from(v[k]);
        ([f(0), f(1), f(2)], [f(3), f(4), f(5)])
    }

    /// Kinetic energy of the links `½ Σ (m v² + I_yy ω_y²)` (J), without the armature's.
    pub fn kinetic_energy(&self) -> f64 {
        let mut e = 0.0;
        for (i, link) in self.model.links.iter().enumerate() {
            let (v, w) = self.link_velocity(i);
            let m = f64::from(link.mass);
            e += 0.5 * m * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
                + 0.5 * f64::from(link.inertia[1]) * w[1] * w[1];
        }
        e
    }

    /// Mechanical energy of the links: [`kinetic_energy`](Self::kinetic_energy) plus the
    /// potential `Σ m g z_com` (J), without the joint springs.
    pub fn link_energy(&self) -> f64 {
        let potential: f64 = (0..self.model.links.len())
            .map(|i| {
                f64::from(self.model.links[i].mass) * f64::from(-GRAVITY) * self.link_com(i)[2]
            })
            .sum();
        self.kinetic_energy() + potential
    }

    /// Total linear momentum of the links `Σ m v` (kg·m/s).
    pub fn momentum(&self) -> [f64; 3] {
        let mut p = [0.0; 3];
        for (i, link) in self.model.links.iter().enumerate() {
            let (v, _) = self.link_velocity(i);
            for k in 0..3 {
                p[k] += f64::from(link.mass) * v[k];
            }
        }
        p
    }

    /// Centre of mass of the whole robot (m).
    pub fn com(&self) -> [f64; 3] {
        let (mut c, mut m) = ([0.0; 3], 0.0);
        for (i, link) in self.model.links.iter().enumerate() {
            let li = self.link_com(i);
            let mi = f64::from(link.mass);
            m += mi;
            for k in 0..3 {
                c[k] += mi * li[k];
            }
        }
        c.map(|x| x / m)
    }

    /// Lowest point of any capsule (m): the minimum over geoms of centre z minus the axis'
    /// vertical half-extent minus the radius.
    pub fn lowest_point(&self) -> f64 {
        let mut low = f64::INFINITY;
        for (i, link) in self.model.links.iter().enumerate() {
            let pose = self.link_pose(i);
            for c in link.capsules {
                let centre = pose * Vector::from_array(c.centre);
                let axis = pose.rotation * capsule_axis(c.angle);
                let z = centre.z - axis.z.abs() * c.half_length - c.radius;
                low = low.min(f64::from(z));
            }
        }
        low
    }
}

/// Index of a revolute joint's free coordinate in rapier's spatial layout (angular x of the
/// joint frame, which the revolute builder aligns with the hinge axis).
const HINGE_AXIS: usize = 3;

/// The axis of a capsule rotated by `angle` about y: `(sin a, 0, cos a)`.
pub fn capsule_axis(angle: f32) -> Vector {
    Vector::new(angle.sin(), 0.0, angle.cos())
}

/// The root joint: free translations along x and z and rotation about y at the torso origin
/// `pivot` (world, at `qpos0`), so its coordinates are MuJoCo's `rootx`, `rootz − ref`, `rooty`.
fn root_joint(pivot: Vector) -> GenericJoint {
    GenericJointBuilder::new(JointAxesMask::LIN_Y | JointAxesMask::ANG_X | JointAxesMask::ANG_Z)
        .local_anchor1(pivot)
        .local_anchor2(Vector::ZERO)
        .build()
}

/// A hinge about `(0, axis_sign, 0)` at the child's origin, limited to the link's range with a
/// soft limit of the model's frequency (critically damped).
fn hinge_joint(link: &Link, limit_frequency: f32) -> GenericJoint {
    let axis = Vector::new(0.0, link.axis_sign, 0.0);
    let mut joint = RevoluteJointBuilder::new(axis)
        .local_anchor1(Vector::from_array(link.pos))
        .local_anchor2(Vector::ZERO)
        .limits(link.range)
        .build()
        .data;
    joint.softness = SpringCoefficients::new(limit_frequency, 1.0);
    joint
}

/// Inserts a link's dynamic body at world position `pos` with its mass properties and capsules.
fn insert_link_body(physics: &mut PhysicsWorld, link: &Link, pos: Vector) -> RigidBodyHandle {
    let mprops = MassProperties::new(
        Vector::from_array(link.com),
        link.mass,
        Vector::from_array(link.inertia),
    );
    let body = physics.bodies.insert(
        RigidBodyBuilder::dynamic()
            .translation(pos)
            .additional_mass_properties(mprops)
            .can_sleep(false)
            .build(),
    );
    for c in link.capsules {
        let collider = ColliderBuilder::capsule_z(c.half_length, c.radius)
            .position(Pose::from_parts(
                Vector::from_array(c.centre),
                Rotation::from_axis_angle(Vector::Y, c.angle),
            ))
            .density(0.0)
            .friction(0.0)
            .friction_combine_rule(CoefficientCombineRule::Max)
            .collision_groups(InteractionGroups::new(
                ROBOT,
                GROUND,
                InteractionTestMode::And,
            ))
            .build();
        let PhysicsWorld {
            colliders, bodies, ..
        } = physics;
        colliders.insert_with_parent(collider, body, bodies);
    }
    body
}

fn snapshot(p: &PhysicsWorld) -> PhysicsState {
    PhysicsState {
        islands: p.islands.clone(),
        broad_phase: p.broad_phase.clone(),
        narrow_phase: p.narrow_phase.clone(),
        bodies: p.bodies.clone(),
        colliders: p.colliders.clone(),
        impulse_joints: p.impulse_joints.clone(),
        multibody_joints: p.multibody_joints.clone(),
        soft_bodies: p.soft_bodies.clone(),
        ccd_solver: p.ccd_solver.clone(),
    }
}

/// Restores the sealed state with fresh pipelines, so an episode depends on its reset alone.
fn restore(p: &mut PhysicsWorld, s: &PhysicsState) {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::locomotion::Robot;

    /// The friction impulses are external and bounded: applied alone (no rapier step), they
    /// change the x momentum by exactly their sum, never by more than `Σ μ λₙ`, and never add
    /// kinetic energy.
    #[test]
    fn friction_changes_the_momentum_by_its_impulses_alone() {
        let model = Robot::HalfCheetah.model();
        let mut sim = PlanarRobot::new(model);
        let mut qvel = vec![0.0; model.dofs()];
        qvel[0] = 5.0;
        sim.reset(&vec![0.0; model.dofs()], &qvel);
        sim.set_controls(&vec![0.0; model.actuators()]);
        let mut checked = 0;
        for _ in 0..100 {
            let (p0, e0) = (sim.momentum(), sim.kinetic_energy());
            sim.apply_ground_friction();
            let (p1, e1) = (sim.momentum(), sim.kinetic_energy());
            let (sum, bound) = sim.last_friction_impulse();
            if bound > 0.0 {
                checked += 1;
                assert!(
                    (p1[0] - p0[0] - sum).abs() < 1e-4 * (1.0 + sum.abs()),
                    "{p0:?} {p1:?} {sum}"
                );
                assert!(sum.abs() <= bound * (1.0 + 1e-9), "{sum} beyond {bound}");
                assert!(e1 <= e0 + 1e-6, "kinetic energy {e0} → {e1}");
            }
            sim.physics.step();
            let (mb, _) = sim.physics.multibody_joints.get(sim.joints[0]).unwrap();
            sim.friction.record_step(mb);
        }
        assert!(
            checked > 50,
            "the cheetah touched the ground in {checked} of 100 steps"
        );
    }
}
