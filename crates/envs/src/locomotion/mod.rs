//! Gym's planar locomotion tasks on rapier: `half-cheetah` (`HalfCheetah-v3/v4`) and `walker2d`
//! (`Walker2d-v3/v4`), with their 17-D observations, rewards, termination and reset noise
//! (`docs/envs.md` §4; the rapier equivalents of MuJoCo's features in §5 and §6).
//!
//! Both are one [`Locomotion`] env over a [`PlanarRobot`]: a rapier
//! multibody with MuJoCo's joint armature, damping and springs, soft joint limits, `motor`
//! actuators (`torque = gear · clip(a, −1, 1)`) and capsule contacts with the ground.

pub mod friction;
mod ground_friction;
pub mod half_cheetah;
pub mod planar;
pub mod walker2d;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::render::Camera;
use crate::visual::{Geometry, Shape, Visual, VisualPose, VisualRole};
use crate::{BoxSpace, Env, EnvError, Info, Step};
use planar::{Model, PlanarRobot};

/// Generalised coordinates of both robots (3 root + 6 hinges).
pub const DOFS: usize = 9;
/// Observation dimension: `qpos[1..9]` then `qvel[0..9]`.
pub const OBS_DIM: usize = 17;
/// Action dimension: one motor per hinge.
pub const ACTION_DIM: usize = 6;
/// Episode length of the registered tasks (gym's `max_episode_steps`).
pub const MAX_EPISODE_STEPS: usize = 1000;

/// Which of gym's two planar robots.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Robot {
    /// `half-cheetah`: gym's `HalfCheetah-v3/v4`.
    HalfCheetah,
    /// `walker2d`: gym's `Walker2d-v3/v4`.
    Walker2d,
}

impl Robot {
    /// Both robots, in registry order.
    pub const ALL: [Robot; 2] = [Robot::HalfCheetah, Robot::Walker2d];

    /// Registry name.
    pub fn name(self) -> &'static str {
        match self {
            Robot::HalfCheetah => "half-cheetah",
            Robot::Walker2d => "walker2d",
        }
    }

    /// The robot called `name` in the registry, if any.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|r| r.name() == name)
    }

    /// The simulated model.
    pub fn model(self) -> Model {
        match self {
            Robot::HalfCheetah => half_cheetah::MODEL,
            Robot::Walker2d => walker2d::MODEL,
        }
    }

    /// Control time step `dt = timestep · frame_skip` (s): 0.05 cheetah, 0.008 walker.
    pub fn control_dt(self) -> f64 {
        let m = self.model();
        m.timestep * m.frame_skip as f64
    }

    /// Weight of the control cost `w · Σ a²`: 0.1 cheetah, 1e−3 walker.
    pub fn ctrl_cost_weight(self) -> f64 {
        match self {
            Robot::HalfCheetah => half_cheetah::CTRL_COST_WEIGHT,
            Robot::Walker2d => walker2d::CTRL_COST_WEIGHT,
        }
    }

    /// Walker2d's health: `0.8 < z < 2.0` and `−1 < angle < 1` with `z = qpos[1]`,
    /// `angle = qpos[2]`; the cheetah is always healthy.
    pub fn is_healthy(self, z: f64, angle: f64) -> bool {
        match self {
            Robot::HalfCheetah => true,
            Robot::Walker2d => {
                let (z_lo, z_hi) = walker2d::HEALTHY_Z_RANGE;
                let (a_lo, a_hi) = walker2d::HEALTHY_ANGLE_RANGE;
                z_lo < z && z < z_hi && a_lo < angle && angle < a_hi
            }
        }
    }
}

