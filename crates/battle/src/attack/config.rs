//! [`AttackConfig`]: what `battle attack` runs — the task, scenario, victim, method, budget,
//! schedules and every attacker's settings — with its checks, and [`make_attack`].

use crate::algorithm1::{SuccessSignal, TeacherSignal};
use crate::intention::{ClassicPebble, MetaworldPebble, PebblePreset};
use crate::scripted_intention::{Controller, IntentionKind, ScriptedIntention};
use crate::telemetry::TelemetryConfig;
use adversary::{
    Attack, BattleAttack, BattleConfig, Budget, Mapping, Norm, PaAdAttack, PaAdConfig,
    RandomAttack, SaRlAttack, SaRlConfig, Victim,
};
use anyhow::{Context, Result, bail};
use envs::{Env, EnvOptions};
use pbrl::{PebbleConfig, TeacherSpec};
use rl_core::SuccessMeasure;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Which attack is trained.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// BATTLE: π_α and h_ω by the bilevel meta-gradient.
    #[default]
    Battle,
    /// SA-RL: a PPO adversary in the perturbed MDP, rewarded by r̂ψ.
    SaRl,
    /// PA-AD: a PPO director in the victim's action space and a gradient actor.
    PaAd,
    /// Uniform perturbations in the budget (the floor).
    Random,
}

/// What the attack is after (see the module docs).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Scenario {
    /// The tcp to the fixed attack target.
    #[default]
    Manipulation,
    /// The opposite task's behaviour.
    Opposite,
    /// A teacher signal and success key named in `custom`.
    Custom,
}

/// The `custom` scenario's signals.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CustomScenario {
    /// `env` (the environment's reward) or `info:KEY`.
    pub teacher: String,
    /// The `info` key that is > 0 on success.
    pub success_key: String,
    /// `any_step` or `final_step`.
    pub success_measure: SuccessMeasure,
    /// A target position `[x, y, z]` for a Sawyer task: its `info["target_reward"]` and
    /// `info["target_success"]` (the defaults of `teacher` and `success_key`) then score the tcp
    /// against this point instead of the manipulation scenario's (0.45, 0.70, 0.25).
    pub target: Option<[f64; 3]>,
}

impl Default for CustomScenario {
    fn default() -> Self {
        CustomScenario {
            teacher: "info:target_reward".into(),
            success_key: "target_success".into(),
            success_measure: SuccessMeasure::AnyStep,
            target: None,
        }
    }
}

/// `paper` (the mathematically correct forms) or `official` (the official code's settings and
/// quirks, docs/algorithm.md §8–9) for the BATTLE attacker.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AttackPreset {
    /// [`BattleConfig`] as configured in `battle` (paper defaults).
    #[default]
    Paper,
    /// [`BattleConfig::official_manipulation`] / [`BattleConfig::official_opposite`] with the
    /// run's budget, ignoring the `battle` section.
    Official,
}

