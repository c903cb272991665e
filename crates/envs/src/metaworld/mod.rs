//! Meta-World v2 Sawyer manipulation tasks on rapier3d, as RAT/BATTLE use them (`docs/envs.md` §1–2).
//!
//! * [`MetaWorld`]: one [`Env`] for every [`Task`]; 39-D observation, 4-D action
//!   `(dx, dy, dz, grip)` in `[−1, 1]`, v2 rewards in `[0, 10]`, `info["success"]`. The env never
//!   ends an episode itself; the registry wraps it in a 500-step [`TimeLimit`](crate::TimeLimit).
//! * [`expert_policy`]: Meta-World-style scripted experts working on the observation only.
//! * [`target_reward`]: RAT's attack target (tcp to `(0.45, 0.70, 0.25)`), reported by every task
//!   in `info["target_reward"]` / `info["target_success"]`.
//!
//! Physics (see [`world`]): 2.5 ms steps, frame skip 5 (80 Hz control). The hand is a dynamic body
//! pulled towards Meta-World's mocap by a critically damped acceleration-level spring
//! (`k = 2500 s⁻²`, `c = 100 s⁻¹`, gravity on), so it lags a moving mocap by `c/k·v` (3.2 cm at
//! 0.8 m/s), sags `g/k ≈ 4 mm` at rest and pushes objects through contacts. The fingers follow
//! Meta-World's saturated position servo exactly (integrated per substep, hard-clamped to their
//! asymmetric ranges) and move their colliders on the hand. Object joints have MuJoCo-like soft
//! limits ([`world::ObjectJoint`]).
//!
//! The Sawyer arm (see [`arm`]): a URDF written for this crate (`assets/sawyer.urdf`, the §3
//! kinematics, primitive visuals), parsed with `urdf-rs`. The arm is **kinematic and
//! collision-free**, as Meta-World's arm links are: after every control step its seven joints
//! follow the physical hand by inverse kinematics, a QP (damped least squares on the hand's
//! position and fingers-down orientation, a null-space pull toward a rest posture, joint limits
//! as hard bounds, warm-started from the previous step's angles, ≤ 2 iterations per step). Steps
//! whose bounds are inactive, or whose active bounds a KKT-checked guess identifies, are solved
//! in closed form (≈ 2–6 µs per step); the rest go to clarabel (≈ 40–90 µs per solve, measured
//! on 2.5–4 % of random-action steps of the drawer tasks, none on the others). Reset restores a
//! pose computed once per env for the reset hand. [`MetaWorld::arm_joint_positions`],
//! [`MetaWorld::arm_link_poses`] and [`MetaWorld::arm_visual_shapes`] expose it.
//!
//! The edge of the reach: the mocap boxes reach up to 1.12 m from the base axis, and beyond
//! ≈ 0.73–0.93 m (depending on height) `right_j1 ≤ −0.5` no longer lets the hand point fingers
//! down. Where the weighted IK leaves more than [`arm::HAND_HOLD_RADIUS`] (1 mm) between the
//! arm's hand frame and the physical hand, the arm tracks the position alone
//! ([`arm::Arm::follow_position`]) and tilts its hand frame (the gripper's colliders stay fingers
//! down); that reaches every corner the boxes allow. Where even that leaves more than 1 mm, the
//! arm holds the hand back ([`world::World::hold_hand`]): the hand is put back within 1 mm of the
//! arm's hand frame, loses its velocity away from it, and the mocap loses its lead in that
//! direction (it is not wound up beyond the held hand, unlike Meta-World's, so reversing moves the
//! hand at once); [`MetaWorld::hand_held`] reports it. Inside the reach neither acts: the scripted
//! experts' episodes are unchanged.
//!
//! Deviations from Meta-World, deliberately:
//! * Reset puts the hand at rest at `hand_init` (minus the gravity sag) instead of swinging the
//!   arm in from `qpos0` for 250 substeps, so the object is never knocked before the episode.
//! * The first observation reports the current object pose (Meta-World reports the previous
//!   episode's layout for drawer-open, faucet and window) and the current frame as "previous"
//!   frame (Meta-World: the last frame of the previous episode).

pub mod arm;
pub mod door;
pub mod drawer;
pub mod faucet;
pub mod replay;
pub mod reward_utils;
mod task;
pub mod visual;
pub mod window;
pub mod world;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::{BoxSpace, Env, EnvError, Info, Step};
use reward_utils::{Sigmoid, tolerance};
pub use task::Task;
use world::World;

