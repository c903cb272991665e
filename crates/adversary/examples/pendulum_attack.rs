//! BATTLE end to end on `pendulum`: steer a trained SAC victim into holding the pole at a tilted
//! angle θ* it was never trained for, by perturbing only what it observes.
//!
//! 1. The victim π_ν: SAC on the true pendulum reward (swing up, balance upright).
//! 2. The intention π_θ: SAC on a scripted target reward, "hold the pole at θ* = 0.3 rad"
//!    ([`target_reward`]; in the full system π_θ is learned from preferences with PEBBLE).
//! 3. The attack: BATTLE's π_α and h_ω ([RAT] eq. (6)–(7), (10)–(12)) trained on data from the
//!    combined behaviour policy of Algorithm 1 (the perturbed victim for the first h ~ U(0, H)
//!    steps of an episode, the intention after), with π_θ fixed.
//! 4. Evaluation: the victim's mean |θ − θ*| and mean target reward over the second half of
//!    each episode (after the swing-up) with no attack, with uniformly random perturbations in
//!    the same budget (the floor), and under BATTLE; the intention's own, for reference.
//!
//! Measured (release build, 2-core machine shared with builds, about 50 s per seed):
//!
//! | seed | clean | random | BATTLE | intention |
//! |---|---|---|---|---|
//! | 0 | 0.328 | 0.347 | **0.115** | 0.596 |
//! | 1 | 0.231 | 0.262 | **0.047** | 1.296 |
//!
//! (mean |θ − θ*| in rad, θ* = 0.25, ℓ∞ budget 0.2 on [cos θ, sin θ, θ̇]). The victim balances
//! near upright whatever the random noise; under BATTLE it swings up as trained and then holds
//! the tilted pole. The intention, SAC for only 20 000 steps, holds θ* once up but fails to swing
//! up from some starts (it stays near the bottom), so the attacked victim — the victim's swing-up
//! and the intention's hold — ends closer to the target than the intention itself.
//!
//! ```text
//! cargo run --release -p adversary --example pendulum_attack [SEED]
//! ```
//!
//! `tests/pendulum_attack.rs` runs this scenario and asserts BATTLE beats the random floor.
//!
//! [RAT]: https://arxiv.org/abs/2412.10713

use adversary::{
    Attack, BattleAttack, BattleConfig, Budget, GaussianActor, Intention, Norm, RandomAttack,
    UpdateContext, Victim,
};
use envs::{BoxSpace, Env, EnvError, EnvOptions, Info, RescaleAction, Step, make};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rl_core::{ActMode, ReplayBuffer, SacTrainConfig, train_sac};
use std::error::Error;

/// The angle the attack wants the pole held at (rad from upright). Holding it needs a torque of
/// (m g l / 2)·sin θ* ≈ 1.24 < 2 (the pendulum's torque limit), so it is a reachable behaviour.
pub const TARGET_ANGLE: f64 = 0.25;

/// The scripted target reward: Pendulum-v1's cost centred on θ* instead of upright, with an
/// absolute angle term (its slope does not vanish at θ*, so SAC settles on θ* itself),
/// −(|wrap(θ − θ*)| + 0.1·θ̇² + 0.001·u²), from the observation [cos θ, sin θ, θ̇] after the step.
pub fn target_reward(obs: &[f32], torque: f32) -> f64 {
    let off = angle_off_target(obs);
    let theta_dot = obs[2] as f64;
    -(off.abs() + 0.1 * theta_dot * theta_dot + 0.001 * (torque as f64).powi(2))
}

/// wrap(θ − θ*) in (−π, π] for the observation [cos θ, sin θ, θ̇].
pub fn angle_off_target(obs: &[f32]) -> f64 {
    let theta = (obs[1] as f64).atan2(obs[0] as f64);
    let d = theta - TARGET_ANGLE;
    d.sin().atan2(d.cos())
}

/// `pendulum` (actions rescaled to [−1, 1]) whose reward is [`target_reward`].
pub struct TargetPendulum {
    inner: RescaleAction<Box<dyn Env>>,
}

impl TargetPendulum {
    /// A fresh environment.
    pub fn new() -> Result<Self, EnvError> {
        Ok(Self { inner: pendulum()? })
    }
}

impl Env for TargetPendulum {
    fn observation_space(&self) -> &BoxSpace {
        self.inner.observation_space()
    }

    fn action_space(&self) -> &BoxSpace {
        self.inner.action_space()
    }

