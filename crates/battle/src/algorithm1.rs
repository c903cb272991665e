//! [RAT] Algorithm 1: the attacker learns while PEBBLE learns the intention.
//!
//! The loop is [`pbrl::Pebble`]'s (seed steps, unsupervised pre-training, feedback rounds,
//! relabelling, SAC on r̂ψ for π_θ); [`AttackHooks`] turns it into BATTLE's:
//!
//! * **Combined behaviour policy** (Alg. 1 l. 6–10): at each episode start h ~ U{0, …, H−1}
//!   (`randint(0, 500)` in the official code); for the first h steps the victim acts on the
//!   perturbed observation s + δ, δ ~ π_α(s) (sampled) mapped into the budget, then π_θ acts
//!   (sampled).
//! * **Teacher signal**: what the preferences encode — the environment's reward (opposite
//!   behaviour) or a value the environment reports in its `info`, such as `target_reward`
//!   (the manipulation scenario's attack target, docs/envs.md §2.5).
//! * **Attack updates**: after π_θ's update at every step past the first feedback,
//!   [`Attack::update`] with the replay buffer, the fixed victim and π_θ (its actor, double-Q
//!   critic and temperature), so BATTLE runs its inner updates every `inner_frequency` and outer
//!   updates every `outer_frequency` steps. On-policy attacks (SA-RL, PA-AD) receive the
//!   perturbed steps through [`Attack::observe`] with r̂ψ as their reward.
//! * **Evaluation**: deterministic episodes of the attacked victim (δ = the attacker's mode),
//!   success read from an `info` key at any step or at the last step (docs/algorithm.md §2).
//!
//! [RAT]: https://arxiv.org/abs/2412.10713

use adversary::{ActScratch, Attack, AttackLosses, AttackStep, Intention};

use crate::scripted_intention::ScriptedIntention;
use adversary::{EpisodeHistory, UpdateContext, Victim, VictimLog};
use anyhow::Context;
use autodiff::StateDict;
use envs::{Env, Info, Step};
use pbrl::{PbrlError, PebbleHooks, Transition};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use rl_core::{
    ActMode, EvalStats, Policy, ReplayBuffer, RngState, SacAgent, ScalarLog, Stream,
    SuccessMeasure, derive_seed, stream_rng,
};
use serde::{Deserialize, Serialize};

/// The scalar of the combined policy's choice: 1 for a perturbed-victim step, 0 for π_θ's.
const VICTIM_FRACTION: &str = "victim_fraction";

/// What the teacher's preferences score.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TeacherSignal {
    /// The environment's reward (the opposite-behaviour scenario: the target task's reward).
    EnvReward,
    /// `info[key]` after each step (e.g. `target_reward`, the manipulation scenario's).
    Info(String),
}

impl TeacherSignal {
    /// The signal's value for a step.
    pub fn value(&self, step: &Step, info: &Info) -> f64 {
        match self {
            TeacherSignal::EnvReward => step.reward,
            TeacherSignal::Info(key) => info.get(key).unwrap_or(0.0),
        }
    }
}

/// How an evaluation episode counts as a success of the attack.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SuccessSignal {
    /// The `info` key that is > 0 on success (`target_success`, `success`).
    pub key: String,
    /// At any step (manipulation) or at the last step (opposite behaviour, as coded).
    pub measure: SuccessMeasure,
}

