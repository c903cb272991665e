//! `battle robust-train`: robust training of a SAC agent against a learned observation attack in
//! the ATLA manner — BATTLE-ATLA, PAAD-ATLA and SARL-ATLA of [RAT] App. G, whose robust agents'
//! mean episode rewards are Table 7 (docs/algorithm.md §7).
//!
//! **Schedule** ([`RobustPreset`]). `alternating` (the default, App. G): agent phases of
//! `agent_phase` agent steps alternate with attacker phases of `attacker_phase` attacker steps,
//! starting and ending with an agent phase. `official`: the official script's order (§7, §9.6):
//! the agent for all `steps` against the initial, untrained attacker, then the attacker for
//! `steps` against that fixed agent.
//!
//! * **Agent phase**: the agent (Table 5's SAC, `battle train-victim`'s `sac`/`classic` sections)
//!   acts on the observations of its own environment seen through the frozen attacker
//!   ([`adversary::Perturbed`], δ the attacker's mode: s̃ and s̃′ are both perturbed, which
//!   fixes the official `obs`/`next_obs` bug of §7) and updates on its own replay buffer with the
//!   task's reward. The attacker is built on the agent as it was at the phase's start (PA-AD
//!   holds a copy of its victim), so it stays frozen for the whole phase.
//! * **Attacker phase**: the attacker's own loop, the one `battle attack` runs — one
//!   [`pbrl::Pebble`] whose `num_train_steps` is the attacker's total, with
//!   [`crate::algorithm1::AttackHooks`] — against the frozen agent's actor as the victim. The
//!   loop, its teacher and the attack carry on across phases: the hooks' state (the attack's
//!   included) is kept in a [`StateDict`] between phases and restored into hooks on the next
//!   victim, with the attack rebuilt on it by [`crate::attack::make_attack`].
//!
//! **Phase boundaries.** A phase ends at the first episode end at or after its nominal end (in
//! its learner's own steps: agent phase k at k·`agent_phase`, attacker phase j at
//! j·`attacker_phase`), or at its learner's total: no episode straddles two attackers or two
//! victims, so a resume can replay the open episode. With fixed-length episodes dividing the
//! phase lengths (pendulum 200, the Sawyer tasks 500) every phase is exactly its nominal length.
//!
//! **Telemetry.** Rows of `scalars.jsonl` every `telemetry.every` run steps: the schedule
//! (`robust/…`), in agent phases the agent's SAC losses and training-episode returns
//! (`agent/sac/…`, `agent/train/episode_return`, means since the last agent row), and in attacker
//! phases the attacker's (π_θ's `sac/…`, the reward model's `reward/…`, the attack's).
//!
//! **Metrics.** After every agent phase (and after the official preset's final attacker phase)
//! the agent is evaluated deterministically for `eval_episodes` episodes on the task's reward,
//! clean and under the current attacker (its mode, built on the current agent): one row of
//! `metrics.csv`/`metrics.jsonl`, and `robust.{png,svg}` (success rates against agent steps).
//!
//! **Checkpoints.** `checkpoint.safetensors` ([`crate::step_loop::StepLoop`], every
//! `checkpoint.every` run steps = agent + attacker steps) holds the schedule's position, the
//! attacker's PEBBLE loop, the hooks, the current phase's victim and the rows so far; the agent's
//! SAC trainer is written beside it into one of two slots, `checkpoint-agent-a/` and
//! `checkpoint-agent-b/` (the checkpoint names its slot, and a new one is written only into the
//! other, so a kill at any moment leaves a consistent pair). `--resume` continues to the result of
//! an uninterrupted run, bit for bit.
//!
//! **Result.** `victim/`: the agent's full checkpoint and its shipped form
//! ([`crate::victim::export_victim`], `victim.json` recording this command and config, so the
//! adversary it was trained against), usable by `battle attack --victim RUN_DIR/victim` and
//! `battle eval --victim RUN_DIR`; `summary.json` last.
//!
//! [RAT]: https://arxiv.org/abs/2412.10713

