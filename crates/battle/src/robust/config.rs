//! [`RobustConfig`]: what `battle robust-train` runs — the task, the adversary, the schedule of
//! agent and attacker phases, the agent's SAC (the `train-victim` sections) and the attacker (a
//! nested `battle attack` config) — with its checks.

use crate::attack::{AttackConfig, CheckpointConfig, Method, Scenario};
use crate::telemetry::TelemetryConfig;
use crate::train_victim::{ClassicSac, SacPreset, TrainVictimConfig};
use anyhow::{Context, Result, bail};
use envs::{Env as _, EnvOptions};
use rl_core::SacTrainConfig;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// The order of the agent's and the attacker's training ([RAT] App. G; docs/algorithm.md §7).
///
/// [RAT]: https://arxiv.org/abs/2412.10713
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RobustPreset {
    /// ATLA's alternation, as App. G describes it: `agent_phase` agent steps against the frozen
    /// attacker, then `attacker_phase` attacker steps against the frozen agent, and so on; the
    /// run starts and ends with an agent phase.
    #[default]
    Alternating,
    /// The official script's order (`train_RAT_mani_Robust.py`, docs/algorithm.md §7 and §9.6):
    /// the agent trained for all `steps` against the initial, untrained attacker, then the
    /// attacker trained for `steps` against that fixed agent.
    Official,
}

/// Which of the two learners a phase trains.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PhaseKind {
    /// The agent learns on perturbed observations from the frozen attacker.
    Agent,
    /// The attacker learns (its own Algorithm-1 loop) against the frozen agent.
    Attacker,
}

/// One phase of the schedule: it trains `kind` until that learner's own step counter reaches
/// `end` and an episode has ended there (or the learner's total is reached).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Phase {
    /// The learner.
    pub kind: PhaseKind,
    /// Its nominal end, in the learner's own steps (cumulative over its phases).
    pub end: u64,
}

/// The index of the attacker's seed in the run seed's `Init` stream.
const ATTACKER_SEED_INDEX: u64 = 0x4154_4c41;

/// The victim path the attack section sees: the agent being trained is the victim.
pub const AGENT_VICTIM: &str = "(the robust-train agent)";

/// Configuration of `battle robust-train`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobustConfig {
    /// Registered task name: the agent's task and the attacker's environment.
    pub task: String,
    /// The attack trained against the agent: `battle` (BATTLE-ATLA), `pa-ad` (PAAD-ATLA) or
    /// `sa-rl` (SARL-ATLA).
    pub adversary: Method,
    /// Seed of everything random in the run (the agent's and the attacker's).
    pub seed: u64,
    /// Environment steps of the agent (its SAC's `num_train_steps`).
    pub steps: u64,
    /// Start the agent from a trained SAC agent instead of from scratch (robust fine-tuning): a
    /// directory holding its full checkpoint (`agent.json` + `agent.safetensors`: actor, critics,
    /// temperature and optimiser state), such as a `train-victim` run's `victim/` or a shipped
    /// victim's `agent/`. Its SAC settings must be the run's. Empty: from scratch, as ATLA trains.
    pub init: Option<PathBuf>,
    /// `alternating` (the default) or `official` (sequential, see [`RobustPreset`]).
    pub preset: RobustPreset,
    /// Agent steps per agent phase (alternating only).
    pub agent_phase: u64,
    /// Attacker steps per attacker phase (alternating only).
    pub attacker_phase: u64,
    /// Deterministic episodes of each evaluation after an agent phase (clean and attacked).
    pub eval_episodes: usize,
    /// Which SAC section trains the agent: `auto` (Sawyer tasks → `sac`, others → `classic`),
    /// `sawyer` or `classic` (`battle train-victim`'s `preset`).
    pub sac_preset: SacPreset,
    /// The agent's SAC on Sawyer tasks: Table 5's, as `battle train-victim` trains its victims.
    pub sac: SacTrainConfig,
    /// The agent's SAC on classic tasks (`battle train-victim`'s `classic` section).
    pub classic: ClassicSac,
    /// The attacker: a `battle attack` config whose `task`, `seed` (derived from the run's,
    /// [`RobustConfig::attacker_seed`]), `method`, `steps` and `victim` robust-train sets (they
    /// may only repeat its values), and whose `checkpoint` and `telemetry` sections are
    /// robust-train's own.
    pub attack: AttackConfig,
    /// Resumable checkpoints (`battle robust-train --resume RUN_DIR`), every this many steps of
    /// the run (agent and attacker steps together).
    pub checkpoint: CheckpointConfig,
    /// Scalar rows (`scalars.jsonl`, TensorBoard events) every `telemetry.every` run steps.
    pub telemetry: TelemetryConfig,
}

