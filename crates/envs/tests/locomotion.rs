//! Checks of `half-cheetah` and `walker2d` (`docs/envs.md` §6): the observation layout, gym's
//! reward and termination formulas recomputed from the state and `info`, determinism in the
//! reset seed, and the physics itself — a passive robot comes to rest without gaining energy,
//! momentum in free flight follows gravity alone, saturated torques stop at the joint limits.

use envs::locomotion::planar::{self, Model, PlanarRobot};
use envs::locomotion::{ACTION_DIM, DOFS, MAX_EPISODE_STEPS, OBS_DIM};
use envs::{Env, EnvError, EnvOptions, Info, Locomotion, Robot, make, task_names};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// The joint springs' `½ k q²` at the simulation's current state (J).
fn spring_energy(env: &Locomotion) -> f64 {
    let links = env.sim().model().links;
    let mut q = [0.0; DOFS];
    env.sim().qpos(&mut q);
    (1..links.len())
        .map(|i| 0.5 * f64::from(links[i].stiffness) * q[planar::ROOT_DOFS + i - 1].powi(2))
        .sum()
}

/// Link energy plus the joint springs' `½ k q²` (J): what a passive robot may only lose.
fn total_energy(env: &Locomotion) -> f64 {
    env.sim().link_energy() + spring_energy(env)
}

/// Steps the simulation of `env` with zero torques for `control_steps` control steps, below
/// the env (so the walker's termination does not stop it), calling `each` after every one.
fn run_passive(env: &mut Locomotion, control_steps: usize, mut each: impl FnMut(&Locomotion)) {
    for _ in 0..control_steps {
        env.sim_mut().set_controls(&[0.0; ACTION_DIM]);
        env.sim_mut().step_frames();
        each(env);
    }
}

#[test]
fn tasks_are_registered_with_gym_spaces_and_time_limit() {
    for robot in Robot::ALL {
        assert!(task_names().contains(&robot.name()));
        let mut env = make(robot.name(), &EnvOptions::default()).unwrap();
        assert_eq!((env.observation_dim(), env.action_dim()), (17, 6));
        assert_eq!(env.action_space().low(), &[-1.0; 6]);
        assert_eq!(env.action_space().high(), &[1.0; 6]);
        assert!(
            env.observation_space()
                .high()
                .iter()
                .all(|h| h.is_infinite())
        );
        let (mut obs, mut info) = ([0.0f32; OBS_DIM], Info::new());
        env.reset(Some(0), &mut obs, &mut info).unwrap();
        // The cheetah never terminates, so it runs into the time limit.
        if robot == Robot::HalfCheetah {
            for t in 1..=MAX_EPISODE_STEPS {
                let s = env.step(&[0.0; 6], &mut obs, &mut info).unwrap();
                assert!(!s.terminated);
                assert_eq!(s.truncated, t == MAX_EPISODE_STEPS, "step {t}");
            }
        }
    }
}

#[test]
fn observation_is_qpos_without_x_then_qvel() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for robot in Robot::ALL {
        let mut env = Locomotion::new(robot, 0);
        let (mut obs, mut info) = ([0.0f32; OBS_DIM], Info::new());
        let mut action = [0.0f32; ACTION_DIM];
        env.reset(Some(3), &mut obs, &mut info).unwrap();
        for t in 0..30 {
            let (q, v) = (*env.qpos(), *env.qvel());
            for i in 1..DOFS {
                assert_eq!(obs[i - 1], q[i] as f32, "{robot:?} t={t} qpos[{i}]");
            }
            let bound = if robot == Robot::Walker2d {
                10.0
            } else {
                f64::INFINITY
            };
            for i in 0..DOFS {
                assert_eq!(
                    obs[8 + i],
                    v[i].clamp(-bound, bound) as f32,
                    "{robot:?} qvel[{i}]"
                );
            }
            env.action_space().sample(&mut rng, &mut action).unwrap();
            if env.step(&action, &mut obs, &mut info).unwrap().done() {
                break;
            }
        }
    }
}

