//! The ground-friction check of the locomotion robots (docs/envs.md §6): how fast a robot still
//! slides after coasting with zero control, and the same measured on rapier alone with the
//! smallest reproduction of its defect. `crates/envs/tests/locomotion.rs` asserts what MuJoCo
//! does (the tests are ignored while the defect stands); `cargo xtask bench` records both
//! speeds every run (`friction_coast/*`), so the defect's size stays visible.

use rapier3d::prelude::*;

use super::Robot;
use super::planar::{PlanarRobot, ROOT_DOFS};

/// `rootx` velocity (m/s) of `robot` after coasting `seconds` with zero control from `qpos0`,
/// launched forwards at `initial` m/s. In MuJoCo (μ = 0.4) the cheetah launched at 5 m/s has
/// stopped after 1.3 s.
pub fn coast_speed(robot: Robot, initial: f64, seconds: f64) -> f64 {
    let model = robot.model();
    let mut sim = PlanarRobot::new(model);
    let mut qvel = vec![0.0; model.dofs()];
    qvel[0] = initial;
    sim.reset(&vec![0.0; model.dofs()], &qvel);
    sim.set_controls(&vec![0.0; model.actuators()]);
    for _ in 0..(seconds / model.timestep).round() as usize {
        sim.step_once();
    }
    sim.qvel(&mut qvel);
    qvel[0]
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