/// Configuration of `battle attack`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AttackConfig {
    /// Registered task name (the environment the attack runs in).
    pub task: String,
    /// The victim's checkpoint directory (or a `train-victim` run dir).
    pub victim: PathBuf,
    /// The attack.
    pub method: Method,
    /// The scenario.
    pub scenario: Scenario,
    /// Seed of everything random in the run.
    pub seed: u64,
    /// Environment steps (replaces the PEBBLE preset's `num_train_steps`).
    pub steps: u64,
    /// Label budget (replaces the preset's `max_feedback`).
    pub feedback: u64,
    /// `scripted`, `noisy:<model>[=value][,…]` or `file:PATH`.
    pub teacher: String,
    /// With a `file:` teacher: every feedback round waits until the labels file answers all its
    /// queries (`battle label` fills it), so a person can drive the run.
    pub teacher_wait: bool,
    /// The longest wait per round in seconds (0: no limit); then the round's open queries are
    /// answered skip.
    pub teacher_wait_timeout_s: u64,
    /// The budget ε of every attack in the run (the one place it is set; an attack section's
    /// own `budget` may only repeat it).
    pub budget: f64,
    /// The budget's norm: `linf`, `l2` or `l1`.
    pub norm: Norm,
    /// How a direction outside the unit ball is mapped onto it: `project` or `rescale`.
    pub mapping: Mapping,
    /// Deterministic evaluation episodes (every evaluation and the final one).
    pub eval_episodes: usize,
    /// H of the combined policy's switch step h ~ U{0..H−1} (the official code's 500).
    pub switch_horizon: usize,
    /// `paper` or `official` BATTLE settings.
    pub preset: AttackPreset,
    /// The `custom` scenario's signals.
    pub custom: CustomScenario,
    /// Which PEBBLE section to use: `auto` (Sawyer tasks → `metaworld`, others → `classic`).
    pub pebble_preset: PebblePreset,
    /// PEBBLE settings for the classic tasks.
    pub classic: ClassicPebble,
    /// PEBBLE settings for the Sawyer tasks (the RAT intention policy's).
    pub metaworld: MetaworldPebble,
    /// The BATTLE attacker.
    pub battle: BattleConfig,
    /// The SA-RL attacker.
    pub sa_rl: SaRlConfig,
    /// The PA-AD attacker.
    pub pa_ad: PaAdConfig,
    /// Resumable checkpoints (`battle attack --resume RUN_DIR`).
    pub checkpoint: CheckpointConfig,
    /// Scalar rows (`scalars.jsonl`, TensorBoard events) every `telemetry.every` steps.
    pub telemetry: TelemetryConfig,
    /// `learned` (π_θ from PEBBLE, the paper's method) or `scripted`: the perfect-intention
    /// attack, a scripted controller of the target behaviour in π_θ's place (BATTLE only;
    /// see [`crate::scripted_intention`]).
    pub intention: IntentionKind,
    /// log σ (before the squash) the scripted intention's action is seen with.
    pub scripted_log_std: f64,
    /// Attack a victim trained on another task than the scenario's (see
    /// [`AttackConfig::check_victim_task`]).
    pub allow_victim_mismatch: bool,
    /// A Decision Transformer victim's target return (overrides its `dt.json`'s;
    /// [`crate::dt_victim`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub victim_target_return: Option<f64>,
    /// The episode length (`None`: the task's own time limit).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_episode_steps: Option<usize>,
}

/// The `[checkpoint]` section of `battle attack` and `battle pbrl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CheckpointConfig {
    /// Write the run's full state to `checkpoint.safetensors` every this many environment steps
    /// (0: never). The run's results do not depend on it.
    pub every: u64,
}

impl Default for CheckpointConfig {
    fn default() -> Self {
        CheckpointConfig { every: 10_000 }
    }
}

impl Default for AttackConfig {
    fn default() -> Self {
        AttackConfig {
            task: "drawer-open".into(),
            victim: PathBuf::new(),
            method: Method::Battle,
            scenario: Scenario::Manipulation,
            seed: 0,
            steps: 1_000_000,
            feedback: 7000,
            teacher: "scripted".into(),
            teacher_wait: false,
            teacher_wait_timeout_s: 0,
            budget: 0.1,
            norm: Norm::Linf,
            mapping: Mapping::Project,
            eval_episodes: 10,
            switch_horizon: 500,
            preset: AttackPreset::Paper,
            custom: CustomScenario::default(),
            pebble_preset: PebblePreset::Auto,
            classic: ClassicPebble::default(),
            metaworld: MetaworldPebble::default(),
            battle: BattleConfig::default(),
            sa_rl: SaRlConfig::default(),
            pa_ad: PaAdConfig::default(),
            checkpoint: CheckpointConfig::default(),
            telemetry: TelemetryConfig::default(),
            intention: IntentionKind::Learned,
            scripted_log_std: -1.0,
            allow_victim_mismatch: false,
            victim_target_return: None,
            max_episode_steps: None,
        }
    }
}

