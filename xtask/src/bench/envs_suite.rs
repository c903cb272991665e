//! Suite `envs`: environment steps per second under uniform random actions (one thread, resets
//! excluded) and reset times, for every registered manipulation and locomotion task; and the software
//! renderer's time for one default 320×240 frame (2×2 supersampled) of the drawer-open scene.

use super::{Record, Sampling, median_ms};
use anyhow::{Context, Result};
use envs::{EnvOptions, Info};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

const SUITE: &str = "envs";
/// The rapier tasks: manipulation, then locomotion (the classic tasks step in well under a
/// microsecond).
const TASKS: &[&str] = &[
    "door-lock",
    "door-unlock",
    "drawer-open",
    "drawer-close",
    "faucet-open",
    "faucet-close",
    "window-open",
    "window-close",
    "half-cheetah",
    "walker2d",
];

pub fn run(s: Sampling) -> Result<Vec<Record>> {
    let mut out = Vec::new();
    let steps = if s.samples < 31 { 2_000 } else { 10_000 };
    for &task in TASKS.iter().filter(|t| envs::task_names().contains(t)) {
        let mut env =
            envs::make(task, &EnvOptions::default()).with_context(|| format!("making {task}"))?;
        let mut obs = vec![0f32; env.observation_dim()];
        let mut action = vec![0f32; env.action_dim()];
        let mut info = Info::new();
        let mut rng = ChaCha8Rng::seed_from_u64(1000);
        let space = env.action_space().clone();
        env.reset(Some(0), &mut obs, &mut info)?;
        let mut stepping = 0.0;
        let t = Instant::now();
        for _ in 0..steps {
            space.sample(&mut rng, &mut action)?;
            let st = env.step(&action, &mut obs, &mut info)?;
            if st.done() {
                let r = Instant::now();
                env.reset(None, &mut obs, &mut info)?;
                stepping -= r.elapsed().as_secs_f64();
            }
        }
        stepping += t.elapsed().as_secs_f64();
        out.push(Record::value(
            SUITE,
            &format!("env_step/{task}"),
            1,
            steps as f64 / stepping,
            "steps/s",
        ));
        let mut seed = 0;
        let mut failed = None;
        let reset_ms = median_ms(s, 20, || {
            seed += 1;
            if let Err(e) = env.reset(Some(seed), &mut obs, &mut info) {
                failed = Some(e);
            }
        });
        if let Some(e) = failed {
            return Err(e).with_context(|| format!("resetting {task}"));
        }
        out.push(Record::timing(
            SUITE,
            &format!("env_reset/{task}"),
            1,
            reset_ms,
            None,
        ));
    }
    out.push(render_frame(s)?);
    out.extend(friction_coast());
    Ok(out)
}

/// `friction_coast/*`: the speed (m/s) left after 2 s of coasting at zero control from 5 m/s,
/// for the cheetah and for rapier's smallest reproduction (docs/envs.md §6's known defect; with
/// MuJoCo's friction both would be 0).
fn friction_coast() -> [Record; 2] {
    use envs::locomotion::{Robot, friction};
    let cheetah = friction::coast(Robot::HalfCheetah, 5.0, 2.0).speed;
    let legs = f64::from(friction::hinged_legs_coast_speed(5.0, 2.0));
    [
        Record::value(SUITE, "friction_coast/half-cheetah", 1, cheetah, "m/s"),
        Record::value(SUITE, "friction_coast/rapier-hinged-legs", 1, legs, "m/s"),
    ]
}

/// `render_frame/drawer-open`: median time of rendering the reset drawer-open scene with the
/// default [`RenderConfig`](envs::render::RenderConfig) (one thread).
fn render_frame(s: Sampling) -> Result<Record> {
    use envs::Env;
    use envs::metaworld::{MetaWorld, OBS_DIM, Task};
    use envs::render::{Frame, RenderConfig, Renderer};
    let mut env = MetaWorld::new(Task::DrawerOpen, 0);
    let mut obs = vec![0f32; OBS_DIM];
    env.reset(Some(0), &mut obs, &mut Info::new())?;
    let mut renderer = Renderer::new(RenderConfig::default()).context("renderer")?;
    let mut frame = Frame::filled(1, 1, [0; 3]);
    let ms = median_ms(s, 5, || renderer.render_into(&env, &mut frame));
    Ok(Record::timing(
        SUITE,
        "render_frame/drawer-open",
        1,
        ms,
        None,
    ))
}
