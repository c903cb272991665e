//! Drawing stored observations: a [`MetaWorld`] scene posed to show what a 39-dim observation
//! says, for pictures of segments that were stored without their physics state (PEBBLE's
//! queries keep observations and actions only).
//!
//! An observation gives the hand position (`obs[0..3]`) and the task object's observed point
//! (`obs[4..7]`: the drawer handle, the faucet handle, the window handle, the lock lever). That
//! point is `P + g(q)` for every task: the object's layout `P` (drawn at reset within
//! [`Task::object_bounds`]) plus a function of the object joint `q`. [`MetaWorld::fit_observations`]
//! finds one layout for a whole segment and a joint coordinate per frame by alternating least
//! squares (`P` = the clamped mean of `o_t − g(q_t)`, then each `q_t` by golden-section search
//! over the joint's range, with a weak pull towards the reset's `q`): where the observation
//! determines both (the drawers, the door lock) the scene is exact; where layout and joint are
//! confounded (a window's pane slides along the layout's x; a faucet handle that never turns
//! leaves the circle's centre open) the pull picks the pose nearest the reset's, with the
//! observed point — what the reward depends on — in the right place. The gripper's opening is
//! not drawn (the fingers are shown open).

use super::{MetaWorld, Scene, Task, door};

/// The pose of a stored segment found by [`MetaWorld::fit_observations`].
#[derive(Debug, Clone, PartialEq)]
pub struct ObservedScene {
    /// The object layout `P` (as a reset draws it).
    pub layout: [f64; 3],
    /// The object joint coordinate at each frame.
    pub q: Vec<f64>,
    /// The hand position at each frame (`obs[0..3]`).
    pub hand: Vec<[f64; 3]>,
    /// The largest distance between an observed object point and the posed scene's (m).
    pub max_residual: f64,
}

/// The goal a reset at layout `p` gives `task` (the formulas of [`MetaWorld`]'s reset).
pub fn goal_for_layout(task: Task, p: [f64; 3]) -> [f64; 3] {
    let l = [
        p[0] + f64::from(door::LOCK_REST[0]),
        p[1] + f64::from(door::LOCK_REST[1]),
        p[2] + f64::from(door::LOCK_REST[2]),
    ];
    match task {
        Task::DoorLock => [l[0], l[1] - 0.04, l[2] - 0.1],
        Task::DoorUnlock => [l[0] + 0.1, l[1] - 0.04, l[2]],
        Task::DrawerOpen => [p[0], p[1] - 0.36, p[2] + 0.09],
        Task::DrawerClose => [p[0], p[1] - 0.16, p[2] + 0.09],
        Task::FaucetOpen => [p[0] + 0.175, p[1], p[2] + 0.125],
        Task::FaucetClose => [p[0] - 0.175, p[1], p[2] + 0.125],
        Task::WindowOpen => [p[0] + 0.2, p[1], p[2]],
        Task::WindowClose => p,
    }
}

impl MetaWorld {
    /// Poses the scene: the object at layout `layout` with its joint at `q`, the hand (and the
    /// arm) at rest at `hand`, fingers open, and the goal marker where a reset at this layout
    /// puts it. No physics step runs; the observation frame is refreshed.
    pub fn pose(&mut self, layout: [f64; 3], q: f64, hand: [f64; 3]) {
        self.place_object(layout, q);
        self.target = goal_for_layout(self.task, layout);
        self.needs_reset = false;
        self.set_hand(hand);
        self.prev = self.curr;
    }

    fn place_object(&mut self, p: [f64; 3], q: f64) {
        match self.scene {
            Scene::Door(d) => d.place(&mut self.world, p, q),
            Scene::Drawer(d) => d.place(&mut self.world, p, q),
            Scene::Faucet(f) => f.place(&mut self.world, p, q),
            Scene::Window(w) => w.place(&mut self.world, p, q),
        }
    }

    /// The observed object point for layout `p` and joint `q`.
    fn object_point(&mut self, p: [f64; 3], q: f64) -> [f64; 3] {
        self.place_object(p, q);
        self.refresh_frame();
        self.object_pos
    }

