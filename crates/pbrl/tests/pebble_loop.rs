//! The steppable PEBBLE loop: running it in pieces gives the run of one go bit for bit, and each
//! hook changes what it says it changes (the behaviour policy, the teacher's reward, extra
//! learning after π_θ's update, the evaluation).

use envs::{Env, EnvOptions, Info, RescaleAction, Step, make};
use pbrl::{
    Pebble, PebbleConfig, PebbleHooks, PlainPebble, RewardModelConfig, ScriptedTeacher,
    TeacherConfig,
};
use rl_core::{EvalStats, ReplayBuffer, SacAgent, SacConfig};

fn tiny() -> PebbleConfig {
    PebbleConfig {
        num_train_steps: 1400,
        num_seed_steps: 200,
        num_unsup_steps: 200,
        num_interact: 300,
        max_feedback: 25,
        reward_batch: 10,
        segment: 20,
        large_batch: 3,
        reset_update: 5,
        eval_frequency: 1000,
        num_eval_episodes: 1,
        sac: SacConfig {
            hidden_dim: 16,
            hidden_depth: 2,
            batch_size: 16,
            ..SacConfig::intention()
        },
        reward_model: RewardModelConfig {
            hidden_dim: 8,
            max_epochs: 3,
            ..RewardModelConfig::default()
        },
        ..PebbleConfig::default()
    }
}

fn env() -> RescaleAction<Box<dyn Env>> {
    let options = EnvOptions {
        seed: 0,
        max_episode_steps: Some(100),
        ..Default::default()
    };
    RescaleAction::new(make("pendulum", &options).unwrap()).unwrap()
}

fn teacher() -> ScriptedTeacher {
    ScriptedTeacher::new(TeacherConfig::scripted()).unwrap()
}

/// Bits of every parameter of π_θ and r̂ψ and of every evaluation's returns.
fn fingerprint(p: &Pebble) -> Vec<u64> {
    let mut bits: Vec<u64> = p
        .agent()
        .param_stores()
        .iter()
        .flat_map(|s| s.iter().flat_map(|t| t.value.data().to_vec()))
        .map(|v| u64::from(v.to_bits()))
        .collect();
    bits.extend(
        p.evaluations().iter().flat_map(|(step, e)| {
            std::iter::once(*step).chain(e.returns.iter().map(|r| r.to_bits()))
        }),
    );
    bits.extend(p.replay().rewards().iter().map(|r| u64::from(r.to_bits())));
    bits
}

#[test]
fn running_in_pieces_equals_one_run() {
    let c = tiny();
    let mut whole = Pebble::new(3, 1, &c, 7).unwrap();
    whole
        .run_until(
            &mut env(),
            &mut teacher(),
            &mut PlainPebble,
            1400,
            &mut |_| {},
        )
        .unwrap();
    let mut pieces = Pebble::new(3, 1, &c, 7).unwrap();
    let (mut e, mut t) = (env(), teacher());
    for until in [1, 250, 399, 400, 401, 999, 1400, 5000] {
        pieces
            .run_until(&mut e, &mut t, &mut PlainPebble, until, &mut |_| {})
            .unwrap();
    }
    assert_eq!(pieces.step(), 1400, "capped at num_train_steps");
    assert_eq!(whole.rounds(), pieces.rounds());
    assert_eq!(fingerprint(&whole), fingerprint(&pieces));
}

/// The loop's whole state as the bytes of a state file.
fn state_bytes(p: &Pebble, dir: &std::path::Path) -> Vec<u8> {
    let path = dir.join("final.safetensors");
    let mut s = autodiff::StateDict::new();
    p.save_state(&mut s).unwrap();
    s.save(&path).unwrap();
    std::fs::read(path).unwrap()
}

#[test]
fn a_saved_and_reloaded_loop_continues_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let c = tiny();
    let mut whole = Pebble::new(3, 1, &c, 7).unwrap();
    let (mut e, mut t) = (env(), teacher());
    whole
        .run_until(&mut e, &mut t, &mut PlainPebble, 1400, &mut |_| {})
        .unwrap();
    whole
        .final_evaluation(&mut e, &mut PlainPebble, &mut |_| {})
        .unwrap();
    let expected = state_bytes(&whole, dir.path());
    // Before any feedback, mid-episode after the first round, at an episode boundary.
    for split in [150, 455, 1000] {
        let mut first = Pebble::new(3, 1, &c, 7).unwrap();
        first
            .run_until(
                &mut env(),
                &mut teacher(),
                &mut PlainPebble,
                split,
                &mut |_| {},
            )
            .unwrap();
        let path = dir.path().join(format!("at-{split}.safetensors"));
        let mut s = autodiff::StateDict::new();
        first.save_state(&mut s).unwrap();
        s.save(&path).unwrap();
        drop(first);
        let mut resumed = Pebble::new(3, 1, &c, 7).unwrap();
        resumed
            .load_state(&mut autodiff::StateDict::load(&path).unwrap())
            .unwrap();
        let (mut e, mut t) = (env(), teacher());
        resumed
            .run_until(&mut e, &mut t, &mut PlainPebble, 1400, &mut |_| {})
            .unwrap();
        resumed
            .final_evaluation(&mut e, &mut PlainPebble, &mut |_| {})
            .unwrap();
        assert_eq!(whole.rounds(), resumed.rounds(), "split {split}");
        assert_eq!(fingerprint(&whole), fingerprint(&resumed), "split {split}");
        // Everything else too: the whole state, byte for byte.
        assert!(
            state_bytes(&resumed, dir.path()) == expected,
            "split {split}"
        );
    }
    // A loop of another seed refuses the state.
    let path = dir.path().join("at-150.safetensors");
    let err = Pebble::new(3, 1, &c, 8)
        .unwrap()
        .load_state(&mut autodiff::StateDict::load(&path).unwrap())
        .unwrap_err();
    assert!(err.to_string().contains("seed 7"), "{err}");
}