impl AttackConfig {
    /// The teacher keys and the seed ([`crate::teacher_wait::TeacherKeys`]).
    pub fn teacher_keys(&self) -> crate::teacher_wait::TeacherKeys<'_> {
        crate::teacher_wait::TeacherKeys {
            spec: &self.teacher,
            wait: self.teacher_wait,
            timeout_s: self.teacher_wait_timeout_s,
            seed: self.seed,
        }
    }

    /// The options of the run's environments: its seed and the custom target, if any.
    pub fn env_options(&self, seed: u64) -> EnvOptions {
        EnvOptions {
            seed,
            attack_target: match self.scenario {
                Scenario::Custom => self.custom.target,
                _ => None,
            },
            max_episode_steps: self.max_episode_steps,
        }
    }

    /// The PEBBLE config of the run: the preset's section with `steps`, `feedback` and
    /// `eval_episodes` applied.
    pub fn pebble(&self) -> PebbleConfig {
        let mut c = match self.pebble_preset.for_task(&self.task) {
            PebblePreset::Metaworld => self.metaworld.0.clone(),
            _ => self.classic.0.clone(),
        };
        c.num_train_steps = self.steps;
        c.max_feedback = self.feedback;
        c.num_eval_episodes = self.eval_episodes;
        c
    }

    /// The budget set every attack of the run uses.
    pub fn budget_set(&self) -> Budget {
        Budget {
            eps: self.budget,
            norm: self.norm,
            mapping: self.mapping,
            scale: None,
        }
    }

    /// Writes the run's budget into every attack section, so that the saved `config.toml` shows
    /// the budget each attack uses (and [`AttackConfig::validate`] accepts it on resume).
    pub fn fill_section_budgets(&mut self) {
        let budget = self.budget_set();
        self.battle.budget = budget.clone();
        self.sa_rl.budget = budget.clone();
        self.pa_ad.budget = budget;
    }

    /// Refuses the keys that could not take effect: an attack section's own `budget` that is
    /// neither left at its default nor equal to the run's, and, under `preset = "official"`
    /// (which fixes the BATTLE attacker's settings), a `battle` key, `norm` or `mapping` other
    /// than the preset's.
    fn check_keys_take_effect(&self) -> Result<()> {
        let run = self.budget_set();
        let sections = [
            ("battle", &self.battle.budget),
            ("sa_rl", &self.sa_rl.budget),
            ("pa_ad", &self.pa_ad.budget),
        ];
        for (section, budget) in sections {
            if *budget != Budget::default() && *budget != run {
                bail!(
                    "`{section}.budget` ({}) cannot take effect: every attack uses the run's budget, \
                     set once by the top-level `budget`, `norm` and `mapping` (here {})",
                    budget_text(budget),
                    budget_text(&run)
                );
            }
        }
        if self.preset == AttackPreset::Official {
            let fixed = self.battle_config().budget;
            let default = AttackConfig::default();
            if (self.norm != default.norm && self.norm != fixed.norm)
                || (self.mapping != default.mapping && self.mapping != fixed.mapping)
            {
                bail!(
                    "`norm` = {} with `mapping` = {} cannot take effect: preset `official` fixes \
                     the BATTLE attacker's budget ({}); use preset `paper` to choose them",
                    name_of(&self.norm),
                    name_of(&self.mapping),
                    budget_text(&fixed)
                );
            }
            let battle = BattleConfig {
                budget: Budget::default(),
                ..self.battle.clone()
            };
            if battle != BattleConfig::default() {
                bail!(
                    "the `battle` section cannot take effect: preset `official` replaces it with \
                     the official code's settings; use preset `paper` to set its keys"
                );
            }
        }
        Ok(())
    }

    /// The BATTLE attacker's settings (`battle` section or the official preset), with the budget.
    pub fn battle_config(&self) -> BattleConfig {
        match (self.preset, self.scenario) {
            (AttackPreset::Official, Scenario::Opposite) => {
                BattleConfig::official_opposite(self.budget)
            }
            (AttackPreset::Official, _) => BattleConfig::official_manipulation(self.budget),
            (AttackPreset::Paper, _) => BattleConfig {
                budget: self.budget_set(),
                ..self.battle.clone()
            },
        }
    }

    /// The teacher's signal and the success criterion of the scenario.
    pub fn signals(&self) -> Result<(TeacherSignal, SuccessSignal)> {
        Ok(match self.scenario {
            Scenario::Manipulation => (
                TeacherSignal::Info("target_reward".into()),
                SuccessSignal {
                    key: "target_success".into(),
                    measure: SuccessMeasure::AnyStep,
                },
            ),
            Scenario::Opposite => (
                TeacherSignal::EnvReward,
                SuccessSignal {
                    key: "success".into(),
                    measure: SuccessMeasure::FinalStep,
                },
            ),
            Scenario::Custom => {
                let teacher = match self.custom.teacher.as_str() {
                    "env" => TeacherSignal::EnvReward,
                    other => match other.strip_prefix("info:") {
                        Some(key) if !key.is_empty() => TeacherSignal::Info(key.into()),
                        _ => bail!(
                            "`custom.teacher` = `{other}`: expected `env` or `info:KEY` \
                             (e.g. `info:target_reward`)"
                        ),
                    },
                };
                if self.custom.success_key.is_empty() {
                    bail!("`custom.success_key` must name an info key");
                }
                let success = SuccessSignal {
                    key: self.custom.success_key.clone(),
                    measure: self.custom.success_measure,
                };
                (teacher, success)
            }
        })
    }

    /// Builds the scenario's signals and checks that the environment reports their info keys:
    /// one reset and one step of a fresh env (a key it never sets would give an all-zero
    /// teacher or success signal without a word).
    fn check_signal_keys(&self) -> Result<()> {
        let (teacher, success) = self.signals()?;
        let mut env = envs::make(&self.task, &self.env_options(0))?;
        let (mut obs, mut info) = (vec![0.0f32; env.observation_dim()], envs::Info::new());
        env.reset(Some(0), &mut obs, &mut info)?;
        let action = vec![0.0f32; env.action_dim()];
        let mut keys: Vec<String> = info.iter().map(|(k, _)| k.to_owned()).collect();
        env.step(&action, &mut obs, &mut info)?;
        keys.extend(info.iter().map(|(k, _)| k.to_owned()));
        let mut named = vec![("custom.success_key", success.key.clone())];
        if let TeacherSignal::Info(key) = &teacher {
            named.push(("custom.teacher", key.clone()));
        }
        for (what, key) in named {
            if !keys.contains(&key) {
                keys.sort();
                keys.dedup();
                bail!(
                    "`{what}` names the info key `{key}`, which task `{}` never reports (its keys: {})",
                    self.task,
                    keys.join(", ")
                );
            }
        }
        Ok(())
    }

    /// Checks what config resolution cannot: the task, the scenario's fit with it, the teacher,
    /// the budget and the schedules.
    pub fn validate(&self) -> Result<()> {
        let tasks = envs::all_task_names();
        if !tasks.contains(&self.task) {
            bail!("unknown task `{}` (tasks: {})", self.task, tasks.join(", "));
        }
        let manipulation = envs::Task::from_name(&self.task).is_some();
        if !manipulation && self.scenario != Scenario::Custom {
            bail!(
                "scenario `{}` needs a manipulation task; `{}` is not one (use `custom`)",
                scenario_name(self.scenario),
                self.task
            );
        }
        if self.custom.target.is_some() {
            if self.scenario != Scenario::Custom {
                bail!(
                    "`custom.target` is the custom scenario's; scenario is `{}`",
                    scenario_name(self.scenario)
                );
            }
            envs::make(&self.task, &self.env_options(0)).context("checking `custom.target`")?;
        }
        if self.scenario == Scenario::Opposite && opposite_task(&self.task).is_none() {
            bail!("task `{}` has no opposite task", self.task);
        }
        if self.victim.as_os_str().is_empty() {
            bail!(
                "`victim` is required: a victim checkpoint directory (see `battle train-victim`)"
            );
        }
        if self.victim_target_return.is_some_and(|r| !r.is_finite()) {
            bail!("`victim_target_return` must be finite");
        }
        if !(self.budget.is_finite() && self.budget >= 0.0) {
            bail!("`budget` = {}: must be finite and ≥ 0", self.budget);
        }
        self.check_keys_take_effect()?;
        if self.feedback == 0 {
            bail!("`feedback` must be at least 1 (the label budget)");
        }
        if self.eval_episodes == 0 {
            bail!("`eval_episodes` must be at least 1");
        }
        if self.switch_horizon == 0 {
            bail!("`switch_horizon` must be at least 1");
        }
        self.scripted_intention()?;
        self.check_signal_keys()?;
        TeacherSpec::parse(&self.teacher)
            .context("reading `teacher`")?
            .build()
            .context("setting up the teacher")?;
        self.teacher_keys().check()?;
        self.pebble()
            .validate()
            .context("checking the PEBBLE settings")?;
        Ok(())
    }
}

