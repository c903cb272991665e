//! The Sawyer arm (`docs/envs.md` §3): the embedded URDF and its typed errors, forward kinematics
//! against MuJoCo's numbers, the Jacobian against finite differences, the IK across every
//! task's mocap bounds, joint limits and determinism inside the Meta-World env, and the link
//! visuals.

use envs::metaworld::arm::{
    Arm, ArmError, ArmModel, DOF, HAND_HOLD_RADIUS, HAND_LINK, IkConfig, IkSolver, JointVector,
    REST_POSTURE, SAWYER_URDF, hand_orientation, hand_target,
};
use envs::metaworld::world::{GRAVITY, HAND_STIFFNESS};
use envs::{Env, Info, MetaWorld, Task, VisualRole};
use nalgebra::{Isometry3, UnitQuaternion, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// IK position tolerance (m) wherever the hand can go.
const IK_POSITION_TOL: f64 = 1e-3;
/// The lowest the hand gets: the fingertips (4.5 cm below the hand) stop on the table top.
const HAND_Z_MIN: f64 = 0.05;
/// Horizontal distance from the base axis within which a full solve (weighted for fingers-down)
/// reaches every grid point (measured: the first miss is at 0.729 m). The mocap boxes reach
/// 1.12 m; beyond this radius the env's arm follows by position-only tracking, and holds the
/// hand back where even that fails ([`the_arm_holds_the_hand_back_at_the_edge_of_its_reach`]).
const WORKSPACE_RADIUS: f64 = 0.72;

fn sawyer() -> ArmModel {
    ArmModel::from_urdf(SAWYER_URDF, HAND_LINK).expect("the embedded URDF is valid")
}

fn dist(a: [f64; 3], b: Vector3<f64>) -> f64 {
    (Vector3::from(a) - b).norm()
}

#[test]
fn urdf_parses_with_the_section_3_joints_and_limits() {
    let model = sawyer();
    // (name, lower, upper): MJCF ranges of §3 (right_j1: MJCF −3.8..−0.5).
    let expected = [
        ("right_j0", -3.0503, 3.0503),
        ("right_j1", -3.8, -0.5),
        ("right_j2", -3.0426, 3.0426),
        ("right_j3", -3.0439, 3.0439),
        ("right_j4", -2.9761, 2.9761),
        ("right_j5", -2.9761, 2.9761),
        ("right_j6", -4.7124, 4.7124),
    ];
    assert_eq!(model.joints().len(), DOF);
    for (joint, (name, lo, hi)) in model.joints().iter().zip(expected) {
        assert_eq!(joint.name, name);
        assert_eq!((joint.lower, joint.upper), (lo, hi), "{name}");
    }
    assert_eq!(model.links()[0].name, "base");
    assert_eq!(model.links()[model.hand_index()].name, "hand");
    // Every link's parent comes before it, and every revolute joint's axis is local z.
    for (i, link) in model.links().iter().enumerate() {
        assert!(link.parent.is_none_or(|p| p < i), "{}", link.name);
        if let Some((_, axis)) = link.joint {
            assert_eq!(axis.into_inner(), Vector3::z(), "{}", link.name);
        }
    }
}

#[test]
fn forward_kinematics_matches_mujoco_at_known_angles() {
    let model = sawyer();
    // qpos0: MuJoCo puts `hand` at (1.1355, 0.1603, 0.317), quat (0.6428, −0.7660, 0, 0) (§3;
    // printed to 4 digits).
    let pose = model.hand_pose(&JointVector::zeros());
    assert!(
        dist([1.1355, 0.1603, 0.317], pose.translation.vector) < 1e-4,
        "{pose:?}"
    );
    let mj = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(0.6428, -0.7660, 0.0, 0.0));
    assert!(pose.rotation.angle_to(&mj) < 1e-3, "{:?}", pose.rotation);

    // Meta-World's reset from hand_init (0, 0.6, 0.2): q ≈ (1.883, …) puts the hand at
    // (0.0062, 0.6003, 0.1943) fingers down (§1.5). The angles are printed to 1 mrad, and an arm
    // of ~1 m turns that into ~1 mm per joint, hence the 3 mm / 0.01 rad tolerance.
    let pose = model.hand_pose(&JointVector::from(REST_POSTURE));
    assert!(
        dist([0.0062, 0.6003, 0.1943], pose.translation.vector) < 3e-3,
        "{pose:?}"
    );
    // MuJoCo's weld is soft: the reset hand is ~2° off the commanded orientation.
    assert!(pose.rotation.angle_to(&hand_orientation()) < 0.05);
    let q = [2.164, -0.563, -1.226, 2.174, 1.237, 1.003, 1.918];
    let pose = model.hand_pose(&JointVector::from(q));
    assert!(
        dist([0.0059, 0.3997, 0.1950], pose.translation.vector) < 3e-3,
        "{pose:?}"
    );

    // Hand computation: right_j0 turns about world z through the origin, so turning it by θ
    // turns the whole hand pose by Rz(θ).
    for theta in [-2.0, -0.4, 0.7, 3.0] {
        let mut q = JointVector::from([0.0, -1.18, 0.0, 2.18, 0.0, 0.57, 3.3161]);
        let base = model.hand_pose(&q);
        q[0] = theta;
        let turned = model.hand_pose(&q);
        let rz = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta);
        let want = Isometry3::from_parts(nalgebra::Translation3::identity(), rz) * base;
        assert!((turned.translation.vector - want.translation.vector).norm() < 1e-12);
        assert!(turned.rotation.angle_to(&want.rotation) < 1e-12);
    }

    // Hand computation at q = 0 of the first joints: the shoulder (right_l1) sits at
    // (0.081, 0.05, 0.08 + 0.237) with its z axis (the shoulder's pitch axis) along world y:
    // rpy (−π/2, π/2, 0) is Ry(π/2)·Rx(−π/2), and Rx(−π/2) turns z into y, which Ry keeps.
    let mut poses = Vec::new();
    model.forward(&JointVector::zeros(), &mut poses);
    let l1 = model
        .links()
        .iter()
        .position(|l| l.name == "right_l1")
        .unwrap();
    assert!(dist([0.081, 0.05, 0.317], poses[l1].translation.vector) < 1e-12);
    assert!((poses[l1].rotation * Vector3::z() - Vector3::y()).norm() < 1e-12);
}

