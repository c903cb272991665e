//! Suite `battle`: the composed system.
//!
//! * `attack_iteration` (`value`, env steps/s): [RAT] Algorithm 1 on `drawer-open` at the paper's
//!   sizes — SAC intention 3×256 at batch 512, BATTLE's attacker 3×256 with inner updates
//!   (10 Adam steps at batch 2048) every 100 steps and an exact outer step every 1000, the
//!   combined behaviour policy, the 3 × (3×256) reward ensemble's r̂ on every step — timed over
//!   1000 steps from step 2100 (past step 2048, from which the replay holds the attacker's
//!   batch, so the inner and outer updates run as in a real run), plus the amortised cost of a
//!   feedback round (queries, ensemble training, relabelling) every `num_interact` = 5000
//!   steps: value = 1000 / (t_window + t_round · 1000 / 5000). The victim is an untrained 3×256 SAC actor (its
//!   weights do not change the cost).
//! * `feedback_round` (ms): that round alone (the step that holds it, less a plain step).
//! * `attack_step_share/<phase>` and `feedback_round_share/<phase>` (`value`, %): where the
//!   window's and the round's time went, from the loop's phase clock
//!   ([`pbrl::Pebble::take_phase_times`]; `other` is the window's time outside every phase).
//! * `attack_step_over_sac_update_b512` (ratio): the amortised step time over one update of π_θ
//!   alone (its SAC, batch 512, timed in the same run): the loop's floor, as π_θ's update runs
//!   once per step.
//! * `attack_1m_hours` (`value`, h): the projected wall time of a 10⁶-step run at the paper's
//!   settings ([`projected_hours`]).
//! * `train_victim_step` (`value`, env steps/s): `battle train-victim`'s loop, Table 5's SAC
//!   (3×256, batch 1024) on `drawer-open`, one env step and one update per step, timed over
//!   [`VICTIM_WINDOW`] steps after learning starts.
//! * `peak_rss_1m_capacity` (`value`, MB): the peak resident memory of building the loop with a
//!   1 000 000-transition replay buffer and filling it, above what the process held before (its
//!   peak reset first, so the benchmarks run before it in the same process do not count).
//!
//! [RAT]: https://arxiv.org/abs/2412.10713