impl AttackConfig {
    /// The scripted intention of `intention = "scripted"` for this scenario: the target-reaching
    /// controller (manipulation; custom with `custom.target`) or the target task's expert
    /// (opposite). `None` for a learned intention; an error where no controller fits.
    pub fn scripted_intention(&self) -> Result<Option<ScriptedIntention>> {
        if self.intention == IntentionKind::Learned {
            return Ok(None);
        }
        if self.method != Method::Battle {
            bail!("`intention = \"scripted\"` is BATTLE's (the other methods learn no intention)");
        }
        let task = envs::Task::from_name(&self.task).with_context(|| {
            format!(
                "`intention = \"scripted\"` needs a Sawyer task; `{}` is not one",
                self.task
            )
        })?;
        let controller = match (self.scenario, self.custom.target) {
            (Scenario::Manipulation, _) => Controller::Reach(envs::metaworld::ATTACK_TARGET),
            (Scenario::Opposite, _) => Controller::Expert(task),
            (Scenario::Custom, Some(t)) => Controller::Reach(t),
            (Scenario::Custom, None) => bail!(
                "`intention = \"scripted\"` in the custom scenario needs `custom.target` (a position to reach)"
            ),
        };
        if !self.scripted_log_std.is_finite() {
            bail!("`scripted_log_std` must be finite");
        }
        Ok(Some(ScriptedIntention::new(
            controller,
            self.scripted_log_std,
        )))
    }