#[test]
fn jacobian_matches_finite_differences_of_forward_kinematics() {
    let model = sawyer();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (lo, hi) = (model.lower(), model.upper());
    let mut poses = Vec::new();
    let h = 1e-6;
    for _ in 0..20 {
        let q = JointVector::from_fn(|i, _| rng.random_range(lo[i]..hi[i]));
        model.forward(&q, &mut poses);
        let jac = model.jacobian(&poses);
        for j in 0..DOF {
            let mut qp = q;
            let mut qm = q;
            qp[j] += h;
            qm[j] -= h;
            let (p, m) = (model.hand_pose(&qp), model.hand_pose(&qm));
            let lin = (p.translation.vector - m.translation.vector) / (2.0 * h);
            let ang = (p.rotation * m.rotation.inverse()).scaled_axis() / (2.0 * h);
            for r in 0..3 {
                assert!((jac[(r, j)] - lin[r]).abs() < 1e-6, "linear {r},{j}");
                assert!((jac[(r + 3, j)] - ang[r]).abs() < 1e-6, "angular {r},{j}");
            }
        }
    }
}

/// A grid of `n³` points spanning a task's mocap box above [`HAND_Z_MIN`], corners included,
/// less the points outside [`WORKSPACE_RADIUS`].
fn grid(task: Task, n: usize) -> Vec<[f64; 3]> {
    let (mut lo, hi) = task.hand_bounds();
    lo[2] = lo[2].max(HAND_Z_MIN);
    let at = |i: usize, k: usize| lo[i] + (hi[i] - lo[i]) * k as f64 / (n - 1) as f64;
    let mut out = Vec::new();
    for a in 0..n {
        for b in 0..n {
            for c in 0..n {
                let p = [at(0, a), at(1, b), at(2, c)];
                if p[0].hypot(p[1]) <= WORKSPACE_RADIUS {
                    out.push(p);
                }
            }
        }
    }
    out
}