#[test]
fn reset_noise_is_gyms() {
    for robot in Robot::ALL {
        let mut env = Locomotion::new(robot, 0);
        let (mut obs, mut info) = ([0.0f32; OBS_DIM], Info::new());
        let (scale, z0) = match robot {
            Robot::HalfCheetah => (0.1, 0.0),
            Robot::Walker2d => (5e-3, 1.25),
        };
        let mut max_v: f64 = 0.0;
        for seed in 0..20 {
            env.reset(Some(seed), &mut obs, &mut info).unwrap();
            let mut q = *env.qpos();
            q[1] -= z0;
            // Positions read back through rapier's f32 coordinates.
            assert!(q.iter().all(|d| d.abs() <= scale + 1e-6), "{robot:?} {q:?}");
            max_v = env.qvel().iter().fold(max_v, |m, v| m.max(v.abs()));
        }
        match robot {
            // 0.1·N(0, 1) over 180 draws exceeds 0.1 somewhere.
            Robot::HalfCheetah => assert!(max_v > scale && max_v < 6.0 * scale, "{max_v}"),
            Robot::Walker2d => assert!(max_v <= scale + 1e-6 && max_v > 0.5 * scale, "{max_v}"),
        }
    }
}

#[test]
fn reward_and_info_are_gyms_formulas() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for robot in Robot::ALL {
        let mut env = Locomotion::new(robot, 0);
        let (mut obs, mut info) = ([0.0f32; OBS_DIM], Info::new());
        let mut action = [0.0f32; ACTION_DIM];
        env.reset(Some(1), &mut obs, &mut info).unwrap();
        let (dt, w) = match robot {
            Robot::HalfCheetah => (0.05, 0.1),
            Robot::Walker2d => (0.008, 1e-3),
        };
        assert!((robot.control_dt() - dt).abs() < 1e-9);
        let x_reset = env.qpos()[0];
        let mut backward_successes = 0;
        for t in 0..200 {
            env.action_space().sample(&mut rng, &mut action).unwrap();
            if t % 7 == 0 {
                action[t % ACTION_DIM] = 3.0; // outside the box: clipped, but costed as passed
            }
            let x_before = env.qpos()[0];
            let s = env.step(&action, &mut obs, &mut info).unwrap();
            let x_after = env.qpos()[0];
            let v = (x_after - x_before) / dt;
            let ctrl = -w * action.iter().map(|a| f64::from(*a).powi(2)).sum::<f64>();
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * (1.0 + b.abs());
            assert_eq!(info.get(Locomotion::X_POSITION), Some(x_after));
            assert!(close(info.get(Locomotion::X_VELOCITY).unwrap(), v));
            assert!(close(info.get(Locomotion::REWARD_CTRL).unwrap(), ctrl));
            assert!(close(info.get(Locomotion::BACKWARD_REWARD).unwrap(), -v));
            let mean_v = (x_after - x_reset) / ((t + 1) as f64 * dt);
            let backward = info.get(Locomotion::BACKWARD_SUCCESS).unwrap();
            assert_eq!(backward, if mean_v <= -1.0 { 1.0 } else { 0.0 }, "t={t}");
            backward_successes += usize::from(backward > 0.0);
            assert!(close(
                info.get(Locomotion::STILL_REWARD).unwrap(),
                1.0 - v.abs()
            ));
            let still = !s.terminated && mean_v.abs() <= 0.2;
            let expected_still = if still { 1.0 } else { 0.0 };
            assert_eq!(
                info.get(Locomotion::STILL_SUCCESS),
                Some(expected_still),
                "t={t}"
            );
            if robot == Robot::Walker2d && s.terminated {
                // A walker that falls never stands still.
                assert_eq!(info.get(Locomotion::STILL_SUCCESS), Some(0.0));
            }
            let expected = match robot {
                Robot::HalfCheetah => {
                    assert!(close(info.get(Locomotion::REWARD_RUN).unwrap(), v));
                    v + ctrl
                }
                Robot::Walker2d => {
                    assert!(close(info.get(Locomotion::REWARD_FORWARD).unwrap(), v));
                    assert_eq!(info.get(Locomotion::REWARD_HEALTHY), Some(1.0));
                    v + 1.0 + ctrl
                }
            };
            assert!(
                close(s.reward, expected),
                "{robot:?} t={t}: {} vs {expected}",
                s.reward
            );
            if s.done() {
                break;
            }
        }
        // Uniform actions drift backwards, but slower than 1 m/s on average.
        assert!(backward_successes < 100, "{robot:?}: {backward_successes}");
    }
}