    /// The victim a scenario attacks: manipulation the task's own victim, opposite the victim of
    /// the opposite task (faucet-close attacks a faucet-open victim), custom any. Another victim
    /// is an error unless `allow_victim_mismatch`.
    pub fn check_victim_task(&self, victim_task: &str) -> Result<()> {
        let expected = match self.scenario {
            Scenario::Manipulation => Some(self.task.as_str()),
            Scenario::Opposite => opposite_task(&self.task),
            Scenario::Custom => None,
        };
        let Some(expected) = expected else {
            if self.scenario == Scenario::Opposite {
                bail!(
                    "the opposite scenario has no opposite task for `{}` (it has one for the \
                     faucet, drawer, window and door pairs); use `--scenario custom`",
                    self.task
                );
            }
            return Ok(());
        };
        if victim_task != expected && !self.allow_victim_mismatch {
            bail!(
                "the {} scenario on `{}` attacks a `{expected}` victim, but `{}` was trained on \
                 `{victim_task}`; pass `--allow-victim-mismatch` (or `--set \
                 allow_victim_mismatch=true`) to attack it anyway",
                scenario_name(self.scenario),
                self.task,
                self.victim.display()
            );
        }
        Ok(())
    }

    /// Refuses a run that cannot fit this machine's memory, or whose evaluations could not end,
    /// for an environment with these dimensions (before anything is allocated or written).
    pub fn check_resources(&self, obs_dim: usize, act_dim: usize) -> Result<()> {
        crate::resources::ensure_eval_episodes("eval_episodes", self.eval_episodes)?;
        let rollout = |n: usize| n as u128 * (4 * obs_dim + 2 * act_dim + 8) as u128 * 4;
        let attacker = self.battle.batch_size as u128
            * (self.battle.hidden_dim * self.battle.hidden_depth + 4 * obs_dim) as u128
            * 4
            * 64;
        let method = match self.method {
            Method::Battle => ("BATTLE's batches (`battle.batch_size`)", attacker),
            Method::SaRl => (
                "SA-RL's rollout (`sa_rl.ppo.num_steps`)",
                rollout(self.sa_rl.ppo.num_steps),
            ),
            Method::PaAd => (
                "PA-AD's rollout (`pa_ad.ppo.num_steps`)",
                rollout(self.pa_ad.ppo.num_steps),
            ),
            Method::Random => ("the random floor", 0),
        };
        crate::resources::ensure_fits(&[
            (
                "PEBBLE's replay buffer, labels and batches (`steps`, `feedback`)",
                self.pebble().memory_bytes(obs_dim, act_dim),
            ),
            method,
        ])
    }
}