/// A full solve (as at reset) reaches every point of an 8 × 8 × 8 grid over each task's mocap
/// bounds inside the workspace, within the joint limits; at the tasks' reset positions with the
/// fingers exactly down.
#[test]
fn ik_reaches_the_hand_pose_across_every_tasks_mocap_bounds() {
    let mut arm = Arm::sawyer().unwrap();
    let (lo, hi) = (arm.model().lower(), arm.model().upper());
    for task in Task::ALL {
        let r = arm.place(task.hand_init()).unwrap();
        assert!(
            r.position_error < 1e-4 && r.orientation_error < 1e-3,
            "{r:?}"
        );
        let points = grid(task, 8);
        assert!(points.len() >= 200, "{task:?}: {}", points.len());
        for p in points {
            let r = arm.place(p).unwrap();
            assert!(r.position_error < IK_POSITION_TOL, "{task:?} {p:?}: {r:?}");
            assert!(dist(p, arm.hand_pose().translation.vector) < IK_POSITION_TOL);
            let q = JointVector::from(arm.joint_positions());
            assert!(
                q.iter()
                    .zip(lo.iter().zip(hi.iter()))
                    .all(|(v, (l, h))| l <= v && v <= h)
            );
        }
    }
}

/// Tracking (two iterations per call, warm-started) along random walks of ≤ 1 cm per axis per
/// step through each task's mocap box (inside the workspace) stays within the tolerance at
/// every step.
#[test]
fn ik_tracks_moving_hands_within_tolerance() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    for task in Task::ALL {
        let (lo, hi) = task.hand_bounds();
        let mut arm = Arm::sawyer().unwrap();
        let mut p = task.hand_init();
        arm.place(p).unwrap();
        let mut worst = 0.0_f64;
        for step in 0..3_000 {
            // Every 100 steps a new random heading at full speed, so the walk reaches the walls.
            let dir: [f64; 3] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
            for i in 0..3 {
                let d = if step % 100 < 50 { dir[i] } else { -dir[i] };
                let low = if i == 2 { lo[2].max(HAND_Z_MIN) } else { lo[i] };
                p[i] = (p[i] + 0.01 * d).clamp(low, hi[i]);
            }
            let radius = p[0].hypot(p[1]);
            if radius > WORKSPACE_RADIUS {
                p[0] *= WORKSPACE_RADIUS / radius;
                p[1] *= WORKSPACE_RADIUS / radius;
            }
            let r = arm.follow(p).unwrap();
            worst = worst.max(r.position_error);
        }
        assert!(worst < IK_POSITION_TOL, "{task:?}: worst {worst}");
        assert_eq!(arm.failures(), 0);
    }
}

