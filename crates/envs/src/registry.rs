//! The task registry: `make(name, options)` builds a built-in task (one `match` on the name) or
//! one a user crate added with [`register`].

use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::sync::{Arc, RwLock};

use crate::locomotion::{self, Locomotion, Robot};
use crate::metaworld::{self, MetaWorld, Task};
use crate::{CartPoleContinuous, Env, EnvError, Pendulum, PointReach, TimeLimit};

/// Options common to every registered task.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvOptions {
    /// Seed of the environment's generator until the first `reset(Some(_))`. Unlike Gymnasium,
    /// which seeds an unseeded environment from the OS, the default `0` keeps every run
    /// reproducible.
    pub seed: u64,
    /// Episode length; `None` uses the task's own (Gymnasium's `max_episode_steps`).
    /// Must be at least 1.
    pub max_episode_steps: Option<usize>,
    /// The Sawyer tasks' attack target, scored by `info["target_reward"]` and
    /// `info["target_success"]` ([`MetaWorld::with_attack_target`]); `None` keeps docs/envs.md §2.5's
    /// (0.45, 0.70, 0.25). Other tasks refuse it.
    pub attack_target: Option<[f64; 3]>,
}

/// Every task [`make`] knows, in registry order.
const TASK_NAMES: &[&str] = &[
    "pendulum",
    "point-reach",
    "cartpole-continuous",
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

/// The built-in tasks' names, in registry order.
pub fn task_names() -> &'static [&'static str] {
    TASK_NAMES
}

/// Builds a registered task for the given options (seed, episode length, attack target: what
/// the constructor honours is up to it; the built-in tasks honour all three).
pub type Constructor = Arc<dyn Fn(&EnvOptions) -> Result<Box<dyn Env>, EnvError> + Send + Sync>;

static REGISTERED: RwLock<BTreeMap<String, Constructor>> = RwLock::new(BTreeMap::new());

/// Adds the task `name` to the registry of this process, so that [`make`] — and everything built
/// on it: `battle`'s commands run through its library API, the evaluation, the victim loaders —
/// builds it with `constructor`. A name must be non-empty, of ASCII letters, digits, `-`, `_`
/// and `.`, and neither a built-in task's nor already registered.
pub fn register(
    name: &str,
    constructor: impl Fn(&EnvOptions) -> Result<Box<dyn Env>, EnvError> + Send + Sync + 'static,
) -> Result<(), EnvError> {
    let refuse = |reason: &str| {
        Err(EnvError::TaskName {
            name: name.to_owned(),
            reason: reason.to_owned(),
        })
    };
    let allowed = |c: char| c.is_ascii_alphanumeric() || "-_.".contains(c);
    if name.is_empty() || !name.chars().all(allowed) {
        return refuse("use ASCII letters, digits, `-`, `_` and `.`");
    }
    if TASK_NAMES.contains(&name) {
        return refuse("a built-in task has this name");
    }
    let mut registered = REGISTERED.write().unwrap_or_else(|e| e.into_inner());
    if registered.contains_key(name) {
        return refuse("it is already registered");
    }
    registered.insert(name.to_owned(), Arc::new(constructor));
    Ok(())
}

/// Every name [`make`] accepts: the built-in tasks in registry order, then the registered ones
/// by name.
pub fn all_task_names() -> Vec<String> {
    let registered = REGISTERED.read().unwrap_or_else(|e| e.into_inner());
    TASK_NAMES
        .iter()
        .map(|n| (*n).to_owned())
        .chain(registered.keys().cloned())
        .collect()
}