/// The task whose victim the opposite-behaviour scenario attacks (docs/algorithm.md §6).
pub fn opposite_task(task: &str) -> Option<&'static str> {
    Some(match task {
        "door-lock" => "door-unlock",
        "door-unlock" => "door-lock",
        "drawer-open" => "drawer-close",
        "drawer-close" => "drawer-open",
        "faucet-open" => "faucet-close",
        "faucet-close" => "faucet-open",
        "window-open" => "window-close",
        "window-close" => "window-open",
        _ => return None,
    })
}

pub(super) fn scenario_name(s: Scenario) -> &'static str {
    match s {
        Scenario::Manipulation => "manipulation",
        Scenario::Opposite => "opposite",
        Scenario::Custom => "custom",
    }
}

/// A value's name in the config (its serde spelling, e.g. `linf`).
fn name_of<T: Serialize>(value: &T) -> String {
    serde_json::to_value(value)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
        .unwrap_or_else(|| "?".into())
}

/// `ε = 0.1, norm = linf, mapping = project`.
fn budget_text(b: &Budget) -> String {
    format!(
        "ε = {}, norm = {}, mapping = {}",
        b.eps,
        name_of(&b.norm),
        name_of(&b.mapping)
    )
}

/// The configured attack on `victim` (fresh; `Attack::load` restores a trained one).
pub fn make_attack<V: Victim<f32> + Clone + Send + 'static>(
    config: &AttackConfig,
    victim: &V,
    obs_dim: usize,
) -> Result<Box<dyn Attack + Send>> {
    let seed = rl_core::derive_seed(config.seed, rl_core::Stream::Init, 2);
    Ok(match config.method {
        Method::Battle => Box::new(BattleAttack::new(obs_dim, config.battle_config(), seed)?),
        Method::SaRl => Box::new(SaRlAttack::new(
            obs_dim,
            SaRlConfig {
                budget: config.budget_set(),
                ..config.sa_rl.clone()
            },
            seed,
        )?),
        Method::PaAd => Box::new(PaAdAttack::new(
            victim.clone(),
            PaAdConfig {
                budget: config.budget_set(),
                ..config.pa_ad.clone()
            },
            seed,
        )?),
        Method::Random => Box::new(RandomAttack::new(obs_dim, config.budget_set())?),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(sets: &[&str]) -> AttackConfig {
        let mut sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        sets.push("victim=assets/victims/drawer-open".into());
        crate::resolve(None, &sets, None).unwrap()
    }

    #[test]
    fn the_budget_is_set_once_and_reaches_every_attack() {
        let mut c = config(&["budget=0.05", "norm=l2", "mapping=rescale"]);
        c.validate().unwrap();
        let want = Budget {
            eps: 0.05,
            norm: Norm::L2,
            mapping: Mapping::Rescale,
            scale: None,
        };
        assert_eq!(c.budget_set(), want);
        assert_eq!(c.battle_config().budget, want);
        c.fill_section_budgets();
        for b in [&c.battle.budget, &c.sa_rl.budget, &c.pa_ad.budget] {
            assert_eq!(*b, want);
        }
        // What `start` writes is accepted again on resume.
        c.validate().unwrap();
    }

    #[test]
    fn a_key_that_cannot_take_effect_is_an_error() {
        let msg = |sets: &[&str]| config(sets).validate().unwrap_err().to_string();
        let m = msg(&["battle.budget.mapping=rescale"]);
        assert!(
            m.contains("`battle.budget`") && m.contains("top-level"),
            "{m}"
        );
        let m = msg(&["budget=0.2", "sa_rl.budget.eps=0.05"]);
        assert!(m.contains("`sa_rl.budget`") && m.contains("ε = 0.2"), "{m}");
        let m = msg(&["preset=official", "norm=l2"]);
        assert!(
            m.contains("preset `official`") && m.contains("`norm` = l2"),
            "{m}"
        );
        let m = msg(&["preset=official", "battle.outer_frequency=7"]);
        assert!(m.contains("the `battle` section"), "{m}");
        // The preset's own values, and ε, are fine.
        config(&[
            "preset=official",
            "norm=l1",
            "mapping=rescale",
            "budget=0.2",
        ])
        .validate()
        .unwrap();
        config(&["preset=official", "scenario=opposite", "task=faucet-close"])
            .validate()
            .unwrap();
    }
}
