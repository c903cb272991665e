//! Suite `battle`: the composed system.
//!
//! * `attack_iteration` (`value`, env steps/s): [RAT] Algorithm 1 on `drawer-open` at the paper's
//!   sizes — SAC intention 3×256 at batch 512, BATTLE's attacker 3×256 with inner updates
//!   (10 Adam steps at batch 2048) every 100 steps and an exact outer step every 1000, the
//!   combined behaviour policy, the 3 × (3×256) reward ensemble's r̂ on every step — timed over
//!   1000 steps after the first feedback round, plus the amortised cost of a feedback round
//!   (queries, ensemble training, relabelling) every `num_interact` = 5000 steps: value =
//!   1000 / (t_window + t_round · 1000 / 5000). The victim is an untrained 3×256 SAC actor (its
//!   weights do not change the cost).
//! * `peak_rss_1m_capacity` (`value`, MB): the peak resident memory of building the loop with a
//!   1 000 000-transition replay buffer and filling it, above what the process held before (its
//!   peak reset first, so the benchmarks run before it in the same process do not count).

use super::{Record, with_threads};
use adversary::{BattleAttack, BattleConfig, GaussianActor};
use anyhow::{Context, Result};
use battle::algorithm1::{AttackHooks, SuccessSignal, TeacherSignal};
use envs::{EnvOptions, RescaleAction};
use pbrl::{Pebble, PebbleConfig, ScriptedTeacher, TeacherConfig};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rl_core::SuccessMeasure;
use std::time::Instant;

const SUITE: &str = "battle";
/// First feedback at step 500 (no seed steps, 500 unsupervised): the window starts at 1000.
const WINDOW_START: u64 = 1000;
const WINDOW: u64 = 1000;

fn config(steps: u64) -> PebbleConfig {
    PebbleConfig {
        num_train_steps: steps,
        num_seed_steps: 0,
        num_unsup_steps: 500,
        eval_frequency: u64::MAX / 2,
        ..PebbleConfig::default()
    }
}

/// (window seconds, one feedback round's seconds).
fn attack_iteration() -> Result<(f64, f64)> {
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
    let t = Instant::now();
    pebble.run_until(
        &mut env,
        &mut teacher,
        &mut hooks,
        WINDOW_START + WINDOW,
        quiet,
    )?;
    let window = t.elapsed().as_secs_f64();
    // A feedback round on the data of these 2000 steps: rerun the loop up to one round past the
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
    let t = Instant::now();
    p2.run_until(&mut env, &mut teacher, &mut hooks2, round_at + 1, quiet)?;
    let round_step = t.elapsed().as_secs_f64();
    let per_step = window / WINDOW as f64;
    Ok((window, (round_step - per_step).max(0.0)))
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

pub fn run(threads: &[usize]) -> Result<Vec<Record>> {
    let mut out = Vec::new();
    for &t in threads {
        let (window, round) = with_threads(t, attack_iteration)?.context("attack_iteration")?;
        let amortised =
            window + round * WINDOW as f64 / PebbleConfig::default().num_interact as f64;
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
            round * 1e3,
            None,
        ));
    }
    if let Some(mb) = peak_rss_1m()? {
        out.push(Record::value(SUITE, "peak_rss_1m_capacity", 1, mb, "MB"));
    }
    Ok(out)
}
