//! Cost of the arm's IK alone: time per control-step IK call ([`Arm::follow`]) along random
//! hand walks (≤ 1 cm per axis per step) inside a task's mocap bounds, its iterations, clarabel
//! solves and residuals, and the full solve of a reset ([`Arm::place`]). Two walks per task: one
//! over the whole mocap box (much of it beyond the arm's reach, where the IK keeps pressing
//! joints against their limits: the worst case), one kept within 0.72 m of the base axis and
//! above the table (the workspace).
//!
//! `cargo run -p envs --release --example arm_ik_speed`

use std::time::Instant;

use envs::Task;
use envs::metaworld::arm::Arm;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn main() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for (task, workspace) in [
        (Task::DrawerOpen, false),
        (Task::DrawerOpen, true),
        (Task::FaucetOpen, false),
        (Task::FaucetOpen, true),
    ] {
        let (lo, hi) = task.hand_bounds();
        let mut arm = Arm::sawyer().expect("the embedded URDF is valid");
        let start = task.hand_init();
        arm.place(start).expect("reset pose");
        let mut pos = start;
        let steps = 20_000;
        let (mut iters, mut qps, mut worst, mut sum_err) = (0, 0, 0.0_f64, 0.0);
        let t = Instant::now();
        for _ in 0..steps {
            for i in 0..3 {
                let d: f64 = rng.random_range(-0.01..0.01);
                let low = if workspace && i == 2 { 0.05 } else { lo[i] };
                pos[i] = (pos[i] + d).clamp(low, hi[i]);
            }
            let radius = pos[0].hypot(pos[1]);
            if workspace && radius > 0.72 {
                pos[0] *= 0.72 / radius;
                pos[1] *= 0.72 / radius;
            }
            let r = arm.follow(pos).expect("IK step");
            iters += r.iterations;
            qps += r.clarabel_solves;
            worst = worst.max(r.position_error);
            sum_err += r.position_error;
        }
        let per_step = t.elapsed().as_secs_f64() / f64::from(steps) * 1e6;
        let t = Instant::now();
        let resets = 200;
        for _ in 0..resets {
            arm.place(start).expect("reset pose");
        }
        let per_reset = t.elapsed().as_secs_f64() / f64::from(resets) * 1e6;
        println!(
            "{} ({}): follow {per_step:.1} µs/step, {:.2} QP iterations/step ({:.1} % to clarabel), position error mean {:.2e} m max {worst:.2e} m; place {per_reset:.0} µs ({} iterations)",
            task.name(),
            if workspace { "workspace" } else { "whole box" },
            iters as f64 / f64::from(steps),
            100.0 * qps as f64 / iters as f64,
            sum_err / f64::from(steps),
            arm.last_report().iterations,
        );
    }
}