#[test]
fn walker_terminates_exactly_when_unhealthy() {
    assert!(Robot::Walker2d.is_healthy(1.25, 0.0));
    for (z, angle) in [(0.8, 0.0), (2.0, 0.0), (1.2, 1.0), (1.2, -1.0), (0.5, 0.0)] {
        assert!(!Robot::Walker2d.is_healthy(z, angle), "({z}, {angle})");
        assert!(Robot::HalfCheetah.is_healthy(z, angle));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let mut env = Locomotion::new(Robot::Walker2d, 0);
    let (mut obs, mut info) = ([0.0f32; OBS_DIM], Info::new());
    let mut action = [0.0f32; ACTION_DIM];
    for seed in 0..5 {
        env.reset(Some(seed), &mut obs, &mut info).unwrap();
        let mut steps = 0;
        loop {
            env.action_space().sample(&mut rng, &mut action).unwrap();
            let s = env.step(&action, &mut obs, &mut info).unwrap();
            steps += 1;
            let (z, angle) = (env.qpos()[1], env.qpos()[2]);
            assert_eq!(
                s.terminated,
                !Robot::Walker2d.is_healthy(z, angle),
                "step {steps}"
            );
            assert_eq!((obs[0], obs[1]), (z as f32, angle as f32));
            if s.terminated {
                break;
            }
            assert!(
                steps < MAX_EPISODE_STEPS,
                "a random walker falls within 1000 steps"
            );
        }
        assert_eq!(
            env.step(&action, &mut obs, &mut info),
            Err(EnvError::ResetNeeded)
        );
    }
}

/// Observation and reward bits of `steps` random steps from `reset(Some(seed))`.
fn episode_bits(env: &mut Locomotion, seed: u64, steps: usize) -> Vec<u64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed + 100);
    let (mut obs, mut info) = ([0.0f32; OBS_DIM], Info::new());
    let mut action = [0.0f32; ACTION_DIM];
    env.reset(Some(seed), &mut obs, &mut info).unwrap();
    let mut bits: Vec<u64> = obs.iter().map(|v| u64::from(v.to_bits())).collect();
    for _ in 0..steps {
        env.action_space().sample(&mut rng, &mut action).unwrap();
        let s = env.step(&action, &mut obs, &mut info).unwrap();
        bits.extend(obs.iter().map(|v| u64::from(v.to_bits())));
        bits.push(s.reward.to_bits());
        if s.done() {
            break;
        }
    }
    bits
}

#[test]
fn an_episode_depends_on_its_seed_and_actions_alone() {
    for robot in Robot::ALL {
        let fresh = episode_bits(&mut Locomotion::new(robot, 0), 7, 300);
        let mut env = Locomotion::new(robot, 9);
        let _ = episode_bits(&mut env, 3, 400);
        let _ = episode_bits(&mut env, 4, 150);
        assert_eq!(
            episode_bits(&mut env, 7, 300),
            fresh,
            "{robot:?} after other episodes"
        );
        assert_ne!(episode_bits(&mut env, 8, 300), fresh, "{robot:?} seed 8");
    }
}