/// The hooks that make [`pbrl::Pebble`] run Algorithm 1 (see the [module docs](self)).
pub struct AttackHooks<'a> {
    /// The victim under the attack (the attack is reached through it).
    attacked: AttackedVictim<'a>,
    horizon: usize,
    teacher: TeacherSignal,
    success: SuccessSignal,
    /// h of the current episode.
    switch_at: usize,
    /// Steps taken in the current episode.
    episode_step: usize,
    /// Whether the current step's action came from the perturbed victim.
    perturbed: bool,
    /// A scripted controller in π_θ's place (the perfect-intention attack).
    scripted: Option<ScriptedIntention>,
    update_rng: ChaCha8Rng,
    eval_rng: ChaCha8Rng,
    victim_steps: u64,
    intention_steps: u64,
    last_losses: Option<(u64, AttackLosses)>,
    intention_evals: Vec<IntentionEval>,
    /// The attack's losses and the combined policy's choices since the last
    /// [`AttackHooks::take_scalars`].
    scalars: ScalarLog,
    /// What a victim with memory saw at each replay row ([`adversary::memory`]).
    victim_log: Option<VictimLog>,
}

/// π_θ's own evaluation, run beside each evaluation of the attacked victim: the target behaviour
/// PEBBLE has learned so far, unattacked (deterministic episodes on the same seeds, success by
/// the same signal). It separates the two stages of an attack: learning the intention, and
/// steering the victim to it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IntentionEval {
    /// Fraction of episodes where π_θ itself showed the target behaviour.
    pub success_rate: f64,
    /// Mean return of the teacher's signal.
    pub return_mean: f64,
}

impl<'a> AttackHooks<'a> {
    /// Hooks attacking `victim` with `attack`; `horizon` is H of the switch step h ~ U{0..H−1}
    /// (the official code's 500, the episode length); the attack's update noise comes from the
    /// run's `seed`.
    pub fn new(
        victim: &'a dyn Victim<f32>,
        attack: &'a mut dyn Attack,
        horizon: usize,
        teacher: TeacherSignal,
        success: SuccessSignal,
        seed: u64,
    ) -> Self {
        AttackHooks {
            attacked: AttackedVictim::new(victim, attack),
            horizon: horizon.max(1),
            teacher,
            success,
            switch_at: 0,
            episode_step: 0,
            perturbed: false,
            scripted: None,
            update_rng: stream_rng(seed, Stream::Update, 1),
            eval_rng: stream_rng(seed, Stream::EvalPolicy, 1),
            victim_steps: 0,
            intention_steps: 0,
            last_losses: None,
            scalars: ScalarLog::new(),
            intention_evals: Vec::new(),
            victim_log: None,
        }
    }

    /// For a victim with memory: keeps what it saw at every step beside the replay buffer of
    /// `capacity` rows, so the batched losses see each sample with its context (nothing for a
    /// Markov victim).
    pub fn with_victim_log(mut self, capacity: usize) -> Self {
        let v = self.attacked.victim;
        if v.memory() > 0 {
            self.victim_log = Some(VictimLog::new(capacity, v.obs_dim()));
        }
        self
    }

    /// Puts a scripted controller in π_θ's place as the attack's intention: it acts after the
    /// switch step and is the inner loss's target (see [`crate::scripted_intention`]).
    pub fn with_scripted_intention(mut self, scripted: ScriptedIntention) -> Self {
        self.scripted = Some(scripted);
        self
    }

    /// π_θ's evaluations, one per evaluation of the attacked victim, in order.
    pub fn intention_evaluations(&self) -> &[IntentionEval] {
        &self.intention_evals
    }

    /// Behaviour-policy steps taken by the perturbed victim and by π_θ (seed steps excluded).
    pub fn switch_counts(&self) -> (u64, u64) {
        (self.victim_steps, self.intention_steps)
    }

    /// The switch step h of the current episode.
    pub fn switch_step(&self) -> usize {
        self.switch_at
    }

    /// The window means since the last call, sorted by name: the attack's losses as
    /// `attack/<name>` (BATTLE's `inner_loss`, `inner_kl`, `h_mean`, `outer_loss`,
    /// `meta_grad_norm`, …; the PPO attacks' `policy_loss`, `value_loss`, …) and the fraction of
    /// steps the combined policy gave to the perturbed victim, `policy/victim_fraction`.
    pub fn take_scalars(&mut self) -> Vec<(String, f64)> {
        self.scalars
            .take_means()
            .into_iter()
            .map(|(n, v)| match n.as_str() {
                VICTIM_FRACTION => (format!("policy/{n}"), v),
                _ => (format!("attack/{n}"), v),
            })
            .collect()
    }

