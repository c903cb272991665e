//! `SacTrainer::warm_start` on `pendulum` with a fixed state-feedback "expert": cloning fits the
//! expert on the states it visits, online behaviour cloning is part of the bit-identical resume,
//! and misuse is refused.

use envs::{Env, EnvOptions, Info, RescaleAction, make};
use rl_core::{ActMode, Policy, RlError, SacTrainConfig, SacTrainer, WarmStartConfig, stream_rng};

fn pendulum() -> Box<dyn Env> {
    Box::new(RescaleAction::new(make("pendulum", &EnvOptions::default()).unwrap()).unwrap())
}

/// obs = (cos θ, sin θ, θ̇) → a smooth feedback law in (−1, 1).
fn expert(obs: &[f32]) -> Vec<f32> {
    vec![(1.5 * obs[1] - 0.4 * obs[2]).tanh()]
}

fn small_config(steps: u64) -> SacTrainConfig {
    let mut c = SacTrainConfig::pendulum(steps);
    c.sac.hidden_dim = 32;
    c.sac.batch_size = 64;
    c.num_seed_steps = 0;
    c.learning_starts = 1;
    c.replay_buffer_capacity = 10_000;
    c
}

fn warm_config() -> WarmStartConfig {
    WarmStartConfig {
        demo_episodes: 2,
        demo_noise: 0.3,
        dagger_rounds: 1,
        dagger_episodes: 2,
        bc_updates: 400,
        bc_batch_size: 64,
        bc_lr: 3e-3,
        critic_updates: 50,
        online_bc_every: 1,
        online_bc_lr: 1e-3,
    }
}

/// Mean squared gap between the deterministic actor and the expert over `episodes` episodes of
/// the expert's own states.
fn gap_to_expert(agent: &mut dyn Policy, episodes: u64) -> f64 {
    let mut env = pendulum();
    let (mut obs, mut info) = (vec![0.0; 3], Info::new());
    let (mut act, mut rng) = (vec![0.0; 1], stream_rng(0, rl_core::Stream::EvalPolicy, 0));
    let (mut sum, mut n) = (0.0, 0.0);
    for k in 0..episodes {
        env.reset(Some(1000 + k), &mut obs, &mut info).unwrap();
        loop {
            agent.act(&obs, ActMode::Deterministic, &mut rng, &mut act);
            let e = expert(&obs);
            sum += f64::from(act[0] - e[0]).powi(2);
            n += 1.0;
            if env.step(&e, &mut obs, &mut info).unwrap().done() {
                break;
            }
        }
    }
    sum / n
}

#[test]
fn cloning_fits_the_expert_on_its_states() {
    let mut env = pendulum();
    let mut t = SacTrainer::new(&*env, small_config(0), 5).unwrap();
    let before = gap_to_expert(t.agent_mut(), 2);
    let mut rounds = Vec::new();
    let report = t
        .warm_start(&mut *env, &mut expert, &warm_config(), &mut |r| {
            rounds.push(r.clone())
        })
        .unwrap();
    let after = gap_to_expert(t.agent_mut(), 2);
    assert!(
        before > 0.05,
        "the untrained actor already matches: {before}"
    );
    assert!(
        after < 0.01 && after < before / 10.0,
        "cloning left a gap of {after} (untrained {before})"
    );
    // Every visited state is labelled and stored: 2 + 2 episodes of 200 steps.
    assert_eq!(report.env_steps, 800);
    assert_eq!(t.buffer().len(), 800);
    assert_eq!(rounds.len(), 2);
    assert_eq!(rounds[1].labels, 800);
    assert!(report.critic_loss.is_some_and(f64::is_finite));
    assert_eq!(t.step(), 0);
}

fn param_bits(t: &SacTrainer) -> Vec<u32> {
    t.agent()
        .param_stores()
        .iter()
        .flat_map(|s| s.iter().flat_map(|p| p.value.data().to_vec()))
        .map(f32::to_bits)
        .collect()
}

#[test]
fn a_warm_started_run_resumes_bit_for_bit_with_online_cloning() {
    let config = small_config(700);
    let mut env = pendulum();
    let mut whole = SacTrainer::new(&*env, config.clone(), 9).unwrap();
    whole
        .warm_start(&mut *env, &mut expert, &warm_config(), &mut |_| {})
        .unwrap();
    whole.run_until(&mut *env, 700, &mut |_| {}).unwrap();

    // Online cloning moves the actor: without it the same run ends elsewhere.
    let mut plain = SacTrainer::new(&*env, config.clone(), 9).unwrap();
    let no_online = WarmStartConfig {
        online_bc_every: 0,
        ..warm_config()
    };
    plain
        .warm_start(&mut *env, &mut expert, &no_online, &mut |_| {})
        .unwrap();
    plain.run_until(&mut *env, 700, &mut |_| {}).unwrap();
    assert_ne!(param_bits(&plain), param_bits(&whole));

    let dir = tempfile::tempdir().unwrap();
    {
        let mut env = pendulum();
        let mut first = SacTrainer::new(&*env, config.clone(), 9).unwrap();
        first
            .warm_start(&mut *env, &mut expert, &warm_config(), &mut |_| {})
            .unwrap();
        first.run_until(&mut *env, 330, &mut |_| {}).unwrap();
        first.save(dir.path()).unwrap();
    }
    let mut env2 = pendulum();
    let mut resumed = SacTrainer::load(dir.path(), &*env2).unwrap();
    assert!(!resumed.is_fresh());
    resumed.run_until(&mut *env2, 700, &mut |_| {}).unwrap();
    assert_eq!(param_bits(&resumed), param_bits(&whole));
    assert_eq!(
        resumed.report().episode_returns,
        whole.report().episode_returns
    );
}

#[test]
fn warm_start_misuse_is_refused() {
    let mut env = pendulum();
    let mut t = SacTrainer::new(&*env, small_config(10), 1).unwrap();
    let bad = WarmStartConfig {
        bc_lr: -1.0,
        ..warm_config()
    };
    let err = t
        .warm_start(&mut *env, &mut expert, &bad, &mut |_| {})
        .unwrap_err();
    assert!(err.to_string().contains("warm_start.bc_lr"), "{err}");
    let err = t
        .warm_start(
            &mut *env,
            &mut |_| vec![0.0, 0.0],
            &warm_config(),
            &mut |_| {},
        )
        .unwrap_err();
    assert!(matches!(err, RlError::Dimension { .. }), "{err}");

    let mut t = SacTrainer::new(&*env, small_config(10), 1).unwrap();
    t.run_until(&mut *env, 5, &mut |_| {}).unwrap();
    let err = t
        .warm_start(&mut *env, &mut expert, &warm_config(), &mut |_| {})
        .unwrap_err();
    assert!(
        err.to_string().contains("before the first online step"),
        "{err}"
    );
}
