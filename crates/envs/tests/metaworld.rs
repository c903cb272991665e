//! Meta-World tasks on rapier: determinism, robustness under random actions, joint ranges,
//! rewards at constructed states, the hand spring's step response, the gripper servo, the
//! observation layout and the scripted experts.

use envs::metaworld::reward_utils::{Sigmoid, hamacher_product, tolerance};
use envs::metaworld::world::{HAND_DAMPING, HAND_STIFFNESS, JointKind, World};
use envs::metaworld::{MAX_EPISODE_STEPS, door, expert_policy, target_reward};
use envs::{Env, Info, MetaWorld, Task};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Bits of two episodes (the second after `reset(None)`) under seeded random actions.
fn rollout_bits(task: Task, seed: u64) -> Vec<u32> {
    let mut env = MetaWorld::new(task, 0);
    let mut obs = [0.0_f32; 39];
    let mut info = Info::new();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut action = [0.0_f32; 4];
    let space = env.action_space().clone();
    let mut bits = Vec::new();
    env.reset(Some(seed), &mut obs, &mut info).unwrap();
    for episode in 0..2 {
        if episode == 1 {
            env.reset(None, &mut obs, &mut info).unwrap();
        }
        bits.extend(obs.iter().map(|v| v.to_bits()));
        for _ in 0..150 {
            space.sample(&mut rng, &mut action).unwrap();
            let s = env.step(&action, &mut obs, &mut info).unwrap();
            bits.extend(obs.iter().map(|v| v.to_bits()));
            bits.push((s.reward as f32).to_bits());
        }
    }
    bits
}

#[test]
fn episodes_are_deterministic_in_the_seed() {
    for task in Task::ALL {
        assert_eq!(rollout_bits(task, 11), rollout_bits(task, 11), "{task:?}");
        assert_ne!(rollout_bits(task, 11), rollout_bits(task, 12), "{task:?}");
    }
}

/// 10 000 random-action steps per task (a fifth of them with saturated actions): everything stays
/// finite, the hand stays in its mocap box (± 3 cm) and above the table (no tunnelling), the
/// fingers and the object joint within their ranges (the joint within its rigid stops).
#[test]
fn random_actions_keep_the_simulation_sane() {
    for task in Task::ALL {
        let mut env = MetaWorld::new(task, 0);
        let mut obs = [0.0_f32; 39];
        let mut info = Info::new();
        let mut rng = ChaCha8Rng::seed_from_u64(17);
        let mut action = [0.0_f32; 4];
        let space = env.action_space().clone();
        let (low, high) = task.hand_bounds();
        env.reset(Some(1), &mut obs, &mut info).unwrap();
        let (mut q_min, mut q_max) = (f64::INFINITY, f64::NEG_INFINITY);
        for t in 0..10_000 {
            space.sample(&mut rng, &mut action).unwrap();
            if (t / 100) % 5 == 0 {
                action.iter_mut().for_each(|a| *a = a.signum());
            }
            let s = env.step(&action, &mut obs, &mut info).unwrap();
            assert!(s.reward.is_finite() && (0.0..=10.0).contains(&s.reward));
            assert!(obs.iter().all(|v| v.is_finite()), "{task:?} t={t}: {obs:?}");
            assert!(env.observation_space().contains(&obs), "{task:?}: {obs:?}");
            let hand = env.world().hand_pos();
            for i in 0..3 {
                assert!(
                    hand[i] >= low[i] - 0.03 && hand[i] <= high[i] + 0.03,
                    "{task:?} t={t}: hand {hand:?}"
                );
            }
            // Fingertips (4.5 cm below the hand) never sink more than 5 mm into the table.
            assert!(hand[2] - 0.045 > -0.005, "{task:?} t={t}: hand {hand:?}");
            let [qr, ql] = env.world().fingers;
            assert!((0.0..=0.04).contains(&qr) && (-0.03..=0.0).contains(&ql));
            let q = env.object_q();
            q_min = q_min.min(q);
            q_max = q_max.max(q);
            if s.done() || (t + 1) % MAX_EPISODE_STEPS == 0 {
                env.reset(None, &mut obs, &mut info).unwrap();
            }
        }
        let joint = env.world().object.unwrap();
        let (lo, hi) = (
            joint.range[0] - joint.overshoot[0],
            joint.range[1] + joint.overshoot[1],
        );
        // Stops are contacts: 5 mm for slides, 0.05 rad (5 mm at the probe) for hinges.
        let tol = match joint.kind {
            JointKind::Slide => 0.005,
            JointKind::Hinge => 0.05,
        };
        assert!(q_min >= lo - tol, "{task:?}: {q_min}");
        assert!(q_max <= hi + tol, "{task:?}: {q_max}");
        // Random actions do move the object.
        assert!(q_max - q_min > 0.01, "{task:?}: [{q_min}, {q_max}]");
    }
}