impl Default for RobustConfig {
    fn default() -> Self {
        RobustConfig {
            task: "drawer-open".into(),
            adversary: Method::Battle,
            seed: 0,
            steps: 1_000_000,
            init: None,
            preset: RobustPreset::Alternating,
            agent_phase: 10_000,
            attacker_phase: 10_000,
            eval_episodes: 10,
            sac_preset: SacPreset::Auto,
            sac: SacTrainConfig::default(),
            classic: ClassicSac::default(),
            attack: AttackConfig::default(),
            checkpoint: CheckpointConfig::default(),
            telemetry: TelemetryConfig::default(),
        }
    }
}

impl RobustConfig {
    /// The phases in order (see [`RobustPreset`]).
    pub fn phases(&self) -> Vec<Phase> {
        let agent = |end| Phase {
            kind: PhaseKind::Agent,
            end,
        };
        let attacker = |end| Phase {
            kind: PhaseKind::Attacker,
            end,
        };
        match self.preset {
            RobustPreset::Official => vec![agent(self.steps), attacker(self.steps)],
            RobustPreset::Alternating => {
                let n = self.agent_phase.max(1);
                let count = self.steps.div_ceil(n);
                let mut phases = Vec::new();
                for k in 1..=count {
                    if k > 1 {
                        phases.push(attacker((k - 1) * self.attacker_phase));
                    }
                    phases.push(agent((k * n).min(self.steps)));
                }
                phases
            }
        }
    }

    /// The attacker's steps in all (its PEBBLE loop's `num_train_steps`).
    pub fn attacker_steps(&self) -> u64 {
        self.phases()
            .iter()
            .filter(|p| p.kind == PhaseKind::Attacker)
            .map(|p| p.end)
            .max()
            .unwrap_or(0)
    }

    /// The SAC section the agent uses (`sac_preset` resolved for `task`, as `train-victim`
    /// resolves its `preset`).
    fn sac_section(&self) -> &SacTrainConfig {
        let view = self.victim_view();
        if std::ptr::eq(view.sac_section(), &view.sac) {
            &self.sac
        } else {
            &self.classic.0
        }
    }

    /// The `train-victim` config with this run's SAC sections (for its preset logic).
    fn victim_view(&self) -> TrainVictimConfig {
        TrainVictimConfig {
            task: self.task.clone(),
            steps: self.steps,
            seed: self.seed,
            preset: self.sac_preset,
            sac: self.sac.clone(),
            classic: self.classic.clone(),
            ..TrainVictimConfig::default()
        }
    }

    /// The agent's SAC settings: the section with `num_train_steps` = `steps`, the task, and no
    /// evaluations or checkpoints of its own (robust-train evaluates after each agent phase and
    /// checkpoints the whole run).
    pub fn agent_sac(&self) -> SacTrainConfig {
        let mut sac = self.sac_section().clone();
        sac.num_train_steps = self.steps;
        sac.task.clone_from(&self.task);
        sac.eval_frequency = 0;
        sac.checkpoint_every = 0;
        sac.checkpoint_dir = None;
        sac.resume_from = None;
        sac
    }

