//! PPO agent and learner contracts: determinism, save → load, KL early stop, typed errors.
//! Short runs; fine in debug builds.

use envs::{BoxSpace, Env, EnvError, EnvOptions, Info, Step, make};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rl_core::{
    AGENT_JSON, AGENT_TENSORS, ActMode, Policy, PpoAgent, PpoConfig, PpoProgress, RlError,
    train_ppo,
};

/// A small config so a run of a few thousand steps is quick.
fn small() -> PpoConfig {
    PpoConfig {
        num_steps: 256,
        num_minibatches: 4,
        update_epochs: 4,
        ..PpoConfig::default()
    }
}

fn train(config: &PpoConfig, steps: usize, seed: u64) -> (PpoAgent, rl_core::PpoReport) {
    let mut env = make("point-reach", &EnvOptions::default()).unwrap();
    train_ppo(env.as_mut(), config, steps, seed, &mut |_| {}).unwrap()
}

fn params(agent: &PpoAgent) -> Vec<f32> {
    let p = agent.policy();
    p.mean_net()
        .params()
        .iter()
        .chain(p.log_std().iter())
        .chain(agent.value_net().params().iter())
        .flat_map(|p| p.value.data().to_vec())
        .collect()
}

#[test]
fn same_seed_gives_identical_parameters_and_episodes() {
    let (a, ra) = train(&small(), 1024, 3);
    let (b, rb) = train(&small(), 1024, 3);
    assert_eq!(params(&a), params(&b));
    assert_eq!(ra.episodes, rb.episodes);
    assert_eq!(ra.final_stats.policy_loss, rb.final_stats.policy_loss);
    assert_eq!(a.obs_rms().unwrap().state(), b.obs_rms().unwrap().state());
    let (c, _) = train(&small(), 1024, 4);
    assert_ne!(params(&a), params(&c));
    assert_eq!(ra.global_steps, 1024);
    assert_eq!(ra.iterations, 4);
    assert_eq!(ra.episodes.len(), 10); // 100-step episodes
}

#[test]
fn save_then_load_gives_identical_actions_values_and_metadata() {
    let (mut agent, report) = train(&small(), 512, 5);
    let dir = tempfile::tempdir().unwrap();
    agent.save(dir.path(), "point-reach").unwrap();
    let mut loaded = PpoAgent::load(dir.path(), 6, 2).unwrap();
    assert_eq!(params(&agent), params(&loaded));
    assert_eq!(loaded.config(), agent.config());
    assert_eq!(loaded.action_space(), agent.action_space());
    assert_eq!(loaded.updates(), report.iterations as u64);
    assert_eq!(
        loaded.obs_rms().unwrap().state(),
        agent.obs_rms().unwrap().state()
    );
    let meta = PpoAgent::read_metadata(dir.path()).unwrap();
    assert_eq!(
        (meta.task.as_str(), meta.algo.as_str()),
        ("point-reach", "ppo")
    );
    assert_eq!((meta.obs_dim, meta.act_dim), (6, 2));
    let names: Vec<String> = autodiff::inspect(dir.path().join(AGENT_TENSORS))
        .unwrap()
        .into_iter()
        .map(|i| i.name)
        .collect();
    for n in [
        "actor_mean.0.weight",
        "actor_mean.4.bias",
        "actor_logstd",
        "critic.4.weight",
    ] {
        assert!(names.iter().any(|m| m == n), "{n} in {names:?}");
    }
    let mut obs_rng = ChaCha8Rng::seed_from_u64(0);
    for mode in [ActMode::Deterministic, ActMode::Sample] {
        let (mut r1, mut r2) = (ChaCha8Rng::seed_from_u64(9), ChaCha8Rng::seed_from_u64(9));
        for _ in 0..20 {
            let obs: Vec<f32> = (0..6)
                .map(|_| rand::RngExt::random_range(&mut obs_rng, -1.0..1.0))
                .collect();
            let (mut a1, mut a2) = ([0.0; 2], [0.0; 2]);
            agent.act(&obs, mode, &mut r1, &mut a1);
            loaded.act(&obs, mode, &mut r2, &mut a2);
            assert_eq!(a1, a2, "{mode:?}");
            assert!(
                a1.iter().all(|a| (-1.0..=1.0).contains(a)),
                "clipped: {a1:?}"
            );
            assert_eq!(agent.value(&obs), loaded.value(&obs));
        }
    }
}

#[test]
fn deterministic_action_is_the_mean_of_the_normalised_observation() {
    let (mut agent, _) = train(&small(), 256, 6);
    let obs = [0.1, -0.2, 0.05, 0.0, 0.3, -0.4];
    let mut z = [0.0; 6];
    agent.normalize_observation(&obs, &mut z);
    let rms = agent.obs_rms().unwrap();
    for j in 0..6 {
        let want = (f64::from(obs[j]) - rms.mean()[j]) / (rms.var()[j] + 1e-8).sqrt();
        assert!((f64::from(z[j]) - want.clamp(-10.0, 10.0)).abs() < 1e-5);
    }
    let mean = agent
        .policy()
        .mean_net()
        .predict(&autodiff::Tensor::from_vec(z.to_vec(), &[1, 6]).unwrap());
    let mut a = [0.0; 2];
    agent.act(
        &obs,
        ActMode::Deterministic,
        &mut ChaCha8Rng::seed_from_u64(0),
        &mut a,
    );
    for (a, m) in a.iter().zip(mean.data()) {
        assert_eq!(*a, m.clamp(-1.0, 1.0));
    }
}