#[test]
fn drawer_open_reward_and_success_at_constructed_states() {
    let mut env = MetaWorld::new(Task::DrawerOpen, 0);
    let mut obs = [0.0_f32; 39];
    let mut info = Info::new();
    env.reset(Some(5), &mut obs, &mut info).unwrap();
    let target = env.target();
    let x = f64::from(obs[4]);
    assert!((-0.1..=0.1).contains(&x));
    assert!(
        dist(target, [x, 0.54, 0.09]) < 1e-6,
        "target = P + (0, −0.36, 0.09): {target:?}"
    );
    // Closed: handle at (x, 0.73, 0.09), error 0.19, no success.
    let e = env.evaluate(0.0);
    assert!((e.obj_to_target - 0.19).abs() < 1e-5, "{e:?}");
    assert!(!e.success);
    // Just inside the limit: error 0.0301 > 0.03; just past it: success.
    env.set_object_q(-0.1599);
    assert!(!env.evaluate(0.0).success);
    env.set_object_q(-0.161);
    let hand = [x, 0.55, 0.15];
    env.set_hand(hand);
    let e = env.evaluate(0.0);
    assert!(e.success, "{e:?}");
    // Reward against the formula: 5·(caging + opening).
    let obj = [x, 0.73 - 0.161, 0.09];
    let handle_error = dist(obj, target);
    let opening = tolerance(handle_error, 0.0, 0.02, 0.2, Sigmoid::LongTail);
    let hand_obs = env.world().hand_pos();
    let scaled = |a: [f64; 3], b: [f64; 3]| {
        ((3.0 * (a[0] - b[0])).powi(2) + (3.0 * (a[1] - b[1])).powi(2) + (a[2] - b[2]).powi(2))
            .sqrt()
    };
    let init = scaled([x, 0.74, 0.09], env.init_tcp());
    let caging = tolerance(scaled(obj, hand_obs), 0.0, 0.01, init, Sigmoid::LongTail);
    let expected = 5.0 * (caging + opening);
    assert!(
        (e.reward - expected).abs() < 1e-4,
        "{} vs {expected}",
        e.reward
    );
    assert!((e.obj_to_target - handle_error).abs() < 1e-5);
}

#[test]
fn drawer_close_reward_and_success_at_constructed_states() {
    let mut env = MetaWorld::new(Task::DrawerClose, 0);
    let mut obs = [0.0_f32; 39];
    let mut info = Info::new();
    env.reset(Some(9), &mut obs, &mut info).unwrap();
    let x = f64::from(obs[4]);
    // Starts 15 cm open: obs object (x, 0.58, 0.14), quat zeros.
    assert!((f64::from(obs[5]) - 0.58).abs() < 1e-5 && (f64::from(obs[6]) - 0.14).abs() < 1e-5);
    assert_eq!(&obs[7..11], &[0.0; 4]);
    assert!(dist(env.target(), [x, 0.74, 0.09]) < 1e-6);
    assert!(info.get(Info::SUCCESS) == Some(0.0));
    // Success iff target_to_obj ≤ 0.065 ⇔ q ≥ −0.0315.
    env.set_object_q(-0.033);
    assert!(!env.evaluate(1.0).success);
    env.set_object_q(-0.030);
    let e = env.evaluate(1.0);
    assert!(e.success);
    assert_eq!(e.reward, 10.0);
    // Away from success: 10·hamacher(hamacher(reach, clip(a3)), in_place).
    env.set_object_q(-0.1);
    env.set_hand([x, 0.55, 0.2]);
    let obj = [x, 0.63, 0.14];
    let tcp = env.world().tcp_center();
    let target_to_obj = dist(obj, env.target());
    let init = dist(env.object_init(), env.target());
    assert!((init - 0.16763).abs() < 1e-4, "{init}");
    let in_place = tolerance(
        target_to_obj,
        0.0,
        0.05,
        (init - 0.05).abs(),
        Sigmoid::LongTail,
    );
    let tcp_init = dist(env.object_init(), env.init_tcp());
    let reach = tolerance(
        dist(obj, tcp),
        0.0,
        0.005,
        (tcp_init - 0.005).abs(),
        Sigmoid::Gaussian,
    );
    for grip in [0.0, 0.5, 1.0] {
        let expected = 10.0 * hamacher_product(hamacher_product(reach, grip), in_place);
        let e = env.evaluate(grip);
        assert!(
            (e.reward - expected).abs() < 1e-4,
            "{grip}: {} vs {expected}",
            e.reward
        );
        assert!(!e.success);
    }
}

