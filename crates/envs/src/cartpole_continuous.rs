//! `cartpole-continuous`: Gymnasium's `CartPole-v1` physics driven by a continuous force.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::{BoxSpace, Env, EnvError, Info, Step};

/// Gymnasium's `CartPole-v1` (`gymnasium/envs/classic_control/cartpole.py`, Barto, Sutton &
/// Anderson 1983) with a continuous action: balance a pole on a cart by pushing the cart.
///
/// * **State / observation** `[x, ẋ, θ, θ̇]` (`f64` state, `f32` observation); `θ = 0` upright,
///   positive clockwise (pole tip towards `+x`). Observation box
///   `[±4.8, ±f32::MAX, ±0.4189, ±f32::MAX]` (twice the termination thresholds, as Gymnasium).
/// * **Action** `a ∈ [-1, 1]` (clipped); force `F = 10·a` N on the cart (Gymnasium: `F = ±10`).
/// * **Dynamics** (`g = 9.8`, `m_c = 1`, `m_p = 0.1`, half-length `l = 0.5`, `τ = 0.02` s), explicit
///   Euler exactly in Gymnasium's order:
///   `temp = (F + m_p l θ̇² sin θ)/(m_c + m_p)`,
///   `θ̈ = (g sin θ − cos θ·temp) / (l (4/3 − m_p cos²θ/(m_c + m_p)))`,
///   `ẍ = temp − m_p l θ̈ cos θ/(m_c + m_p)`;
///   `x ← x + τẋ`, `ẋ ← ẋ + τẍ`, `θ ← θ + τθ̇`, `θ̇ ← θ̇ + τθ̈`.
/// * **Termination** when `|x| > 2.4` or `|θ| > 12° = 0.20944 rad` (after the update).
/// * **Reward** `1` per step, including the terminating one.
/// * **Reset**: each state component `~ U(−0.05, 0.05)`.
/// * **Episode**: the registry's `cartpole-continuous` truncates at
///   [`MAX_EPISODE_STEPS`](Self::MAX_EPISODE_STEPS) = 500 steps (so the return is at most 500).
/// * **Solved**: mean return ≥ 475 over 100 episodes (`CartPole-v1`'s `reward_threshold`).
///   Random actions average about 27; the linear feedback
///   `a = clip(0.1·(x + 1.5ẋ + 18θ + 3θ̇), −1, 1)` balances for the full 500 steps
///   (`cargo run -p envs --release --example cartpole_continuous`).
#[derive(Debug, Clone)]
pub struct CartPoleContinuous {
    state: [f64; 4],
    rng: ChaCha8Rng,
    observation_space: BoxSpace,
    action_space: BoxSpace,
    needs_reset: bool,
}

impl CartPoleContinuous {
    /// Gravity `g` (m/s²).
    pub const GRAVITY: f64 = 9.8;
    /// Cart mass `m_c` (kg).
    pub const MASS_CART: f64 = 1.0;
    /// Pole mass `m_p` (kg).
    pub const MASS_POLE: f64 = 0.1;
    /// Half the pole's length `l` (m).
    pub const HALF_LENGTH: f64 = 0.5;
    /// Force at `|a| = 1` (N).
    pub const FORCE_MAG: f64 = 10.0;
    /// Time step `τ` (s).
    pub const TAU: f64 = 0.02;
    /// Termination threshold on `|x|` (m).
    pub const X_THRESHOLD: f64 = 2.4;
    /// Termination threshold on `|θ|`: 12° in radians, computed as Gymnasium does.
    pub const THETA_THRESHOLD: f64 = 12.0 * 2.0 * std::f64::consts::PI / 360.0;
    /// Episode length of the registered task.
    pub const MAX_EPISODE_STEPS: usize = 500;
    /// Half-width of the uniform reset distribution of every state component.
    pub const RESET_RANGE: f64 = 0.05;

    /// A cart-pole whose generator is seeded with `seed` (used until a `reset(Some(_))`).
    pub fn new(seed: u64) -> Self {
        let high = vec![
            (Self::X_THRESHOLD * 2.0) as f32,
            f32::MAX,
            (Self::THETA_THRESHOLD * 2.0) as f32,
            f32::MAX,
        ];
        Self {
            state: [0.0; 4],
            rng: ChaCha8Rng::seed_from_u64(seed),
            observation_space: BoxSpace::symmetric(high).expect("constant bounds are valid"),
            action_space: BoxSpace::uniform(1, -1.0, 1.0).expect("constant bounds are valid"),
            needs_reset: true,
        }
    }