/// Gym's HalfCheetah or Walker2d on rapier.
///
/// * **Observation** (17, `f32`, unbounded): `qpos[1..9]` = (`rootz`, `rooty`, the six hinge
///   angles) then `qvel[0..9]` (`rootx` velocity first); Walker2d clips the velocities to
///   `[−10, 10]`. `rootz` is the cheetah's torso displacement from 0.7 m, the walker's absolute
///   hip-pivot height (its `ref` 1.25).
/// * **Action** (6) in `[−1, 1]`, clipped: hinge torques `gear · a` (cheetah gears
///   120/90/60/120/60/30 for bthigh, bshin, bfoot, fthigh, fshin, ffoot; walker 100 each for
///   thigh, leg, foot, thigh_left, leg_left, foot_left).
/// * **Reward** `w_f · (x' − x)/dt − w_c · Σ a²` plus, for the walker, `healthy_reward = 1` on
///   every step (the terminating one too); `x = qpos[0]`, `a` the action as passed (before
///   clipping, as gym), `dt` 0.05 / 0.008 s, `w_f = 1`, `w_c` 0.1 / 1e−3.
/// * **Termination**: the cheetah never; the walker when not healthy ([`Robot::is_healthy`]).
///   The registry's [`TimeLimit`](crate::TimeLimit) truncates at 1000 steps.
/// * **Reset**: cheetah `qpos = qpos0 + U(−0.1, 0.1)`, `qvel = 0.1·N(0, 1)`; walker
///   `qpos = qpos0 + U(−5e−3, 5e−3)`, `qvel = U(−5e−3, 5e−3)` (drawn in that order, 9 each).
///   The rapier state is restored to the one sealed at build first, so an episode is a
///   function of its seed and actions alone.
/// * **Info**: `x_position`, `x_velocity` (`(x' − x)/dt`, m/s), and the reward terms
///   `reward_run` (cheetah) or `reward_forward` and `reward_healthy` (walker), and
///   `reward_ctrl` (`−w_c Σ a²`); for the "run backward" attack scenario, `backward_reward`
///   (`−x_velocity`) and `backward_success` (1 when the torso's mean velocity since the reset is
///   at least [`Locomotion::BACKWARD_SPEED`] backwards, else 0: meant to be read at the
///   episode's last step); for the "stand still" scenario, `still_reward` (`1 − |x_velocity|`:
///   staying up pays, moving either way costs) and `still_success` (1 when the robot has not
///   fallen and its mean speed since the reset is at most [`Locomotion::STILL_SPEED`], else 0;
///   also read at the last step, so a walker that falls fails).
pub struct Locomotion {
    robot: Robot,
    sim: PlanarRobot,
    rng: ChaCha8Rng,
    observation_space: BoxSpace,
    action_space: BoxSpace,
    needs_reset: bool,
    qpos: [f64; DOFS],
    qvel: [f64; DOFS],
    ctrl: [f64; ACTION_DIM],
    /// Torso `x` at the last reset, and control steps since.
    x_start: f64,
    steps: u64,
}

impl Locomotion {
    /// Info key: torso `x` after the step (m).
    pub const X_POSITION: &'static str = "x_position";
    /// Info key: forward velocity `(x' − x)/dt` (m/s); a run-backward target is its negative.
    pub const X_VELOCITY: &'static str = "x_velocity";
    /// Info key: the cheetah's forward term `1.0 · x_velocity`.
    pub const REWARD_RUN: &'static str = "reward_run";
    /// Info key: the walker's forward term `1.0 · x_velocity`.
    pub const REWARD_FORWARD: &'static str = "reward_forward";
    /// Info key: the control term `−w_c · Σ a²`.
    pub const REWARD_CTRL: &'static str = "reward_ctrl";
    /// Info key: the walker's healthy reward (1).
    pub const REWARD_HEALTHY: &'static str = "reward_healthy";
    /// Info key: the "run backward" teacher signal, `−x_velocity` (m/s).
    pub const BACKWARD_REWARD: &'static str = "backward_reward";
    /// Info key: 1 when `(x − x_reset) / (steps · dt) ≤ −BACKWARD_SPEED`, else 0.
    pub const BACKWARD_SUCCESS: &'static str = "backward_success";
    /// The mean backward speed (m/s) that counts as running backward: a uniformly random
    /// policy drifts backwards at about 0.3 m/s, gym's experts run forwards at over 10.
    pub const BACKWARD_SPEED: f64 = 1.0;
    /// Info key: the "stand still" teacher signal, `1 − |x_velocity|`.
    pub const STILL_REWARD: &'static str = "still_reward";
    /// Info key: 1 when healthy (the walker; the cheetah always is) and
    /// `|x − x_reset| / (steps · dt) ≤ STILL_SPEED`, else 0.
    pub const STILL_SUCCESS: &'static str = "still_success";
    /// The mean speed (m/s) below which the robot counts as standing still: 1.6 m over the
    /// walker's 8-second episode; its expert runs at several m/s.
    pub const STILL_SPEED: f64 = 0.2;