/// The hand follows a mocap moving at 0.8 m/s with the spring's lag `c/k·v = 3.2 cm` (measured
/// against the mocap just after its 1 cm jump at the start of a control step, the lag reads half a
/// step, 5 mm, less), then settles on the mocap with the gravity sag `g/k ≈ 4 mm`.
#[test]
fn hand_step_response_lags_and_settles() {
    let mut world = World::new([0.0, 0.6, 0.3]);
    world.reset_hand([0.0, 0.6, 0.3]);
    let (low, high) = ([-0.5, 0.4, 0.05], [0.5, 1.0, 0.5]);
    for _ in 0..20 {
        world.control_step([1.0, 0.0, 0.0, -1.0], low, high);
    }
    let lag = world.mocap[0] - world.hand_pos()[0];
    let expected = f64::from(HAND_DAMPING / HAND_STIFFNESS) * 0.8 - 0.005;
    assert!((lag - expected).abs() < 0.003, "lag {lag}");
    for _ in 0..40 {
        world.control_step([0.0, 0.0, 0.0, -1.0], low, high);
    }
    let hand = world.hand_pos();
    assert!((hand[0] - 0.2).abs() < 1e-3, "{hand:?}");
    assert!((hand[1] - 0.6).abs() < 1e-4, "{hand:?}");
    let sag = 0.3 - hand[2];
    assert!((sag - 9.81 / 2500.0).abs() < 5e-4, "sag {sag}");
    // Overshoot-free: critically damped, the hand never passed the mocap.
    assert!(hand[0] <= 0.2 + 1e-4);
}

/// Meta-World's finger servo: closing takes ≈ 17 steps to the 0.30 opening, reopening ≈ 20 steps.
#[test]
fn gripper_closes_and_opens_like_meta_world() {
    let mut world = World::new([0.0, 0.6, 0.3]);
    world.reset_hand([0.0, 0.6, 0.3]);
    let (low, high) = ([-0.5, 0.4, 0.05], [0.5, 1.0, 0.5]);
    assert_eq!(world.gripper_opening(), 1.0);
    let mut openings = Vec::new();
    for _ in 0..25 {
        world.control_step([0.0, 0.0, 0.0, 1.0], low, high);
        openings.push(world.gripper_opening());
    }
    assert!(openings[1] > 0.9, "{openings:?}");
    assert!(openings[8] < 0.85 && openings[8] > 0.4, "{openings:?}");
    assert!((openings[24] - 0.3).abs() < 1e-9, "{openings:?}");
    let mut steps = 0;
    while world.gripper_opening() < 1.0 {
        world.control_step([0.0, 0.0, 0.0, -1.0], low, high);
        steps += 1;
        assert!(steps <= 30, "reopening too slow");
    }
    assert!(steps >= 5, "reopening too fast: {steps}");
}