/// Builds the task `name` wrapped in its [`TimeLimit`], as `gym.make` does.
/// Unknown names fail with [`EnvError::UnknownTask`], which lists the known ones.
///
/// | name | env | episode |
/// |---|---|---|
/// | `pendulum` | [`Pendulum`] (Gymnasium `Pendulum-v1`) | 200 |
/// | `point-reach` | [`PointReach`] | 100 |
/// | `cartpole-continuous` | [`CartPoleContinuous`] (`CartPole-v1` physics, force `10·a`) | 500 |
/// | `door-lock`, `door-unlock`, `drawer-open`, `drawer-close`, `faucet-open`, `faucet-close`, `window-open`, `window-close` | [`MetaWorld`] (Meta-World v2 on rapier, goal hidden) | 500 |
/// | `half-cheetah`, `walker2d` | [`Locomotion`] (gym `HalfCheetah-v3`, `Walker2d-v3` on rapier) | 1000 |
pub fn make(name: &str, options: &EnvOptions) -> Result<Box<dyn Env>, EnvError> {
    let steps = |default: usize| options.max_episode_steps.unwrap_or(default);
    let seed = options.seed;
    if let Some(t) = options.attack_target {
        if Task::from_name(name).is_none() && TASK_NAMES.contains(&name) {
            return Err(EnvError::InvalidArgument {
                what: "attack_target",
                reason: format!("`{name}` has no attack target: only the Sawyer tasks do"),
            });
        }
        if t.iter().any(|v| !v.is_finite()) {
            return Err(EnvError::InvalidArgument {
                what: "attack_target",
                reason: format!("{t:?} is not a finite position"),
            });
        }
    }
    // To add a task: one arm here and its name in `TASK_NAMES`.
    Ok(match name {
        "pendulum" => Box::new(TimeLimit::new(
            Pendulum::new(seed),
            steps(Pendulum::MAX_EPISODE_STEPS),
        )?),
        "point-reach" => Box::new(TimeLimit::new(
            PointReach::new(seed),
            steps(PointReach::MAX_EPISODE_STEPS),
        )?),
        "cartpole-continuous" => Box::new(TimeLimit::new(
            CartPoleContinuous::new(seed),
            steps(CartPoleContinuous::MAX_EPISODE_STEPS),
        )?),
        "door-lock" | "door-unlock" | "drawer-open" | "drawer-close" | "faucet-open"
        | "faucet-close" | "window-open" | "window-close" => {
            let task = Task::from_name(name).expect("every matched name is a task");
            let env = MetaWorld::new(task, seed);
            let env = match options.attack_target {
                Some(t) => env.with_attack_target(t),
                None => env,
            };
            Box::new(TimeLimit::new(env, steps(metaworld::MAX_EPISODE_STEPS))?)
        }
        "half-cheetah" | "walker2d" => {
            let robot = Robot::from_name(name).expect("every matched name is a robot");
            Box::new(TimeLimit::new(
                Locomotion::new(robot, seed),
                steps(locomotion::MAX_EPISODE_STEPS),
            )?)
        }
        _ => {
            let constructor = REGISTERED
                .read()
                .unwrap_or_else(|e| e.into_inner())
                .get(name)
                .cloned();
            return match constructor {
                Some(c) => c(options),
                None => Err(EnvError::UnknownTask {
                    name: name.to_owned(),
                    known: all_task_names(),
                }),
            };
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Info;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn every_listed_name_builds() {
        assert_eq!(task_names().len(), 13);
        for name in task_names() {
            let env = make(name, &EnvOptions::default()).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert!(env.observation_dim() > 0 && env.action_dim() > 0);
        }
    }

    #[test]
    fn unknown_task_is_a_typed_error_listing_the_known_ones() {
        let err = make("Pendulum-v1", &EnvOptions::default()).err().unwrap();
        assert_eq!(
            err,
            EnvError::UnknownTask {
                name: "Pendulum-v1".into(),
                known: all_task_names()
            }
        );
        let msg = err.to_string();
        assert!(msg.contains("`Pendulum-v1`"), "{msg}");
        for name in task_names() {
            assert!(msg.contains(name), "{msg}");
        }
    }

    #[test]
    fn a_registered_task_is_built_by_make_and_names_are_checked() {
        register("test-registry-pendulum", |o: &EnvOptions| {
            let steps = o.max_episode_steps.unwrap_or(50);
            Ok(Box::new(TimeLimit::new(Pendulum::new(o.seed), steps)?) as Box<dyn Env>)
        })
        .unwrap();
        let options = EnvOptions {
            max_episode_steps: Some(7),
            ..EnvOptions::default()
        };
        let mut env = make("test-registry-pendulum", &options).unwrap();
        let (mut obs, mut info) = (vec![0.0f32; env.observation_dim()], Info::new());
        env.reset(Some(3), &mut obs, &mut info).unwrap();
        let mut steps = 0;
        loop {
            steps += 1;
            if env.step(&[0.0], &mut obs, &mut info).unwrap().done() {
                break;
            }
        }
        assert_eq!(steps, 7, "the options reach the constructor");
        assert!(
            all_task_names()
                .iter()
                .any(|n| n == "test-registry-pendulum")
        );
        for (name, why) in [
            ("test-registry-pendulum", "already registered"),
            ("pendulum", "built-in"),
            ("", "ASCII"),
            ("a/b", "ASCII"),
        ] {
            let e = register(name, |_: &EnvOptions| unreachable!()).unwrap_err();
            assert!(e.to_string().contains(why), "{name}: {e}");
        }
    }

    #[test]
    fn attack_target_moves_the_target_signals_of_sawyer_tasks_only() {
        let (mut info, mut obs) = (Info::new(), [0.0f32; 39]);
        let mut env = make("drawer-open", &EnvOptions::default()).unwrap();
        env.reset(Some(3), &mut obs, &mut info).unwrap();
        let tcp = info.get_slice(MetaWorld::TCP_CENTER).unwrap().to_vec();
        // The default target is far from the reset tcp; one 5 cm from it is reached at once.
        let near = [tcp[0] + 0.05, tcp[1], tcp[2]];
        let mut success = Vec::new();
        for attack_target in [None, Some(near)] {
            let options = EnvOptions {
                attack_target,
                ..EnvOptions::default()
            };
            let mut env = make("drawer-open", &options).unwrap();
            env.reset(Some(3), &mut obs, &mut info).unwrap();
            env.step(&[0.0; 4], &mut obs, &mut info).unwrap();
            success.push(info.get(MetaWorld::TARGET_SUCCESS).unwrap());
        }
        assert_eq!(success, [0.0, 1.0]);
        for (name, target) in [
            ("pendulum", [0.0; 3]),
            ("drawer-open", [f64::NAN, 0.0, 0.0]),
        ] {
            let err = make(
                name,
                &EnvOptions {
                    attack_target: Some(target),
                    ..EnvOptions::default()
                },
            )
            .err()
            .unwrap();
            assert!(err.to_string().contains("attack_target"), "{err}");
        }
    }

    #[test]
    fn options_apply() {
        let opts = EnvOptions {
            seed: 5,
            max_episode_steps: Some(2),
            attack_target: None,
        };
        let mut env = make("pendulum", &opts).unwrap();
        let mut obs = [0.0; 3];
        let mut info = Info::new();
        env.reset(None, &mut obs, &mut info).unwrap();
        assert!(!env.step(&[0.0], &mut obs, &mut info).unwrap().truncated);
        assert!(env.step(&[0.0], &mut obs, &mut info).unwrap().truncated);
        // The option seed acts like the first reset seed.
        let mut a = make("pendulum", &opts).unwrap();
        let mut b = make("pendulum", &EnvOptions::default()).unwrap();
        let (mut oa, mut ob) = ([0.0; 3], [0.0; 3]);
        a.reset(None, &mut oa, &mut info).unwrap();
        b.reset(Some(5), &mut ob, &mut info).unwrap();
        assert_eq!(oa, ob);
        let zero = EnvOptions {
            max_episode_steps: Some(0),
            ..EnvOptions::default()
        };
        assert!(matches!(
            make("point-reach", &zero),
            Err(EnvError::InvalidArgument { .. })
        ));
    }

    /// Observation, reward and flag bits of a 300-step random-action rollout with auto-reset.
    fn rollout_bits(name: &str, seed: u64) -> Vec<u64> {
        let mut env = make(name, &EnvOptions::default()).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(99);
        let mut obs = vec![0.0; env.observation_dim()];
        let mut action = vec![0.0; env.action_dim()];
        let mut info = Info::new();
        env.reset(Some(seed), &mut obs, &mut info).unwrap();
        let mut bits: Vec<u64> = obs.iter().map(|v| u64::from(v.to_bits())).collect();
        for _ in 0..300 {
            env.action_space().sample(&mut rng, &mut action).unwrap();
            let s = env.step(&action, &mut obs, &mut info).unwrap();
            bits.extend(obs.iter().map(|v| u64::from(v.to_bits())));
            bits.push(s.reward.to_bits());
            bits.push(u64::from(s.terminated) << 1 | u64::from(s.truncated));
            if s.done() {
                env.reset(None, &mut obs, &mut info).unwrap();
                bits.extend(obs.iter().map(|v| u64::from(v.to_bits())));
            }
        }
        bits
    }

    #[test]
    fn every_task_is_deterministic_in_its_seed() {
        for name in task_names() {
            assert_eq!(rollout_bits(name, 7), rollout_bits(name, 7), "{name}");
            assert_ne!(rollout_bits(name, 7), rollout_bits(name, 8), "{name}");
        }
    }

    /// 10 000 uniformly random actions per task (with auto-reset): every observation stays finite
    /// and inside the observation space, every reward is finite.
    #[test]
    fn no_nan_over_10000_random_steps_for_every_task() {
        for name in task_names() {
            let mut env = make(name, &EnvOptions::default()).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(12345);
            let mut obs = vec![0.0; env.observation_dim()];
            let mut action = vec![0.0; env.action_dim()];
            let mut info = Info::new();
            env.reset(Some(0), &mut obs, &mut info).unwrap();
            let mut episodes = 0;
            for _ in 0..10_000 {
                env.action_space().sample(&mut rng, &mut action).unwrap();
                // Exercise clipping too: a tenth of the actions far outside the box.
                if episodes % 10 == 0 {
                    action.iter_mut().for_each(|a| *a *= 50.0);
                }
                let s = env.step(&action, &mut obs, &mut info).unwrap();
                assert!(s.reward.is_finite(), "{name}: reward {}", s.reward);
                assert!(obs.iter().all(|v| v.is_finite()), "{name}: {obs:?}");
                assert!(env.observation_space().contains(&obs), "{name}: {obs:?}");
                assert!(info.iter().all(|(_, v)| v.iter().all(|x| x.is_finite())));
                if s.done() {
                    episodes += 1;
                    env.reset(None, &mut obs, &mut info).unwrap();
                }
            }
            // Every task's episodes last at most 500 steps, the locomotion tasks' 1000.
            let longest = if Robot::from_name(name).is_some() {
                locomotion::MAX_EPISODE_STEPS
            } else {
                500
            };
            assert!(episodes >= 10_000 / longest, "{name}: {episodes} episodes");
        }
    }
}