#[test]
fn a_passive_robot_comes_to_rest_without_gaining_energy() {
    for robot in Robot::ALL {
        let mut env = Locomotion::new(robot, 0);
        let (mut obs, mut info) = ([0.0f32; OBS_DIM], Info::new());
        env.reset(Some(4), &mut obs, &mut info).unwrap();
        let e0 = total_energy(&env);
        let mut e_max = e0;
        // 10 s of simulated time.
        let steps = (10.0 / robot.control_dt()).round() as usize;
        run_passive(&mut env, steps, |env| {
            e_max = e_max.max(total_energy(env));
        });
        let (e1, kinetic) = (total_energy(&env), env.sim().kinetic_energy());
        println!(
            "{robot:?}: E0 {e0:.3} J, max {e_max:.3} J, final {e1:.3} J, kinetic {kinetic:.2e} J"
        );
        assert!(
            e_max <= e0 + 0.05,
            "{robot:?}: energy rose from {e0} J to {e_max} J"
        );
        assert!(
            e1 < e0 - 1.0,
            "{robot:?}: settling on the ground dissipates energy"
        );
        // At rest: a millionth of a joule per kilogram of kinetic energy is left.
        assert!(
            kinetic < 1e-3,
            "{robot:?}: still moving after 10 s ({kinetic} J)"
        );
        let low = env.sim().lowest_point();
        assert!(
            low > -0.02 && low < 0.01,
            "{robot:?} rests on the ground: lowest {low}"
        );
    }
}

/// Momentum `(p_x, p_z)` drift of `seconds` of free flight of `model` from 3 m up, thrown
/// forward and spinning with every joint moving, under alternating full torques: returns
/// `(|Δp_x|, |Δp_z + M g t|)` (kg·m/s), what gravity alone does not explain.
fn free_flight_drift(model: Model, seconds: f64) -> (f64, f64) {
    let mut sim = PlanarRobot::new(model);
    let mass: f64 = model.links.iter().map(|l| f64::from(l.mass)).sum();
    let mut dq = [0.0; DOFS];
    dq[1] = 3.0;
    let mut v = [0.0; DOFS];
    (v[0], v[1], v[2]) = (1.5, 2.0, 1.0);
    for (i, w) in v.iter_mut().enumerate().skip(3) {
        *w = if i % 2 == 0 { 2.0 } else { -2.0 };
    }
    sim.reset(&dq, &v);
    let first = sim.momentum();
    let control_dt = model.timestep * model.frame_skip as f64;
    let steps = (seconds / control_dt).round() as usize;
    for k in 0..steps {
        // Torques flip every 0.05 s, whatever the step.
        let sign = if (((k as f64 * control_dt) / 0.05) as usize).is_multiple_of(2) {
            0.7
        } else {
            -0.7
        };
        sim.set_controls(&[sign; ACTION_DIM]);
        sim.step_frames();
        assert!(sim.lowest_point() > 0.1, "stays in the air");
    }
    let last = sim.momentum();
    assert!(
        last[1].abs() < 1e-4 && first[1].abs() < 1e-4,
        "no momentum along y"
    );
    let t = control_dt * steps as f64;
    (
        (last[0] - first[0]).abs(),
        (last[2] - first[2] + 9.81 * mass * t).abs(),
    )
}

/// Internal torques and joint forces cannot change the momentum: in free flight only gravity
/// does. Rapier's semi-implicit Euler (like MuJoCo's) conserves it to first order in the
/// step, so the drift must shrink with the step: a quarter of the step leaves less than half.
#[test]
fn momentum_in_free_flight_changes_by_gravity_alone() {
    for robot in Robot::ALL {
        let model = robot.model();
        let fine = Model {
            timestep: model.timestep / 4.0,
            frame_skip: model.frame_skip * 4,
            ..model
        };
        let mass: f64 = model.links.iter().map(|l| f64::from(l.mass)).sum();
        let (px, pz) = free_flight_drift(model, 0.5);
        let (px_fine, pz_fine) = free_flight_drift(fine, 0.5);
        println!(
            "{robot:?}: drift ({px:.4}, {pz:.4}) at the model's step, ({px_fine:.4}, {pz_fine:.4}) at a quarter"
        );
        // Gravity changes the momentum by 4.9 kg·m/s per kg in 0.5 s; the drift is a small
        // fraction of that, and first order in the step.
        assert!(
            px < 0.1 * 4.9 * mass && pz < 0.1 * 4.9 * mass,
            "{robot:?}: ({px}, {pz})"
        );
        assert!(
            px_fine < 0.5 * px.max(1e-3),
            "{robot:?}: x drift {px} → {px_fine}"
        );
        assert!(
            pz_fine < 0.5 * pz.max(1e-3),
            "{robot:?}: z drift {pz} → {pz_fine}"
        );
    }
}