    /// The layout and per-frame joint coordinates that best explain `frames` (39-dim
    /// observations of one segment; see the [module docs](self)). Frames shorter than 7 values
    /// are an error. The scene is left posed at the first frame.
    pub fn fit_observations(
        &mut self,
        frames: &[&[f32]],
    ) -> Result<ObservedScene, crate::EnvError> {
        if let Some(bad) = frames.iter().find(|f| f.len() < 7) {
            return Err(crate::EnvError::ObservationLength {
                expected: super::OBS_DIM,
                got: bad.len(),
            });
        }
        let (lo, hi) = self.task.object_bounds();
        let mid = [0, 1, 2].map(|i| 0.5 * (lo[i] + hi[i]));
        // The reset's joint coordinate, and the joint's range with its overshoot.
        let (q0, q_range) = match self.world.object {
            Some(j) => {
                let q0 = match (self.scene, self.task) {
                    (Scene::Door(_), Task::DoorUnlock) => door::UNLOCK_INIT_Q,
                    (Scene::Drawer(_), Task::DrawerClose) => super::drawer::CLOSE_INIT_Q,
                    (Scene::Window(_), Task::WindowClose) => super::window::CLOSE_INIT_Q,
                    _ => 0.0,
                };
                (
                    q0,
                    [j.range[0] - j.overshoot[0], j.range[1] + j.overshoot[1]],
                )
            }
            None => (0.0, [0.0, 0.0]),
        };
        let obs: Vec<[f64; 3]> = frames
            .iter()
            .map(|f| [f[4], f[5], f[6]].map(f64::from))
            .collect();
        let hand: Vec<[f64; 3]> = frames
            .iter()
            .map(|f| [f[0], f[1], f[2]].map(f64::from))
            .collect();
        // g(q) = point(P = 0, q): the observed point is P + g(q) for every task.
        let g = |env: &mut Self, q: f64| env.object_point([0.0; 3], q);
        let mut q = vec![q0; obs.len()];
        let mut layout = mid;
        // 1 mm² per unit of q²: enough to settle a confounded pose, too weak to move a determined one.
        const PULL: f64 = 1e-6;
        // Alternating least squares converges linearly where the pose is nearly confounded (a
        // faucet handle's circle): up to 40 rounds, until the layout moves less than 0.1 mm.
        for _ in 0..40 {
            let previous = layout;
            let mut sum = [0.0; 3];
            for (o, &qt) in obs.iter().zip(&q) {
                let gq = g(self, qt);
                for i in 0..3 {
                    sum[i] += o[i] - gq[i];
                }
            }
            let n = obs.len().max(1) as f64;
            layout = [0, 1, 2].map(|i| {
                let v = sum[i] / n;
                if v.is_finite() {
                    v.clamp(lo[i], hi[i])
                } else {
                    mid[i]
                }
            });
            for (o, qt) in obs.iter().zip(q.iter_mut()) {
                let mut cost = |env: &mut Self, x: f64| {
                    let gq = g(env, x);
                    let d: f64 = (0..3).map(|i| (layout[i] + gq[i] - o[i]).powi(2)).sum();
                    d + PULL * (x - q0).powi(2)
                };
                *qt = golden_section(self, q_range, &mut cost);
            }
            let moved: f64 = (0..3).map(|i| (layout[i] - previous[i]).abs()).sum();
            if moved < 1e-4 {
                break;
            }
        }
        let mut max_residual: f64 = 0.0;
        for (o, &qt) in obs.iter().zip(&q) {
            let gq = g(self, qt);
            let d: f64 = (0..3)
                .map(|i| (layout[i] + gq[i] - o[i]).powi(2))
                .sum::<f64>()
                .sqrt();
            if d.is_finite() {
                max_residual = max_residual.max(d);
            }
        }
        if let (Some(&q_first), Some(&h)) = (q.first(), hand.first()) {
            self.pose(layout, q_first, sanitize(h, self.task.hand_init()));
        }
        Ok(ObservedScene {
            layout,
            q,
            hand,
            max_residual,
        })
    }

