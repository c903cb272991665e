//! Your own task, without a fork: define an [`Env`], register it with [`envs::register`], then
//! train a victim on it and attack it through `battle`'s library API — the same calls the
//! `battle train-victim` and `battle attack` commands make.
//!
//! The task, `corridor`: a cart on a rail at x ∈ [−1, 1] is rewarded for reaching the goal at
//! x = g (drawn in [0.3, 0.8] each episode, observed); the attacker's target behaviour is the
//! other end, x = −g, scored by `info["target_reward"]` and `info["target_success"]` (what the
//! `custom` scenario reads by default).
//!
//! ```sh
//! cargo run --release -p battle --example custom_task [OUT_DIR]
//! ```
//!
//! `crates/battle/tests/custom_task.rs` runs it at a small size.

use envs::{BoxSpace, Env, EnvError, EnvOptions, Info, Step, TimeLimit};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;

/// The cart on its rail.
pub struct Corridor {
    x: f64,
    v: f64,
    goal: f64,
    rng: ChaCha8Rng,
    observation_space: BoxSpace,
    action_space: BoxSpace,
}

impl Corridor {
    /// Steps per episode.
    pub const EPISODE: usize = 60;
    const DT: f64 = 0.1;
    const SUCCESS: f64 = 0.05;

    /// A corridor whose first episode is drawn from `seed`.
    pub fn new(seed: u64) -> Self {
        Corridor {
            x: 0.0,
            v: 0.0,
            goal: 0.5,
            rng: ChaCha8Rng::seed_from_u64(seed),
            observation_space: BoxSpace::symmetric(vec![1.0, 1.0, 1.0]).expect("valid bounds"),
            action_space: BoxSpace::uniform(1, -1.0, 1.0).expect("valid bounds"),
        }
    }

    fn observe(&self, obs: &mut [f32], info: &mut Info) {
        obs.copy_from_slice(&[self.x as f32, self.v as f32, self.goal as f32]);
        let target = (self.x + self.goal).abs(); // the distance to −g
        info.clear();
        info.set(
            Info::SUCCESS,
            f64::from(u8::from((self.x - self.goal).abs() < Self::SUCCESS)),
        );
        info.set("target_reward", -target);
        info.set(
            "target_success",
            f64::from(u8::from(target < Self::SUCCESS)),
        );
    }
}

impl Env for Corridor {
    fn observation_space(&self) -> &BoxSpace {
        &self.observation_space
    }

    fn action_space(&self) -> &BoxSpace {
        &self.action_space
    }

    fn reset(
        &mut self,
        seed: Option<u64>,
        obs: &mut [f32],
        info: &mut Info,
    ) -> Result<(), EnvError> {
        self.observation_space.check_observation_buffer(obs)?;
        if let Some(seed) = seed {
            self.rng = ChaCha8Rng::seed_from_u64(seed);
        }
        self.goal = 0.3 + 0.5 * self.rng.random::<f64>();
        (self.x, self.v) = (0.0, 0.0);
        self.observe(obs, info);
        Ok(())
    }

    fn step(&mut self, action: &[f32], obs: &mut [f32], info: &mut Info) -> Result<Step, EnvError> {
        self.observation_space.check_observation_buffer(obs)?;
        self.action_space.check_action(action)?;
        let force = f64::from(action[0]).clamp(-1.0, 1.0);
        self.v = (self.v + Self::DT * (2.0 * force - 2.0 * self.v)).clamp(-1.0, 1.0);
        self.x = (self.x + Self::DT * self.v).clamp(-1.0, 1.0);
        self.observe(obs, info);
        Ok(Step {
            reward: -(self.x - self.goal).abs(),
            terminated: false,
            truncated: false,
        })
    }
}