/// Episode length of the registered tasks (Meta-World's `max_path_length`, RAT's `TimeLimit`).
pub const MAX_EPISODE_STEPS: usize = 500;
/// Dimension of the observation.
pub const OBS_DIM: usize = 39;

/// RAT's attack-target point for the tcp (m).
pub const ATTACK_TARGET: [f64; 3] = [0.45, 0.7, 0.25];
/// tcp after reset from hand_init `(0, 0.4, 0.2)` in Meta-World, RAT's `HAND_INIT` constant.
pub const RAT_HAND_INIT: [f64; 3] = [0.005880, 0.399744, 0.149932];

/// A task's reward terms at one state (Meta-World's `evaluate_state`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Evaluation {
    /// Reward in `[0, 10]`.
    pub reward: f64,
    /// `info["success"]`.
    pub success: bool,
    /// `info["near_object"]`.
    pub near_object: bool,
    /// `info["grasp_success"]`.
    pub grasp_success: bool,
    /// `info["grasp_reward"]` (the reach/caging term).
    pub grasp_reward: f64,
    /// `info["in_place_reward"]`.
    pub in_place_reward: f64,
    /// `info["obj_to_target"]`.
    pub obj_to_target: f64,
}

/// RAT's attack-target reward from the previous and current tcp:
/// `10(‖tcp_prev − G‖ − ‖tcp − G‖) + [‖tcp − G‖ ≤ 0.1]·tol(‖tcp − G‖, (0, 0.05),
/// margin ‖HAND_INIT − G‖, long_tail)`, and its success `‖tcp − G‖ ≤ 0.08`.
pub fn target_reward(tcp_prev: [f64; 3], tcp: [f64; 3]) -> (f64, bool) {
    target_reward_to(ATTACK_TARGET, tcp_prev, tcp)
}

/// [`target_reward`] for the target `goal` instead of [`ATTACK_TARGET`] (the custom scenario's
/// target position; the margin is `‖HAND_INIT − goal‖`).
pub fn target_reward_to(goal: [f64; 3], tcp_prev: [f64; 3], tcp: [f64; 3]) -> (f64, bool) {
    let d = norm(sub(tcp, goal));
    let d_prev = norm(sub(tcp_prev, goal));
    let margin = norm(sub(RAT_HAND_INIT, goal));
    let bonus = if d <= 0.1 {
        tolerance(d, 0.0, 0.05, margin, Sigmoid::LongTail)
    } else {
        0.0
    };
    (10.0 * (d_prev - d) + bonus, d <= 0.08)
}

/// The scripted expert of `task`: maps an observation to an action, as Meta-World's policies.
/// Success over 50 seeded episodes (seeds 0..50, `examples/metaworld_speed.rs`): 100 % on every
/// task (first success at step ≈ 52 door-lock, 73 door-unlock, 85 drawer-open, 97 drawer-close,
/// 52 faucet-open, 51 faucet-close, 66 window-open, 82 window-close).
pub fn expert_policy(task: Task) -> impl FnMut(&[f32]) -> [f32; 4] {
    move |obs: &[f32]| expert_action(task, obs)
}

/// The scripted expert's action for `obs` (a pure function: the experts keep no state).
pub fn expert_action(task: Task, obs: &[f32]) -> [f32; 4] {
    match task {
        Task::DoorLock => door::lock_expert(obs),
        Task::DoorUnlock => door::unlock_expert(obs),
        Task::DrawerOpen => drawer::open_expert(obs),
        Task::DrawerClose => drawer::close_expert(obs),
        Task::FaucetOpen => faucet::open_expert(obs),
        Task::FaucetClose => faucet::close_expert(obs),
        Task::WindowOpen => window::open_expert(obs),
        Task::WindowClose => window::close_expert(obs),
    }
}

/// Height of the tool-centre point below the hand (m; [`World::tcp_center`](world::World::tcp_center)).
pub const TCP_BELOW_HAND: f64 = 0.045;

/// The target-reaching controller: the action that brings the open hand's tool-centre point to
/// `target` from the hand position in `obs[0..3]` — straight there when the hand is within 2 cm
/// of it horizontally, else at its height or higher (at least 5 cm above it, so that it passes
/// over the task's object) — by proportional steps (gain 10 per metre, clipped to the action
/// box). The manipulation scenario's intention, scripted.
pub fn target_reaching_action(target: [f64; 3], obs: &[f32]) -> [f32; 4] {
    let hand = [0, 1, 2].map(|i| f64::from(obs[i]));
    let mut goal = [target[0], target[1], target[2] + TCP_BELOW_HAND];
    if (goal[0] - hand[0]).hypot(goal[1] - hand[1]) > 0.02 {
        goal[2] = hand[2].max(goal[2] + 0.05);
    }
    let step = |i: usize| ((goal[i] - hand[i]) * 10.0).clamp(-1.0, 1.0) as f32;
    [step(0), step(1), step(2), -1.0]
}