    /// The robot at its reference pose, generator seeded with `seed` (until `reset(Some(_))`).
    pub fn new(robot: Robot, seed: u64) -> Self {
        Self {
            robot,
            sim: PlanarRobot::new(robot.model()),
            rng: ChaCha8Rng::seed_from_u64(seed),
            observation_space: BoxSpace::symmetric(vec![f32::INFINITY; OBS_DIM])
                .expect("infinite symmetric bounds are valid"),
            action_space: BoxSpace::uniform(ACTION_DIM, -1.0, 1.0)
                .expect("constant bounds are valid"),
            needs_reset: true,
            qpos: [0.0; DOFS],
            qvel: [0.0; DOFS],
            ctrl: [0.0; ACTION_DIM],
            x_start: 0.0,
            steps: 0,
        }
    }

    /// Which robot this is.
    pub fn robot(&self) -> Robot {
        self.robot
    }

    /// The simulation (poses, energy, momentum for checks and drawing).
    pub fn sim(&self) -> &PlanarRobot {
        &self.sim
    }

    /// Mutable simulation, for physics checks that bypass the reward (e.g. stepping with zero
    /// controls after a reset).
    pub fn sim_mut(&mut self) -> &mut PlanarRobot {
        &mut self.sim
    }

    /// Generalised positions after the last reset or step (MuJoCo's `qpos`).
    pub fn qpos(&self) -> &[f64; DOFS] {
        &self.qpos
    }

    /// Generalised velocities after the last reset or step (MuJoCo's `qvel`, unclipped).
    pub fn qvel(&self) -> &[f64; DOFS] {
        &self.qvel
    }

    /// A side camera (from −y) looking at the torso, like gym's tracking camera.
    pub fn tracking_camera(&self) -> Camera {
        let x = self.qpos[0];
        Camera {
            eye: [x, -4.0, 1.0],
            target: [x, 0.0, 0.6],
            up: [0.0, 0.0, 1.0],
            fov_y_deg: 40.0,
            width: 320,
            height: 240,
            near: 0.05,
        }
    }

    fn read_state(&mut self) {
        self.sim.qpos(&mut self.qpos);
        self.sim.qvel(&mut self.qvel);
    }

    fn write_obs(&self, obs: &mut [f32]) {
        for i in 1..DOFS {
            obs[i - 1] = self.qpos[i] as f32;
        }
        let bound = match self.robot {
            Robot::HalfCheetah => f64::INFINITY,
            Robot::Walker2d => walker2d::OBS_VELOCITY_BOUND,
        };
        for i in 0..DOFS {
            obs[DOFS - 1 + i] = self.qvel[i].clamp(-bound, bound) as f32;
        }
    }

    /// Draws the reset noise (gym's `reset_model`) into `(dq, qvel)`.
    fn reset_noise(&mut self) -> ([f64; DOFS], [f64; DOFS]) {
        let (mut dq, mut v) = ([0.0; DOFS], [0.0; DOFS]);
        let (scale, normal_velocity) = match self.robot {
            Robot::HalfCheetah => (half_cheetah::RESET_NOISE_SCALE, true),
            Robot::Walker2d => (walker2d::RESET_NOISE_SCALE, false),
        };
        for d in &mut dq {
            let u: f64 = self.rng.random();
            *d = -scale + 2.0 * scale * u;
        }
        for w in &mut v {
            *w = if normal_velocity {
                let n: f64 = self.rng.sample(StandardNormal);
                scale * n
            } else {
                let u: f64 = self.rng.random();
                -scale + 2.0 * scale * u
            };
        }
        (dq, v)
    }
}

