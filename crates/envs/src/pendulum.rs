//! `pendulum`: Gymnasium's `Pendulum-v1` swing-up, formula for formula.

use std::f64::consts::PI;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::{BoxSpace, Env, EnvError, Info, Step};

/// Gymnasium's `Pendulum-v1` (`gymnasium/envs/classic_control/pendulum.py`): swing a pendulum up
/// and hold it upright with a bounded torque.
///
/// * **State** `(θ, θ̇)` in `f64`; `θ = 0` is upright, positive counter-clockwise.
/// * **Observation** `[cos θ, sin θ, θ̇]` (`f32`) in `[-1, 1] × [-1, 1] × [-8, 8]`.
/// * **Action** torque `u` in `[-2, 2]`, clipped: `u ← clip(u, −2, 2)`.
/// * **Reward**, from the *pre-step* state: `r = −(angle_normalize(θ)² + 0.1·θ̇² + 0.001·u²)`
///   with `angle_normalize(x) = ((x + π) mod 2π) − π` (floor modulo, as Python's `%`);
///   `r ∈ [−16.2736044, 0]`.
/// * **Dynamics** (`g = 10`, `m = 1`, `l = 1`, `dt = 0.05`), semi-implicit Euler in Gymnasium's
///   order:
///   `θ̇' = clip(θ̇ + (3g/(2l)·sin θ + 3/(m l²)·u)·dt, −8, 8)`, then `θ' = θ + θ̇'·dt`.
/// * **Reset**: `θ ~ U(−π, π)`, `θ̇ ~ U(−1, 1)` (drawn in that order as `low + (high − low)·U[0,1)`).
/// * **Episode**: never terminates; the registry's `pendulum` wraps it in a
///   [`TimeLimit`](crate::TimeLimit) of [`MAX_EPISODE_STEPS`](Self::MAX_EPISODE_STEPS) = 200 steps,
///   like `gym.make("Pendulum-v1")`. `info` is empty, as in Gymnasium.
/// * **Solved**: there is no official threshold; a good policy averages a return of about −150
///   per 200-step episode; random torques average about −1100
///   (`cargo run -p envs --release --example pendulum`).
///
/// Difference from Gymnasium: it computes with the `f32` action promoted to `f64` throughout,
/// whereas NumPy 2 evaluates the `3/(m l²)·u` and `0.001·u²` terms in `f32` when given an `f32`
/// action (relative differences ~1e-7).
#[derive(Debug, Clone)]
pub struct Pendulum {
    theta: f64,
    theta_dot: f64,
    rng: ChaCha8Rng,
    observation_space: BoxSpace,
    action_space: BoxSpace,
    needs_reset: bool,
}

impl Pendulum {
    /// Gravity `g` (m/s²); Gymnasium's default argument.
    pub const GRAVITY: f64 = 10.0;
    /// Pendulum mass `m` (kg).
    pub const MASS: f64 = 1.0;
    /// Pendulum length `l` (m).
    pub const LENGTH: f64 = 1.0;
    /// Control time step `dt` (s).
    pub const DT: f64 = 0.05;
    /// Bound on `|θ̇|` (rad/s).
    pub const MAX_SPEED: f64 = 8.0;
    /// Bound on `|u|` (N·m).
    pub const MAX_TORQUE: f64 = 2.0;
    /// Episode length of the registered task (Gymnasium's `max_episode_steps`).
    pub const MAX_EPISODE_STEPS: usize = 200;

    /// A pendulum whose generator is seeded with `seed` (used until a `reset(Some(_))`).
    pub fn new(seed: u64) -> Self {
        Self {
            theta: 0.0,
            theta_dot: 0.0,
            rng: ChaCha8Rng::seed_from_u64(seed),
            observation_space: BoxSpace::symmetric(vec![1.0, 1.0, Self::MAX_SPEED as f32])
                .expect("constant bounds are valid"),
            action_space: BoxSpace::uniform(1, -Self::MAX_TORQUE as f32, Self::MAX_TORQUE as f32)
                .expect("constant bounds are valid"),
            needs_reset: true,
        }
    }

    /// `angle_normalize(x) = ((x + π) mod 2π) − π ∈ [−π, π)`, with the floor modulo of Python.
    pub fn angle_normalize(x: f64) -> f64 {
        (x + PI).rem_euclid(2.0 * PI) - PI
    }

    /// One transition from `(θ, θ̇)` under torque `u` (clipped to `[-2, 2]`):
    /// returns `(θ', θ̇', reward)` exactly as [`step`](Env::step) computes them.
    pub fn transition(theta: f64, theta_dot: f64, u: f64) -> (f64, f64, f64) {
        let (g, m, l, dt) = (Self::GRAVITY, Self::MASS, Self::LENGTH, Self::DT);
        let u = u.clamp(-Self::MAX_TORQUE, Self::MAX_TORQUE);
        // Cost from the pre-step state, as Gymnasium.
        let costs =
            Self::angle_normalize(theta).powi(2) + 0.1 * theta_dot.powi(2) + 0.001 * (u * u);
        // Same operation order as `pendulum.py` so f64 results agree with NumPy's.
        let new_theta_dot =
            theta_dot + (3.0 * g / (2.0 * l) * theta.sin() + 3.0 / (m * l * l) * u) * dt;
        let new_theta_dot = new_theta_dot.clamp(-Self::MAX_SPEED, Self::MAX_SPEED);
        let new_theta = theta + new_theta_dot * dt;
        (new_theta, new_theta_dot, -costs)
    }