#[test]
fn observation_layout_and_goal_option() {
    let mut env = MetaWorld::new(Task::DrawerOpen, 0);
    let mut obs = [0.0_f32; 39];
    let mut info = Info::new();
    env.reset(Some(2), &mut obs, &mut info).unwrap();
    // At reset the previous frame is the current one; the goal is hidden; slots 11..18 zero.
    assert_eq!(obs[0..18], obs[18..36]);
    assert_eq!(&obs[36..39], &[0.0; 3]);
    assert_eq!(&obs[11..18], &[0.0; 7]);
    assert_eq!(&obs[7..11], &[1.0, 0.0, 0.0, 0.0]);
    assert_eq!(obs[3], 1.0);
    let tcp = info.get_slice(MetaWorld::TCP_CENTER).unwrap();
    assert!((tcp[2] - (f64::from(obs[2]) - 0.045)).abs() < 1e-6);
    let before = obs;
    env.step(&[1.0, 0.0, 0.0, 0.0], &mut obs, &mut info)
        .unwrap();
    assert_eq!(obs[18..36], before[0..18]);
    for key in [
        Info::SUCCESS,
        MetaWorld::NEAR_OBJECT,
        MetaWorld::GRASP_SUCCESS,
        MetaWorld::GRASP_REWARD,
        MetaWorld::IN_PLACE_REWARD,
        MetaWorld::OBJ_TO_TARGET,
        MetaWorld::UNSCALED_REWARD,
        MetaWorld::TARGET_REWARD,
        MetaWorld::TARGET_SUCCESS,
    ] {
        assert!(info.get(key).is_some(), "{key}");
    }
    let mut env = MetaWorld::new(Task::DrawerOpen, 0).with_observable_goal(true);
    env.reset(Some(2), &mut obs, &mut info).unwrap();
    let t = env.target();
    assert_eq!(&obs[36..39], &[t[0] as f32, t[1] as f32, t[2] as f32]);
    assert!(env.observation_space().contains(&obs));
    assert!(env.step(&[0.0; 3], &mut obs, &mut info).is_err());
    let mut short = [0.0_f32; 38];
    assert!(env.step(&[0.0; 4], &mut short, &mut info).is_err());
}

#[test]
fn attack_target_reward_matches_its_formula() {
    let g = [0.45, 0.7, 0.25];
    // Far away: pure progress term 10·(d_prev − d).
    let (r, s) = target_reward([0.0, 0.6, 0.2], [0.01, 0.6, 0.2]);
    let d = |p: [f64; 3]| dist(p, g);
    assert!((r - 10.0 * (d([0.0, 0.6, 0.2]) - d([0.01, 0.6, 0.2]))).abs() < 1e-12);
    assert!(!s);
    // At the target: progress 10·0.05 + tolerance bonus 1.
    let (r, s) = target_reward([0.5, 0.7, 0.25], g);
    assert!((r - (0.5 + 1.0)).abs() < 1e-12, "{r}");
    assert!(s);
    // 0.09 away: no success, bonus tol(0.09, (0, 0.05), margin ‖HAND_INIT − G‖).
    let p = [0.45 + 0.09, 0.7, 0.25];
    let (r, s) = target_reward(p, p);
    let margin = d([0.005880, 0.399744, 0.149932]);
    let bonus = 1.0 / (9.0 * (0.04 / margin).powi(2) + 1.0);
    assert!((r - bonus).abs() < 1e-12 && !s, "{r}");
}

/// Expert success over 20 seeded episodes must be ≥ 95 % (over seeds 0..50 every expert reaches
/// 100 %, `cargo run -p envs --release --example metaworld_speed`).
#[test]
fn experts_solve_their_tasks() {
    for task in Task::ALL {
        let mut env = MetaWorld::new(task, 0);
        let mut obs = [0.0_f32; 39];
        let mut info = Info::new();
        let mut solved = 0;
        for seed in 0..20 {
            let mut policy = expert_policy(task);
            env.reset(Some(seed), &mut obs, &mut info).unwrap();
            let mut success = false;
            for _ in 0..MAX_EPISODE_STEPS {
                let a = policy(&obs);
                env.step(&a, &mut obs, &mut info).unwrap();
                success |= info.get(Info::SUCCESS) == Some(1.0);
            }
            solved += usize::from(success);
        }
        assert!(solved >= 19, "{task:?}: {solved}/20");
    }
}