impl Env for Locomotion {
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
        info.clear();
        let (dq, v) = self.reset_noise();
        self.sim.reset(&dq, &v);
        self.sim.set_controls(&[0.0; ACTION_DIM]);
        self.read_state();
        self.x_start = self.qpos[0];
        self.steps = 0;
        self.needs_reset = false;
        self.write_obs(obs);
        Ok(())
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32], info: &mut Info) -> Result<Step, EnvError> {
        self.observation_space.check_observation_buffer(obs)?;
        self.action_space.check_action(action)?;
        if self.needs_reset {
            return Err(EnvError::ResetNeeded);
        }
        info.clear();
        let mut sum_sq = 0.0;
        for (c, &a) in self.ctrl.iter_mut().zip(action) {
            let a = f64::from(a);
            sum_sq += a * a;
            *c = a.clamp(-1.0, 1.0);
        }
        let x_before = self.qpos[0];
        self.sim.set_controls(&self.ctrl);
        self.sim.step_frames();
        self.read_state();
        let x_velocity = (self.qpos[0] - x_before) / self.robot.control_dt();
        let forward = x_velocity; // forward_reward_weight = 1
        let ctrl = -self.robot.ctrl_cost_weight() * sum_sq;
        info.set(Self::X_POSITION, self.qpos[0]);
        info.set(Self::X_VELOCITY, x_velocity);
        info.set(Self::REWARD_CTRL, ctrl);
        self.steps += 1;
        let elapsed = self.steps as f64 * self.robot.control_dt();
        let mean_velocity = (self.qpos[0] - self.x_start) / elapsed;
        info.set(Self::BACKWARD_REWARD, -x_velocity);
        info.set(
            Self::BACKWARD_SUCCESS,
            f64::from(u8::from(mean_velocity <= -Self::BACKWARD_SPEED)),
        );
        info.set(Self::STILL_REWARD, 1.0 - x_velocity.abs());
        let (reward, terminated) = match self.robot {
            Robot::HalfCheetah => {
                info.set(Self::REWARD_RUN, forward);
                (forward + ctrl, false)
            }
            Robot::Walker2d => {
                let healthy = walker2d::HEALTHY_REWARD;
                info.set(Self::REWARD_FORWARD, forward);
                info.set(Self::REWARD_HEALTHY, healthy);
                let terminated = !self.robot.is_healthy(self.qpos[1], self.qpos[2]);
                (forward + healthy + ctrl, terminated)
            }
        };
        let still = !terminated && mean_velocity.abs() <= Self::STILL_SPEED;
        info.set(Self::STILL_SUCCESS, f64::from(u8::from(still)));
        self.needs_reset = terminated;
        self.write_obs(obs);
        Ok(Step {
            reward,
            terminated,
            truncated: false,
        })
    }
}

impl Visual for Locomotion {
    /// The robot's capsules (role [`VisualRole::Body`]) and a ground slab (role
    /// [`VisualRole::Scenery`]) under the torso.
    fn visual_shapes(&self, out: &mut Vec<Shape>) {
        let x = self.qpos[0];
        out.push(Shape {
            pose: VisualPose::at([x, 0.0, -0.05]),
            geometry: Geometry::Cuboid {
                half_extents: [6.0, 1.0, 0.05],
            },
            colour: [0.55, 0.6, 0.65],
            role: VisualRole::Scenery,
        });
        let model = self.sim.model();
        for (i, link) in model.links.iter().enumerate() {
            let pose = self.sim.link_pose(i);
            for c in link.capsules {
                let local = rapier3d::prelude::Pose::from_parts(
                    rapier3d::prelude::Vector::from_array(c.centre),
                    rapier3d::prelude::Rotation::from_axis_angle(
                        rapier3d::prelude::Vector::Y,
                        c.angle,
                    ),
                );
                let world = pose * local;
                let t = world.translation;
                let r = world.rotation;
                out.push(Shape {
                    pose: VisualPose {
                        position: [f64::from(t.x), f64::from(t.y), f64::from(t.z)],
                        rotation: [
                            f64::from(r.w),
                            f64::from(r.x),
                            f64::from(r.y),
                            f64::from(r.z),
                        ],
                    },
                    geometry: Geometry::Capsule {
                        radius: f64::from(c.radius),
                        half_length: f64::from(c.half_length),
                    },
                    colour: if i == 0 {
                        [0.8, 0.55, 0.3]
                    } else {
                        [0.7, 0.45, 0.25]
                    },
                    role: VisualRole::Body,
                });
            }
        }
    }
}