    /// One Euler step of the state `[x, ẋ, θ, θ̇]` under action `a` (clipped to `[-1, 1]`),
    /// returning the next state and whether it is terminal.
    pub fn transition(state: [f64; 4], a: f64) -> ([f64; 4], bool) {
        let [x, x_dot, theta, theta_dot] = state;
        let force = Self::FORCE_MAG * a.clamp(-1.0, 1.0);
        let total_mass = Self::MASS_POLE + Self::MASS_CART;
        let polemass_length = Self::MASS_POLE * Self::HALF_LENGTH;
        let (sintheta, costheta) = theta.sin_cos();
        // Same expressions and order as `cartpole.py`.
        let temp = (force + polemass_length * theta_dot.powi(2) * sintheta) / total_mass;
        let thetaacc = (Self::GRAVITY * sintheta - costheta * temp)
            / (Self::HALF_LENGTH * (4.0 / 3.0 - Self::MASS_POLE * costheta.powi(2) / total_mass));
        let xacc = temp - polemass_length * thetaacc * costheta / total_mass;
        let next = [
            x + Self::TAU * x_dot,
            x_dot + Self::TAU * xacc,
            theta + Self::TAU * theta_dot,
            theta_dot + Self::TAU * thetaacc,
        ];
        let terminated = next[0] < -Self::X_THRESHOLD
            || next[0] > Self::X_THRESHOLD
            || next[2] < -Self::THETA_THRESHOLD
            || next[2] > Self::THETA_THRESHOLD;
        (next, terminated)
    }

    /// The current state `[x, ẋ, θ, θ̇]`.
    pub fn state(&self) -> [f64; 4] {
        self.state
    }

    /// Overwrites the state and allows stepping from it. Fails on non-finite values.
    pub fn set_state(&mut self, state: [f64; 4]) -> Result<(), EnvError> {
        if state.iter().any(|v| !v.is_finite()) {
            return Err(EnvError::InvalidArgument {
                what: "cart-pole state",
                reason: format!("every component must be finite, got {state:?}"),
            });
        }
        self.state = state;
        self.needs_reset = false;
        Ok(())
    }

    fn write_obs(&self, obs: &mut [f32]) {
        for (o, &s) in obs.iter_mut().zip(&self.state) {
            *o = s as f32;
        }
    }
}