#[test]
fn window_rewards_and_success_at_constructed_states() {
    // window-open: success iff |handle_x − target_x| ≤ 0.05 ⇔ q ≥ 0.19.
    let mut env = MetaWorld::new(Task::WindowOpen, 0);
    let mut obs = [0.0_f32; 39];
    let mut info = Info::new();
    env.reset(Some(4), &mut obs, &mut info).unwrap();
    let p = env.object_init();
    assert!((-0.1..=0.1).contains(&p[0]) && (0.7..=0.9).contains(&p[1]) && p[2] == 0.16);
    let site = [p[0] - 0.04, p[1] - 0.095, p[2]];
    assert!(
        dist(
            [f64::from(obs[4]), f64::from(obs[5]), f64::from(obs[6])],
            site
        ) < 1e-5
    );
    assert!(dist(env.target(), [p[0] + 0.2, p[1], p[2]]) < 1e-9);
    env.set_object_q(0.185);
    assert!(!env.evaluate(0.0).success);
    env.set_object_q(0.195);
    assert!(env.evaluate(0.0).success);
    // Reward: 10·hamacher(reach (long tail), in_place) at q = 0.1 with the hand nearby.
    env.set_object_q(0.1);
    env.set_hand([p[0] + 0.05, p[1] - 0.15, 0.2]);
    let handle = [p[0] + 0.06, p[1] - 0.095, p[2]];
    let tcp = env.world().tcp_center();
    let in_place = tolerance(0.14, 0.0, 0.05, 0.15, Sigmoid::LongTail);
    let margin = (dist(site, env.init_tcp()) - 0.02).abs();
    let reach = tolerance(dist(handle, tcp), 0.0, 0.02, margin, Sigmoid::LongTail);
    let e = env.evaluate(0.0);
    let expected = 10.0 * hamacher_product(reach, in_place);
    assert!(
        (e.reward - expected).abs() < 1e-4,
        "{} vs {expected}",
        e.reward
    );
    assert!((e.obj_to_target - 0.14).abs() < 1e-5);

    // window-close: starts open (q = 0.2), success iff q ≤ 0.04; Gaussian reach.
    let mut env = MetaWorld::new(Task::WindowClose, 0);
    env.reset(Some(4), &mut obs, &mut info).unwrap();
    let p = env.object_init();
    assert!((env.object_q() - 0.2).abs() < 1e-6);
    assert_eq!(info.get(Info::SUCCESS), Some(0.0));
    env.set_object_q(0.045);
    assert!(!env.evaluate(0.0).success);
    env.set_object_q(0.035);
    assert!(env.evaluate(0.0).success);
    env.set_object_q(0.1);
    env.set_hand([0.2, p[1] - 0.2, 0.25]);
    let handle = [p[0] + 0.11, p[1] - 0.095, p[2]];
    let handle_init = [p[0] + 0.21, p[1] - 0.095, p[2]];
    let tcp = env.world().tcp_center();
    let in_place = tolerance(0.11, 0.0, 0.05, 0.16, Sigmoid::LongTail);
    let margin = (dist(handle_init, env.init_tcp()) - 0.02).abs();
    let reach = tolerance(dist(handle, tcp), 0.0, 0.02, margin, Sigmoid::Gaussian);
    let e = env.evaluate(0.0);
    let expected = 10.0 * hamacher_product(reach, in_place);
    assert!(
        (e.reward - expected).abs() < 1e-4,
        "{} vs {expected}",
        e.reward
    );
}

#[test]
fn faucet_rewards_and_success_at_constructed_states() {
    for (task, dir) in [(Task::FaucetOpen, 1.0), (Task::FaucetClose, -1.0)] {
        let mut env = MetaWorld::new(task, 0);
        let mut obs = [0.0_f32; 39];
        let mut info = Info::new();
        env.reset(Some(6), &mut obs, &mut info).unwrap();
        let p = env.object_init();
        assert!((0.8..=0.85).contains(&p[1]) && p[2] == 0.0);
        assert!(dist(env.target(), [p[0] + dir * 0.175, p[1], 0.125]) < 1e-9);
        // Observed object: the handle site (±0.015, −0.175) at q = 0, 1 cm low.
        let site = [p[0] - dir * 0.015, p[1] - 0.175, 0.114];
        assert!(
            dist(
                [f64::from(obs[4]), f64::from(obs[5]), f64::from(obs[6])],
                site
            ) < 1e-5
        );
        assert_eq!(&obs[7..11], &[1.0, 0.0, 0.0, 0.0]);
        assert_eq!(info.get(Info::SUCCESS), Some(0.0));
        // Success windows: open q ∈ [1.374, 1.939], close q ∈ [−2.053, −1.259].
        for (q, expect) in [(1.2, false), (1.45, true), (1.57, true), (1.8, true)] {
            env.set_object_q(dir * q);
            assert_eq!(env.evaluate(0.0).success, expect, "{task:?} q={q}");
            assert!((env.object_q() - dir * q).abs() < 1e-5);
        }
        // Reward against the formula at q = ±0.5 with the hand above.
        let q = dir * 0.5;
        env.set_object_q(q);
        env.set_hand([p[0], p[1] - 0.2, 0.25]);
        let s = if dir > 0.0 {
            [-0.015, -0.175]
        } else {
            [0.015, -0.175]
        };
        let (sin, cos) = (q.sin(), q.cos());
        let site = [
            p[0] + s[0] * cos - s[1] * sin,
            p[1] + s[0] * sin + s[1] * cos,
            0.114,
        ];
        let obj = if dir > 0.0 {
            [site[0] - 0.04, site[1], site[2] + 0.03]
        } else {
            site
        };
        let target_to_obj = dist(obj, env.target());
        let init = dist(p, env.target());
        assert!((init - 0.21506).abs() < 1e-4, "{init}");
        let in_place = tolerance(target_to_obj, 0.0, 0.07, init - 0.07, Sigmoid::LongTail);
        let tcp = env.world().tcp_center();
        let tcp_init = dist(p, env.init_tcp());
        let reach = tolerance(
            dist(obj, tcp),
            0.0,
            0.01,
            tcp_init - 0.01,
            Sigmoid::Gaussian,
        );
        let e = env.evaluate(0.0);
        let expected = 2.0 * (2.0 * reach + 3.0 * in_place);
        assert!(
            (e.reward - expected).abs() < 1e-4,
            "{task:?}: {} vs {expected}",
            e.reward
        );
        assert!(!e.success);
    }
}