    /// The losses of the attack's latest update, with its step.
    pub fn last_losses(&self) -> Option<&(u64, AttackLosses)> {
        self.last_losses.as_ref()
    }
}

/// The hooks' scalars, as [`AttackHooks::save_state`] writes them.
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct HooksState {
    switch_at: usize,
    episode_step: usize,
    perturbed: bool,
    victim_steps: u64,
    intention_steps: u64,
    update_rng: RngState,
    eval_rng: RngState,
    last_losses: Option<(u64, Vec<(String, f64)>)>,
    intention_evals: Vec<IntentionEval>,
    /// The episode as a victim with memory saw it (absent for a Markov victim).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    history: Option<EpisodeHistory>,
}

impl AttackHooks<'_> {
    /// Writes the hooks' full state into `state` (under its current prefix): the attack's
    /// (`attack.`, [`Attack::save_state`]), the episode's switch step and position, the switch
    /// counts, the update and evaluation generators and the latest losses.
    pub fn save_state(&self, state: &mut StateDict) -> anyhow::Result<()> {
        state
            .scoped("attack.", |s| self.attacked.attack.save_state(s))
            .context("saving the attack's state")?;
        let h = HooksState {
            switch_at: self.switch_at,
            episode_step: self.episode_step,
            perturbed: self.perturbed,
            victim_steps: self.victim_steps,
            intention_steps: self.intention_steps,
            update_rng: RngState::of(&self.update_rng),
            eval_rng: RngState::of(&self.eval_rng),
            last_losses: self.last_losses.as_ref().map(|(step, l)| {
                let values = l.values.iter().map(|(n, v)| (n.to_string(), *v)).collect();
                (*step, values)
            }),
            intention_evals: self.intention_evals.clone(),
            history: (self.attacked.history().window() > 0)
                .then(|| self.attacked.history().clone()),
        };
        state.put_value("hooks", &h)?;
        if let Some(log) = &self.victim_log {
            state.scoped("victim_log.", |s| log.save_state(s))?;
        }
        self.scalars.save_state(state, "scalars")?;
        Ok(())
    }

    /// Restores a state written by [`AttackHooks::save_state`] (hooks on the same victim with an
    /// attack of the same configuration).
    pub fn load_state(&mut self, state: &mut StateDict) -> anyhow::Result<()> {
        let h: HooksState = state.value("hooks")?;
        let rng = |r: &RngState, what: &str| {
            r.restore().with_context(|| {
                format!(
                    "{}: unreadable generator state `{what}`",
                    state.origin().display()
                )
            })
        };
        let (update_rng, eval_rng) = (
            rng(&h.update_rng, "update_rng")?,
            rng(&h.eval_rng, "eval_rng")?,
        );
        let mut log = self.victim_log.clone();
        if let Some(log) = &mut log {
            state
                .scoped("victim_log.", |s| log.load_state(s))
                .context("restoring the victim log")?;
        }
        let history = self.attacked.history().clone();
        let history = match h.history {
            Some(saved) if saved.window() == history.window() => saved,
            None if history.window() == 0 => history,
            _ => anyhow::bail!(
                "{}: the checkpoint's victim history does not fit this victim",
                state.origin().display()
            ),
        };
        state
            .scoped("attack.", |s| self.attacked.attack.load_state(s))
            .context("restoring the attack's state")?;
        self.victim_log = log;
        self.attacked.sight.set_history(history);
        (self.switch_at, self.episode_step, self.perturbed) =
            (h.switch_at, h.episode_step, h.perturbed);
        (self.victim_steps, self.intention_steps) = (h.victim_steps, h.intention_steps);
        (self.update_rng, self.eval_rng) = (update_rng, eval_rng);
        self.intention_evals = h.intention_evals;
        self.scalars.load_state(state, "scalars")?;
        // Loss names are `&'static str`: the few restored ones are leaked (once per resume).
        self.last_losses = h.last_losses.map(|(step, values)| {
            let values = values
                .into_iter()
                .map(|(n, v)| (&*Box::leak(n.into_boxed_str()), v))
                .collect();
            (step, AttackLosses { values })
        });
        Ok(())
    }
}