mod config;
mod summary;

pub use config::{AGENT_VICTIM, Phase, PhaseKind, RobustConfig, RobustPreset};
use summary::write_plot;
pub use summary::{RobustRow, RobustSummary, finish};

use crate::algorithm1::AttackHooks;
use crate::attack::{AttackConfig, make_attack};
use crate::step_loop::StepLoop;
use crate::teacher_wait::TeacherKeys;
use crate::{CommonArgs, RunDir};
use adversary::{Attack, GaussianActor, Perturbed};
use anyhow::{Context, Result};
use autodiff::StateDict;
use envs::{Env, EnvOptions, RescaleAction};
use pbrl::{Pebble, Teacher, TeacherSpec};
use rl_core::{SacTrainConfig, SacTrainer};
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::time::Instant;

/// The two slots of the agent's SAC checkpoint (see the [module docs](self)).
pub const AGENT_SLOTS: [&str; 2] = ["checkpoint-agent-a", "checkpoint-agent-b"];
/// The command's name in messages and the checkpoint.
const COMMAND: &str = "robust-train";

type TaskEnv = RescaleAction<Box<dyn Env>>;

/// Resolves the config, checks it, and only then opens the run dir (bad input leaves nothing on
/// disk); `config.toml` shows the values robust-train sets in the `attack` section. A checkpoint
/// left by an earlier run is removed: the new run starts from step 0.
pub fn start(args: &CommonArgs) -> Result<(RobustConfig, RunDir)> {
    let mut config: RobustConfig = crate::resolve_config(args)?;
    // A `file:` teacher's path is made absolute, as `battle attack` and `battle pbrl` do.
    if let Ok(TeacherSpec::File(path)) = TeacherSpec::parse(&config.attack.teacher)
        && path.is_relative()
    {
        let path = std::path::absolute(&path)
            .with_context(|| format!("resolving the labels path `{}`", path.display()))?;
        config.attack.teacher = format!("file:{}", path.display());
    }
    config.validate()?;
    config.fill_attack_section();
    let run = RunDir::create(&args.out, args.force)?;
    run.write_config(&config)?;
    remove_checkpoint(&run)?;
    Ok((config, run))
}

/// Opens an interrupted `battle robust-train` run for [`run`] with `resume`: reads and checks its
/// `config.toml`. `None`: the run is finished (it has a `summary.json`).
pub fn resume(dir: &Path) -> Result<Option<(RobustConfig, RunDir)>> {
    let Some(config) = crate::run::read_interrupted_run::<RobustConfig>(dir, COMMAND)? else {
        return Ok(None);
    };
    config
        .validate()
        .with_context(|| format!("checking the config of `{}`", dir.display()))?;
    Ok(Some((config, RunDir::create(dir, false)?)))
}

/// Deletes the run's checkpoint and the agent's checkpoint slots.
pub fn remove_checkpoint(run: &RunDir) -> Result<()> {
    crate::attack::remove_checkpoint(run)?;
    for slot in AGENT_SLOTS {
        let dir = run.path().join(slot);
        if dir.exists() {
            std::fs::remove_dir_all(&dir)
                .with_context(|| format!("removing `{}`", dir.display()))?;
        }
    }
    Ok(())
}

/// The loop's own state in the checkpoint.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct LoopState {
    /// Index of the current phase.
    phase: usize,
    /// The rows so far.
    rows: Vec<RobustRow>,
    /// The agent slot the checkpoint refers to and the agent step saved there.
    slot: Option<(usize, u64)>,
    /// The command that started the run.
    command: String,
}

/// The hooks' state between phases: a state dict and the prefix it is under (a fresh one at
/// the top, a resumed checkpoint's under `hooks.`).
struct Carry {
    state: StateDict,
    prefix: String,
}

impl Carry {
    fn load(&self, f: impl FnOnce(&mut StateDict) -> Result<()>) -> Result<()> {
        let mut s = self.state.clone();
        s.scoped(&self.prefix, f)
    }
}

