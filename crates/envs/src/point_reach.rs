//! `point-reach`: drive a damped 2-D point mass to a random goal; a fast task that PPO learns in seconds.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::{BoxSpace, Env, EnvError, Info, Step};

/// A point mass in the square arena `[-1, 1]²` pushed by a bounded force towards a goal drawn at
/// every reset. Small, smooth and fully observed: a linear policy solves it, so PPO learns it
/// within a few tens of thousands of steps.
///
/// * **State** position `p ∈ [-1, 1]²`, velocity `v ∈ [-1, 1]²`, goal `g ∈ [-0.8, 0.8]²` (`f64`).
/// * **Observation** `[p_x, p_y, v_x, v_y, g_x − p_x, g_y − p_y]` (`f32`), box
///   `[±1, ±1, ±1, ±1, ±1.8, ±1.8]`.
/// * **Action** force direction `a ∈ [-1, 1]²` (clipped); force `F·a` with `F = 2` N.
/// * **Dynamics** (mass `m = 1` kg, linear drag `c = 2` N·s/m, `dt = 0.1` s), semi-implicit Euler:
///   `v ← v + (F·a − c·v)/m·dt` (so `v ← 0.8·v + 0.2·a`, terminal speed `F/c = 1` m/s per axis),
///   then `p ← p + v·dt`; a coordinate leaving `[-1, 1]` is put back on the wall and its velocity
///   component zeroed (inelastic walls).
/// * **Reward** after the move: `r = −‖g − p‖ − 0.01·‖a‖²` (`a` clipped), so `r ∈ [−2.85, 0]`.
/// * **Info**: [`Info::SUCCESS`] = `1` when `‖g − p‖ ≤ 0.05` (else `0`), and `"distance"` = `‖g − p‖`;
///   both after reset and after every step.
/// * **Reset**: `p ~ U([-0.8, 0.8]²)`, `g ~ U([-0.8, 0.8]²)` (drawn `p_x, p_y, g_x, g_y`), `v = 0`.
/// * **Episode**: never terminates (the agent must stay on the goal); the registry's `point-reach`
///   truncates at [`MAX_EPISODE_STEPS`](Self::MAX_EPISODE_STEPS) = 100 steps.
/// * **Solved**: success at the last step in ≥ 90 % of episodes and a mean return above −15.
///   The proportional-derivative controller `a = clip(3·(g − p) − v)` reaches 100 % and a return
///   of about −6; uniform random actions reach 0 % and about −80
///   (`cargo run -p envs --release --example point_reach`).
#[derive(Debug, Clone)]
pub struct PointReach {
    pos: [f64; 2],
    vel: [f64; 2],
    goal: [f64; 2],
    rng: ChaCha8Rng,
    observation_space: BoxSpace,
    action_space: BoxSpace,
    needs_reset: bool,
}

impl PointReach {
    /// Half-width of the arena `[-1, 1]²` (m).
    pub const ARENA: f64 = 1.0;
    /// Half-width of the square `[-0.8, 0.8]²` that start and goal are drawn from (m).
    pub const SPAWN: f64 = 0.8;
    /// Control time step `dt` (s).
    pub const DT: f64 = 0.1;
    /// Point mass `m` (kg).
    pub const MASS: f64 = 1.0;
    /// Force per axis at `|a_i| = 1` (N).
    pub const MAX_FORCE: f64 = 2.0;
    /// Linear drag coefficient `c` (N·s/m).
    pub const DAMPING: f64 = 2.0;
    /// Terminal speed per axis `F/c` (m/s); velocities never exceed it.
    pub const MAX_SPEED: f64 = Self::MAX_FORCE / Self::DAMPING;
    /// Distance to the goal that counts as success (m).
    pub const SUCCESS_RADIUS: f64 = 0.05;
    /// Weight of the control cost `‖a‖²`.
    pub const CTRL_COST: f64 = 0.01;
    /// Episode length of the registered task.
    pub const MAX_EPISODE_STEPS: usize = 100;
    /// Info key of the distance to the goal.
    pub const DISTANCE: &'static str = "distance";

    /// A point-reach task whose generator is seeded with `seed` (used until a `reset(Some(_))`).
    pub fn new(seed: u64) -> Self {
        let (a, s) = (Self::ARENA as f32, Self::MAX_SPEED as f32);
        let rel = (Self::ARENA + Self::SPAWN) as f32;
        Self {
            pos: [0.0; 2],
            vel: [0.0; 2],
            goal: [0.0; 2],
            rng: ChaCha8Rng::seed_from_u64(seed),
            observation_space: BoxSpace::symmetric(vec![a, a, s, s, rel, rel])
                .expect("constant bounds are valid"),
            action_space: BoxSpace::uniform(2, -1.0, 1.0).expect("constant bounds are valid"),
            needs_reset: true,
        }
    }

    /// The current `(position, velocity, goal)`.
    pub fn state(&self) -> ([f64; 2], [f64; 2], [f64; 2]) {
        (self.pos, self.vel, self.goal)
    }