    /// The trained agent `init` names, loaded for observations of `od` and actions of `ad`
    /// (`None` from scratch). Its SAC settings must be the run's agent's (`agent_sac().sac`), its
    /// task the run's.
    pub fn init_agent(&self, od: usize, ad: usize) -> Result<Option<rl_core::SacAgent>> {
        let Some(path) = &self.init else {
            return Ok(None);
        };
        let context = || format!("loading `init` = `{}`", path.display());
        let dir = crate::victim::checkpoint_dir(path).with_context(context)?;
        if !dir.join(rl_core::AGENT_JSON).is_file() {
            bail!(
                "`init` = `{}` holds no full SAC agent (`{}` + `{}`): a shipped victim's \
                 `actor.safetensors` alone has no critics to go on training with; give a \
                 `train-victim` run dir's `victim/` or a shipped victim's `agent/`",
                path.display(),
                rl_core::AGENT_JSON,
                rl_core::AGENT_TENSORS
            );
        }
        let meta = rl_core::read_agent_metadata(&dir).with_context(context)?;
        if meta.task != self.task {
            bail!(
                "`init` = `{}` was trained on `{}`, the run's task is `{}`",
                path.display(),
                meta.task,
                self.task
            );
        }
        let want = self.agent_sac().sac;
        if meta.config != want {
            let (a, b) = (
                toml::to_string(&meta.config).unwrap_or_default(),
                toml::to_string(&want).unwrap_or_default(),
            );
            let differ: Vec<String> = a
                .lines()
                .zip(b.lines())
                .filter(|(x, y)| x != y)
                .map(|(x, y)| format!("{x} (the run's: {y})"))
                .collect();
            bail!(
                "`init` = `{}` was trained with other SAC settings than the run's `{}` section: {}",
                path.display(),
                if std::ptr::eq(self.sac_section(), &self.sac) {
                    "sac.sac"
                } else {
                    "classic.sac"
                },
                differ.join(", ")
            );
        }
        Ok(Some(
            rl_core::load_agent(&dir, od, ad).with_context(context)?,
        ))
    }

    /// The attacker's seed, derived from `seed` (the agent's): the two learners' SAC networks and
    /// generators stay unrelated (the same seed would give π_θ the agent's initial weights).
    pub fn attacker_seed(&self) -> u64 {
        rl_core::derive_seed(self.seed, rl_core::Stream::Init, ATTACKER_SEED_INDEX)
    }

    /// The attack config the attacker phases run: the `attack` section with the task, seed,
    /// method, steps and budget robust-train sets.
    pub fn attack_config(&self) -> AttackConfig {
        let mut a = self.attack.clone();
        a.task.clone_from(&self.task);
        a.seed = self.attacker_seed();
        a.method = self.adversary;
        a.steps = self.attacker_steps();
        a.victim = PathBuf::from(AGENT_VICTIM);
        a.fill_section_budgets();
        a
    }

    /// Writes the values robust-train sets into the `attack` section, so that `config.toml`
    /// shows what the attacker runs (and [`RobustConfig::validate`] accepts it again). The seed
    /// stays at its default, 0 (derived): a derived seed may exceed TOML's integers (i64), and
    /// `config.toml` must be readable by `--config`.
    pub fn fill_attack_section(&mut self) {
        let a = self.attack_config();
        self.attack.task = a.task;
        self.attack.method = a.method;
        self.attack.steps = a.steps;
        self.attack.fill_section_budgets();
    }