/// Random actions (a fifth saturated) over ten 500-step episodes per task: the arm's angles
/// never leave their limits, its hand frame stays on the physical hand (1 mm), no IK call fails.
#[test]
fn joint_limits_hold_over_long_random_action_episodes() {
    let model = sawyer();
    let (lo, hi) = (model.lower(), model.upper());
    for task in Task::ALL {
        let mut env = MetaWorld::new(task, 0);
        let mut obs = [0.0_f32; 39];
        let mut info = Info::new();
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        let space = env.action_space().clone();
        let mut action = [0.0_f32; 4];
        env.reset(Some(4), &mut obs, &mut info).unwrap();
        let mut worst = 0.0_f64;
        for step in 0..5_000 {
            space.sample(&mut rng, &mut action).unwrap();
            if step % 5 == 0 {
                action = action.map(|a| a.signum());
            }
            env.step(&action, &mut obs, &mut info).unwrap();
            if step % 500 == 499 {
                env.reset(None, &mut obs, &mut info).unwrap();
            }
            let q = env.arm_joint_positions();
            for i in 0..DOF {
                assert!(
                    lo[i] <= q[i] && q[i] <= hi[i],
                    "{task:?} step {step} joint {i}"
                );
            }
            let hand = [f64::from(obs[0]), f64::from(obs[1]), f64::from(obs[2])];
            worst = worst.max(dist(hand, env.arm().hand_pose().translation.vector));
        }
        // obs is f32: 1e-7 relative rounding on top of the IK tolerance.
        assert!(worst < IK_POSITION_TOL, "{task:?}: worst {worst}");
        assert_eq!(env.arm().failures(), 0, "{task:?}");
    }
}

#[test]
fn reset_puts_the_arm_on_the_reset_hand_consistently() {
    for task in Task::ALL {
        let mut env = MetaWorld::new(task, 3);
        let mut obs = [0.0_f32; 39];
        let mut info = Info::new();
        env.reset(Some(1), &mut obs, &mut info).unwrap();
        let first = env.arm_joint_positions();
        let h = task.hand_init();
        let sag = f64::from(-GRAVITY / HAND_STIFFNESS);
        let hand = env.arm().hand_pose();
        assert!(dist([h[0], h[1], h[2] - sag], hand.translation.vector) < 1e-4);
        assert!(hand.rotation.angle_to(&hand_orientation()) < 1e-3);
        for _ in 0..50 {
            env.step(&[1.0, -1.0, 0.5, 1.0], &mut obs, &mut info)
                .unwrap();
        }
        assert_ne!(env.arm_joint_positions(), first);
        // The reset pose does not depend on the previous episode.
        env.reset(Some(2), &mut obs, &mut info).unwrap();
        assert_eq!(env.arm_joint_positions(), first, "{task:?}");
    }
}

#[test]
fn arm_motion_is_deterministic() {
    let run = |seed: u64| {
        let mut env = MetaWorld::new(Task::FaucetOpen, 0);
        let mut obs = [0.0_f32; 39];
        let mut info = Info::new();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut action = [0.0_f32; 4];
        let space = env.action_space().clone();
        env.reset(Some(seed), &mut obs, &mut info).unwrap();
        let mut bits = Vec::new();
        for _ in 0..300 {
            space.sample(&mut rng, &mut action).unwrap();
            env.step(&action, &mut obs, &mut info).unwrap();
            bits.extend(env.arm_joint_positions().map(f64::to_bits));
        }
        bits
    };
    assert_eq!(run(5), run(5));
    assert_ne!(run(5), run(6));
}