    /// Overwrites the state and allows stepping from it. Fails unless position lies in the arena,
    /// velocity within the terminal speed and the goal in the spawn square.
    pub fn set_state(
        &mut self,
        pos: [f64; 2],
        vel: [f64; 2],
        goal: [f64; 2],
    ) -> Result<(), EnvError> {
        let inside = |x: [f64; 2], h: f64| x.iter().all(|v| v.abs() <= h);
        if !(inside(pos, Self::ARENA) && inside(vel, Self::MAX_SPEED) && inside(goal, Self::SPAWN))
        {
            return Err(EnvError::InvalidArgument {
                what: "point-reach state",
                reason: format!(
                    "need |p| ≤ 1, |v| ≤ 1, |g| ≤ 0.8 per axis, got {pos:?}, {vel:?}, {goal:?}"
                ),
            });
        }
        self.pos = pos;
        self.vel = vel;
        self.goal = goal;
        self.needs_reset = false;
        Ok(())
    }

    fn distance(&self) -> f64 {
        (self.goal[0] - self.pos[0]).hypot(self.goal[1] - self.pos[1])
    }

    fn write_obs(&self, obs: &mut [f32]) {
        obs[0] = self.pos[0] as f32;
        obs[1] = self.pos[1] as f32;
        obs[2] = self.vel[0] as f32;
        obs[3] = self.vel[1] as f32;
        obs[4] = (self.goal[0] - self.pos[0]) as f32;
        obs[5] = (self.goal[1] - self.pos[1]) as f32;
    }

    fn write_info(&self, info: &mut Info, distance: f64) {
        info.clear();
        info.set(
            Info::SUCCESS,
            f64::from(u8::from(distance <= Self::SUCCESS_RADIUS)),
        );
        info.set(Self::DISTANCE, distance);
    }

    fn uniform(&mut self, half_width: f64) -> f64 {
        let u: f64 = self.rng.random();
        -half_width + 2.0 * half_width * u
    }
}

