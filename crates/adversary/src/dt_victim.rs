//! [`DtVictim`]: a Decision Transformer (docs/baselines.md §5) as a fixed victim with memory.
//!
//! The attack perturbs the **raw** observation s_t; the victim normalises what it sees itself,
//! ŝ = (s̃ − mean) / std, and acts by the return-conditioned inference loop (§5.3): its context is
//! the last K steps of its episode as it saw them — the earlier *perturbed* observations, its own
//! actions, the return-to-go R̂_t = (target − Σ_{t'<t} r_t') / scale with the environment's true
//! rewards, the timesteps — plus the current observation ([`crate::memory`] holds that history).
//!
//! **Gaussian view** (for the inner and outer losses, eqs. (6)–(7), and PA-AD's actor): the DT is
//! deterministic; [`Victim::gaussian_in`] returns μ = the action head *before* its tanh, so that
//! tanh(μ) is the DT's action (as for a SAC victim's pre-squash mean), and log σ = 0: the
//! official inner loss's unit victim std ([`crate::KlForm::AsCoded`], `utils.py:145-152`).
//! Gradients reach the newest state token only; the rest of the context is a constant.

use crate::actor::Victim;
use crate::error::AdversaryError;
use crate::memory::{EpisodeHistory, HistoryBatch};
use autodiff::{Float, Tape, Tensor, Var};
use rl_core::{ActScratch, DecisionTransformer, DtInputs, DtScratch};
use std::sync::Mutex;

/// How a [`DtVictim`] conditions and normalises (the DT training side's sidecar, `dt.json`).
#[derive(Clone, Debug, PartialEq)]
pub struct DtVictimConfig {
    /// The state mean (`None`: 0).
    pub state_mean: Option<Vec<f64>>,
    /// The state std the states are divided by (`None`: 1), every entry > 0.
    pub state_std: Option<Vec<f64>>,
    /// The return scale (1000 in the DT code).
    pub scale: f64,
    /// The target return R̂₀·scale the episode is conditioned on.
    pub target_return: f64,
    /// The context length K (20: transformers' default `max_length`, docs/baselines.md §5.1).
    pub context_len: usize,
}

/// Buffers of one batch-1 action.
#[derive(Clone, Debug, Default)]
struct Work<T> {
    states: Vec<T>,
    actions: Vec<T>,
    returns_to_go: Vec<T>,
    timesteps: Vec<usize>,
    scratch: DtScratch<T>,
}

/// A Decision Transformer victim (see the module docs).
#[derive(Debug)]
pub struct DtVictim<T: Float> {
    model: DecisionTransformer<T>,
    mean: Vec<T>,
    inv_std: Vec<T>,
    scale: f64,
    target_return: f64,
    context_len: usize,
    work: Mutex<Work<T>>,
}

impl<T: Float> Clone for DtVictim<T> {
    fn clone(&self) -> Self {
        DtVictim {
            model: self.model.clone(),
            mean: self.mean.clone(),
            inv_std: self.inv_std.clone(),
            scale: self.scale,
            target_return: self.target_return,
            context_len: self.context_len,
            work: Mutex::new(Work::default()),
        }
    }
}