#[test]
fn link_visuals_are_the_urdf_visuals_at_the_link_poses() {
    let mut env = MetaWorld::new(Task::DrawerOpen, 0);
    let mut obs = [0.0_f32; 39];
    let mut info = Info::new();
    env.reset(Some(0), &mut obs, &mut info).unwrap();
    let mut shapes = Vec::new();
    env.arm_visual_shapes(&mut shapes);
    let model = env.arm().model();
    let count: usize = model.links().iter().map(|l| l.visuals.len()).sum();
    assert_eq!(shapes.len(), count);
    assert!(count >= 15, "every arm link has geometry");
    assert!(shapes.iter().all(|s| s.role == VisualRole::Arm));
    // The base column stands at the origin, untouched by the joints; the last link's visual is
    // close to the hand (right_hand's cylinder is 0.12 m behind the hand frame).
    assert_eq!(shapes[0].pose.position, [0.0, 0.0, 0.12]);
    let hand = env.arm().hand_pose().translation.vector;
    let last = shapes.last().unwrap().pose.position;
    assert!((dist(last, hand) - 0.105).abs() < 1e-9, "{last:?} {hand:?}");
    // Link poses are exposed by name, with unit quaternions.
    let poses: Vec<_> = env.arm().link_world_poses().collect();
    assert_eq!(poses.len(), model.links().len());
    let (name, hand_pose) = poses[model.hand_index()];
    assert_eq!(name, "hand");
    assert!(dist(hand_pose.position, hand) < 1e-12);
    for (_, p) in poses {
        let n: f64 = p.rotation.iter().map(|v| v * v).sum();
        assert!((n - 1.0).abs() < 1e-9);
    }
    // Moving the hand moves the drawn arm.
    env.step(&[1.0, 0.0, 0.0, 0.0], &mut obs, &mut info)
        .unwrap();
    let mut moved = Vec::new();
    env.arm_visual_shapes(&mut moved);
    assert_ne!(shapes.last().unwrap().pose, moved.last().unwrap().pose);
}

#[test]
fn a_failed_ik_call_keeps_the_last_pose_and_is_reported() {
    let mut arm = Arm::sawyer().unwrap();
    arm.place([0.1, 0.6, 0.2]).unwrap();
    let q = arm.joint_positions();
    let pose = arm.hand_pose();
    assert_eq!(
        arm.follow([f64::NAN, 0.6, 0.2]),
        Err(ArmError::NonFiniteTarget)
    );
    assert_eq!(arm.joint_positions(), q);
    assert_eq!(arm.hand_pose(), pose);
    assert_eq!(arm.failures(), 1);
    assert_eq!(arm.last_error(), Some(&ArmError::NonFiniteTarget));
    assert!(arm.follow([0.1, 0.61, 0.2]).is_ok());
}

#[test]
fn unreachable_targets_give_the_closest_pose_within_limits() {
    let mut arm = Arm::sawyer().unwrap();
    let r = arm.place([0.0, 3.0, 0.2]).unwrap();
    assert!(r.position_error > 1.0, "{r:?}");
    let (lo, hi) = (arm.model().lower(), arm.model().upper());
    let q = arm.joint_positions();
    assert!((0..DOF).all(|i| lo[i] <= q[i] && q[i] <= hi[i]));
    // Stretched toward the target: the hand is ~1 m from the base, further than any grid point.
    assert!(arm.hand_pose().translation.vector.norm() > 1.0);
    assert!(hand_target([0.0, 3.0, 0.2]).translation.vector.y == 3.0);
}

fn replace(text: &str, from: &str, to: &str) -> String {
    assert!(text.contains(from), "{from}");
    text.replacen(from, to, 1)
}