#[test]
fn loading_rejects_other_tasks_algorithms_and_shapes_with_typed_errors() {
    let (agent, _) = train(&small(), 256, 7);
    let dir = tempfile::tempdir().unwrap();
    agent.save(dir.path(), "point-reach").unwrap();
    let json_path = dir.path().join(AGENT_JSON);
    let tensor_path = dir.path().join(AGENT_TENSORS);

    let e = PpoAgent::load(dir.path(), 3, 1).unwrap_err();
    assert!(
        matches!(&e, RlError::TaskMismatch { what: "obs_dim", expected: 3, found: 6, task, .. } if task == "point-reach"),
        "{e}"
    );
    let empty = tempfile::tempdir().unwrap();
    assert!(matches!(
        PpoAgent::load(empty.path(), 6, 2).unwrap_err(),
        RlError::Io { .. }
    ));

    // Another algorithm's description is named as such.
    let json = std::fs::read_to_string(&json_path).unwrap();
    let mut value: serde_json::Value = serde_json::from_str(&json).unwrap();
    value["algo"] = "sac".into();
    std::fs::write(&json_path, value.to_string()).unwrap();
    let e = PpoAgent::load(dir.path(), 6, 2).unwrap_err();
    assert!(
        matches!(&e, RlError::CheckpointFormat { reason, .. } if reason.contains("algo `sac`")),
        "{e}"
    );
    // An unknown config field.
    let mut value: serde_json::Value = serde_json::from_str(&json).unwrap();
    value["config"]["clip_eps"] = 0.2.into();
    std::fs::write(&json_path, value.to_string()).unwrap();
    let e = PpoAgent::load(dir.path(), 6, 2).unwrap_err();
    assert!(
        matches!(&e, RlError::CheckpointFormat { reason, .. } if reason.contains("clip_eps")),
        "{e}"
    );
    std::fs::write(&json_path, &json).unwrap();
    assert!(PpoAgent::load(dir.path(), 6, 2).is_ok());

    // A tensor of the wrong shape, then a corrupt tensor file.
    let (tensors, header) = autodiff::load_safetensors::<f32>(&tensor_path).unwrap();
    let wrong = autodiff::Tensor::<f32>::zeros(&[1, 3]);
    let reshaped: Vec<(&str, &autodiff::Tensor<f32>)> = tensors
        .iter()
        .map(|(n, t)| (n.as_str(), if n == "actor_logstd" { &wrong } else { t }))
        .collect();
    autodiff::save_safetensors(&tensor_path, &reshaped, &header).unwrap();
    let e = PpoAgent::load(dir.path(), 6, 2).unwrap_err();
    assert!(
        matches!(&e, RlError::CheckpointShape { tensor, found, .. } if tensor == "actor_logstd" && found == &[1, 3]),
        "{e}"
    );
    std::fs::write(&tensor_path, b"not a checkpoint").unwrap();
    assert!(matches!(
        PpoAgent::load(dir.path(), 6, 2).unwrap_err(),
        RlError::Checkpoint { .. }
    ));
}

#[test]
fn tiny_target_kl_stops_after_the_first_epoch() {
    let mut env = make("point-reach", &EnvOptions::default()).unwrap();
    let mut seen: Vec<(usize, bool, usize)> = Vec::new();
    let mut record = |p: &PpoProgress| {
        seen.push((
            p.stats.epochs,
            p.stats.early_stopped,
            p.stats.minibatch_steps,
        ))
    };
    let config = PpoConfig {
        target_kl: Some(1e-12),
        ..small()
    };
    train_ppo(env.as_mut(), &config, 768, 0, &mut record).unwrap();
    assert_eq!(seen, vec![(1, true, 4); 3]);
    seen.clear();
    let mut record = |p: &PpoProgress| {
        seen.push((
            p.stats.epochs,
            p.stats.early_stopped,
            p.stats.minibatch_steps,
        ))
    };
    train_ppo(env.as_mut(), &small(), 768, 0, &mut record).unwrap();
    assert_eq!(seen, vec![(4, false, 16); 3]);
}

/// Pays NaN at the fifth step.
struct NanReward {
    space: BoxSpace,
    t: usize,
}

impl Env for NanReward {
    fn observation_space(&self) -> &BoxSpace {
        &self.space
    }
    fn action_space(&self) -> &BoxSpace {
        &self.space
    }
    fn reset(&mut self, _: Option<u64>, obs: &mut [f32], info: &mut Info) -> Result<(), EnvError> {
        info.clear();
        obs[0] = 0.0;
        Ok(())
    }
    fn step(&mut self, _: &[f32], obs: &mut [f32], info: &mut Info) -> Result<Step, EnvError> {
        info.clear();
        self.t += 1;
        obs[0] = self.t as f32;
        let reward = if self.t == 5 { f64::NAN } else { 0.0 };
        Ok(Step {
            reward,
            terminated: false,
            truncated: false,
        })
    }
}

#[test]
fn training_errors_are_typed() {
    let mut env = NanReward {
        space: BoxSpace::uniform(1, -1.0, 1.0).unwrap(),
        t: 0,
    };
    let e = train_ppo(&mut env, &small(), 256, 0, &mut |_| {})
        .err()
        .unwrap();
    assert!(
        matches!(
            &e,
            RlError::NonFinite {
                what: "env reward",
                ..
            }
        ),
        "{e}"
    );
    let e = train_ppo(&mut env, &small(), 0, 0, &mut |_| {})
        .err()
        .unwrap();
    assert!(
        matches!(&e, RlError::Config { key, .. } if key == "total_steps"),
        "{e}"
    );
    let bad = PpoConfig {
        num_minibatches: 0,
        ..small()
    };
    let e = train_ppo(&mut env, &bad, 256, 0, &mut |_| {})
        .err()
        .unwrap();
    assert!(
        matches!(&e, RlError::Config { key, .. } if key == "num_minibatches"),
        "{e}"
    );
}