/// Counts hook calls, acts with a constant action and scores the negated reward.
#[derive(Default)]
struct Probe {
    episodes: usize,
    acts: usize,
    after_updates: Vec<u64>,
    evaluations: usize,
}

impl PebbleHooks for Probe {
    fn episode_start(&mut self, _rng: &mut rand_chacha::ChaCha8Rng) {
        self.episodes += 1;
    }

    fn act(
        &mut self,
        _agent: &mut SacAgent,
        _obs: &[f32],
        _episode_step: usize,
        _rng: &mut rand_chacha::ChaCha8Rng,
        action: &mut [f32],
    ) {
        self.acts += 1;
        action[0] = 0.75;
    }

    fn teacher_reward(&mut self, step: &Step, _info: &Info) -> f64 {
        -step.reward
    }

    fn after_update(
        &mut self,
        step: u64,
        _agent: &SacAgent,
        replay: &ReplayBuffer,
    ) -> pbrl::Result<()> {
        assert_eq!(
            replay.len() as u64,
            step,
            "called before step's transition is stored"
        );
        self.after_updates.push(step);
        Ok(())
    }

    fn evaluate(
        &mut self,
        _env: &mut dyn Env,
        _agent: &mut SacAgent,
        episodes: usize,
        _seed: u64,
    ) -> pbrl::Result<EvalStats> {
        self.evaluations += 1;
        Ok(EvalStats {
            episodes,
            return_mean: 42.0,
            return_std: 0.0,
            success_rate: 0.0,
            success_std: 0.0,
            success_reported: false,
            length_mean: 0.0,
            returns: vec![42.0; episodes],
        })
    }
}

#[test]
fn hooks_choose_actions_score_transitions_learn_and_evaluate() {
    let c = tiny();
    let mut probe = Probe::default();
    let mut p = Pebble::new(3, 1, &c, 1).unwrap();
    let mut episode_returns = Vec::new();
    p.run_until(&mut env(), &mut teacher(), &mut probe, 1400, &mut |e| {
        if let pbrl::PebbleProgress::Episode { true_return, .. } = e {
            episode_returns.push(*true_return);
        }
    })
    .unwrap();
    let last = p
        .final_evaluation(&mut env(), &mut probe, &mut |_| {})
        .unwrap();
    // 14 episodes of 100 steps; the behaviour hook acts after the 200 seed steps.
    assert_eq!(probe.episodes, 14);
    assert_eq!(probe.acts, 1200);
    // After π_θ's update on every step past the first feedback (step 400).
    assert_eq!(probe.after_updates, (401..1400).collect::<Vec<u64>>());
    // Evaluations at the boundaries at or after 1000 (one) and the final one, both the hook's.
    assert_eq!((probe.evaluations, last.return_mean), (2, 42.0));
    assert!(p.evaluations().iter().all(|(_, e)| e.return_mean == 42.0));
    // The teacher scored −r: the pendulum's reward is ≤ 0, so every scored return is ≥ 0.
    assert!(episode_returns.len() >= 13);
    assert!(
        episode_returns.iter().all(|r| *r >= 0.0),
        "{episode_returns:?}"
    );
    // The constant action 0.75 is what was stored after the seed steps.
    let actions = p.replay().actions();
    assert!(actions[200..1400].iter().all(|a| *a == 0.75));
    assert!(actions[..200].iter().any(|a| *a != 0.75));
}

#[test]
fn an_environment_of_other_dimensions_is_refused() {
    let mut p = Pebble::new(4, 1, &tiny(), 0).unwrap();
    let err = p
        .run_until(
            &mut env(),
            &mut teacher(),
            &mut PlainPebble,
            10,
            &mut |_| {},
        )
        .unwrap_err();
    assert!(err.to_string().contains("made for 4 and 1"), "{err}");
}

#[test]
fn the_phase_clock_accounts_for_the_loop_and_restarts_when_taken() {
    let mut p = Pebble::new(3, 1, &tiny(), 2).unwrap();
    let (mut e, mut t) = (env(), teacher());
    let start = std::time::Instant::now();
    p.run_until(&mut e, &mut t, &mut PlainPebble, 1400, &mut |_| {})
        .unwrap();
    let wall = start.elapsed().as_secs_f64();
    let times = p.take_phase_times();
    let names: Vec<&str> = times.iter().map(|(n, _)| *n).collect();
    // Every phase this schedule has: pre-training, three feedback rounds, one evaluation.
    for phase in [
        "env_step",
        "reward_model",
        "store",
        "unsup_update",
        "act",
        "feedback_queries",
        "feedback_teacher",
        "feedback_reward_training",
        "feedback_relabel",
        "sac_update",
        "hooks_update",
        "evaluation",
    ] {
        assert!(names.contains(&phase), "{phase} missing from {names:?}");
    }
    let timed: f64 = times.iter().map(|(_, s)| s).sum();
    assert!(times.iter().all(|(_, s)| *s >= 0.0), "{times:?}");
    // The phases are disjoint and inside the call; on a tiny run the updates dominate, so they
    // cover most of it (what is left: the loop's own bookkeeping and the resets).
    assert!(timed <= wall, "{timed} s timed in {wall} s");
    assert!(
        timed >= 0.5 * wall,
        "{timed} s timed in {wall} s: {times:?}"
    );
    assert!(p.phase_clock().total() == 0.0, "{:?}", p.phase_clock());
    assert!(times.iter().any(|(n, s)| *n == "sac_update" && *s > 0.0));
    assert!(p.take_phase_times().iter().all(|(_, s)| *s == 0.0));
}
