//! Learning check: PEBBLE ([PEBBLE] Alg. 1) with the scripted teacher of [RAT] App. E on
//! Gymnasium Pendulum-v1 must reach a true mean return ≥ −400 with ≤ 500 labels within
//! 30 000 environment steps, for seeds 0 and 1.
//!
//! Pendulum-sized settings (stated here because they differ from the Meta-World defaults):
//! SAC 2×128 ReLU networks, batch 128, lr 3e-4 (actor/critic) and 1e-4 (temp), γ 0.99, τ 0.005;
//! reward ensemble of 3 members of 3×64 LeakyReLU with tanh output, Adam 3e-4, minibatch 128;
//! 1000 seed steps, 2000 unsupervised steps, a round of 100 queries every 2000 steps (5 rounds,
//! steps 3000–11000), 15 000 steps in all, disagreement
//! selection with large_batch 10, segments of 50 steps, budget 500 queries.

use pbrl::{PebbleConfig, PebbleProgress, ScriptedTeacher, TeacherConfig, run_pebble};

fn config() -> PebbleConfig {
    PebbleConfig {
        num_train_steps: 15_000,
        ..PebbleConfig::pendulum()
    }
}

fn run(seed: u64) {
    let t0 = std::time::Instant::now();
    let env = envs::make(
        "pendulum",
        &envs::EnvOptions {
            seed,
            max_episode_steps: None,
            ..Default::default()
        },
    )
    .unwrap();
    let mut env = envs::RescaleAction::new(env).unwrap();
    let mut teacher = ScriptedTeacher::new(TeacherConfig::scripted()).unwrap();
    let c = config();
    let mut log = |p: &PebbleProgress| match p {
        PebbleProgress::Feedback(r) => eprintln!(
            "seed {seed} step {} round {}: {} queries, {} labels, reward acc {:.3} in {} epochs",
            r.step,
            r.round,
            r.queries,
            r.counts.stored(),
            r.train.accuracy,
            r.train.epochs
        ),
        PebbleProgress::Eval { step, mean_return } => {
            eprintln!(
                "seed {seed} step {step}: eval return {mean_return:.1} ({:.0} s)",
                t0.elapsed().as_secs_f64()
            )
        }
        PebbleProgress::Episode { .. } => {}
    };
    let report = run_pebble(&mut env, &mut teacher, &c, seed, &mut log).unwrap();
    let s = &report.stats;
    eprintln!(
        "seed {seed}: final return {:.1}, labels {}, reward corr {:.3}, {:.0} s",
        s.final_mean_return,
        s.labels_used,
        s.reward_correlation,
        t0.elapsed().as_secs_f64()
    );
    assert!(s.steps <= 30_000);
    assert!(
        report.labels_used() <= 500,
        "{} labels",
        report.labels_used()
    );
    assert_eq!(s.label_counts.asked, 500);
    assert!(
        s.final_mean_return >= -400.0,
        "seed {seed}: final mean return {}",
        s.final_mean_return
    );
    assert_eq!(s.reward_trace.len(), 200);
}

#[test]
fn pebble_pendulum_seed0() {
    run(0);
}

#[test]
fn pebble_pendulum_seed1() {
    run(1);
}