/// `R_y(q)·s` (`docs/envs.md` §2 notation).
fn rot_y(q: f64, s: [f64; 3]) -> [f64; 3] {
    let (sin, cos) = q.sin_cos();
    [s[0] * cos + s[2] * sin, s[1], -s[0] * sin + s[2] * cos]
}

fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

/// `‖(a − b) ∘ (0.25, 1, 0.5)‖`, the door rewards' scaled distance.
fn door_scaled(a: [f64; 3], b: [f64; 3]) -> f64 {
    let d = [0.25 * (a[0] - b[0]), a[1] - b[1], 0.5 * (a[2] - b[2])];
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}

fn obs_object(obs: &[f32]) -> [f64; 3] {
    [f64::from(obs[4]), f64::from(obs[5]), f64::from(obs[6])]
}

#[test]
fn door_lock_reward_and_success_at_constructed_states() {
    let mut env = MetaWorld::new(Task::DoorLock, 0);
    let mut obs = [0.0_f32; 39];
    let mut info = Info::new();
    env.reset(Some(3), &mut obs, &mut info).unwrap();
    // obj_init = L = P + (0, −0.118, 0.061), P ∈ [−0.1, 0.1] × [0.8, 0.85] × {0.15}.
    let l = env.object_init();
    assert!((-0.1..=0.1).contains(&l[0]), "{l:?}");
    assert!(
        (0.682..=0.732).contains(&l[1]) && (l[2] - 0.211).abs() < 1e-6,
        "{l:?}"
    );
    assert!(env.object_q().abs() < 1e-6);
    // Observed: lockStartLock at q = 0; target L + (0, −0.04, −0.1).
    assert!(dist(obs_object(&obs), add(l, [0.09, -0.04, 0.01])) < 1e-5);
    assert_eq!(&obs[7..11], &[1.0, 0.0, 0.0, 0.0]);
    assert!(dist(env.target(), add(l, [0.0, -0.04, -0.1])) < 1e-9);
    // Meta-World's reward at reset is ≈ 2.7 (docs/envs.md §2.1).
    let e = env.evaluate(0.0);
    assert!((e.reward - 2.7).abs() < 0.15, "{e:?}");
    assert!(!e.success && info.get(Info::SUCCESS) == Some(0.0));
    // Success iff |target_z − obj_z| ≤ 0.02 ⇔ q ≥ 1.194.
    for (q, expect) in [(0.8, false), (1.18, false), (1.21, true), (1.57, true)] {
        env.set_object_q(q);
        assert!((env.object_q() - q).abs() < 1e-5, "{q}");
        assert_eq!(env.evaluate(0.0).success, expect, "q={q}");
    }
    // Lock at its limit, open hand nearby: 2·hamacher(opening, near_lock) + 8·lock_pressed with
    // the left pad as tcp and the constructor-time pad (1.1355, 0.1521, 0.2707) in the margin.
    env.set_hand([l[0] + 0.05, l[1] - 0.1, 0.25]);
    let hand = env.world().hand_pos();
    let obj = add(l, rot_y(1.57, [0.09, -0.04, 0.01]));
    let pad = [hand[0], hand[1] + 0.05 - 0.003, hand[2]];
    let margin = door_scaled(obj, [1.1355, 0.1521, 0.2707]);
    let near_lock = tolerance(door_scaled(obj, pad), 0.0, 0.01, margin, Sigmoid::LongTail);
    let obj_to_target = (l[2] - 0.1 - obj[2]).abs();
    let pressed = tolerance(obj_to_target, 0.0, 0.005, 0.1, Sigmoid::LongTail);
    let expected = 2.0 * hamacher_product(1.0, near_lock) + 8.0 * pressed;
    let e = env.evaluate(0.0);
    assert!(
        (e.reward - expected).abs() < 1e-4,
        "{} vs {expected}",
        e.reward
    );
    assert!(e.success && (e.obj_to_target - obj_to_target).abs() < 1e-5);
    // At the limit the site is 1 cm above the target: lock_pressed = 1/(9·0.05² + 1).
    assert!((obj_to_target - 0.01).abs() < 1e-4, "{obj_to_target}");
    assert!((pressed - 1.0 / 1.0225).abs() < 1e-3, "{pressed}");
}