    /// Checks everything before the run dir is touched: the schedule, the adversary, the keys
    /// that could not take effect, the agent's SAC and the attack section.
    pub fn validate(&self) -> Result<()> {
        let env = envs::make(&self.task, &EnvOptions::default())
            .with_context(|| format!("making task `{}`", self.task))?;
        if self.steps == 0 {
            bail!("`steps` must be at least 1");
        }
        if self.adversary == Method::Random {
            bail!(
                "`adversary` = random: robust-train trains against a learned attacker \
                 (`battle`, `pa-ad` or `sa-rl`)"
            );
        }
        crate::resources::ensure_eval_episodes("eval_episodes", self.eval_episodes)?;
        if self.eval_episodes == 0 {
            bail!("`eval_episodes` must be at least 1");
        }
        match self.preset {
            RobustPreset::Alternating => {
                if self.agent_phase == 0 || self.attacker_phase == 0 {
                    bail!("`agent_phase` and `attacker_phase` must be at least 1");
                }
                if self.steps <= self.agent_phase {
                    bail!(
                        "`steps` = {} is at most one agent phase (`agent_phase` = {}): no attacker \
                         phase would run; give more steps or a shorter `agent_phase`",
                        self.steps,
                        self.agent_phase
                    );
                }
            }
            RobustPreset::Official => {
                let d = RobustConfig::default();
                if self.agent_phase != d.agent_phase || self.attacker_phase != d.attacker_phase {
                    bail!(
                        "`agent_phase` and `attacker_phase` cannot take effect: preset `official` \
                         trains the agent for all `steps`, then the attacker for `steps`"
                    );
                }
            }
        }
        self.check_sac_sections()?;
        self.check_attack_section()?;
        let (od, ad) = (env.observation_dim(), env.action_dim());
        self.init_agent(od, ad)?;
        let sac = self.agent_sac();
        sac.validate()
            .context("checking the agent's SAC settings")?;
        let attack = self.attack_config();
        attack.validate().context("checking the `attack` section")?;
        attack
            .check_resources(od, ad)
            .context("checking the `attack` section")?;
        crate::resources::ensure_fits(&[
            (
                "the agent's replay buffer and batches",
                sac.memory_bytes(od, ad),
            ),
            (
                "the attacker's PEBBLE replay buffer, labels and batches",
                attack.pebble().memory_bytes(od, ad),
            ),
        ])?;
        Ok(())
    }

    /// The SAC section the run does not use must keep its defaults, and the keys robust-train
    /// sets in the one it uses must keep the section's.
    fn check_sac_sections(&self) -> Result<()> {
        let uses_sawyer = std::ptr::eq(self.sac_section(), &self.sac);
        let (name, default) = if uses_sawyer {
            if self.classic != ClassicSac::default() {
                bail!(
                    "task `{}` trains the agent with the `sac` section (`sac_preset` = {}): the \
                     `classic.*` keys set would have no effect",
                    self.task,
                    preset_name(self.sac_preset)
                );
            }
            ("sac", SacTrainConfig::default())
        } else {
            if self.sac != SacTrainConfig::default() {
                bail!(
                    "task `{}` trains the agent with the `classic` section (`sac_preset` = {}): \
                     set `classic.*` instead of `sac.*`, or `sac_preset = \"sawyer\"`",
                    self.task,
                    preset_name(self.sac_preset)
                );
            }
            ("classic", ClassicSac::default().0)
        };
        let s = self.sac_section();
        let fixed = [
            (
                "num_train_steps",
                s.num_train_steps != default.num_train_steps,
                "set `steps`",
            ),
            (
                "task",
                s.task != default.task,
                "the top-level `task` sets it",
            ),
            (
                "eval_frequency",
                s.eval_frequency != default.eval_frequency,
                "robust-train evaluates after each agent phase (`eval_episodes`)",
            ),
            (
                "num_eval_episodes",
                s.num_eval_episodes != default.num_eval_episodes,
                "set `eval_episodes`",
            ),
            (
                "checkpoint_every",
                s.checkpoint_every != default.checkpoint_every,
                "set `checkpoint.every`",
            ),
            (
                "checkpoint_dir",
                s.checkpoint_dir != default.checkpoint_dir,
                "checkpoints go into the run dir",
            ),
            (
                "resume_from",
                s.resume_from != default.resume_from,
                "use `--resume RUN_DIR`",
            ),
        ];
        for (key, changed, instead) in fixed {
            if changed {
                bail!("`{name}.{key}` cannot take effect in robust-train: {instead}");
            }
        }
        Ok(())
    }