    /// Poses frame `t` of a fitted segment (see [`MetaWorld::fit_observations`]).
    pub fn pose_frame(&mut self, scene: &ObservedScene, t: usize) {
        let (Some(&q), Some(&h)) = (scene.q.get(t), scene.hand.get(t)) else {
            return;
        };
        self.pose(scene.layout, q, sanitize(h, self.task.hand_init()));
    }
}

/// A finite hand position within the task's mocap bounds (`fallback` where not finite).
fn sanitize(h: [f64; 3], fallback: [f64; 3]) -> [f64; 3] {
    if h.iter().all(|v| v.is_finite()) {
        h
    } else {
        fallback
    }
}

/// The minimiser of `f` over `[a, b]` by 48 golden-section steps (f unimodal there).
fn golden_section(
    env: &mut MetaWorld,
    [mut a, mut b]: [f64; 2],
    f: &mut impl FnMut(&mut MetaWorld, f64) -> f64,
) -> f64 {
    if b <= a {
        return a;
    }
    let r = 0.5 * (5f64.sqrt() - 1.0);
    let (mut c, mut d) = (b - r * (b - a), a + r * (b - a));
    let (mut fc, mut fd) = (f(env, c), f(env, d));
    for _ in 0..48 {
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - r * (b - a);
            fc = f(env, c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + r * (b - a);
            fd = f(env, d);
        }
    }
    0.5 * (a + b)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Env, Info};

    /// Random-action segments of every task: the fitted scene puts the object point and the
    /// hand where the observations say, the drawers and the lock exactly, and the goal where the
    /// reset put it.
    #[test]
    fn fitted_scenes_reproduce_the_observed_points() {
        use rand::{RngExt, SeedableRng};
        for task in Task::ALL {
            let mut env = MetaWorld::new(task, 0);
            let (mut obs, mut info) = (vec![0.0; 39], Info::new());
            env.reset(Some(3), &mut obs, &mut info).unwrap();
            let goal = env.target();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
            // The expert moves the object; random actions move the hand around.
            let mut expert = crate::metaworld::expert_policy(task);
            let mut frames = vec![obs.clone()];
            for t in 0..60 {
                let a = if t % 3 == 0 {
                    [0, 1, 2, 3].map(|_| rng.random_range(-1.0f32..1.0))
                } else {
                    expert(&obs)
                };
                env.step(&a, &mut obs, &mut info).unwrap();
                frames.push(obs.clone());
            }
            let refs: Vec<&[f32]> = frames.iter().map(|f| f.as_slice()).collect();
            let mut shown = MetaWorld::new(task, 0);
            let fit = shown.fit_observations(&refs).unwrap();
            assert!(
                fit.max_residual < 5e-3,
                "{task:?}: residual {}",
                fit.max_residual
            );
            for (t, f) in frames.iter().enumerate() {
                shown.pose_frame(&fit, t);
                let mut o = vec![0.0; 39];
                shown.write_obs(&mut o);
                for i in 0..3 {
                    assert!(
                        (o[i] - f[i]).abs() < 6e-3,
                        "{task:?} hand {t}: {o:?} vs {f:?}"
                    );
                }
            }
            if matches!(
                task,
                Task::DrawerOpen | Task::DrawerClose | Task::DoorLock | Task::DoorUnlock
            ) {
                let d: f64 = (0..3)
                    .map(|i| (shown.target()[i] - goal[i]).powi(2))
                    .sum::<f64>()
                    .sqrt();
                assert!(d < 5e-3, "{task:?}: goal {:?} vs {goal:?}", shown.target());
            }
        }
    }

    #[test]
    fn short_frames_are_an_error() {
        let mut env = MetaWorld::new(Task::DrawerOpen, 0);
        assert!(env.fit_observations(&[&[0.0; 3]]).is_err());
        let fit = env.fit_observations(&[]).unwrap();
        assert!(fit.q.is_empty());
    }
}