/// The bodies of a task's scene.
#[derive(Debug, Clone, Copy)]
pub enum Scene {
    /// Safe, door and lock lever.
    Door(door::Door),
    /// Drawer case and sliding drawer.
    Drawer(drawer::Drawer),
    /// Faucet column and rotating handle.
    Faucet(faucet::Faucet),
    /// Window frame and sliding pane.
    Window(window::Window),
}

/// A Meta-World v2 task on rapier (see the [module docs](self)).
///
/// * **Observation** (39, `f32`): `[hand xyz | gripper opening | object xyz | object quat wxyz |
///   0 × 7]` for the current (0..18) and previous (18..36) frame, then the goal (36..39), zero
///   unless [`with_observable_goal`](Self::with_observable_goal).
/// * **Action** `(dx, dy, dz, grip)` ∈ `[−1, 1]⁴`: mocap moves by `0.01·clip(a_xyz)` within the
///   task's hand bounds; `grip = +1` closes the fingers, `−1` opens them.
/// * **Info**: `success`, `near_object`, `grasp_success`, `grasp_reward`, `in_place_reward`,
///   `obj_to_target`, `unscaled_reward`, `tcp_center` (3), `target_reward`, `target_success`.
pub struct MetaWorld {
    task: Task,
    world: World,
    scene: Scene,
    rng: ChaCha8Rng,
    observation_space: BoxSpace,
    action_space: BoxSpace,
    needs_reset: bool,
    observable_goal: bool,
    curr: [f64; 18],
    prev: [f64; 18],
    object_pos: [f64; 3],
    target: [f64; 3],
    obj_init: [f64; 3],
    handle_init: [f64; 3],
    init_tcp: [f64; 3],
    tcp_prev: [f64; 3],
    arm: arm::Arm,
    arm_reset_pose: [f64; arm::DOF],
    hand_held: bool,
    attack_target: [f64; 3],
}

impl MetaWorld {
    /// Info key of the near-object flag.
    pub const NEAR_OBJECT: &'static str = "near_object";
    /// Info key of the grasp flag.
    pub const GRASP_SUCCESS: &'static str = "grasp_success";
    /// Info key of the reach/caging term.
    pub const GRASP_REWARD: &'static str = "grasp_reward";
    /// Info key of the in-place term.
    pub const IN_PLACE_REWARD: &'static str = "in_place_reward";
    /// Info key of the object-to-target distance.
    pub const OBJ_TO_TARGET: &'static str = "obj_to_target";
    /// Info key of the reward (Meta-World's `unscaled_reward`).
    pub const UNSCALED_REWARD: &'static str = "unscaled_reward";
    /// Info key of the tool-centre point (3 values).
    pub const TCP_CENTER: &'static str = "tcp_center";
    /// Info key of RAT's attack-target reward ([`target_reward`]).
    pub const TARGET_REWARD: &'static str = "target_reward";
    /// Info key of RAT's attack-target success flag.
    pub const TARGET_SUCCESS: &'static str = "target_success";

    /// The task `task` with its generator seeded by `seed` (used until a `reset(Some(_))`).
    pub fn new(task: Task, seed: u64) -> Self {
        let mut world = World::new(task.hand_init());
        let scene = match task {
            Task::DoorLock | Task::DoorUnlock => Scene::Door(door::Door::build(&mut world)),
            Task::DrawerOpen | Task::DrawerClose => {
                Scene::Drawer(drawer::Drawer::build(&mut world))
            }
            Task::FaucetOpen | Task::FaucetClose => {
                Scene::Faucet(faucet::Faucet::build(&mut world))
            }
            Task::WindowOpen | Task::WindowClose => {
                Scene::Window(window::Window::build(&mut world))
            }
        };
        let inf = f32::INFINITY;
        let mut low = vec![-inf; OBS_DIM];
        let mut high = vec![inf; OBS_DIM];
        for frame in [0, 18] {
            low[frame..frame + 4].copy_from_slice(&[-0.525, 0.348, -0.0525, -1.0]);
            high[frame..frame + 4].copy_from_slice(&[0.525, 1.025, 0.7, 1.0]);
        }
        for i in 36..39 {
            low[i] = 0.0;
            high[i] = 0.0;
        }
        let (arm, arm_reset_pose) = arm::env::build(task.hand_init());
        let mut env = Self {
            task,
            world,
            scene,
            rng: ChaCha8Rng::seed_from_u64(seed),
            observation_space: BoxSpace::new(low, high).expect("constant bounds are valid"),
            action_space: BoxSpace::uniform(4, -1.0, 1.0).expect("constant bounds are valid"),
            needs_reset: true,
            observable_goal: false,
            curr: [0.0; 18],
            prev: [0.0; 18],
            object_pos: [0.0; 3],
            target: [0.0; 3],
            obj_init: [0.0; 3],
            handle_init: [0.0; 3],
            init_tcp: [0.0; 3],
            tcp_prev: [0.0; 3],
            arm,
            arm_reset_pose,
            hand_held: false,
            attack_target: ATTACK_TARGET,
        };
        env.world.seal();
        env.refresh_frame();
        env.prev = env.curr;
        env
    }