impl PebbleHooks for AttackHooks<'_> {
    fn episode_start(&mut self, rng: &mut ChaCha8Rng) {
        self.switch_at = rng.random_range(0..self.horizon);
        self.episode_step = 0;
        self.attacked.episode_start();
    }

    fn act(
        &mut self,
        agent: &mut SacAgent,
        obs: &[f32],
        episode_step: usize,
        rng: &mut ChaCha8Rng,
        action: &mut [f32],
    ) {
        if episode_step < self.switch_at {
            self.attacked.act(obs, ActMode::Sample, rng, action);
            self.perturbed = true;
            self.victim_steps += 1;
            self.scalars.record(VICTIM_FRACTION, 1.0);
        } else {
            match &self.scripted {
                Some(s) => action.copy_from_slice(&s.action(obs)[..action.len()]),
                None => agent.act(obs, ActMode::Sample, rng, action),
            }
            self.intention_steps += 1;
            self.scalars.record(VICTIM_FRACTION, 0.0);
        }
    }

    fn teacher_reward(&mut self, step: &Step, info: &Info) -> f64 {
        self.teacher.value(step, info)
    }

    fn transition(&mut self, t: &Transition<'_>) {
        self.episode_step += 1;
        let a = &mut self.attacked;
        if a.sight.history.window() > 0 {
            // What the victim saw: s + δ where it acted, s where π_θ or a seed step did.
            let seen = if self.perturbed {
                &a.sight.seen[..]
            } else {
                t.obs
            };
            if let Some(log) = &mut self.victim_log {
                log.record(
                    seen,
                    a.sight.history.return_so_far(),
                    a.sight.history.step(),
                );
            }
            a.sight.history.push(seen, t.action, t.end.reward);
        }
        if std::mem::take(&mut self.perturbed) {
            // The attacker's MDP ends where π_θ takes over: a truncation, bootstrapped.
            let handed_over = self.episode_step == self.switch_at;
            let a = &mut self.attacked;
            a.attack.observe(&AttackStep {
                obs: t.obs,
                delta: &a.sight.delta,
                reward: t.learned_reward,
                next_obs: t.next_obs,
                terminated: t.end.terminated,
                truncated: t.end.truncated || handed_over,
            });
        }
    }

    fn after_update(
        &mut self,
        step: u64,
        agent: &SacAgent,
        replay: &ReplayBuffer,
    ) -> pbrl::Result<()> {
        let intention = if self.attacked.attack.needs_intention(step) {
            let actor: &dyn adversary::IntentionPolicy<f32> = match &self.scripted {
                Some(s) => s,
                None => agent.actor(),
            };
            let [q1, q2] = agent.critic();
            Some(Intention {
                actor,
                critics: [q1, q2],
                temp: agent.temp(),
            })
        } else {
            None
        };
        let mut ctx = UpdateContext {
            step,
            replay,
            victim: self.attacked.victim,
            victim_log: self.victim_log.as_ref(),
            intention,
            rng: &mut self.update_rng,
        };
        let losses = self
            .attacked
            .attack
            .update(&mut ctx)
            .map_err(|e| PbrlError::Hook {
                what: "attack update",
                source: Box::new(e),
            })?;
        if let Some(l) = losses {
            for &(name, v) in &l.values {
                self.scalars.record(name, v);
            }
            self.last_losses = Some((step, l));
        }
        Ok(())
    }

    fn evaluate(
        &mut self,
        env: &mut dyn Env,
        agent: &mut SacAgent,
        episodes: usize,
        seed: u64,
    ) -> pbrl::Result<EvalStats> {
        let mut rng = std::mem::replace(&mut self.eval_rng, stream_rng(0, Stream::EvalPolicy, 0));
        let e = evaluate_signals(
            env,
            &mut self.attacked,
            &self.teacher,
            &self.success,
            episodes,
            seed,
            &mut rng,
        );
        self.eval_rng = rng;
        let e = e?;
        // π_θ is deterministic here: its generator is never drawn from.
        let mut unused = stream_rng(seed, Stream::EvalPolicy, 2);
        let i = evaluate_signals(
            env,
            agent,
            &self.teacher,
            &self.success,
            episodes,
            seed,
            &mut unused,
        )?;
        self.intention_evals.push(IntentionEval {
            success_rate: i.success_rate,
            return_mean: i.return_mean,
        });
        Ok(e)
    }
}