#[test]
fn malformed_urdfs_give_typed_errors() {
    let err = |urdf: &str| ArmModel::from_urdf(urdf, HAND_LINK).unwrap_err();
    assert!(matches!(err("<robot"), ArmError::Urdf { .. }));
    assert!(matches!(
        ArmModel::from_urdf(SAWYER_URDF, "gripper"),
        Err(ArmError::UnknownLink { name }) if name == "gripper"
    ));
    let prismatic = replace(
        SAWYER_URDF,
        r#"<joint name="right_j3" type="revolute">"#,
        r#"<joint name="right_j3" type="prismatic">"#,
    );
    assert!(
        matches!(err(&prismatic), ArmError::UnsupportedJoint { joint, kind } if joint == "right_j3" && kind == "prismatic")
    );
    let fixed = replace(
        SAWYER_URDF,
        r#"<joint name="right_j6" type="revolute">"#,
        r#"<joint name="right_j6" type="fixed">"#,
    );
    assert_eq!(
        err(&fixed),
        ArmError::JointCount {
            expected: 7,
            got: 6
        }
    );
    let limits = replace(
        SAWYER_URDF,
        r#"lower="-3.0426" upper="3.0426""#,
        r#"lower="1" upper="-1""#,
    );
    assert!(matches!(err(&limits), ArmError::JointLimits { joint, .. } if joint == "right_j2"));
    let head = replace(
        SAWYER_URDF,
        r#"<joint name="head_pan" type="fixed">"#,
        r#"<joint name="head_pan" type="revolute"><limit lower="-1" upper="1" effort="1" velocity="1"/>"#,
    );
    // Eight revolute joints.
    assert!(matches!(err(&head), ArmError::JointCount { got: 8, .. }));
    // Seven revolute joints again, but the head's pan does not move the hand.
    let off_chain = replace(
        &head,
        r#"<joint name="right_j6" type="revolute">"#,
        r#"<joint name="right_j6" type="fixed">"#,
    );
    assert!(
        matches!(err(&off_chain), ArmError::JointOffChain { joint, hand } if joint == "head_pan" && hand == "hand")
    );
    let mesh = replace(
        SAWYER_URDF,
        r#"<geometry><sphere radius="0.07"/></geometry>"#,
        r#"<geometry><mesh filename="l0.dae"/></geometry>"#,
    );
    assert!(matches!(err(&mesh), ArmError::Geometry { link, .. } if link == "right_l0"));
    let orphan = replace(
        SAWYER_URDF,
        r#"<parent link="right_l5"/>"#,
        r#"<parent link="right_l9"/>"#,
    );
    assert!(matches!(err(&orphan), ArmError::UnknownLink { name } if name == "right_l9"));
    let config = IkConfig {
        damping: -1.0,
        ..IkConfig::default()
    };
    assert!(matches!(
        Arm::new(sawyer(), config, JointVector::from(REST_POSTURE)),
        Err(ArmError::InvalidConfig {
            what: "damping",
            ..
        })
    ));
}

/// The QP's shortcuts (unconstrained minimiser inside the box; a KKT-verified active-set guess)
/// give clarabel's solution: at every state of a tracked walk out to the far wall (where
/// `right_j1` sits on its limit) and back, one iteration's step from the default solver and from
/// one that sends every QP to clarabel agree to 1e-5 rad (10 µm at the hand). The difference is
/// clarabel's accuracy on this QP (measured up to 2e-6): its smallest curvature is the damping
/// λ = 1e-6, along which clarabel's regularised interior-point solution moves by ~1e-6, while the
/// shortcuts solve the KKT system exactly.
#[test]
fn qp_shortcuts_agree_with_clarabel() {
    let model = sawyer();
    let rest = JointVector::from(REST_POSTURE);
    let mut fast = IkSolver::new(&model, IkConfig::default(), rest).unwrap();
    let always = IkConfig {
        always_clarabel: true,
        ..IkConfig::default()
    };
    let mut slow = IkSolver::new(&model, always, rest).unwrap();
    let mut arm = Arm::sawyer().unwrap();
    let mut p = Task::DrawerOpen.hand_init();
    arm.place(p).unwrap();
    let mut bound = 0;
    for step in 0..400 {
        let d = if step < 200 {
            [0.002, 0.0025, -0.0005]
        } else {
            [-0.002, -0.0025, 0.0005]
        };
        for i in 0..3 {
            p[i] += d[i];
        }
        // The step a control step would take, before the arm takes it.
        let q = JointVector::from(arm.joint_positions());
        let target = hand_target(p);
        let a = fast.qp_step(&model, &q, &target).unwrap();
        let b = slow.qp_step(&model, &q, &target).unwrap();
        assert!((a - b).amax() < 1e-5, "step {step}: {a:?} vs {b:?}");
        if (0..DOF).any(|i| {
            (q[i] + b[i] - model.upper()[i]).abs() < 1e-9
                || (q[i] + b[i] - model.lower()[i]).abs() < 1e-9
        }) {
            bound += 1;
        }
        arm.follow(p).unwrap();
    }
    assert!(bound >= 50, "a joint limit binds in {bound} steps");
}

