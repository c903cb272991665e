//! The ground-friction check of the locomotion robots (docs/envs.md §6): how a robot launched
//! with zero control coasts to a stop, and the same measured on rapier alone with the smallest
//! reproduction of rapier's defect (hinged multibody links feel almost no friction), which
//! `ground_friction` works around. `crates/envs/tests/locomotion.rs` asserts what
//! MuJoCo does; `cargo xtask bench` records both speeds every run (`friction_coast/*`).

use rapier3d::prelude::*;

use super::Robot;
use super::planar::{PlanarRobot, ROOT_DOFS};

/// How a robot coasted: see [`coast`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Coast {
    /// `rootx` velocity at the end (m/s).
    pub speed: f64,
    /// `rootx` distance travelled (m).
    pub distance: f64,
    /// The first time the `rootx` velocity fell below 1 % of the launch speed (s), if it did.
    pub stopped_after: Option<f64>,
}

/// `robot` launched forwards at `initial` m/s from `qpos0` and left to coast `seconds` with zero
/// control. In MuJoCo (μ = 0.4) the cheetah launched at 5 m/s stops within 1.3 s, 3.25 m on;
/// Coulomb friction alone allows no shorter distance than `v² / (2 μ g)` = 3.19 m.
pub fn coast(robot: Robot, initial: f64, seconds: f64) -> Coast {
    let model = robot.model();
    let mut sim = PlanarRobot::new(model);
    let mut qvel = vec![0.0; model.dofs()];
    qvel[0] = initial;
    sim.reset(&vec![0.0; model.dofs()], &qvel);
    sim.set_controls(&vec![0.0; model.actuators()]);
    let mut qpos = vec![0.0; model.dofs()];
    let mut stopped_after = None;
    let steps = (seconds / model.timestep).round() as usize;
    for k in 1..=steps {
        sim.step_once();
        sim.qvel(&mut qvel);
        if stopped_after.is_none() && qvel[0].abs() < 0.01 * initial.abs() {
            stopped_after = Some(k as f64 * model.timestep);
        }
    }
    sim.qpos(&mut qpos);
    Coast {
        speed: qvel[0],
        distance: qpos[0],
        stopped_after,
    }
}

/// Velocity (m/s) after `seconds` of a bar (a 1 m capsule) standing on two legs hinged to it with
/// tight limits (±0.01 rad), launched at `initial` m/s over a half-space, everything μ = 0.4, in
/// rapier alone (one multibody: the bar on a planar root, the legs on hinges). With the legs
/// welded it stops after `initial / (μ g)` s, as it should; with the hinges it slides on.
pub fn hinged_legs_coast_speed(initial: f32, seconds: f32) -> f32 {
    let mut w = PhysicsWorld::new();
    w.gravity = Vector::new(0.0, 0.0, -9.81);
    w.integration_parameters.dt = 0.01;
    let insert = |w: &mut PhysicsWorld, body: RigidBodyHandle, c: Collider| {
        let PhysicsWorld {
            colliders, bodies, ..
        } = w;
        colliders.insert_with_parent(c, body, bodies);
    };
    let ground = w.bodies.insert(RigidBodyBuilder::fixed().build());
    let plane = ColliderBuilder::halfspace(nalgebra::Unit::new_unchecked(Vector::Z)).friction(0.4);
    insert(&mut w, ground, plane.build());
    let bar = RigidBodyBuilder::dynamic().translation(Vector::new(0.0, 0.0, 0.4));
    let bar = w.bodies.insert(bar.build());
    insert(
        &mut w,
        bar,
        ColliderBuilder::capsule_x(0.5, 0.05).friction(0.4).build(),
    );
    let anchor = w.bodies.insert(RigidBodyBuilder::fixed().build());
    let axes = JointAxesMask::LIN_Y | JointAxesMask::ANG_X | JointAxesMask::ANG_Z;
    let root = GenericJointBuilder::new(axes).local_anchor1(Vector::new(0.0, 0.0, 0.4));
    let handle = w
        .multibody_joints
        .insert(anchor, bar, root.build(), true)
        .expect("the bar joins the anchor once");
    for x in [0.4, -0.4] {
        let leg = RigidBodyBuilder::dynamic().translation(Vector::new(x, 0.0, 0.225));
        let leg = w.bodies.insert(leg.build());
        insert(
            &mut w,
            leg,
            ColliderBuilder::capsule_z(0.125, 0.05)
                .friction(0.4)
                .build(),
        );
        let hinge = RevoluteJointBuilder::new(Vector::Y)
            .local_anchor1(Vector::new(x, 0.0, 0.0))
            .local_anchor2(Vector::new(0.0, 0.0, 0.175))
            .limits([-0.01, 0.01]);
        w.multibody_joints
            .insert(bar, leg, hinge, true)
            .expect("each leg joins the bar once");
    }
    // The first step collapses the anchored root to its 3 planar DoFs.
    w.step();
    {
        let PhysicsWorld {
            bodies,
            multibody_joints,
            ..
        } = &mut w;
        let (mb, _) = multibody_joints
            .get_mut(handle)
            .expect("the bar's multibody exists");
        debug_assert_eq!(mb.ndofs(), ROOT_DOFS + 2);
        mb.generalized_velocity_mut()[0] = initial;
        mb.update_rigid_bodies(bodies, true);
    }
    for _ in 0..(seconds / 0.01).round() as usize {
        w.step();
    }
    w.bodies[bar].linvel().x
}