impl Env for PointReach {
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
        self.pos = [self.uniform(Self::SPAWN), self.uniform(Self::SPAWN)];
        self.goal = [self.uniform(Self::SPAWN), self.uniform(Self::SPAWN)];
        self.vel = [0.0; 2];
        self.needs_reset = false;
        self.write_obs(obs);
        self.write_info(info, self.distance());
        Ok(())
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32], info: &mut Info) -> Result<Step, EnvError> {
        self.observation_space.check_observation_buffer(obs)?;
        self.action_space.check_action(action)?;
        if self.needs_reset {
            return Err(EnvError::ResetNeeded);
        }
        let mut ctrl = 0.0;
        for (i, &action_i) in action.iter().enumerate() {
            let a = f64::from(action_i).clamp(-1.0, 1.0);
            ctrl += a * a;
            let accel = (Self::MAX_FORCE * a - Self::DAMPING * self.vel[i]) / Self::MASS;
            // The clamp only guards rounding: exactly, |0.8·v + 0.2·a| ≤ 1 already.
            self.vel[i] = (self.vel[i] + accel * Self::DT).clamp(-Self::MAX_SPEED, Self::MAX_SPEED);
            self.pos[i] += self.vel[i] * Self::DT;
            if self.pos[i].abs() > Self::ARENA {
                self.pos[i] = Self::ARENA.copysign(self.pos[i]);
                self.vel[i] = 0.0;
            }
        }
        let distance = self.distance();
        self.write_obs(obs);
        self.write_info(info, distance);
        Ok(Step {
            reward: -distance - Self::CTRL_COST * ctrl,
            terminated: false,
            truncated: false,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{EnvOptions, make};

    #[test]
    fn hand_computed_step() {
        // p = (0, 0), v = (0.5, −1), g = (0.5, 0.5), a = (1, 3 → 1):
        // v_x = 0.5 + (2·1 − 2·0.5)·0.1 = 0.6,  v_y = −1 + (2 + 2)·0.1 = −0.6
        // p = (0.06, −0.06); d = ‖(0.44, 0.56)‖ = √(0.1936 + 0.3136) = 0.7121797525905943
        // r = −0.7121797525905943 − 0.01·2 = −0.7321797525905943
        let mut env = PointReach::new(0);
        env.set_state([0.0, 0.0], [0.5, -1.0], [0.5, 0.5]).unwrap();
        let mut obs = [0.0; 6];
        let mut info = Info::new();
        let s = env.step(&[1.0, 3.0], &mut obs, &mut info).unwrap();
        let (p, v, _) = env.state();
        assert!(
            (v[0] - 0.6).abs() < 1e-12 && (v[1] - -0.6).abs() < 1e-12,
            "{v:?}"
        );
        assert!(
            (p[0] - 0.06).abs() < 1e-12 && (p[1] - -0.06).abs() < 1e-12,
            "{p:?}"
        );
        assert!(
            (s.reward - -0.732_179_752_590_594_3).abs() < 1e-12,
            "{}",
            s.reward
        );
        assert!((info.get(PointReach::DISTANCE).unwrap() - 0.712_179_752_590_594_3).abs() < 1e-12);
        assert_eq!(info.get(Info::SUCCESS), Some(0.0));
        assert!(!s.done());
        let expect = [0.06, -0.06, 0.6, -0.6, 0.44, 0.56];
        for (o, e) in obs.iter().zip(expect) {
            assert!((f64::from(*o) - e).abs() < 1e-6, "{obs:?}");
        }
    }

    #[test]
    fn walls_stop_the_mass_and_success_is_reported() {
        let mut env = PointReach::new(0);
        env.set_state([0.99, 0.0], [1.0, 0.0], [0.0, 0.0]).unwrap();
        let mut obs = [0.0; 6];
        let mut info = Info::new();
        env.step(&[1.0, 0.0], &mut obs, &mut info).unwrap();
        let (p, v, _) = env.state();
        assert_eq!(p[0], 1.0);
        assert_eq!(v[0], 0.0);
        env.set_state([0.3, 0.3], [0.0, 0.0], [0.31, 0.3]).unwrap();
        let s = env.step(&[0.0, 0.0], &mut obs, &mut info).unwrap();
        assert_eq!(info.get(Info::SUCCESS), Some(1.0));
        assert!((s.reward - -0.01).abs() < 1e-12);
        assert!(env.set_state([1.5, 0.0], [0.0; 2], [0.0; 2]).is_err());
        assert!(env.set_state([0.0; 2], [0.0; 2], [f64::NAN, 0.0]).is_err());
    }

    #[test]
    fn observations_stay_in_bounds_at_full_force() {
        let mut env = PointReach::new(1);
        let mut obs = [0.0; 6];
        let mut info = Info::new();
        env.reset(None, &mut obs, &mut info).unwrap();
        for t in 0..400 {
            let a = if (t / 50) % 2 == 0 {
                [1.0, -1.0]
            } else {
                [-1.0, 1.0]
            };
            env.step(&a, &mut obs, &mut info).unwrap();
            assert!(env.observation_space().contains(&obs), "{obs:?}");
        }
    }

    /// Mean return and final-step success rate over `episodes` seeded episodes.
    fn evaluate(policy: impl Fn(&[f32], &mut ChaCha8Rng) -> [f32; 2], episodes: u64) -> (f64, f64) {
        let mut env = make("point-reach", &EnvOptions::default()).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(77);
        let mut obs = [0.0; 6];
        let mut info = Info::new();
        let (mut ret, mut succ) = (0.0, 0.0);
        for ep in 0..episodes {
            env.reset(Some(ep), &mut obs, &mut info).unwrap();
            loop {
                let a = policy(&obs, &mut rng);
                let s = env.step(&a, &mut obs, &mut info).unwrap();
                ret += s.reward;
                if s.done() {
                    succ += info.get(Info::SUCCESS).unwrap();
                    break;
                }
            }
        }
        (ret / episodes as f64, succ / episodes as f64)
    }

    #[test]
    fn pd_controller_solves_random_does_not() {
        let pd = |o: &[f32], _: &mut ChaCha8Rng| {
            [
                (3.0 * o[4] - o[2]).clamp(-1.0, 1.0),
                (3.0 * o[5] - o[3]).clamp(-1.0, 1.0),
            ]
        };
        let (ret, succ) = evaluate(pd, 50);
        assert!(
            succ >= 0.9 && ret > -15.0,
            "PD: return {ret}, success {succ}"
        );
        let random = |_: &[f32], rng: &mut ChaCha8Rng| {
            [rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)]
        };
        let (ret, succ) = evaluate(random, 50);
        assert!(
            succ <= 0.1 && ret < -40.0,
            "random: return {ret}, success {succ}"
        );
    }

    #[test]
    fn same_seed_same_episode_and_truncation_at_100() {
        let run = |seed| {
            let mut env = make("point-reach", &EnvOptions::default()).unwrap();
            let mut obs = [0.0; 6];
            let mut info = Info::new();
            env.reset(Some(seed), &mut obs, &mut info).unwrap();
            let mut out = vec![obs.map(f32::to_bits)];
            for t in 1..=100 {
                let x = t as f32 * 0.1;
                let s = env.step(&[x.sin(), x.cos()], &mut obs, &mut info).unwrap();
                assert_eq!(s.truncated, t == 100);
                out.push(obs.map(f32::to_bits));
            }
            out
        };
        assert_eq!(run(3), run(3));
        assert_ne!(run(3), run(4));
    }

    #[test]
    fn reset_ranges() {
        let mut env = PointReach::new(9);
        let mut obs = [0.0; 6];
        let mut info = Info::new();
        for _ in 0..500 {
            env.reset(None, &mut obs, &mut info).unwrap();
            let (p, v, g) = env.state();
            assert!(p.iter().chain(&g).all(|x| x.abs() < 0.8));
            assert_eq!(v, [0.0; 2]);
            assert!(info.contains(Info::SUCCESS));
        }
    }
}