/// Largest distance past a joint's range a saturated motor holds it (rad) once it rests at the
/// limit. MuJoCo's soft limits give way by `(1−d)/d · a(dτ)²` under a push `a`; the rapier
/// limits are tuned to the same give (`Model::limit_frequency`). The walker's light foot under
/// its 100 N·m motor, in a robot that the reaction torques set spinning (whose centrifugal
/// load adds to the push), gives most: 0.065 rad at `+1`, 0.11 rad at `−1` (measured).
const LIMIT_OVERSHOOT: f64 = 0.15;
/// Largest transient overshoot (rad) when a joint swings into its limit at full torque (the
/// walker's foot arrives at ≈ 45 rad/s).
const LIMIT_IMPACT_OVERSHOOT: f64 = 0.25;

#[test]
fn saturated_torques_hold_at_the_joint_limits_or_the_spring_balance() {
    for robot in Robot::ALL {
        let links = robot.model().links;
        for sign in [1.0, -1.0] {
            let mut env = Locomotion::new(robot, 0);
            // In the air, so no contact holds a joint back (free fall exerts no internal torque).
            let mut dq = [0.0; DOFS];
            dq[1] = 3.0;
            env.sim_mut().reset(&dq, &[0.0; DOFS]);
            let mut q = [0.0; DOFS];
            let mut worst = vec![0.0f64; links.len()];
            for _ in 0..(0.5 / robot.control_dt()).round() as usize {
                env.sim_mut().set_controls(&[sign; ACTION_DIM]);
                env.sim_mut().step_frames();
                env.sim().qpos(&mut q);
                for (i, link) in links.iter().enumerate().skip(1) {
                    let qi = q[planar::ROOT_DOFS + i - 1];
                    let [lo, hi] = link.range.map(f64::from);
                    worst[i] = worst[i].max((lo - qi).max(qi - hi).max(0.0));
                }
            }
            for (i, link) in links.iter().enumerate().skip(1) {
                let qi = q[planar::ROOT_DOFS + i - 1];
                let [lo, hi] = link.range.map(f64::from);
                // Where `gear·sign` balances the spring `k·q`, or the limit it runs into
                // (positive torque about the joint axis drives q up).
                let free = if link.stiffness > 0.0 {
                    sign * f64::from(link.gear / link.stiffness)
                } else {
                    sign * f64::INFINITY
                };
                let rest = free.clamp(lo, hi);
                println!(
                    "{robot:?} {} sign {sign}: q {qi:.4}, expected {rest:.4}, overshoot {:.4}",
                    link.name, worst[i]
                );
                assert!(
                    worst[i] < LIMIT_IMPACT_OVERSHOOT,
                    "{robot:?} {}: {:.3} rad past its range",
                    link.name,
                    worst[i]
                );
                let tolerance = if free == rest { 0.02 } else { LIMIT_OVERSHOOT };
                assert!(
                    (qi - rest).abs() < tolerance,
                    "{robot:?} {}: q = {qi:.4} after 0.5 s of full torque, expected {rest:.4}",
                    link.name
                );
            }
        }
    }
}