    /// The current state `(θ, θ̇)`.
    pub fn state(&self) -> (f64, f64) {
        (self.theta, self.theta_dot)
    }

    /// Overwrites the state (Gymnasium's `env.unwrapped.state = ...`) and allows stepping from it.
    /// Fails on non-finite values or `|θ̇| > 8`.
    pub fn set_state(&mut self, theta: f64, theta_dot: f64) -> Result<(), EnvError> {
        if !theta.is_finite() || !theta_dot.is_finite() || theta_dot.abs() > Self::MAX_SPEED {
            return Err(EnvError::InvalidArgument {
                what: "pendulum state",
                reason: format!("need finite θ and |θ̇| ≤ 8, got ({theta}, {theta_dot})"),
            });
        }
        self.theta = theta;
        self.theta_dot = theta_dot;
        self.needs_reset = false;
        Ok(())
    }

    fn write_obs(&self, obs: &mut [f32]) {
        obs[0] = self.theta.cos() as f32;
        obs[1] = self.theta.sin() as f32;
        obs[2] = self.theta_dot as f32;
    }
}

impl Env for Pendulum {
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
        let u_theta: f64 = self.rng.random();
        let u_theta_dot: f64 = self.rng.random();
        self.theta = -PI + 2.0 * PI * u_theta;
        self.theta_dot = -1.0 + 2.0 * u_theta_dot;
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
        let (theta, theta_dot, reward) =
            Self::transition(self.theta, self.theta_dot, f64::from(action[0]));
        self.theta = theta;
        self.theta_dot = theta_dot;
        self.write_obs(obs);
        Ok(Step {
            reward,
            terminated: false,
            truncated: false,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TOL: f64 = 1e-12;

    #[test]
    fn hand_computed_step() {
        // θ = 0.5, θ̇ = 1, u = 1.5:
        // cost = 0.5² + 0.1·1² + 0.001·1.5² = 0.25 + 0.1 + 0.00225 = 0.35225
        // θ̇' = 1 + (15·sin 0.5 + 3·1.5)·0.05 = 1 + (7.191383079063045 + 4.5)·0.05 = 1.5845691539531521
        // θ'  = 0.5 + 1.5845691539531521·0.05 = 0.5792284576976576
        let mut env = Pendulum::new(0);
        env.set_state(0.5, 1.0).unwrap();
        let mut obs = [0.0; 3];
        let mut info = Info::new();
        let step = env.step(&[1.5], &mut obs, &mut info).unwrap();
        let (th, thd) = env.state();
        assert!((step.reward - -0.35225).abs() < TOL, "{}", step.reward);
        assert!((thd - 1.584_569_153_953_152_1).abs() < TOL, "{thd}");
        assert!((th - 0.579_228_457_697_657_6).abs() < TOL, "{th}");
        assert_eq!(obs[0], 0.579_228_457_697_657_6_f64.cos() as f32);
        assert_eq!(obs[1], 0.579_228_457_697_657_6_f64.sin() as f32);
        assert_eq!(obs[2], 1.584_569_153_953_152_1_f64 as f32);
        assert!(!step.terminated && !step.truncated);
        assert!(info.is_empty());
    }

    #[test]
    fn speed_and_torque_are_clipped() {
        // θ = π/2, θ̇ = 7.9, u = 5 → u = 2: θ̇' = 7.9 + (15·1 + 6)·0.05 = 8.95 → 8; θ' = π/2 + 0.4.
        // cost = 0.25π² + 0.1·62.41 + 0.001·4 = 2.4674011002723395 + 6.241 + 0.004 = 8.71240110027234
        let (th, thd, r) = Pendulum::transition(PI / 2.0, 7.9, 5.0);
        assert_eq!(thd, 8.0);
        assert!((th - (PI / 2.0 + 0.4)).abs() < TOL);
        assert!((r - -8.712_401_100_272_34).abs() < 1e-12, "{r}");
        // Negative side.
        let (_, thd, _) = Pendulum::transition(-PI / 2.0, -7.9, -5.0);
        assert_eq!(thd, -8.0);
    }

    #[test]
    fn reward_formula_uses_normalised_angle() {
        // angle_normalize(4) = 4 − 2π = −2.2831853071795862; r = −(that)² with θ̇ = u = 0.
        assert!((Pendulum::angle_normalize(4.0) - -2.283_185_307_179_586_2).abs() < TOL);
        assert!((Pendulum::angle_normalize(-4.0) - 2.283_185_307_179_586_2).abs() < TOL);
        assert!((Pendulum::angle_normalize(7.0 * PI) - -PI).abs() < 1e-9);
        assert_eq!(Pendulum::angle_normalize(0.0), 0.0);
        let (_, _, r) = Pendulum::transition(4.0, 0.0, 0.0);
        assert!((r - -5.212_935_146_920_741).abs() < 1e-12, "{r}");
        // θ̇ and u terms: −(0 + 0.1·4 + 0.001·1) = −0.401.
        let (_, _, r) = Pendulum::transition(0.0, 2.0, -1.0);
        assert!((r - -0.401).abs() < TOL, "{r}");
        // Worst case from the Gymnasium docs: −(π² + 0.1·64 + 0.001·4) = −16.2736044.
        let (_, _, r) = Pendulum::transition(-PI, 8.0, 2.0);
        assert!((r - -16.273_604_4).abs() < 1e-7, "{r}");
    }

    #[test]
    fn reset_samples_the_documented_ranges() {
        let mut env = Pendulum::new(0);
        let mut obs = [0.0; 3];
        let mut info = Info::new();
        let (mut min_th, mut max_th, mut max_thd) = (f64::MAX, f64::MIN, 0.0_f64);
        for i in 0..2000 {
            env.reset(if i == 0 { Some(11) } else { None }, &mut obs, &mut info)
                .unwrap();
            let (th, thd) = env.state();
            assert!((-PI..PI).contains(&th));
            assert!((-1.0..1.0).contains(&thd));
            min_th = min_th.min(th);
            max_th = max_th.max(th);
            max_thd = max_thd.max(thd.abs());
            assert_eq!(obs[2], thd as f32);
        }
        // The whole range is covered, not just a corner of it.
        assert!(min_th < -3.0 && max_th > 3.0 && max_thd > 0.95);
    }

    #[test]
    fn observations_stay_in_bounds() {
        let mut env = Pendulum::new(5);
        let mut obs = [0.0; 3];
        let mut info = Info::new();
        env.reset(None, &mut obs, &mut info).unwrap();
        // Bang-bang energy pumping (torque along θ̇) spins the pendulum up to the speed limit.
        let mut max_speed = 0.0_f32;
        for _ in 0..400 {
            let u = if obs[2] >= 0.0 { 2.0 } else { -2.0 };
            env.step(&[u], &mut obs, &mut info).unwrap();
            assert!(env.observation_space().contains(&obs), "{obs:?}");
            max_speed = max_speed.max(obs[2].abs());
        }
        assert_eq!(max_speed, 8.0);
    }

    #[test]
    fn same_seed_same_trajectory_bit_for_bit() {
        let run = |seed| {
            let mut env = Pendulum::new(999);
            let mut obs = [0.0; 3];
            let mut info = Info::new();
            env.reset(Some(seed), &mut obs, &mut info).unwrap();
            let mut bits = vec![obs.map(f32::to_bits)];
            for t in 0..50 {
                let u = ((t as f32) * 0.37).sin() * 2.0;
                let s = env.step(&[u], &mut obs, &mut info).unwrap();
                bits.push(obs.map(f32::to_bits));
                bits.push([
                    s.reward.to_bits() as u32,
                    (s.reward.to_bits() >> 32) as u32,
                    0,
                ]);
            }
            bits
        };
        assert_eq!(run(42), run(42));
        assert_ne!(run(42), run(43));
    }

    #[test]
    fn reseeding_repeats_and_none_continues() {
        let mut env = Pendulum::new(0);
        let mut obs = [0.0; 3];
        let mut info = Info::new();
        env.reset(Some(8), &mut obs, &mut info).unwrap();
        let first = obs;
        env.reset(None, &mut obs, &mut info).unwrap();
        assert_ne!(obs, first, "reset(None) continues the stream");
        env.reset(Some(8), &mut obs, &mut info).unwrap();
        assert_eq!(obs, first);
        // The construction seed plays the role of the first reset seed.
        let mut fresh = Pendulum::new(8);
        fresh.reset(None, &mut obs, &mut info).unwrap();
        assert_eq!(obs, first);
    }

    #[test]
    fn bad_input_is_an_error_and_changes_nothing() {
        let mut env = Pendulum::new(0);
        let mut obs = [0.0; 3];
        let mut info = Info::new();
        assert_eq!(
            env.step(&[0.0], &mut obs, &mut info),
            Err(EnvError::ResetNeeded)
        );
        assert!(matches!(
            env.reset(None, &mut [0.0; 2], &mut info),
            Err(EnvError::ObservationLength {
                expected: 3,
                got: 2
            })
        ));
        env.reset(Some(1), &mut obs, &mut info).unwrap();
        let before = env.state();
        assert!(matches!(
            env.step(&[f32::NAN], &mut obs, &mut info),
            Err(EnvError::NonFiniteAction { index: 0, .. })
        ));
        assert!(matches!(
            env.step(&[0.0, 0.0], &mut obs, &mut info),
            Err(EnvError::ActionLength {
                expected: 1,
                got: 2
            })
        ));
        assert_eq!(env.state(), before);
        assert!(env.set_state(f64::NAN, 0.0).is_err());
        assert!(env.set_state(0.0, 9.0).is_err());
    }
}