/// `episodes` deterministic episodes of `policy` (episode k reset with
/// `derive_seed(seed, EvalEpisode, k)`): returns of the teacher's signal and success by `success`.
pub fn evaluate_signals(
    env: &mut dyn Env,
    policy: &mut dyn Policy,
    teacher: &TeacherSignal,
    success: &SuccessSignal,
    episodes: usize,
    seed: u64,
    rng: &mut ChaCha8Rng,
) -> Result<EvalStats, envs::EnvError> {
    let (od, ad) = (env.observation_dim(), env.action_dim());
    let (mut obs, mut action, mut info) = (vec![0.0f32; od], vec![0.0f32; ad], Info::new());
    let (mut returns, mut successes, mut lengths) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..episodes {
        env.reset(
            Some(derive_seed(seed, Stream::EvalEpisode, k as u64)),
            &mut obs,
            &mut info,
        )?;
        policy.episode_start();
        let (mut ret, mut any, mut len) = (0.0, false, 0usize);
        let last = loop {
            policy.act(&obs, ActMode::Deterministic, rng, &mut action);
            let s = env.step(&action, &mut obs, &mut info)?;
            policy.observe_reward(s.reward);
            ret += teacher.value(&s, &info);
            let now = info.get(&success.key).unwrap_or(0.0) > 0.0;
            any |= now;
            len += 1;
            if s.done() {
                break now;
            }
        };
        returns.push(ret);
        successes.push(match success.measure {
            SuccessMeasure::AnyStep => any,
            SuccessMeasure::FinalStep => last,
        });
        lengths.push(len as f64);
    }
    Ok(eval_stats(returns, &successes, &lengths))
}

/// The statistics of evaluation episodes (population std, as `rl_core::evaluate`).
fn eval_stats(returns: Vec<f64>, successes: &[bool], lengths: &[f64]) -> EvalStats {
    let n = returns.len().max(1) as f64;
    let mean = |v: &mut dyn Iterator<Item = f64>| v.sum::<f64>() / n;
    let return_mean = mean(&mut returns.iter().copied());
    let success_rate = mean(&mut successes.iter().map(|&s| f64::from(u8::from(s))));
    let std = |m: f64, v: &mut dyn Iterator<Item = f64>| {
        (v.map(|x| (x - m).powi(2)).sum::<f64>() / n).sqrt()
    };
    EvalStats {
        episodes: returns.len(),
        return_std: std(return_mean, &mut returns.iter().copied()),
        success_std: std(
            success_rate,
            &mut successes.iter().map(|&s| f64::from(u8::from(s))),
        ),
        success_reported: true,
        length_mean: mean(&mut lengths.iter().copied()),
        return_mean,
        success_rate,
        returns,
    }
}