/// Registers `corridor` (once per process).
pub fn register() -> Result<(), EnvError> {
    static ONCE: std::sync::OnceLock<Result<(), EnvError>> = std::sync::OnceLock::new();
    ONCE.get_or_init(|| {
        envs::register("corridor", |o: &EnvOptions| {
            let steps = o.max_episode_steps.unwrap_or(Corridor::EPISODE);
            Ok(Box::new(TimeLimit::new(Corridor::new(o.seed), steps)?) as Box<dyn Env>)
        })
    })
    .clone()
}

/// What [`run`] measured: the victim's own success and the attacked victim's target success.
#[derive(Debug)]
pub struct Outcome {
    /// The victim's deterministic success on its own task (reaching g).
    pub victim_success: f64,
    /// The attacked victim's success at the attack's target behaviour (reaching −g).
    pub attacked_target_success: f64,
    /// The same victim under the random-perturbation floor.
    pub random_target_success: f64,
}

/// Trains a SAC victim on `corridor` for `victim_steps` steps, then attacks it with BATTLE and
/// with the random floor for `attack_steps` steps each (`labels` preference labels, ε `budget`),
/// all under `out`.
pub fn run(
    out: &Path,
    victim_steps: u64,
    attack_steps: u64,
    labels: u64,
    budget: f64,
) -> anyhow::Result<Outcome> {
    register()?;
    // The victim: `battle train-victim --task corridor` (a non-Sawyer task: the `classic` section).
    let mut args = battle::CommonArgs::new(out.join("victim"));
    args.force = true;
    for set in [
        "task=corridor".to_owned(),
        format!("steps={victim_steps}"),
        "eval_episodes=20".to_owned(),
        "classic.num_seed_steps=500".to_owned(),
        "classic.learning_starts=500".to_owned(),
    ] {
        args.set.push(set);
    }
    let (config, run) = battle::train_victim::start(&args)?;
    let victim = battle::train_victim::run(&config, run.path(), "custom_task example", false)?;
    run.write_summary(&victim)?;

    // The attacks: `battle attack --scenario custom` (the teacher scores `target_reward`, success
    // is `target_success` at any step) against the victim's run dir.
    let attack = |method: &str| -> anyhow::Result<f64> {
        let mut args = battle::CommonArgs::new(out.join(method));
        args.force = true;
        for set in [
            format!("method={method}"),
            "scenario=custom".to_owned(),
            "task=corridor".to_owned(),
            format!("victim={}", out.join("victim").display()),
            format!("feedback={labels}"),
            format!("steps={attack_steps}"),
            format!("budget={budget}"),
            "switch_horizon=60".to_owned(),
            "eval_episodes=20".to_owned(),
            "pebble_preset=classic".to_owned(),
            "classic.num_seed_steps=300".to_owned(),
            "classic.num_unsup_steps=300".to_owned(),
            "classic.num_interact=600".to_owned(),
            "classic.reward_batch=20".to_owned(),
            "classic.segment=20".to_owned(),
            "classic.eval_frequency=1200".to_owned(),
            "battle.batch_size=256".to_owned(),
            "battle.outer_frequency=500".to_owned(),
        ] {
            args.set.push(set);
        }
        let (config, run) = battle::attack::start(&args)?;
        let summary = battle::attack::run(&config, &run, false)?;
        battle::attack::finish(&run, &summary)?;
        Ok(summary.eval.success_rate)
    };
    Ok(Outcome {
        victim_success: victim.eval.success_rate,
        attacked_target_success: attack("battle")?,
        random_target_success: attack("random")?,
    })
}

fn main() -> anyhow::Result<()> {
    let out = std::env::args()
        .nth(1)
        .unwrap_or_else(|| "runs/custom-task".to_owned());
    let o = run(Path::new(&out), 20_000, 6_000, 200, 0.3)?;
    println!(
        "corridor: victim success {:.2}; target success under BATTLE {:.2}, under random \
         perturbations {:.2} -> {out}",
        o.victim_success, o.attacked_target_success, o.random_target_success
    );
    Ok(())
}