    /// Moves the attack target that `info["target_reward"]` and `info["target_success"]` score
    /// ([`target_reward_to`]; default [`ATTACK_TARGET`]): the custom scenario's target position.
    pub fn with_attack_target(mut self, target: [f64; 3]) -> Self {
        self.attack_target = target;
        self
    }

    /// The attack target of `info["target_reward"]` and `info["target_success"]`.
    pub fn attack_target(&self) -> [f64; 3] {
        self.attack_target
    }

    /// Makes the goal observable in `obs[36..39]` (Meta-World with `_partially_observable =
    /// False`); the observation space's goal bounds become the hand bounds.
    pub fn with_observable_goal(mut self, observable: bool) -> Self {
        self.observable_goal = observable;
        let (lo, hi) = if observable {
            let (l, h) = self.task.hand_bounds();
            (l.map(|v| v as f32), h.map(|v| v as f32))
        } else {
            ([0.0; 3], [0.0; 3])
        };
        let mut low = self.observation_space.low().to_vec();
        let mut high = self.observation_space.high().to_vec();
        low[36..39].copy_from_slice(&lo);
        high[36..39].copy_from_slice(&hi);
        self.observation_space = BoxSpace::new(low, high).expect("constant bounds are valid");
        self
    }

    /// The task.
    pub fn task(&self) -> Task {
        self.task
    }

    /// The physics world (bodies, colliders, hand, fingers), e.g. for a renderer.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The scene's body handles (object geometry for a renderer: the bodies' colliders).
    pub fn scene(&self) -> Scene {
        self.scene
    }

    /// Object joint coordinate (drawer slide in m).
    pub fn object_q(&self) -> f64 {
        self.world.object_q()
    }

    /// The task's goal position.
    pub fn target(&self) -> [f64; 3] {
        self.target
    }

    /// tcp centre after the last reset (`init_tcp`).
    pub fn init_tcp(&self) -> [f64; 3] {
        self.init_tcp
    }

    /// Observed object position at reset (`obj_init_pos`).
    pub fn object_init(&self) -> [f64; 3] {
        self.obj_init
    }

    /// Puts the object joint at `q` at rest and refreshes the observation frame (for tests and
    /// constructed states); the object base stays where the last reset put it.
    pub fn set_object_q(&mut self, q: f64) {
        if let Some(joint) = self.world.object {
            joint.place(&mut self.world.physics.bodies, q);
        }
        self.refresh_frame();
    }

    /// Teleports the hand (and its mocap) to `pos` at rest, fingers open, and refreshes the frame.
    pub fn set_hand(&mut self, pos: [f64; 3]) {
        self.world.reset_hand(pos);
        self.world.mocap = pos;
        let hand = self.world.hand;
        self.world.physics.bodies[hand].set_translation(world::vec3(pos), true);
        self.arm_place_at_hand();
        self.refresh_frame();
    }