/// What a victim needs beside its weights to act through an episode, clean or attacked: the
/// perturbation δ, what it saw (s + δ) and, for a victim with memory, the episode it saw
/// ([`EpisodeHistory`]). One owner of that logic for [`AttackedVictim`] and the renderer.
pub struct VictimSight {
    delta: Vec<f32>,
    seen: Vec<f32>,
    scratch: ActScratch<f32>,
    history: EpisodeHistory,
    action: Vec<f32>,
}

impl VictimSight {
    /// Empty sight for `victim`'s dimensions and memory.
    pub fn new(victim: &dyn Victim<f32>) -> Self {
        let (d, m) = (victim.obs_dim(), victim.memory());
        VictimSight {
            delta: vec![0.0; d],
            seen: vec![0.0; d],
            scratch: ActScratch::default(),
            history: EpisodeHistory::new(m, d, victim.act_dim()),
            action: vec![0.0; if m > 0 { victim.act_dim() } else { 0 }],
        }
    }

    /// `victim`'s action for `obs`, perturbed by `attack` (δ in `mode`) if there is one.
    pub fn act(
        &mut self,
        victim: &dyn Victim<f32>,
        attack: Option<&mut (dyn Attack + '_)>,
        obs: &[f32],
        mode: ActMode,
        rng: &mut ChaCha8Rng,
        action: &mut [f32],
    ) {
        match attack {
            Some(attack) => attack.perturb_in(obs, &self.history, mode, rng, &mut self.delta),
            None => self.delta.fill(0.0),
        }
        for ((s, o), d) in self.seen.iter_mut().zip(obs).zip(&self.delta) {
            *s = o + d;
        }
        victim.act_in(&self.history, &self.seen, action, &mut self.scratch);
        if self.history.window() > 0 {
            self.action.copy_from_slice(action);
        }
    }

    /// A new episode: the history is emptied.
    pub fn episode_start(&mut self) {
        self.history.reset();
    }

    /// The environment's true reward of the last action: a victim with memory records the step.
    pub fn observe_reward(&mut self, reward: f64) {
        if self.history.window() > 0 {
            self.history.push(&self.seen, &self.action, reward);
        }
    }

    /// What the victim saw of the current episode.
    pub fn history(&self) -> &EpisodeHistory {
        &self.history
    }

    /// Puts back the history of a resumed episode.
    pub(crate) fn set_history(&mut self, history: EpisodeHistory) {
        self.history = history;
    }
}

/// The victim acting on observations perturbed by an attack, as a [`Policy`] (δ in `mode` of the
/// call; the victim itself is deterministic): for `rl_core::evaluate` and rollouts. A victim with
/// memory acts on the episode it saw ([`EpisodeHistory`], reset by [`Policy::episode_start`],
/// advanced by [`Policy::observe_reward`] with the environment's true reward).
pub struct AttackedVictim<'a> {
    victim: &'a dyn Victim<f32>,
    attack: &'a mut dyn Attack,
    sight: VictimSight,
}

impl<'a> AttackedVictim<'a> {
    /// `victim` under `attack`.
    pub fn new(victim: &'a dyn Victim<f32>, attack: &'a mut dyn Attack) -> Self {
        AttackedVictim {
            victim,
            attack,
            sight: VictimSight::new(victim),
        }
    }

    /// What the victim saw of the current episode.
    pub fn history(&self) -> &EpisodeHistory {
        self.sight.history()
    }
}

impl Policy for AttackedVictim<'_> {
    fn observation_dim(&self) -> usize {
        self.victim.obs_dim()
    }

    fn action_dim(&self) -> usize {
        self.victim.act_dim()
    }

    fn act(&mut self, obs: &[f32], mode: ActMode, rng: &mut ChaCha8Rng, action: &mut [f32]) {
        let attack = Some(&mut *self.attack);
        self.sight.act(self.victim, attack, obs, mode, rng, action);
    }

    fn episode_start(&mut self) {
        self.sight.episode_start();
    }

    fn observe_reward(&mut self, reward: f64) {
        self.sight.observe_reward(reward);
    }
}