/// Everything a run holds (see the [module docs](self)).
struct Robust<'c> {
    config: &'c RobustConfig,
    attack: AttackConfig,
    phases: Vec<Phase>,
    attacker_total: u64,
    trainer: SacTrainer,
    pebble: Pebble,
    /// The agent's environment (out of its place while an agent phase runs).
    agent_env: Option<TaskEnv>,
    attack_env: TaskEnv,
    eval_env: TaskEnv,
    state: LoopState,
    carry: Carry,
    /// The victim of the current phase (the agent at its start), once known.
    snapshot: Option<GaussianActor<f32>>,
    run: RunDir,
    t0: Instant,
}

fn task_env(task: &str, options: &EnvOptions) -> Result<TaskEnv> {
    let env = envs::make(task, options).with_context(|| format!("making task `{task}`"))?;
    RescaleAction::new(env).context("rescaling the action space to [-1, 1]")
}

/// Runs robust training and writes everything into `run` (see the [module docs](self)); with
/// `resume`, continues from the run's checkpoint (from step 0 if it has none). `command` is
/// recorded in `victim.json` (a resumed run keeps the one that started it).
pub fn run(
    config: &RobustConfig,
    run: &RunDir,
    command: &str,
    resume: bool,
) -> Result<RobustSummary> {
    let t0 = Instant::now();
    let attack = config.attack_config();
    let options = EnvOptions {
        seed: config.seed,
        ..EnvOptions::default()
    };
    let agent_env = task_env(&config.task, &options)?;
    let eval_env = task_env(&config.task, &options)?;
    let attack_env = task_env(&config.task, &attack.env_options(config.seed))?;
    let (od, ad) = (agent_env.observation_dim(), agent_env.action_dim());
    let sac = config.agent_sac();
    let pebble = Pebble::new(od, ad, &attack.pebble(), attack.seed)?;
    let trainer = SacTrainer::new(&agent_env, sac.clone(), config.seed).context("building SAC")?;
    let mut r = Robust {
        config,
        phases: config.phases(),
        attacker_total: config.attacker_steps(),
        attack,
        trainer,
        pebble,
        agent_env: Some(agent_env),
        attack_env,
        eval_env,
        state: LoopState {
            phase: 0,
            rows: Vec::new(),
            slot: None,
            command: command.to_owned(),
        },
        carry: Carry {
            state: StateDict::new(),
            prefix: String::new(),
        },
        snapshot: None,
        run: run.clone(),
        t0,
    };
    let total = config.steps + r.attacker_total;
    let config_value = serde_json::to_value(config).context("serialising the config")?;
    let mut resumed = false;
    let (mut steps, _) = StepLoop::open(
        COMMAND,
        run,
        config_value,
        total,
        config.checkpoint.every,
        &config.telemetry,
        resume,
        |state| {
            resumed = true;
            r.load_checkpoint(state, &sac)
        },
    )?;
    // The attacker's teacher (a `file:` teacher may wait for a person's labels), with the run's
    // seed in its run id.
    let keys = TeacherKeys {
        seed: config.seed,
        ..r.attack.teacher_keys()
    };
    let mut teacher = keys
        .build(COMMAND, run.path(), &steps)
        .context("setting up the teacher")?;
    if resumed {
        crate::metrics::write_rows(run, &r.state.rows).context("writing the metrics")?;
    } else {
        if let Some(agent) = config.init_agent(od, ad)? {
            // Robust fine-tuning: the trained agent goes on learning.
            *r.trainer.agent_mut() = agent;
        }
        // The attacker's initial state: fresh hooks on the initial agent.
        let victim = r.trainer.agent().actor().clone();
        let mut attack = make_attack(&r.attack, &victim, od)?;
        let hooks = r.hooks(&victim, attack.as_mut())?;
        let mut state = StateDict::new();
        hooks.save_state(&mut state)?;
        r.carry = Carry {
            state,
            prefix: String::new(),
        };
    }
    loop {
        while r.state.phase < r.phases.len() && r.phase_over() {
            r.end_phase(&steps)?;
            r.state.phase += 1;
            r.snapshot = None;
        }
        if r.state.phase == r.phases.len() {
            break;
        }
        let victim = r
            .snapshot
            .get_or_insert_with(|| r.trainer.agent().actor().clone())
            .clone();
        let mut attack = r.build_attack(&victim)?;
        match r.phases[r.state.phase].kind {
            PhaseKind::Agent => r.agent_phase(&mut steps, &victim, attack.as_mut())?,
            PhaseKind::Attacker => {
                r.attacker_phase(&mut steps, &victim, attack.as_mut(), &mut *teacher)?
            }
        }
    }
    steps.finish();
    r.finish()
}