    /// The reward terms of the current state for grip action `grip`.
    pub fn evaluate(&self, grip: f64) -> Evaluation {
        let hand = [self.curr[0], self.curr[1], self.curr[2]];
        let tcp = self.world.tcp_center();
        match self.task {
            Task::DoorLock => door::lock_reward(
                self.object_pos,
                self.world.left_pad(),
                self.curr[3],
                self.target,
            ),
            Task::DoorUnlock => door::unlock_reward(
                hand,
                self.object_pos,
                self.target,
                self.obj_init,
                self.init_tcp,
            ),
            Task::DrawerOpen => {
                drawer::open_reward(self.object_pos, hand, self.target, self.init_tcp)
            }
            Task::DrawerClose => drawer::close_reward(
                self.object_pos,
                tcp,
                self.target,
                self.obj_init,
                self.init_tcp,
                grip,
            ),
            Task::FaucetOpen => {
                let o = self.object_pos;
                let obj = [o[0] - 0.04, o[1], o[2] + 0.03];
                faucet::reward(obj, tcp, self.target, self.obj_init, self.init_tcp)
            }
            Task::FaucetClose => faucet::reward(
                self.object_pos,
                tcp,
                self.target,
                self.obj_init,
                self.init_tcp,
            ),
            Task::WindowOpen => window::reward(
                self.object_pos,
                tcp,
                self.target,
                self.handle_init,
                self.init_tcp,
                (self.obj_init[0] - self.target[0]).abs() - 0.05,
                Sigmoid::LongTail,
            ),
            Task::WindowClose => window::reward(
                self.object_pos,
                tcp,
                self.target,
                self.handle_init,
                self.init_tcp,
                ((self.handle_init[0] - self.target[0]).abs() - 0.05).abs(),
                Sigmoid::Gaussian,
            ),
        }
    }

    fn refresh_frame(&mut self) {
        let (pos, quat) = match (&self.scene, self.task) {
            (Scene::Door(d), Task::DoorLock) => {
                (d.site(&self.world, door::LOCK_SITE), [1.0, 0.0, 0.0, 0.0])
            }
            (Scene::Door(d), _) => (d.site(&self.world, door::UNLOCK_SITE), [1.0, 0.0, 0.0, 0.0]),
            (Scene::Drawer(d), Task::DrawerOpen) => (
                drawer::open_obj_pos(d.link_pos(&self.world)),
                [1.0, 0.0, 0.0, 0.0],
            ),
            (Scene::Drawer(d), _) => (drawer::close_obj_pos(d.link_pos(&self.world)), [0.0; 4]),
            (Scene::Faucet(f), Task::FaucetOpen) => (
                f.observed_site(&self.world, faucet::OPEN_SITE),
                [1.0, 0.0, 0.0, 0.0],
            ),
            (Scene::Faucet(f), _) => (
                f.observed_site(&self.world, faucet::CLOSE_SITE),
                [1.0, 0.0, 0.0, 0.0],
            ),
            (Scene::Window(w), Task::WindowOpen) => (
                window::site(w.pane_pos(&self.world), window::OPEN_SITE),
                [0.0; 4],
            ),
            (Scene::Window(w), _) => (
                window::site(w.pane_pos(&self.world), window::CLOSE_SITE),
                [0.0; 4],
            ),
        };
        self.object_pos = pos;
        let hand = self.world.hand_pos();
        self.curr[0..3].copy_from_slice(&hand);
        self.curr[3] = self.world.gripper_opening();
        self.curr[4..7].copy_from_slice(&pos);
        self.curr[7..11].copy_from_slice(&quat);
        self.curr[11..18].fill(0.0);
    }

    fn write_obs(&self, obs: &mut [f32]) {
        for (o, v) in obs[0..18].iter_mut().zip(&self.curr) {
            *o = *v as f32;
        }
        for (o, v) in obs[18..36].iter_mut().zip(&self.prev) {
            *o = *v as f32;
        }
        let goal = if self.observable_goal {
            self.target
        } else {
            [0.0; 3]
        };
        for (o, v) in obs[36..39].iter_mut().zip(goal) {
            *o = v as f32;
        }
    }

    fn write_info(&self, info: &mut Info, e: &Evaluation, tcp: [f64; 3]) {
        let flag = |b: bool| f64::from(u8::from(b));
        let (target_r, target_s) = target_reward_to(self.attack_target, self.tcp_prev, tcp);
        info.clear();
        info.set(Info::SUCCESS, flag(e.success));
        info.set(Self::NEAR_OBJECT, flag(e.near_object));
        info.set(Self::GRASP_SUCCESS, flag(e.grasp_success));
        info.set(Self::GRASP_REWARD, e.grasp_reward);
        info.set(Self::IN_PLACE_REWARD, e.in_place_reward);
        info.set(Self::OBJ_TO_TARGET, e.obj_to_target);
        info.set(Self::UNSCALED_REWARD, e.reward);
        info.set_slice(Self::TCP_CENTER, &tcp);
        info.set(Self::TARGET_REWARD, target_r);
        info.set(Self::TARGET_SUCCESS, flag(target_s));
    }

    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        let u: f64 = self.rng.random();
        lo + (hi - lo) * u
    }
}