impl<T: Float> DtVictim<T> {
    /// `model` as a victim with `config`'s normalisation and target; checks every value.
    pub fn new(
        model: DecisionTransformer<T>,
        config: &DtVictimConfig,
    ) -> Result<Self, AdversaryError> {
        let c = model.config();
        let bad = |key: &str, reason: String| {
            Err(AdversaryError::Config {
                key: key.into(),
                reason,
            })
        };
        if !c.action_tanh {
            return bad(
                "victim",
                "the DT has no tanh on its action head (`action_tanh: false`); attacks need \
                 actions in [−1, 1]"
                    .into(),
            );
        }
        let sd = c.state_dim;
        let vector = |key: &str, v: &Option<Vec<f64>>, default: f64, positive: bool| {
            let v = v.clone().unwrap_or_else(|| vec![default; sd]);
            if v.len() != sd {
                return Err(AdversaryError::Config {
                    key: key.into(),
                    reason: format!("has {} entries; the DT's state_dim is {sd}", v.len()),
                });
            }
            if let Some(x) = v
                .iter()
                .find(|x| !x.is_finite() || (positive && **x <= 0.0))
            {
                return Err(AdversaryError::Config {
                    key: key.into(),
                    reason: format!(
                        "entry {x} is not finite{}",
                        if positive { " and > 0" } else { "" }
                    ),
                });
            }
            Ok(v)
        };
        let mean = vector("state_mean", &config.state_mean, 0.0, false)?;
        let std = vector("state_std", &config.state_std, 1.0, true)?;
        if !(config.scale.is_finite() && config.scale > 0.0) {
            return bad("scale", format!("{} must be finite and > 0", config.scale));
        }
        if !config.target_return.is_finite() {
            return bad("target_return", "must be finite".into());
        }
        if config.context_len == 0 || config.context_len > c.max_ep_len {
            return bad(
                "context_len",
                format!("{} must be in 1..={}", config.context_len, c.max_ep_len),
            );
        }
        Ok(DtVictim {
            mean: mean.iter().map(|&m| T::from_f64(m)).collect(),
            inv_std: std.iter().map(|&s| T::from_f64(1.0 / s)).collect(),
            scale: config.scale,
            target_return: config.target_return,
            context_len: config.context_len,
            work: Mutex::new(Work::default()),
            model,
        })
    }

    /// The model.
    pub fn model(&self) -> &DecisionTransformer<T> {
        &self.model
    }

    /// R̂ after a return `ret` so far: (target − ret) / scale.
    fn rtg(&self, ret: f64) -> T {
        T::from_f64((self.target_return - ret) / self.scale)
    }

    /// τ clamped into the timestep table (as the DT training code clamps).
    fn tau(&self, t: usize) -> usize {
        t.min(self.model.config().max_ep_len - 1)
    }

    fn normalise_into(&self, s: &[T], out: &mut [T]) {
        for (((o, &x), &m), &i) in out.iter_mut().zip(s).zip(&self.mean).zip(&self.inv_std) {
            *o = (x - m) * i;
        }
    }

    /// The constant inputs of a batched forward for `rows` samples: normalised history states
    /// `[rows, W·sd]`, actions `[rows, K·ad]`, R̂ `[rows, K]`, τ and mask `[rows·K]`.
    #[allow(clippy::type_complexity)]
    fn batch_inputs(
        &self,
        rows: usize,
        h: &HistoryBatch<T>,
    ) -> (usize, Vec<T>, Vec<T>, Vec<T>, Vec<usize>, Vec<bool>) {
        let (sd, ad) = (self.model.config().state_dim, self.model.config().act_dim);
        let w = if h.is_empty() { 0 } else { h.window };
        let k = w + 1;
        let mut states = vec![T::ZERO; rows * w * sd];
        let mut actions = vec![T::ZERO; rows * k * ad];
        let mut rtg = vec![T::ZERO; rows * k];
        let mut taus = vec![0; rows * k];
        let mut mask = vec![false; rows * k];
        for r in 0..rows {
            let (lens, cur) = if h.is_empty() {
                (0, (0.0, 0))
            } else {
                (h.lens[r], (h.returns[r * k + w], h.timesteps[r * k + w]))
            };
            for slot in w - lens..w {
                let (i, o) = ((r * w + slot) * sd, (r * w + slot) * ad);
                self.normalise_into(&h.obs[i..i + sd], &mut states[i..i + sd]);
                let a = (r * k + slot) * ad;
                actions[a..a + ad].copy_from_slice(&h.actions[o..o + ad]);
                rtg[r * k + slot] = self.rtg(h.returns[r * k + slot]);
                taus[r * k + slot] = self.tau(h.timesteps[r * k + slot]);
                mask[r * k + slot] = true;
            }
            rtg[r * k + w] = self.rtg(cur.0);
            taus[r * k + w] = self.tau(cur.1);
            mask[r * k + w] = true;
        }
        (k, states, actions, rtg, taus, mask)
    }
}

impl<T: Float> Victim<T> for DtVictim<T> {
    fn obs_dim(&self) -> usize {
        self.model.config().state_dim
    }

    fn act_dim(&self) -> usize {
        self.model.config().act_dim
    }

    fn memory(&self) -> usize {
        self.context_len - 1
    }