    /// The `attack` keys robust-train sets may only repeat its values; its own `checkpoint` and
    /// `telemetry` sections apply; the opposite scenario (an attacker on the opposite task's
    /// environment) is not supported.
    fn check_attack_section(&self) -> Result<()> {
        let a = &self.attack;
        let d = AttackConfig::default();
        let want = self.attack_config();
        let repeated = [
            ("task", a.task != d.task && a.task != want.task, "`task`"),
            ("seed", a.seed != d.seed && a.seed != want.seed, "`seed`"),
            (
                "method",
                a.method != d.method && a.method != want.method,
                "`adversary` (`--adversary`)",
            ),
            (
                "steps",
                a.steps != d.steps && a.steps != want.steps,
                "the schedule (`steps`, `agent_phase`, `attacker_phase`, `preset`)",
            ),
        ];
        for (key, bad, by) in repeated {
            if bad {
                bail!("`attack.{key}` cannot take effect: robust-train sets it from {by}");
            }
        }
        if !a.victim.as_os_str().is_empty() {
            bail!(
                "`attack.victim` cannot take effect: the attacker's victim is the agent robust-train trains"
            );
        }
        if a.allow_victim_mismatch {
            bail!(
                "`attack.allow_victim_mismatch` cannot take effect: the victim is trained on the run's task"
            );
        }
        if a.checkpoint != d.checkpoint {
            bail!(
                "`attack.checkpoint` cannot take effect: set robust-train's own `checkpoint.every`"
            );
        }
        if a.telemetry != d.telemetry {
            bail!("`attack.telemetry` cannot take effect: set robust-train's own `telemetry`");
        }
        if a.scenario == Scenario::Opposite {
            bail!(
                "`attack.scenario` = opposite is not supported by robust-train (its attacker would \
                 run on the opposite task's environment); use `manipulation` or `custom`"
            );
        }
        Ok(())
    }
}

