//! SAC end to end on `pendulum` (Gymnasium Pendulum-v1 behind `RescaleAction`): learning with
//! fixed seeds and a stated threshold, bit-for-bit reproducibility, checkpoint → resume equal to
//! an uninterrupted run, and refusal of checkpoints from another task or corrupt files.

use envs::{Env, EnvOptions, RescaleAction, make};
use rl_core::{ActMode, RlError, SacTrainConfig, SacTrainer, TrainReport, evaluate, train_sac};
use std::time::Instant;

fn pendulum() -> Box<dyn Env> {
    Box::new(RescaleAction::new(make("pendulum", &EnvOptions::default()).unwrap()).unwrap())
}

/// The pendulum-sized setting of the learning test: 2×64 ReLU networks, batch 256, lr 1e-3 for
/// actor, critic and temperature, 1000 uniform seed steps, updates from step 1000, every other
/// hyper-parameter as the victim's SAC (γ 0.99, τ 0.005, target every 2 steps, init temp 0.1).
fn pendulum_config(num_train_steps: u64) -> SacTrainConfig {
    SacTrainConfig::pendulum(num_train_steps)
}

/// A smaller setting for the equality tests (2×32 networks, batch 64, 500 seed steps).
fn tiny_config(num_train_steps: u64) -> SacTrainConfig {
    let mut c = pendulum_config(num_train_steps);
    c.sac.hidden_dim = 32;
    c.sac.batch_size = 64;
    c.num_seed_steps = 500;
    c.learning_starts = 500;
    c.eval_frequency = 1000;
    c.num_eval_episodes = 2;
    c
}

/// Bits of every parameter and optimiser moment of the trainer's agent, and of its report.
fn fingerprint(t: &SacTrainer) -> (Vec<u32>, Vec<u64>) {
    let params = t
        .agent()
        .param_stores()
        .iter()
        .flat_map(|s| {
            s.iter().flat_map(|p| {
                p.value
                    .data()
                    .iter()
                    .map(|v| v.to_bits())
                    .collect::<Vec<_>>()
            })
        })
        .collect();
    (params, report_bits(&t.report()))
}

fn report_bits(r: &TrainReport) -> Vec<u64> {
    let mut v: Vec<u64> = r.episode_returns.iter().map(|x| x.to_bits()).collect();
    v.extend(
        r.evaluations
            .iter()
            .flat_map(|e| e.stats.returns.iter().map(|x| x.to_bits())),
    );
    v.extend([r.steps, r.episodes, r.updates]);
    v
}

/// Threshold −250 over 10 deterministic episodes, checked every 2000 steps up to 20 000 steps.
const THRESHOLD: f64 = -250.0;

/// Trains on pendulum with `seed` until a 10-episode deterministic evaluation reaches the
/// threshold or 20 000 steps pass; returns (step reached, evaluation return, wall seconds).
fn learn(seed: u64) -> (u64, f64, f64) {
    let start = Instant::now();
    let (mut env, mut eval_env) = (pendulum(), pendulum());
    let mut trainer = SacTrainer::new(&*env, pendulum_config(20_000), seed).unwrap();
    let mut last = f64::NEG_INFINITY;
    for k in 1..=10 {
        trainer.run_until(&mut *env, 2000 * k, &mut |_| {}).unwrap();
        let stats = evaluate(
            &mut *eval_env,
            trainer.agent_mut(),
            10,
            ActMode::Deterministic,
            1000 + seed,
        )
        .unwrap();
        last = stats.return_mean;
        if last >= THRESHOLD {
            break;
        }
    }
    (trainer.step(), last, start.elapsed().as_secs_f64())
}

#[test]
fn sac_learns_pendulum_for_three_seeds() {
    // One single-threaded rayon pool per seed, the three seeds on their own threads.
    let handles: Vec<_> = (0..3u64)
        .map(|seed| {
            std::thread::spawn(move || {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(1)
                    .build()
                    .unwrap();
                pool.install(|| learn(seed))
            })
        })
        .collect();
    let results: Vec<(u64, f64, f64)> = handles.into_iter().map(|h| h.join().unwrap()).collect();
    for (seed, (step, ret, wall)) in results.iter().enumerate() {
        eprintln!("seed {seed}: evaluation return {ret:.1} at step {step} ({wall:.1} s)");
    }
    for (seed, (step, ret, _)) in results.iter().enumerate() {
        assert!(
            *ret >= THRESHOLD,
            "seed {seed}: return {ret:.1} < {THRESHOLD} after {step} steps"
        );
    }
}