/// Rounding of the hand body's `f32` translation: half an ulp per component at |x| < 1.5 m, so
/// ≤ 1.2e-7 m in norm.
const F32_ROUNDING: f64 = 2e-7;

/// Full speed towards each of the eight corners of every task's mocap box for 150 steps: after
/// every step the physical hand is within [`HAND_HOLD_RADIUS`] (1 mm) of the arm's hand point.
/// The drives to the far wall's top corners go 1.12 m out from the base axis, beyond where the
/// weighted IK keeps fingers down (≈ 0.93 m): the arm follows there by its position-only
/// tracking, tilting the hand. The near corners (`y = 0.4`, ≤ 0.64 m) are inside the reach, and
/// there the hold never acts. (The door tasks' safe stops the hand short of the far corners, at
/// ≈ 0.66 m.) A hand teleported 1.5 m out, beyond any pose of the arm, is held on the arm's
/// edge (> 1 m out), and stays within the radius of the arm while actions push outward and the
/// spring pulls it back towards the mocap box.
#[test]
fn the_arm_holds_the_hand_back_at_the_edge_of_its_reach() {
    let mut obs = [0.0_f32; 39];
    let mut info = Info::new();
    let gap = |env: &MetaWorld| {
        dist(
            env.world().hand_pos(),
            env.arm().hand_pose().translation.vector,
        )
    };
    for task in Task::ALL {
        let mut env = MetaWorld::new(task, 0);
        let (lo, hi) = task.hand_bounds();
        let (qlo, qhi) = (env.arm().model().lower(), env.arm().model().upper());
        let mut farthest = 0.0_f64;
        for corner in 0..8 {
            let far = corner & 2 != 0;
            let target: [f64; 3] =
                std::array::from_fn(|i| if corner >> i & 1 == 0 { lo[i] } else { hi[i] });
            env.reset(Some(0), &mut obs, &mut info).unwrap();
            for step in 0..150 {
                let h = env.world().hand_pos();
                let mut a = [-1.0_f32; 4];
                for i in 0..3 {
                    a[i] = ((target[i] - h[i]) * 100.0).clamp(-1.0, 1.0) as f32;
                }
                env.step(&a, &mut obs, &mut info).unwrap();
                assert!(obs.iter().all(|v| v.is_finite()), "{task:?} {corner}");
                let g = gap(&env);
                assert!(
                    g <= HAND_HOLD_RADIUS + F32_ROUNDING,
                    "{task:?} corner {target:?} step {step}: gap {g}"
                );
                let hand = env.world().hand_pos();
                farthest = farthest.max(hand[0].hypot(hand[1]));
                let q = env.arm_joint_positions();
                assert!((0..DOF).all(|i| qlo[i] <= q[i] && q[i] <= qhi[i]));
                assert!(far || !env.hand_held(), "{task:?}: held near {target:?}");
            }
        }
        if !matches!(task, Task::DoorLock | Task::DoorUnlock) {
            assert!(farthest > 1.1, "{task:?}: farthest {farthest}");
        }
        assert_eq!(env.arm().failures(), 0, "{task:?}");

        // Beyond any pose of the arm: held at its edge, and kept there.
        env.set_hand([0.0, 1.5, 0.3]);
        assert!(env.hand_held(), "{task:?}");
        for step in 0..30 {
            let g = gap(&env);
            assert!(g <= HAND_HOLD_RADIUS + F32_ROUNDING, "{task:?} {step}: {g}");
            let h = env.world().hand_pos();
            let r = h[0].hypot(h[1]);
            assert!(r > 1.0 && r < 1.4, "{task:?} {step}: {h:?}");
            assert!(h.iter().all(|v| v.is_finite()));
            env.step(&[0.0, 1.0, 0.0, -1.0], &mut obs, &mut info)
                .unwrap();
        }
    }
}