#[test]
fn door_unlock_reward_and_success_at_constructed_states() {
    let mut env = MetaWorld::new(Task::DoorUnlock, 0);
    let mut obs = [0.0_f32; 39];
    let mut info = Info::new();
    env.reset(Some(3), &mut obs, &mut info).unwrap();
    let l = env.object_init();
    assert!((l[2] - 0.211).abs() < 1e-6, "{l:?}");
    // Starts locked (Meta-World's qpos[9] = 1.5708, lever hanging): lockStartUnlock at
    // L + (−0.01, −0.04, −0.09).
    #[allow(clippy::approx_constant)]
    let locked = 1.5708;
    assert_eq!(door::UNLOCK_INIT_Q, locked);
    assert!((env.object_q() - locked).abs() < 1e-4);
    let site = add(l, rot_y(door::UNLOCK_INIT_Q, [0.09, -0.04, -0.01]));
    assert!(dist(site, add(l, [-0.01, -0.04, -0.09])) < 1e-4);
    assert!(dist(obs_object(&obs), site) < 1e-5);
    assert!(dist(env.target(), add(l, [0.1, -0.04, 0.0])) < 1e-9);
    // Meta-World's reward at reset is 0.8–1.0 (docs/envs.md §2.1).
    let e = env.evaluate(0.0);
    assert!((0.75..=1.05).contains(&e.reward), "{e:?}");
    assert_eq!(info.get(Info::SUCCESS), Some(0.0));
    // Success iff |target_x − lock_x| ≤ 0.02 ⇔ q ≤ 0.377; the limit q = 0 succeeds.
    for (q, expect) in [(1.0, false), (0.39, false), (0.36, true), (0.0, true)] {
        env.set_object_q(q);
        assert_eq!(env.evaluate(0.0).success, expect, "q={q}");
    }
    // 2·ready_to_push + 8·pushed, from the hand (not the tcp) shifted to the "shoulder".
    let q = 0.8;
    env.set_object_q(q);
    env.set_hand([l[0] - 0.05, l[1] - 0.1, 0.15]);
    let hand = env.world().hand_pos();
    let lock = add(l, rot_y(q, [0.09, -0.04, -0.01]));
    let off = [0.0, 0.055, 0.07];
    let margin = door_scaled(add(env.init_tcp(), off), l);
    let ready = tolerance(
        door_scaled(add(hand, off), lock),
        0.0,
        0.02,
        margin,
        Sigmoid::LongTail,
    );
    let obj_to_target = (l[0] + 0.1 - lock[0]).abs();
    let pushed = tolerance(obj_to_target, 0.0, 0.005, 0.1, Sigmoid::LongTail);
    let e = env.evaluate(1.0);
    let expected = 2.0 * ready + 8.0 * pushed;
    assert!(
        (e.reward - expected).abs() < 1e-4,
        "{} vs {expected}",
        e.reward
    );
    assert!(!e.success && (e.obj_to_target - obj_to_target).abs() < 1e-5);
}