#[test]
fn a_run_is_bit_for_bit_reproducible_from_its_seed() {
    let run = |seed| {
        let mut env = pendulum();
        let mut t = SacTrainer::new(&*env, tiny_config(2000), seed).unwrap();
        t.run_until(&mut *env, 2000, &mut |_| {}).unwrap();
        fingerprint(&t)
    };
    let (a, b) = (run(7), run(7));
    assert_eq!(a, b);
    assert_eq!(
        a.1.len(),
        10 + 2 + 3,
        "10 episodes, 1 evaluation of 2 episodes"
    );
    assert_ne!(a, run(8));
    // The same on one and on two threads.
    let on = |threads| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| run(7))
    };
    assert_eq!(on(1), a);
    assert_eq!(on(2), a);
}

#[test]
fn checkpoint_and_resume_equal_an_uninterrupted_run() {
    let config = tiny_config(2100);
    let mut env = pendulum();
    let mut whole = SacTrainer::new(&*env, config.clone(), 3).unwrap();
    whole.run_until(&mut *env, 2100, &mut |_| {}).unwrap();

    // Stop mid-episode (1500 = 7.5 episodes), save, drop everything, load into a fresh env.
    let dir = tempfile::tempdir().unwrap();
    {
        let mut env = pendulum();
        let mut first = SacTrainer::new(&*env, config.clone(), 3).unwrap();
        first.run_until(&mut *env, 1500, &mut |_| {}).unwrap();
        first.save(dir.path()).unwrap();
    }
    let mut env2 = pendulum();
    let mut resumed = SacTrainer::load(dir.path(), &*env2).unwrap();
    assert_eq!(resumed.step(), 1500);
    resumed.run_until(&mut *env2, 2100, &mut |_| {}).unwrap();
    assert_eq!(fingerprint(&whole), fingerprint(&resumed));

    // The same through `train_sac`'s checkpoint_every / resume_from.
    let ckpt = tempfile::tempdir().unwrap();
    let mut with_ckpt = config.clone();
    with_ckpt.checkpoint_every = 1300;
    with_ckpt.checkpoint_dir = Some(ckpt.path().to_path_buf());
    let mut episodes = 0;
    let (_, full) = train_sac(&mut *pendulum(), &with_ckpt, 3, &mut |p| {
        episodes += p.episode.is_some() as u64
    })
    .unwrap();
    assert_eq!(report_bits(&full), report_bits(&whole.report()));
    assert_eq!(episodes, full.episodes);
    let mut resume = config;
    resume.resume_from = Some(ckpt.path().to_path_buf());
    let (agent, report) = train_sac(&mut *pendulum(), &resume, 999, &mut |_| {}).unwrap();
    assert_eq!(report_bits(&report), report_bits(&whole.report()));
    let bits = |stores: [&autodiff::ParamStore<f32>; 6]| -> Vec<u32> {
        stores
            .iter()
            .flat_map(|s| {
                s.iter().flat_map(|p| {
                    p.value
                        .data()
                        .iter()
                        .map(|v| v.to_bits())
                        .collect::<Vec<_>>()
                })
            })
            .collect()
    };
    assert_eq!(
        bits(agent.param_stores()),
        bits(whole.agent().param_stores())
    );
}

#[test]
fn checkpoints_of_another_task_or_corrupt_files_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let mut env = pendulum();
    let mut t = SacTrainer::new(&*env, tiny_config(600), 0).unwrap();
    t.run_until(&mut *env, 600, &mut |_| {}).unwrap();
    t.save(dir.path()).unwrap();
    // point-reach: 6-d observations, 2-d actions in [-1, 1].
    let other = make("point-reach", &EnvOptions::default()).unwrap();
    match SacTrainer::load(dir.path(), &*other) {
        Err(e @ RlError::TaskMismatch { .. }) => {
            let m = e.to_string();
            assert!(
                m.contains("obs_dim") && m.contains("pendulum") && m.contains("observation dim 6"),
                "{m}"
            );
        }
        Err(e) => panic!("wrong error: {e}"),
        Ok(_) => panic!("a pendulum checkpoint loaded for point-reach"),
    }
    // An un-rescaled pendulum (torque in [-2, 2]) is refused up front.
    let raw = make("pendulum", &EnvOptions::default()).unwrap();
    assert!(matches!(
        SacTrainer::load(dir.path(), &*raw),
        Err(RlError::Config { .. })
    ));
    // A corrupt replay file.
    std::fs::write(
        dir.path().join("replay.safetensors"),
        b"not a safetensors file",
    )
    .unwrap();
    assert!(matches!(
        SacTrainer::load(dir.path(), &*env),
        Err(RlError::Checkpoint { .. })
    ));
}