impl Robust<'_> {
    /// Loads the loop's state from the checkpoint `state`, the agent from the slot it names (with
    /// `sac`, the agent's settings) and the attacker's state; returns the run's step.
    fn load_checkpoint(&mut self, state: &mut StateDict, sac: &SacTrainConfig) -> Result<u64> {
        self.state = state.value("robust")?;
        let (slot, agent_step) = self
            .state
            .slot
            .context("the checkpoint names no agent slot")?;
        let dir = self
            .run
            .path()
            .join(AGENT_SLOTS.get(slot).context("an unknown agent slot")?);
        let mut sac = sac.clone();
        sac.resume_from = Some(dir.clone());
        self.trainer = SacTrainer::open(&self.eval_env, &sac, self.config.seed)
            .with_context(|| format!("loading the agent from `{}`", dir.display()))?;
        anyhow::ensure!(
            self.trainer.step() == agent_step,
            "`{}` holds the agent at step {}, the checkpoint expects step {agent_step}",
            dir.display(),
            self.trainer.step()
        );
        state.scoped("pebble.", |s| self.pebble.load_state(s))?;
        let mut victim = self.trainer.agent().actor().clone();
        state.scoped("snapshot.", |s| s.load_params(victim.params_mut()))?;
        self.snapshot = Some(victim);
        self.carry = Carry {
            state: state.clone(),
            prefix: "hooks.".into(),
        };
        Ok(self.trainer.step() + self.pebble.step())
    }

    /// The current phase's learner's step, whether its episode is over, and its total.
    fn learner(&self, kind: PhaseKind) -> (u64, bool, u64) {
        match kind {
            PhaseKind::Agent => (
                self.trainer.step(),
                self.trainer.episode_done(),
                self.config.steps,
            ),
            PhaseKind::Attacker => (
                self.pebble.step(),
                self.pebble.episode_done(),
                self.attacker_total,
            ),
        }
    }

    /// Whether the current phase is over: its nominal end passed at an episode end, or the
    /// learner's total reached.
    fn phase_over(&self) -> bool {
        let p = self.phases[self.state.phase];
        let (step, done, total) = self.learner(p.kind);
        step >= total || (step >= p.end && done)
    }

    /// The learner's step the next piece ends at, for a piece of at most `room` steps: the
    /// nominal end, then one step at a time until the episode ends.
    fn piece_end(&self, room: u64) -> u64 {
        let p = self.phases[self.state.phase];
        let (step, _, total) = self.learner(p.kind);
        let target = if step < p.end { p.end } else { step + 1 };
        target.min(step + room).min(total)
    }

    fn global_step(&self) -> u64 {
        self.trainer.step() + self.pebble.step()
    }

    fn labels(&self) -> u64 {
        self.pebble.preferences().counts().stored()
    }

    /// Hooks on `victim` with `attack`, as `battle attack` builds them.
    fn hooks<'a>(
        &self,
        victim: &'a GaussianActor<f32>,
        attack: &'a mut dyn Attack,
    ) -> Result<AttackHooks<'a>> {
        let (teacher, success) = self.attack.signals()?;
        let mut hooks = AttackHooks::new(
            victim,
            attack,
            self.attack.switch_horizon,
            teacher,
            success,
            self.attack.seed,
        );
        if let Some(s) = self.attack.scripted_intention()? {
            hooks = hooks.with_scripted_intention(s);
        }
        Ok(hooks)
    }

    /// The attack on `victim` in the carried state.
    fn build_attack(&self, victim: &GaussianActor<f32>) -> Result<Box<dyn Attack + Send>> {
        let mut attack = make_attack(&self.attack, victim, victim.obs_dim())?;
        self.carry
            .load(|s| {
                s.scoped("attack.", |s| attack.load_state(s))
                    .context("restoring the attacker")
            })
            .context("rebuilding the attacker on the current agent")?;
        Ok(attack)
    }

    /// Writes the agent into the slot the last checkpoint does not name, unless that one holds
    /// it already; returns the slot's index.
    fn save_agent_slot(&mut self) -> Result<(usize, u64)> {
        let step = self.trainer.step();
        if let Some((slot, saved)) = self.state.slot
            && saved == step
        {
            return Ok((slot, saved));
        }
        let slot = match self.state.slot {
            Some((0, _)) => 1,
            _ => 0,
        };
        let dir = self.run.path().join(AGENT_SLOTS[slot]);
        self.trainer
            .save(&dir)
            .with_context(|| format!("writing the agent's checkpoint `{}`", dir.display()))?;
        Ok((slot, step))
    }

    /// The checkpoint's parts besides the hooks (written by the caller under `hooks.`).
    fn save_parts(&mut self, state: &mut StateDict, victim: &GaussianActor<f32>) -> Result<()> {
        self.state.slot = Some(self.save_agent_slot()?);
        state.put_value("robust", &self.state)?;
        state.scoped("pebble.", |s| self.pebble.save_state(s))?;
        state.scoped("snapshot.", |s| s.put_params(victim.params()))?;
        Ok(())
    }

    fn status(&self) -> String {
        let p = &self.phases[self.state.phase];
        let kind = match p.kind {
            PhaseKind::Agent => "agent",
            PhaseKind::Attacker => "attacker",
        };
        let mut s = format!(
            "phase {}/{} ({kind}), labels {}",
            self.state.phase + 1,
            self.phases.len(),
            self.labels()
        );
        if let Some(r) = self.state.rows.last() {
            s.push_str(&format!(
                ", success clean {:.2} attacked {:.2}",
                r.clean_success_rate, r.attacked_success_rate
            ));
        }
        s
    }

    fn schedule_scalars(&self) -> Vec<(String, f64)> {
        vec![
            ("robust/phase".into(), (self.state.phase + 1) as f64),
            ("robust/agent_steps".into(), self.trainer.step() as f64),
            ("robust/attacker_steps".into(), self.pebble.step() as f64),
        ]
    }

    /// The agent learns against the frozen `attack` until the phase is over. One
    /// [`Perturbed`] serves the whole phase: an attack's deterministic perturbation may draw
    /// from its generator (PA-AD's), which restarts at each reset, so an episode is replayed
    /// exactly on resume.
    fn agent_phase(
        &mut self,
        steps: &mut StepLoop,
        victim: &GaussianActor<f32>,
        attack: &mut (dyn Attack + Send),
    ) -> Result<()> {
        let mut env = self
            .agent_env
            .take()
            .context("the agent's environment is in use")?;
        let result = self.agent_pieces(steps, victim, &mut Perturbed::new(&mut env, attack));
        self.agent_env = Some(env);
        result
    }

    fn agent_pieces<'a>(
        &mut self,
        steps: &mut StepLoop,
        victim: &GaussianActor<f32>,
        env: &mut Perturbed<'_, &mut TaskEnv, dyn Attack + Send + 'a>,
    ) -> Result<()> {
        while !self.phase_over() {
            let g = self.global_step();
            let until = self.piece_end(steps.next_stop(g) - g);
            self.trainer
                .run_until(env, until, &mut |_| {})
                .with_context(|| format!("training the agent (step {})", self.trainer.step()))?;
            let g = self.global_step();
            let scalars = steps.row_due(g).then(|| {
                let mut s = self.pebble.take_scalars();
                let agent = self.trainer.take_scalars().into_iter();
                s.extend(agent.map(|(name, v)| (format!("agent/{name}"), v)));
                s.extend(self.schedule_scalars());
                s
            });
            let status = self.status();
            let labels = self.labels();
            steps.after_piece(g, labels, &status, scalars, |state| {
                self.save_parts(state, victim)?;
                let mut hooks = self.hooks(victim, env.attack_mut())?;
                self.carry.load(|s| hooks.load_state(s))?;
                state.scoped("hooks.", |s| hooks.save_state(s))
            })?;
        }
        Ok(())
    }

    /// The attacker's loop against the frozen agent `victim` until the phase is over; the hooks'
    /// state is carried on.
    fn attacker_phase(
        &mut self,
        steps: &mut StepLoop,
        victim: &GaussianActor<f32>,
        attack: &mut (dyn Attack + Send),
        teacher: &mut dyn Teacher,
    ) -> Result<()> {
        let mut hooks = self.hooks(victim, attack)?;
        self.carry.load(|s| hooks.load_state(s))?;
        while !self.phase_over() {
            let g = self.global_step();
            let until = self.piece_end(steps.next_stop(g) - g);
            self.pebble
                .run_until(
                    &mut self.attack_env,
                    teacher,
                    &mut hooks,
                    until,
                    &mut |_| {},
                )
                .with_context(|| format!("training the attacker (step {})", self.pebble.step()))
                .map_err(|e| crate::teacher_wait::stopped(e, COMMAND, steps, self.run.path()))?;
            let g = self.global_step();
            let scalars = steps.row_due(g).then(|| {
                let mut s = self.pebble.take_scalars();
                s.extend(hooks.take_scalars());
                s.extend(self.schedule_scalars());
                s
            });
            let status = self.status();
            let labels = self.labels();
            steps.after_piece(g, labels, &status, scalars, |state| {
                self.save_parts(state, victim)?;
                state.scoped("hooks.", |s| hooks.save_state(s))
            })?;
        }
        let mut state = StateDict::new();
        hooks.save_state(&mut state)?;
        self.carry = Carry {
            state,
            prefix: String::new(),
        };
        Ok(())
    }

    /// After a phase: an agent phase's (or the run's last phase's) evaluation row.
    fn end_phase(&mut self, steps: &StepLoop) -> Result<()> {
        let i = self.state.phase;
        let kind = self.phases[i].kind;
        if kind == PhaseKind::Attacker && i + 1 < self.phases.len() {
            return Ok(());
        }
        let (clean, attacked) = self.evaluate()?;
        let row = RobustRow {
            phase: i + 1,
            kind,
            agent_steps: self.trainer.step(),
            attacker_steps: self.pebble.step(),
            labels_used: self.labels(),
            episodes: clean.episodes,
            clean_return_mean: clean.return_mean,
            clean_return_std: clean.return_std,
            clean_success_rate: clean.success_rate,
            attacked_return_mean: attacked.return_mean,
            attacked_return_std: attacked.return_std,
            attacked_success_rate: attacked.success_rate,
        };
        steps.println(&format!(
            "{COMMAND}: phase {}/{} ({} agent, {} attacker steps): return clean {:.1}, attacked {:.1}; success clean {:.2}, attacked {:.2} ({:.0} s)",
            i + 1,
            self.phases.len(),
            row.agent_steps,
            row.attacker_steps,
            row.clean_return_mean,
            row.attacked_return_mean,
            row.clean_success_rate,
            row.attacked_success_rate,
            self.t0.elapsed().as_secs_f64()
        ));
        self.state.rows.push(row);
        crate::metrics::write_rows(&self.run, &self.state.rows).context("writing the metrics")?;
        write_plot(&self.run, &self.state.rows).context("plotting the evaluations")
    }
}