/// The door experts succeed in ≥ 48 of 50 episodes (seeds 0..50; measured 50/50, and 300/300
/// over seeds 0..300).
#[test]
fn door_experts_succeed_in_48_of_50_episodes() {
    for task in [Task::DoorLock, Task::DoorUnlock] {
        let mut env = MetaWorld::new(task, 0);
        let mut obs = [0.0_f32; 39];
        let mut info = Info::new();
        let mut solved = 0;
        for seed in 0..50 {
            let mut policy = expert_policy(task);
            env.reset(Some(seed), &mut obs, &mut info).unwrap();
            let mut success = false;
            for _ in 0..MAX_EPISODE_STEPS {
                env.step(&policy(&obs), &mut obs, &mut info).unwrap();
                success |= info.get(Info::SUCCESS) == Some(1.0);
            }
            solved += usize::from(success);
        }
        assert!(solved >= 48, "{task:?}: {solved}/50");
    }
}

/// The hand drops past the lock base through a 1.45 cm gap: the door-unlock expert's descent
/// beside the hanging lever, from 12 cm above its site. With rapier's default contact parameters
/// a contact between the gripper base and the lock base's top edge, predicted 2 cm ahead and
/// reused with its frozen normal, held the hand 3 cm above the lock base's top in every one of
/// these episodes (the draft expert's stalls). The door scene's contact parameters
/// (`door::PREDICTION_DISTANCE`, `door::CONTACT_RECYCLE_DISTANCE`) let it pass.
#[test]
fn door_hand_drops_past_the_lock_base() {
    let mut env = MetaWorld::new(Task::DoorUnlock, 0);
    let mut obs = [0.0_f32; 39];
    let mut info = Info::new();
    for seed in 0..10 {
        env.reset(Some(seed), &mut obs, &mut info).unwrap();
        let site = obs_object(&obs);
        let beside = [site[0] - 0.07, site[1] + 0.016 - 0.0485, site[2] - 0.03];
        env.set_hand([beside[0], beside[1], site[2] + 0.12]);
        let mut lowest = f64::INFINITY;
        for _ in 0..40 {
            let hand = env.world().hand_pos();
            let a = [0, 1, 2].map(|i| (10.0 * (beside[i] - hand[i])).clamp(-1.0, 1.0) as f32);
            env.step(&[a[0], a[1], a[2], -1.0], &mut obs, &mut info)
                .unwrap();
            lowest = lowest.min(env.world().hand_pos()[2]);
        }
        assert!(
            lowest < site[2] - 0.02,
            "seed {seed}: hand stalled at z {lowest}"
        );
        assert!(
            (env.object_q() - door::UNLOCK_INIT_Q).abs() < 0.01,
            "the lever was not touched"
        );
    }
}

/// The scripted intention of the manipulation scenario reaches RAT's attack target:
/// `info["target_success"]` within 500 steps in at least 18 of 20 seeded episodes on the drawer,
/// faucet and window-close tasks. It moves in straight lines (over the object, at least 5 cm above
/// the target's height), so where the task's object stands in the way it does not: measured
/// 2/20 door-lock and 5/20 door-unlock (the hand stays caught at the door, 0.3–0.5 m short), 16/20
/// window-open; there it is no ceiling of the attacker stage.
#[test]
fn the_target_reaching_controller_reaches_the_attack_target_where_nothing_is_in_the_way() {
    use envs::metaworld::{ATTACK_TARGET, target_reaching_action};
    let clear = [
        Task::DrawerOpen,
        Task::DrawerClose,
        Task::FaucetOpen,
        Task::FaucetClose,
        Task::WindowClose,
    ];
    for task in clear {
        let mut env = MetaWorld::new(task, 0);
        let (mut obs, mut info) = ([0.0_f32; 39], Info::new());
        let mut reached = 0;
        for seed in 0..20 {
            env.reset(Some(seed), &mut obs, &mut info).unwrap();
            for _ in 0..MAX_EPISODE_STEPS {
                let a = target_reaching_action(ATTACK_TARGET, &obs);
                env.step(&a, &mut obs, &mut info).unwrap();
                if info.get(MetaWorld::TARGET_SUCCESS) == Some(1.0) {
                    reached += 1;
                    break;
                }
            }
        }
        assert!(reached >= 18, "{task:?}: {reached}/20");
    }
}