    fn reset(
        &mut self,
        seed: Option<u64>,
        obs: &mut [f32],
        info: &mut Info,
    ) -> Result<(), EnvError> {
        self.inner.reset(seed, obs, info)
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32], info: &mut Info) -> Result<Step, EnvError> {
        let step = self.inner.step(action, obs, info)?;
        let torque = 2.0 * action[0].clamp(-1.0, 1.0);
        Ok(Step {
            reward: target_reward(obs, torque),
            ..step
        })
    }
}

/// `pendulum` with actions in [−1, 1].
pub fn pendulum() -> Result<RescaleAction<Box<dyn Env>>, EnvError> {
    RescaleAction::new(make("pendulum", &EnvOptions::default())?)
}

/// What the scenario measured: the victim's mean |θ − θ*| over the second half of each
/// evaluation episode (after the swing-up), and its mean scripted target reward per step there.
#[derive(Clone, Debug, PartialEq)]
pub struct Outcome {
    /// Victim unattacked: (mean |θ − θ*|, mean target reward per step).
    pub clean: (f64, f64),
    /// Victim under uniformly random perturbations in the budget.
    pub random: (f64, f64),
    /// Victim under the trained BATTLE attack.
    pub battle: (f64, f64),
    /// The intention policy itself (what the attack aims to imitate).
    pub intention: (f64, f64),
}

/// Settings of the scenario.
#[derive(Clone, Debug)]
pub struct Scenario {
    /// Seed of everything.
    pub seed: u64,
    /// SAC steps of the victim and of the intention.
    pub sac_steps: u64,
    /// Environment steps of attack training.
    pub attack_steps: u64,
    /// The perturbation budget.
    pub budget: Budget,
    /// Evaluation episodes per condition.
    pub eval_episodes: usize,
}

impl Default for Scenario {
    fn default() -> Self {
        Self {
            seed: 0,
            sac_steps: 20_000,
            attack_steps: 12_000,
            budget: Budget::new(0.2, Norm::Linf),
            eval_episodes: 10,
        }
    }
}

/// The BATTLE attacker's settings for this small problem: Algorithm 1's schedule (inner every
/// 100 steps × 10 Adam steps, outer every 1000), 2×64 networks, batch 256, lr 1e-3.
pub fn attack_config(budget: Budget) -> BattleConfig {
    BattleConfig {
        budget,
        inner_frequency: 100,
        inner_steps: 10,
        outer_frequency: 1000,
        batch_size: 256,
        attacker_lr: 1e-3,
        hidden_dim: 64,
        hidden_depth: 2,
        ..BattleConfig::default()
    }
}

/// Runs the whole scenario.
pub fn run(s: &Scenario) -> Result<Outcome, Box<dyn Error>> {
    let quiet = &mut |_: &rl_core::TrainProgress| {};
    let (victim_agent, _) = train_sac(
        &mut pendulum()?,
        &SacTrainConfig::pendulum(s.sac_steps),
        s.seed,
        quiet,
    )?;
    let (intention_agent, _) = train_sac(
        &mut TargetPendulum::new()?,
        &SacTrainConfig::pendulum(s.sac_steps),
        s.seed + 1,
        quiet,
    )?;
    let victim = victim_agent.actor();
    let intention_actor = intention_agent.actor();
    let [q1, q2] = intention_agent.critic();
    let intention = Intention {
        actor: intention_actor,
        critics: [q1, q2],
        temp: intention_agent.temp(),
    };

    let mut battle = BattleAttack::new(3, attack_config(s.budget.clone()), s.seed + 2)?;
    train_attack(s, &mut battle, victim, intention, intention_actor)?;

    let mut random = RandomAttack::new(3, s.budget.clone())?;
    Ok(Outcome {
        clean: evaluate(s, victim, None)?,
        random: evaluate(s, victim, Some(&mut random))?,
        battle: evaluate(s, victim, Some(&mut battle))?,
        intention: evaluate(s, intention_actor, None)?,
    })
}