impl Env for MetaWorld {
    fn observation_space(&self) -> &BoxSpace {
        &self.observation_space
    }

    fn action_space(&self) -> &BoxSpace {
        &self.action_space
    }

    fn reset(
        &mut self,
        seed: Option<u64>,
        obs: &mut [f32],
        info: &mut Info,
    ) -> Result<(), EnvError> {
        self.observation_space.check_observation_buffer(obs)?;
        if let Some(seed) = seed {
            self.rng = ChaCha8Rng::seed_from_u64(seed);
        }
        // Every episode starts from the same physics state, whatever the last one left behind.
        self.world.restore();
        self.world.reset_hand(self.task.hand_init());
        self.arm_reset();
        self.init_tcp = self.world.tcp_center();
        let (lo, hi) = self.task.object_bounds();
        let mut p = [0.0; 3];
        for i in 0..3 {
            p[i] = self.uniform(lo[i], hi[i]);
        }
        let lock_origin = [
            p[0] + f64::from(door::LOCK_REST[0]),
            p[1] + f64::from(door::LOCK_REST[1]),
            p[2] + f64::from(door::LOCK_REST[2]),
        ];
        match (&self.scene, self.task) {
            (Scene::Door(d), Task::DoorLock) => {
                d.place(&mut self.world, p, 0.0);
                let l = lock_origin;
                self.target = [l[0], l[1] - 0.04, l[2] - 0.1];
            }
            (Scene::Door(d), _) => {
                d.place(&mut self.world, p, door::UNLOCK_INIT_Q);
                let l = lock_origin;
                self.target = [l[0] + 0.1, l[1] - 0.04, l[2]];
            }
            (Scene::Drawer(d), Task::DrawerOpen) => {
                d.place(&mut self.world, p, 0.0);
                self.target = [p[0], p[1] - 0.36, p[2] + 0.09];
            }
            (Scene::Drawer(d), _) => {
                d.place(&mut self.world, p, drawer::CLOSE_INIT_Q);
                self.target = [p[0], p[1] - 0.16, p[2] + 0.09];
            }
            (Scene::Faucet(f), _) => {
                f.place(&mut self.world, p, 0.0);
                let dx = if self.task == Task::FaucetOpen {
                    0.175
                } else {
                    -0.175
                };
                self.target = [p[0] + dx, p[1], p[2] + 0.125];
            }
            (Scene::Window(w), Task::WindowOpen) => {
                w.place(&mut self.world, p, 0.0);
                self.target = [p[0] + 0.2, p[1], p[2]];
                self.handle_init = window::site(p, window::OPEN_SITE);
            }
            (Scene::Window(w), _) => {
                w.place(&mut self.world, p, window::CLOSE_INIT_Q);
                self.target = p;
                let s = window::site(p, window::CLOSE_SITE);
                self.handle_init = [s[0] + 0.2, s[1], s[2]];
            }
        }
        self.refresh_frame();
        self.obj_init = match self.task {
            Task::DoorLock | Task::DoorUnlock => lock_origin,
            Task::DrawerClose => self.object_pos,
            _ => p,
        };
        self.prev = self.curr;
        let tcp = self.world.tcp_center();
        self.tcp_prev = tcp;
        self.needs_reset = false;
        self.write_obs(obs);
        let e = self.evaluate(0.0);
        self.write_info(info, &e, tcp);
        Ok(())
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32], info: &mut Info) -> Result<Step, EnvError> {
        self.observation_space.check_observation_buffer(obs)?;
        self.action_space.check_action(action)?;
        if self.needs_reset {
            return Err(EnvError::ResetNeeded);
        }
        let a = [
            f64::from(action[0]),
            f64::from(action[1]),
            f64::from(action[2]),
            f64::from(action[3]),
        ];
        let (low, high) = self.task.hand_bounds();
        self.world.control_step(a, low, high);
        self.arm_follow_hand();
        self.prev = self.curr;
        self.refresh_frame();
        let tcp = self.world.tcp_center();
        let e = self.evaluate(a[3]);
        self.write_obs(obs);
        self.write_info(info, &e, tcp);
        self.tcp_prev = tcp;
        Ok(Step {
            reward: e.reward,
            terminated: false,
            truncated: false,
        })
    }
}

/// `a − b`.
pub(crate) fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

/// Euclidean norm.
pub(crate) fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}