fn preset_name(p: SacPreset) -> &'static str {
    match p {
        SacPreset::Auto => "auto",
        SacPreset::Sawyer => "sawyer",
        SacPreset::Classic => "classic",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    type GaussianActorF32 = rl_core::GaussianActor<f32>;

    fn config(sets: &[&str]) -> RobustConfig {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        crate::resolve(None, &sets, None).unwrap()
    }

    #[test]
    fn the_alternating_schedule_starts_and_ends_with_an_agent_phase() {
        let c = config(&["steps=25000"]);
        let kinds: Vec<_> = c.phases().iter().map(|p| (p.kind, p.end)).collect();
        use PhaseKind::*;
        assert_eq!(
            kinds,
            [
                (Agent, 10_000),
                (Attacker, 10_000),
                (Agent, 20_000),
                (Attacker, 20_000),
                (Agent, 25_000)
            ]
        );
        assert_eq!(c.attacker_steps(), 20_000);
        let o = config(&["steps=5000", "preset=\"official\""]);
        assert_eq!(
            o.phases()
                .iter()
                .map(|p| (p.kind, p.end))
                .collect::<Vec<_>>(),
            [(Agent, 5000), (Attacker, 5000)]
        );
        assert_eq!(o.attacker_steps(), 5000);
    }

    /// The shipped faucet-open victim's full agent (`agent/`, what `init` fine-tunes) is the
    /// shipped victim: the same actor, bit for bit; the victim's own dir (an actor alone), an
    /// agent of another task and other SAC settings are refused with the reason.
    #[test]
    fn init_loads_the_shipped_victims_full_agent() {
        let shipped = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../assets/victims");
        let agent_dir = shipped.join("faucet-open/agent");
        let init = |task: &str, dir: &std::path::Path, extra: &[&str]| {
            let mut sets = vec![
                format!("task=\"{task}\""),
                "steps=20000".into(),
                format!("init=\"{}\"", dir.display()),
            ];
            sets.extend(extra.iter().map(|s| s.to_string()));
            let c = crate::resolve::<RobustConfig>(None, &sets, None).unwrap();
            c.init_agent(39, 4)
        };
        let agent = init("faucet-open", &agent_dir, &[]).unwrap().unwrap();
        let (victim, task) =
            crate::victim::load_sac_victim(&shipped.join("faucet-open"), 39, 4).unwrap();
        assert_eq!(task, "faucet-open");
        let bits = |a: &GaussianActorF32| -> Vec<Vec<u32>> {
            a.params()
                .iter()
                .map(|p| p.value.data().iter().map(|x| x.to_bits()).collect())
                .collect()
        };
        assert_eq!(bits(agent.actor()), bits(&victim));
        assert!(agent.updates() > 0);
        let err = |r: Result<Option<rl_core::SacAgent>>| format!("{:#}", r.err().unwrap());
        let e = err(init("faucet-open", &shipped.join("faucet-open"), &[]));
        assert!(e.contains("holds no full SAC agent"), "{e}");
        let e = err(init("faucet-close", &agent_dir, &[]));
        assert!(e.contains("was trained on `faucet-open`"), "{e}");
        let e = err(init("faucet-open", &agent_dir, &["sac.sac.batch_size=256"]));
        assert!(
            e.contains("batch_size = 1024 (the run's: batch_size = 256)"),
            "{e}"
        );
    }

    #[test]
    fn a_key_that_cannot_take_effect_is_an_error() {
        let msg = |sets: &[&str]| config(sets).validate().unwrap_err().to_string();
        let base = ["steps=20000"];
        let with = |extra: &str| {
            let mut v = base.to_vec();
            v.push(extra);
            msg(&v)
        };
        assert!(with("attack.seed=3").contains("`attack.seed`"));
        assert!(with("attack.method=\"sa-rl\"").contains("`attack.method`"));
        assert!(with("attack.victim=\"x\"").contains("`attack.victim`"));
        assert!(with("attack.checkpoint.every=5").contains("`attack.checkpoint`"));
        assert!(with("sac.eval_frequency=7").contains("`sac.eval_frequency`"));
        assert!(with("classic.num_seed_steps=7").contains("`classic.*`"));
        assert!(with("adversary=\"random\"").contains("learned attacker"));
        assert!(with("attack.scenario=\"opposite\"").contains("opposite"));
        assert!(msg(&["steps=10000"]).contains("no attacker phase"));
        assert!(msg(&["preset=\"official\"", "agent_phase=5"]).contains("`agent_phase`"));
        // What `start` writes is accepted again.
        let mut c = config(&base);
        c.fill_attack_section();
        c.validate().unwrap();
    }

    /// `config.toml` is read back by `--config` to the same config, for seeds whose attacker seed
    /// exceeds TOML's integers (i64) and seeds whose does not.
    #[test]
    fn the_written_config_is_read_back_by_config() {
        let dir = std::env::temp_dir().join(format!("robust-config-{}", std::process::id()));
        let mut large = 0;
        for seed in 0..6u64 {
            let mut c = config(&["steps=20000", &format!("seed={seed}")]);
            large += u64::from(c.attacker_seed() > i64::MAX as u64);
            c.fill_attack_section();
            let run = crate::RunDir::create(dir.join(seed.to_string()), false).unwrap();
            let path = run.write_config(&c).unwrap();
            let back: RobustConfig = crate::config::resolve(Some(&path), &[], None).unwrap();
            back.validate().unwrap();
            assert_eq!(
                serde_json::to_value(&back).unwrap(),
                serde_json::to_value(&c).unwrap()
            );
            assert_eq!(back.attack_config().seed, c.attacker_seed());
        }
        // Both kinds of seed were met.
        assert!(
            (1..6).contains(&large),
            "{large} of 6 attacker seeds exceed i64"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