    /// As at its episode's first step (no history).
    fn gaussian<'t>(&self, tape: &'t Tape<T>, obs: Var<'t, T>) -> (Var<'t, T>, Var<'t, T>) {
        self.gaussian_in(tape, obs, &HistoryBatch::empty())
    }

    fn gaussian_in<'t>(
        &self,
        tape: &'t Tape<T>,
        obs: Var<'t, T>,
        history: &HistoryBatch<T>,
    ) -> (Var<'t, T>, Var<'t, T>) {
        let (rows, sd) = obs.shape().as_rows();
        let ad = self.model.config().act_dim;
        assert!(
            history.is_empty() || (history.rows == rows && history.obs_dim == sd),
            "DtVictim: a history of {} rows × {} for observations [{rows}, {sd}]",
            history.rows,
            history.obs_dim
        );
        let (k, hist, actions, rtg, taus, mask) = self.batch_inputs(rows, history);
        tape.frozen(|| {
            let mean = tape.constant_slice(&self.mean, &[sd]);
            let inv = tape.constant_slice(&self.inv_std, &[sd]);
            let current = (obs - mean) * inv;
            let states = if k > 1 {
                let past = tape.constant_slice(&hist, &[rows, (k - 1) * sd]);
                tape.concat(&[past, current])
            } else {
                current
            };
            let inputs = DtInputs {
                states: states.reshape(&[rows, k, sd]),
                actions: tape.constant_slice(&actions, &[rows, k, ad]),
                returns_to_go: tape.constant_slice(&rtg, &[rows, k, 1]),
                timesteps: &taus,
                attention_mask: Some(&mask),
            };
            let out = self
                .model
                .forward(tape, &inputs)
                .expect("DtVictim: inputs built to the model's shapes");
            let mu = out
                .action_preactivation
                .reshape(&[rows, k * ad])
                .slice_last((k - 1) * ad, ad);
            (mu, tape.constant(&Tensor::zeros(&[rows, ad])))
        })
    }

    /// As at its episode's first step (no history).
    fn act(&self, obs: &[T], action: &mut [T], scratch: &mut ActScratch<T>) {
        self.act_in(&EpisodeHistory::new(0, 0, 0), obs, action, scratch)
    }

    /// â_t of the inference loop (docs/baselines.md §5.3) on `history` and `obs`; allocation-free
    /// after the first call.
    fn act_in(
        &self,
        history: &EpisodeHistory,
        obs: &[T],
        action: &mut [T],
        _scratch: &mut ActScratch<T>,
    ) {
        let (sd, ad) = (self.model.config().state_dim, self.model.config().act_dim);
        let mut guard = self.work.lock().unwrap_or_else(|e| e.into_inner());
        let w = &mut *guard;
        let held = history.len().min(self.context_len - 1);
        let first = history.len() - held;
        let steps = held + 1;
        w.states.resize(steps * sd, T::ZERO);
        w.actions.resize(steps * ad, T::ZERO);
        w.returns_to_go.resize(steps, T::ZERO);
        w.timesteps.resize(steps, 0);
        for (j, i) in (first..history.len()).enumerate() {
            let out = &mut w.states[j * sd..(j + 1) * sd];
            for (((o, &x), &m), &inv) in out
                .iter_mut()
                .zip(history.obs(i))
                .zip(&self.mean)
                .zip(&self.inv_std)
            {
                *o = (T::from_f64(x as f64) - m) * inv;
            }
            for (d, &s) in w.actions[j * ad..(j + 1) * ad]
                .iter_mut()
                .zip(history.action(i))
            {
                *d = T::from_f64(s as f64);
            }
            w.returns_to_go[j] = self.rtg(history.return_before(i));
            w.timesteps[j] = self.tau(history.timestep(i) as usize);
        }
        self.normalise_into(obs, &mut w.states[held * sd..steps * sd]);
        w.actions[held * ad..].fill(T::ZERO);
        w.returns_to_go[held] = self.rtg(history.return_so_far());
        w.timesteps[held] = self.tau(history.step() as usize);
        let Work {
            states,
            actions,
            returns_to_go,
            timesteps,
            scratch,
        } = w;
        self.model
            .predict_action_into(states, actions, returns_to_go, timesteps, action, scratch)
            .expect("DtVictim: a context built to the model's shapes");
    }
}