use super::{Record, Sampling, rl_suite, with_threads};
use adversary::{BattleAttack, BattleConfig, GaussianActor};
use anyhow::{Context, Result, anyhow};
use battle::algorithm1::{AttackHooks, SuccessSignal, TeacherSignal};
use envs::{EnvOptions, RescaleAction};
use pbrl::{Pebble, PebbleConfig, ScriptedTeacher, TeacherConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rl_core::{SacTrainConfig, SacTrainer, SuccessMeasure};
use std::time::Instant;

const SUITE: &str = "battle";
/// First feedback at step 500 (no seed steps, 500 unsupervised); the window starts once the
/// replay holds the attacker's batch of 2048 observations (BATTLE's inner and outer updates wait
/// for it), so it has the 10 inner updates and the outer update (at step 3000) of a real run's
/// 1000 steps.
const WINDOW_START: u64 = 2100;
const WINDOW: u64 = 1000;
/// The label budget of the projected run: Table 6's drawer-open cell (3000 labels).
const PROJECTED_LABELS: u64 = 3000;
/// `train_victim_step`'s timed steps (after `learning_starts`).
const VICTIM_WINDOW: u64 = 200;
/// `train_victim_step`'s seed steps before learning starts (one batch of 1024 in the buffer).
const VICTIM_START: u64 = 1024;

fn config(steps: u64) -> PebbleConfig {
    PebbleConfig {
        num_train_steps: steps,
        num_seed_steps: 0,
        num_unsup_steps: 500,
        eval_frequency: u64::MAX / 2,
        ..PebbleConfig::default()
    }
}

/// One measurement of the attack loop.
struct LoopMeasure {
    /// Seconds of the 1000-step window (no feedback round in it).
    window_s: f64,
    /// The window's seconds per phase of the loop.
    window_phases: Vec<(&'static str, f64)>,
    /// One feedback round's seconds: the step that holds it, less a plain step.
    round_s: f64,
    /// The round's seconds per feedback phase.
    round_phases: Vec<(&'static str, f64)>,
    /// Labels the round's reward training saw; replay rows its relabelling rewrote.
    round_labels: usize,
    round_rows: usize,
    /// One evaluation's seconds (the loop's `num_eval_episodes` attacked episodes).
    eval_s: f64,
}

fn attack_iteration() -> Result<LoopMeasure> {
    let env = envs::make("drawer-open", &EnvOptions::default())?;
    let mut env = RescaleAction::new(env)?;
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let victim = GaussianActor::<f32>::new("victim", 39, 4, 256, 3, [-5.0, 2.0], &mut rng);
    let mut attack = BattleAttack::new(39, BattleConfig::default(), 1)?;
    let mut teacher = ScriptedTeacher::new(TeacherConfig::scripted())?;
    let c = config(WINDOW_START + WINDOW);
    let mut pebble = Pebble::new(39, 4, &c, 0)?;
    let success = SuccessSignal {
        key: "target_success".into(),
        measure: SuccessMeasure::AnyStep,
    };
    let signal = TeacherSignal::Info("target_reward".into());
    let mut hooks = AttackHooks::new(&victim, &mut attack, 500, signal, success, 0);
    let quiet = &mut |_: &pbrl::PebbleProgress| {};
    pebble.run_until(&mut env, &mut teacher, &mut hooks, WINDOW_START, quiet)?;
    pebble.take_phase_times();
    let t = Instant::now();
    pebble.run_until(
        &mut env,
        &mut teacher,
        &mut hooks,
        WINDOW_START + WINDOW,
        quiet,
    )?;
    let window_s = t.elapsed().as_secs_f64();
    let window_phases = pebble.take_phase_times();
    let t = Instant::now();
    pebble.final_evaluation(&mut env, &mut hooks, quiet)?;
    let eval_s = t.elapsed().as_secs_f64();
    // A feedback round on the data of these 3100 steps: rerun the loop up to one round past the
    // window and time the step that holds it.
    let round_at = WINDOW_START + WINDOW;
    let mut c2 = config(round_at + 1);
    c2.num_interact = round_at - c.first_feedback_step();
    let mut p2 = Pebble::new(39, 4, &c2, 0)?;
    let mut attack2 = BattleAttack::new(39, BattleConfig::default(), 1)?;
    let mut hooks2 = AttackHooks::new(
        &victim,
        &mut attack2,
        500,
        TeacherSignal::Info("target_reward".into()),
        SuccessSignal {
            key: "target_success".into(),
            measure: SuccessMeasure::AnyStep,
        },
        0,
    );
    p2.run_until(&mut env, &mut teacher, &mut hooks2, round_at, quiet)?;
    p2.take_phase_times();
    let t = Instant::now();
    p2.run_until(&mut env, &mut teacher, &mut hooks2, round_at + 1, quiet)?;
    let round_step = t.elapsed().as_secs_f64();
    let round_phases = p2
        .take_phase_times()
        .into_iter()
        .filter(|(p, _)| p.starts_with("feedback_"))
        .collect();
    let per_step = window_s / WINDOW as f64;
    Ok(LoopMeasure {
        window_s,
        window_phases,
        round_s: (round_step - per_step).max(0.0),
        round_phases,
        round_labels: p2.preferences().counts().stored() as usize,
        round_rows: p2.replay().len(),
        eval_s,
    })
}

/// The projected wall hours of a 10⁶-step BATTLE run at the paper's settings
/// ([`PebbleConfig::default`]: a round of 128 queries every 5000 steps from step 10 000, an
/// evaluation every 10 000 steps) with Table 6's drawer-open budget of [`PROJECTED_LABELS`]
/// labels: 10⁶ steps at the window's rate, plus each round until the labels are spent — the
/// measured round's query selection and teacher as they are, its reward training scaled by the
/// labels the round trains on (an epoch's cost grows with them; the epoch count is taken as
/// the measured round's) and its relabelling by the replay rows at the round's step — plus
/// every evaluation at the measured one's cost.
fn projected_hours(m: &LoopMeasure) -> f64 {
    let c = PebbleConfig::default();
    let phase = |name: &str| {
        m.round_phases
            .iter()
            .find(|(p, _)| *p == name)
            .map_or(0.0, |(_, s)| *s)
    };
    let fixed = phase("feedback_queries") + phase("feedback_teacher");
    let (train, relabel) = (phase("feedback_reward_training"), phase("feedback_relabel"));
    let (mut rounds_s, mut labels, mut k) = (0.0, 0u64, 0u64);
    while labels < PROJECTED_LABELS {
        labels = (labels + c.reward_batch as u64).min(PROJECTED_LABELS);
        let rows = c.first_feedback_step() + k * c.num_interact;
        rounds_s += fixed
            + train * labels as f64 / m.round_labels.max(1) as f64
            + relabel * rows as f64 / m.round_rows.max(1) as f64;
        k += 1;
    }
    let steps = 1e6_f64;
    let evals = (steps / c.eval_frequency as f64).floor() + 1.0;
    (steps * m.window_s / WINDOW as f64 + rounds_s + evals * m.eval_s) / 3600.0
}

/// `battle train-victim`'s steps per second: Table 5's SAC on drawer-open, timed over
/// [`VICTIM_WINDOW`] steps once learning has started.
fn train_victim_step() -> Result<f64> {
    let mut env = envs::make("drawer-open", &EnvOptions::default())?;
    let config = SacTrainConfig {
        task: "drawer-open".into(),
        num_train_steps: VICTIM_START + VICTIM_WINDOW,
        num_seed_steps: VICTIM_START,
        learning_starts: VICTIM_START,
        replay_buffer_capacity: (VICTIM_START + VICTIM_WINDOW) as usize,
        eval_frequency: 0,
        ..SacTrainConfig::default()
    };
    let mut trainer = SacTrainer::new(env.as_ref(), config, 0).map_err(|e| anyhow!("{e}"))?;
    let quiet = &mut |_: &rl_core::TrainProgress| {};
    trainer
        .run_until(env.as_mut(), VICTIM_START + 1, quiet)
        .map_err(|e| anyhow!("{e}"))?;
    let t = Instant::now();
    trainer
        .run_until(env.as_mut(), VICTIM_START + VICTIM_WINDOW, quiet)
        .map_err(|e| anyhow!("{e}"))?;
    Ok((VICTIM_WINDOW - 1) as f64 / t.elapsed().as_secs_f64())
}

/// Peak RSS (MB) from `/proc/self/status` (`VmHWM`), if the platform has it.
/// The process's `VmHWM` (peak) or `VmRSS` (current) resident memory in MB.
fn resident_mb(key: &str) -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with(key))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

/// The peak resident memory of a loop with a 10⁶-transition replay buffer, above what the
/// process held before it was built: the peak is reset first (`5` into `/proc/self/clear_refs`,
/// Linux ≥ 4.0), so the benchmarks run before in this process do not count. `None` where the
/// peak cannot be reset or read.
fn peak_rss_1m() -> Result<Option<f64>> {
    if std::fs::write("/proc/self/clear_refs", "5").is_err() {
        return Ok(None);
    }
    let Some(before) = resident_mb("VmRSS:") else {
        return Ok(None);
    };
    let c = PebbleConfig {
        replay_capacity: Some(1_000_000),
        ..PebbleConfig::default()
    };
    let pebble = Pebble::new(39, 4, &c, 0)?;
    // Touch every page of the replay buffer as a full run would.
    let mut replay = rl_core::ReplayBuffer::new(1_000_000, 39, 4)?;
    let (obs, act) = ([0.5f32; 39], [0.1f32; 4]);
    for _ in 0..1_000_000 {
        replay.add(&obs, &act, 1.0, &obs, false, false)?;
    }
    let peak = resident_mb("VmHWM:");
    drop((pebble, replay));
    Ok(peak.map(|p| p - before))
}

pub fn run(threads: &[usize], s: Sampling) -> Result<Vec<Record>> {
    let mut out = Vec::new();
    let few = Sampling {
        warmup: s.warmup.min(3),
        samples: s.samples.min(21),
    };
    for &t in threads {
        let m = with_threads(t, attack_iteration)?.context("attack_iteration")?;
        let amortised =
            m.window_s + m.round_s * WINDOW as f64 / PebbleConfig::default().num_interact as f64;
        out.push(Record::value(
            SUITE,
            "attack_iteration",
            t,
            WINDOW as f64 / amortised,
            "steps/s",
        ));
        out.push(Record::timing(
            SUITE,
            "feedback_round",
            t,
            m.round_s * 1e3,
            None,
        ));
        let timed: f64 = m.window_phases.iter().map(|(_, s)| s).sum();
        let shares = m
            .window_phases
            .iter()
            .copied()
            .filter(|(_, secs)| *secs > 0.0)
            .chain([("other", (m.window_s - timed).max(0.0))]);
        for (phase, secs) in shares {
            out.push(Record::value(
                SUITE,
                &format!("attack_step_share/{phase}"),
                t,
                100.0 * secs / m.window_s,
                "%",
            ));
        }
        let round_total: f64 = m.round_phases.iter().map(|(_, s)| s).sum();
        for (phase, secs) in &m.round_phases {
            out.push(Record::value(
                SUITE,
                &format!("feedback_round_share/{phase}"),
                t,
                100.0 * secs / round_total.max(1e-12),
                "%",
            ));
        }
        let sac_ms = with_threads(t, || {
            rl_suite::sac_update_ms(PebbleConfig::default().sac, few)
        })?
        .context("π_θ's SAC update")?;
        out.push(Record::value(
            SUITE,
            "attack_step_over_sac_update_b512",
            t,
            amortised / WINDOW as f64 * 1e3 / sac_ms,
            "ratio",
        ));
        out.push(Record::value(
            SUITE,
            "attack_1m_hours",
            t,
            projected_hours(&m),
            "h",
        ));
        let victim = with_threads(t, train_victim_step)?.context("train_victim_step")?;
        out.push(Record::value(
            SUITE,
            "train_victim_step",
            t,
            victim,
            "steps/s",
        ));
    }
    if let Some(mb) = peak_rss_1m()? {
        out.push(Record::value(SUITE, "peak_rss_1m_capacity", 1, mb, "MB"));
    }
    Ok(out)
}
