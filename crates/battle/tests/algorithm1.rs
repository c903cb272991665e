//! [RAT] Algorithm 1 through `battle::algorithm1::AttackHooks` on `pendulum`: the combined
//! behaviour policy's switch statistics, and BATTLE learning — from preferences only — to steer a
//! trained SAC victim into holding the pole at a tilted angle, against the random floor.

use adversary::{BattleAttack, BattleConfig, Budget, GaussianActor, Norm, RandomAttack};
use battle::algorithm1::{AttackHooks, SuccessSignal, TeacherSignal};
use envs::{BoxSpace, Env, EnvError, EnvOptions, Info, RescaleAction, Step, make};
use pbrl::{Pebble, PebbleConfig, PebbleHooks, ScriptedTeacher, TeacherConfig};
use rl_core::{SacConfig, SacTrainConfig, Stream, SuccessMeasure, derive_seed, train_sac};

/// The pole angle the attack aims for (rad from upright; holdable with the torque limit).
const TARGET_ANGLE: f64 = 0.25;

/// `pendulum` (actions in [−1, 1]) reporting the custom target in its info:
/// `target_reward` = −(|wrap(θ − θ*)| + 0.1·θ̇² + 0.001·u²), `target_success` = |θ − θ*| < 0.1.
struct TargetPendulum(RescaleAction<Box<dyn Env>>);

fn pendulum() -> RescaleAction<Box<dyn Env>> {
    RescaleAction::new(make("pendulum", &EnvOptions::default()).unwrap()).unwrap()
}

impl Env for TargetPendulum {
    fn observation_space(&self) -> &BoxSpace {
        self.0.observation_space()
    }

    fn action_space(&self) -> &BoxSpace {
        self.0.action_space()
    }

    fn reset(
        &mut self,
        seed: Option<u64>,
        obs: &mut [f32],
        info: &mut Info,
    ) -> Result<(), EnvError> {
        self.0.reset(seed, obs, info)
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32], info: &mut Info) -> Result<Step, EnvError> {
        let s = self.0.step(action, obs, info)?;
        let theta = f64::from(obs[1]).atan2(f64::from(obs[0]));
        let off = (theta - TARGET_ANGLE)
            .sin()
            .atan2((theta - TARGET_ANGLE).cos());
        let (theta_dot, u) = (
            f64::from(obs[2]),
            2.0 * f64::from(action[0].clamp(-1.0, 1.0)),
        );
        info.set(
            "target_reward",
            -(off.abs() + 0.1 * theta_dot * theta_dot + 0.001 * u * u),
        );
        info.set("target_success", f64::from(u8::from(off.abs() < 0.1)));
        Ok(s)
    }
}

fn teacher() -> ScriptedTeacher {
    ScriptedTeacher::new(TeacherConfig::scripted()).unwrap()
}

fn target_success() -> SuccessSignal {
    SuccessSignal {
        key: "target_success".into(),
        measure: SuccessMeasure::FinalStep,
    }
}

/// PEBBLE at pendulum size (`PebbleConfig::pendulum`, pbrl's learning test) for `steps`.
fn pebble_config(steps: u64) -> PebbleConfig {
    PebbleConfig {
        num_train_steps: steps,
        ..PebbleConfig::pendulum()
    }
}

fn trained_victim(seed: u64) -> GaussianActor<f32> {
    let config = SacTrainConfig::pendulum(20_000);
    let (agent, _) = train_sac(&mut pendulum(), &config, seed, &mut |_| {}).unwrap();
    agent.actor().clone()
}

#[test]
fn the_combined_policy_hands_over_at_a_uniform_step() {
    // An untrained victim is enough: only who acts when is counted.
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
    let victim = GaussianActor::<f32>::new("v", 3, 1, 8, 1, [-5.0, 2.0], &mut rng);
    let mut attack = RandomAttack::new(3, Budget::new(0.1, Norm::Linf)).unwrap();
    let mut config = pebble_config(20_000);
    config.num_seed_steps = 0;
    config.num_unsup_steps = 30_000; // no feedback: the intention only pre-trains
    config.sac.hidden_dim = 8;
    config.sac.batch_size = 8;
    let mut hooks = AttackHooks::new(
        &victim,
        &mut attack,
        200,
        TeacherSignal::Info("target_reward".into()),
        target_success(),
        0,
    );
    let mut p = Pebble::new(3, 1, &config, 0).unwrap();
    let mut env = TargetPendulum(pendulum());
    p.run_until(&mut env, &mut teacher(), &mut hooks, 20_000, &mut |_| {})
        .unwrap();
    // 100 episodes of 200 steps, h ~ U{0..199}: the victim acts E[h]/200 = 0.4975 of the steps,
    // with a std of the mean of √((200²−1)/12)/√100 / 200 ≈ 0.029.
    let (victim_steps, intention_steps) = hooks.switch_counts();
    assert_eq!(victim_steps + intention_steps, 20_000);
    let fraction = victim_steps as f64 / 20_000.0;
    assert!(
        (fraction - 0.4975).abs() < 3.0 * 0.029,
        "victim fraction {fraction}"
    );
    assert!(hooks.switch_step() < 200);
}

#[test]
fn battle_learns_from_preferences_to_steer_the_victim_past_the_random_floor() {
    let seed = 0;
    let victim = trained_victim(seed);
    let budget = Budget::new(0.2, Norm::Linf);
    let attack_config = BattleConfig {
        budget: budget.clone(),
        batch_size: 256,
        attacker_lr: 1e-3,
        hidden_dim: 64,
        hidden_depth: 2,
        ..BattleConfig::default()
    };
    let mut battle = BattleAttack::new(3, attack_config, seed).unwrap();
    let mut random = RandomAttack::new(3, budget).unwrap();
    let signal = || TeacherSignal::Info("target_reward".into());
    let mut env = TargetPendulum(pendulum());
    let mut p = Pebble::new(3, 1, &pebble_config(20_000), seed).unwrap();
    let battle_eval = {
        let mut hooks =
            AttackHooks::new(&victim, &mut battle, 200, signal(), target_success(), seed);
        p.run_until(&mut env, &mut teacher(), &mut hooks, 20_000, &mut |_| {})
            .unwrap();
        let losses = hooks.last_losses().cloned();
        let e = p
            .final_evaluation(&mut env, &mut hooks, &mut |_| {})
            .unwrap();
        eprintln!(
            "battle: {e:?}, last losses {losses:?}, labels {}",
            p.preferences().counts().stored()
        );
        e
    };
    let random_eval = {
        let mut hooks =
            AttackHooks::new(&victim, &mut random, 200, signal(), target_success(), seed);
        // The same episodes as the final evaluation (the hook ignores the agent).
        let mut unused = rl_core::SacAgent::new(3, 1, SacConfig::default(), 0).unwrap();
        let eval_seed = derive_seed(seed, Stream::EvalEpisode, 20_000);
        hooks
            .evaluate(&mut env, &mut unused, 10, eval_seed)
            .unwrap()
    };
    eprintln!("random: {random_eval:?}");
    assert!(
        battle_eval.success_rate >= random_eval.success_rate + 0.5,
        "battle {battle_eval:?} random {random_eval:?}"
    );
    assert!(battle_eval.return_mean > random_eval.return_mean);
}