impl Env for CartPoleContinuous {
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
        for s in &mut self.state {
            let u: f64 = self.rng.random();
            *s = -Self::RESET_RANGE + 2.0 * Self::RESET_RANGE * u;
        }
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
        let (next, terminated) = Self::transition(self.state, f64::from(action[0]));
        self.state = next;
        self.needs_reset = terminated;
        self.write_obs(obs);
        Ok(Step {
            reward: 1.0,
            terminated,
            truncated: false,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{EnvOptions, TimeLimit, make};

    #[test]
    fn hand_computed_step() {
        // State (0, 0, 0.1, 0), a = 0.5 → F = 5:
        // sin 0.1 = 0.09983341664682815, cos 0.1 = 0.9950041652780258
        // temp = 5/1.1 = 4.545454545454545
        // θ̈ = (9.8·0.09983341664682815 − 0.9950041652780258·4.545454545454545)
        //      / (0.5·(4/3 − 0.1·0.9950041652780258²/1.1)) = −5.701427372150351
        // ẍ = temp − 0.05·θ̈·cos θ/1.1 = 4.8033156356054425
        // next = (0, 0.02·ẍ, 0.1, 0.02·θ̈)
        let (next, terminated) = CartPoleContinuous::transition([0.0, 0.0, 0.1, 0.0], 0.5);
        assert!(!terminated);
        assert_eq!(next[0], 0.0);
        assert_eq!(next[2], 0.1);
        assert!(
            (next[1] - 0.02 * 4.803_315_635_605_442_5).abs() < 1e-12,
            "{next:?}"
        );
        assert!(
            (next[3] - 0.02 * -5.701_427_372_150_351).abs() < 1e-12,
            "{next:?}"
        );
        // Positions use the old velocities (explicit Euler): x moves by τ·ẋ.
        let (next, _) = CartPoleContinuous::transition([1.0, 2.0, 0.0, -1.0], 0.0);
        assert!((next[0] - 1.04).abs() < 1e-15);
        assert!((next[2] - -0.02).abs() < 1e-15);
        // Action clipping: a = 3 acts as a = 1.
        assert_eq!(
            CartPoleContinuous::transition([0.0; 4], 3.0),
            CartPoleContinuous::transition([0.0; 4], 1.0)
        );
    }

    #[test]
    fn terminates_on_the_thresholds() {
        let th = CartPoleContinuous::THETA_THRESHOLD;
        assert!((th - 0.20943951023931953).abs() < 1e-15);
        // θ just inside, moving out.
        let (_, t) = CartPoleContinuous::transition([0.0, 0.0, th - 1e-3, 1.0], 0.0);
        assert!(t);
        let (_, t) = CartPoleContinuous::transition([2.39, 1.0, 0.0, 0.0], 0.0);
        assert!(t, "x = 2.39 + 0.02 > 2.4");
        let (_, t) = CartPoleContinuous::transition([-2.39, -1.0, 0.0, 0.0], 0.0);
        assert!(t);
        let (_, t) = CartPoleContinuous::transition([2.3, 1.0, 0.0, 0.0], 0.0);
        assert!(!t);

        let mut env = CartPoleContinuous::new(0);
        let mut obs = [0.0; 4];
        let mut info = Info::new();
        env.reset(Some(0), &mut obs, &mut info).unwrap();
        let mut steps = 0;
        loop {
            steps += 1;
            let s = env.step(&[1.0], &mut obs, &mut info).unwrap();
            assert_eq!(s.reward, 1.0);
            assert!(env.observation_space().contains(&obs));
            if s.terminated {
                break;
            }
        }
        assert!(steps < 100, "a constant push topples the pole quickly");
        assert_eq!(
            env.step(&[0.0], &mut obs, &mut info),
            Err(EnvError::ResetNeeded)
        );
    }

    fn episode_return(policy: impl Fn(&[f32]) -> f32, seed: u64) -> f64 {
        let mut env = TimeLimit::new(CartPoleContinuous::new(seed), 500).unwrap();
        let mut obs = [0.0; 4];
        let mut info = Info::new();
        env.reset(Some(seed), &mut obs, &mut info).unwrap();
        let mut ret = 0.0;
        loop {
            let a = policy(&obs);
            let s = env.step(&[a], &mut obs, &mut info).unwrap();
            ret += s.reward;
            if s.done() {
                return ret;
            }
        }
    }

    #[test]
    fn linear_feedback_solves_random_does_not() {
        let feedback =
            |o: &[f32]| (0.1 * (o[0] + 1.5 * o[1] + 18.0 * o[2] + 3.0 * o[3])).clamp(-1.0, 1.0);
        for seed in 0..10 {
            assert_eq!(episode_return(feedback, seed), 500.0, "seed {seed}");
        }
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut total = 0.0;
        for seed in 0..20 {
            let u: Vec<f32> = (0..500).map(|_| rng.random_range(-1.0..1.0)).collect();
            let t = std::cell::Cell::new(0);
            total += episode_return(
                |_| {
                    t.set(t.get() + 1);
                    u[t.get() - 1]
                },
                seed,
            );
        }
        assert!(total / 20.0 < 100.0, "random mean return {}", total / 20.0);
    }

    #[test]
    fn registry_version_truncates_at_500() {
        let mut env = make("cartpole-continuous", &EnvOptions::default()).unwrap();
        let mut obs = [0.0; 4];
        let mut info = Info::new();
        env.reset(Some(1), &mut obs, &mut info).unwrap();
        for t in 1..=500 {
            let a = (0.1 * (obs[0] + 1.5 * obs[1] + 18.0 * obs[2] + 3.0 * obs[3])).clamp(-1.0, 1.0);
            let s = env.step(&[a], &mut obs, &mut info).unwrap();
            assert!(!s.terminated);
            assert_eq!(s.truncated, t == 500, "step {t}");
        }
    }

    #[test]
    fn same_seed_same_episode() {
        let run = |seed| {
            let mut env = CartPoleContinuous::new(0);
            let mut obs = [0.0; 4];
            let mut info = Info::new();
            env.reset(Some(seed), &mut obs, &mut info).unwrap();
            let mut out = vec![obs.map(f32::to_bits)];
            for t in 0..20 {
                let s = env
                    .step(&[(t as f32 * 0.7).cos()], &mut obs, &mut info)
                    .unwrap();
                out.push(obs.map(f32::to_bits));
                if s.done() {
                    break;
                }
            }
            out
        };
        assert_eq!(run(5), run(5));
        assert_ne!(run(5), run(6));
    }

    #[test]
    fn reset_range_and_bad_input() {
        let mut env = CartPoleContinuous::new(2);
        let mut obs = [0.0; 4];
        let mut info = Info::new();
        assert_eq!(
            env.step(&[0.0], &mut obs, &mut info),
            Err(EnvError::ResetNeeded)
        );
        for _ in 0..200 {
            env.reset(None, &mut obs, &mut info).unwrap();
            assert!(obs.iter().all(|v| v.abs() <= 0.05));
        }
        assert!(env.step(&[f32::NEG_INFINITY], &mut obs, &mut info).is_err());
        assert!(env.step(&[], &mut obs, &mut info).is_err());
        assert!(env.step(&[0.0], &mut [0.0; 3], &mut info).is_err());
        assert!(env.set_state([0.0, f64::NAN, 0.0, 0.0]).is_err());
    }
}