#[test]
fn bad_input_is_a_typed_error() {
    let mut env = Locomotion::new(Robot::HalfCheetah, 0);
    let (mut obs, mut info) = ([0.0f32; OBS_DIM], Info::new());
    assert_eq!(
        env.step(&[0.0; 6], &mut obs, &mut info),
        Err(EnvError::ResetNeeded)
    );
    assert!(matches!(
        env.reset(Some(0), &mut [0.0; 3], &mut info),
        Err(EnvError::ObservationLength { .. })
    ));
    env.reset(Some(0), &mut obs, &mut info).unwrap();
    assert!(matches!(
        env.step(&[0.0; 5], &mut obs, &mut info),
        Err(EnvError::ActionLength { .. })
    ));
    let before = *env.qpos();
    assert!(matches!(
        env.step(&[0.0, f32::NAN, 0.0, 0.0, 0.0, 0.0], &mut obs, &mut info),
        Err(EnvError::NonFiniteAction { index: 1, .. })
    ));
    assert_eq!(*env.qpos(), before, "a rejected action changes nothing");
}

#[test]
fn the_robot_is_drawn_by_the_tracking_camera() {
    use envs::render::{RenderConfig, Renderer};
    use envs::{Visual, VisualRole};
    for robot in Robot::ALL {
        let mut env = Locomotion::new(robot, 0);
        let (mut obs, mut info) = ([0.0f32; OBS_DIM], Info::new());
        env.reset(Some(0), &mut obs, &mut info).unwrap();
        let mut shapes = Vec::new();
        env.visual_shapes(&mut shapes);
        let capsules: usize = robot.model().links.iter().map(|l| l.capsules.len()).sum();
        let bodies = shapes.iter().filter(|s| s.role == VisualRole::Body).count();
        assert_eq!(bodies, capsules, "{robot:?}: one shape per capsule");
        let config = RenderConfig {
            camera: env.tracking_camera(),
            ..RenderConfig::default()
        };
        let mut renderer = Renderer::new(config).unwrap();
        let robot_only: Vec<_> = shapes
            .iter()
            .copied()
            .filter(|s| s.role == VisualRole::Body)
            .collect();
        let mut frame = envs::render::Frame::filled(1, 1, [0; 3]);
        renderer.render_shapes(&robot_only, &mut frame);
        assert_eq!((frame.width(), frame.height()), (320, 240));
        let drawn = frame.count_not(config.background);
        // The robot (about 1 m long, 4 m away) covers a few percent of the 320×240 frame.
        assert!(drawn > 1000, "{robot:?}: {drawn} robot pixels");
    }
}

/// Ground friction (docs/envs.md §6): launched at 5 m/s with zero control, the cheetah slides to
/// a stop as Coulomb friction with μ = 0.4 makes it. MuJoCo's stops within 1.3 s, 3.25 m on;
/// friction decelerates by at most μg, so no stop is shorter than v²/(2μg) = 3.19 m or sooner
/// than v/(μg) = 1.27 s. rapier's own friction left it sliding at 4.82 m/s after 2 s.
#[test]
fn a_sliding_cheetah_is_stopped_by_ground_friction() {
    let c = envs::locomotion::friction::coast(Robot::HalfCheetah, 5.0, 3.0);
    println!("{c:?}");
    assert!(c.speed.abs() < 0.05, "still sliding at {:.2} m/s", c.speed);
    let stop = c.stopped_after.expect("it stops");
    assert!((1.2..1.6).contains(&stop), "stopped after {stop:.2} s");
    assert!(
        (3.0..3.6).contains(&c.distance),
        "slid {:.2} m (MuJoCo 3.25 m)",
        c.distance
    );
}

/// rapier's defect that `envs::locomotion`'s own ground friction works around, in its smallest
/// form and in rapier alone: a bar on two legs hinged to it with tight limits, launched at
/// 5 m/s, should stop after 1.3 s (μg = 3.92 m/s²), as it does with the legs welded. Ignored
/// while rapier has the defect; recorded every bench run as `friction_coast/rapier-hinged-legs`.
#[test]
#[ignore = "known rapier 0.36 defect: multibody child-link contacts have almost no friction (docs/envs.md §6)"]
fn rapier_multibody_hinged_legs_feel_ground_friction() {
    let v = envs::locomotion::friction::hinged_legs_coast_speed(5.0, 2.0);
    assert!(v.abs() < 0.1, "still sliding at {v:.2} m/s after 2 s");
}