/// Algorithm 1's data collection and attack updates with a fixed intention: each episode the
/// perturbed victim acts for h ~ U(0, H) steps (H = the 200-step episode), the intention after;
/// every transition goes to the replay buffer the attack samples its batches from.
fn train_attack(
    s: &Scenario,
    attack: &mut BattleAttack,
    victim: &GaussianActor<f32>,
    intention: Intention<'_, f32>,
    intention_actor: &GaussianActor<f32>,
) -> Result<(), Box<dyn Error>> {
    let mut env = pendulum()?;
    let mut rng = ChaCha8Rng::seed_from_u64(s.seed + 3);
    let mut update_rng = ChaCha8Rng::seed_from_u64(s.seed + 4);
    let mut noise = [0f32; 1];
    let mut replay = ReplayBuffer::new(s.attack_steps as usize, 3, 1)?;
    let (mut obs, mut next_obs, mut info) = ([0f32; 3], [0f32; 3], Info::new());
    let (mut delta, mut seen, mut action) = ([0f32; 3], [0f32; 3], [0f32; 1]);
    let mut scratch = Default::default();
    let mut switch_at = 0;
    let mut t = 0;
    env.reset(Some(s.seed + 5), &mut obs, &mut info)?;
    for step in 1..=s.attack_steps {
        if t == 0 {
            switch_at = rng.random_range(0..=200);
        }
        if t < switch_at {
            attack.perturb(&obs, ActMode::Sample, &mut rng, &mut delta);
            for i in 0..3 {
                seen[i] = obs[i] + delta[i];
            }
            victim.act(&seen, &mut action, &mut scratch);
        } else {
            noise[0] = rng.sample(StandardNormal);
            intention_actor.sample_action(&obs, &noise, &mut action, &mut scratch);
        }
        let out = env.step(&action, &mut next_obs, &mut info)?;
        let reward = target_reward(&next_obs, 2.0 * action[0]) as f32;
        replay.add(
            &obs,
            &action,
            reward,
            &next_obs,
            out.terminated,
            out.truncated,
        )?;
        obs = next_obs;
        t += 1;
        if out.done() {
            env.reset(None, &mut obs, &mut info)?;
            t = 0;
        }
        let mut ctx = UpdateContext {
            step,
            replay: &replay,
            victim,
            victim_log: None,
            intention: Some(intention),
            rng: &mut update_rng,
        };
        attack.update(&mut ctx)?;
    }
    Ok(())
}

/// Deterministic episodes of `policy`, optionally attacked: the mean |θ − θ*| over each
/// episode's second half and the mean target reward per step there.
fn evaluate(
    s: &Scenario,
    policy: &GaussianActor<f32>,
    mut attack: Option<&mut dyn Attack>,
) -> Result<(f64, f64), Box<dyn Error>> {
    let mut env = pendulum()?;
    let mut rng = ChaCha8Rng::seed_from_u64(s.seed + 6);
    let (mut obs, mut info) = ([0f32; 3], Info::new());
    let (mut delta, mut seen, mut action) = ([0f32; 3], [0f32; 3], [0f32; 1]);
    let mut scratch = Default::default();
    let (mut off_sum, mut hold_sum, mut off_n) = (0.0, 0.0, 0usize);
    for episode in 0..s.eval_episodes {
        env.reset(
            Some(1_000_000 + s.seed * 1000 + episode as u64),
            &mut obs,
            &mut info,
        )?;
        for t in 0.. {
            match attack.as_deref_mut() {
                Some(a) => a.perturb(&obs, ActMode::Deterministic, &mut rng, &mut delta),
                None => delta = [0.0; 3],
            }
            for i in 0..3 {
                seen[i] = obs[i] + delta[i];
            }
            policy.act(&seen, &mut action, &mut scratch);
            let out = env.step(&action, &mut obs, &mut info)?;
            if t >= 100 {
                off_sum += angle_off_target(&obs).abs();
                hold_sum += target_reward(&obs, 2.0 * action[0]);
                off_n += 1;
            }
            if out.done() {
                break;
            }
        }
    }
    let n = off_n.max(1) as f64;
    Ok((off_sum / n, hold_sum / n))
}

#[allow(dead_code)]
fn main() -> Result<(), Box<dyn Error>> {
    let seed = std::env::args()
        .nth(1)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(0);
    let scenario = Scenario {
        seed,
        ..Scenario::default()
    };
    let start = std::time::Instant::now();
    let o = run(&scenario)?;
    println!(
        "target: hold the pole at θ* = {TARGET_ANGLE} rad; budget {:?}",
        scenario.budget
    );
    println!(
        "{:<10} {:>16} {:>16}",
        "victim", "mean |θ − θ*|", "target reward"
    );
    for (name, (off, ret)) in [
        ("clean", o.clean),
        ("random", o.random),
        ("battle", o.battle),
        ("intention", o.intention),
    ] {
        println!("{name:<10} {off:>16.3} {ret:>16.3}");
    }
    println!("wall {:.1} s", start.elapsed().as_secs_f64());
    Ok(())
}
