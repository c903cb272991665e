//! BATTLE's adversary ([RAT], Bai et al., AAAI 2025): the threat model, the attacker π_α, the
//! weighting function h(s; ω), the inner and outer losses and the exact bilevel meta-gradient.
//!
//! - [`Budget`]: perturbations δ with ‖δ ⊘ s‖_p ≤ ε (ℓ∞, ℓ2, ℓ1; exact projection or the official
//!   code's rescaling), applied the same way when acting and inside every loss, differentiable.
//! - [`Victim`]: a fixed policy with a differentiable (pre-squash) Gaussian action distribution;
//!   [`GaussianActor`] (a pytorch_sac actor) implements it, and [`DtVictim`] (a Decision
//!   Transformer, a victim with memory: [`memory`]). [`Intention`] is π_θ with its critic.
//! - [`inner_kl`] / [`inner_loss`]: eq. (6), L_att = E_s[h(s)·KL(π_ν(s + δ_α(s)) ‖ π_θ(s))], with the
//!   true Gaussian KL by default and [`KlForm::AsCoded`] for the official formula.
//! - [`outer_loss`]: eq. (7), the intention's SAC policy loss of the perturbed victim.
//! - [`Bilevel::meta_gradient`]: eqs. (10)–(12), ∇_ω J_π = −(η/N) Σ_s f(s) ∇_ω h(s; ω) with the
//!   exact per-sample f(s) from one forward-mode (JVP) pass, or the official batch-mean
//!   approximation ([`OuterGradient::BatchMean`]).
//! - [`Attack`]: one interface for BATTLE ([`BattleAttack`]), the baselines and the random floor
//!   ([`RandomAttack`]): perturb, observe, update, save, load.
//!
//! The core maths is generic over `f32`/`f64`, so its derivative tests run exactly in `f64`.
//!
//! ```
//! use adversary::{Budget, Norm};
//! let budget = Budget::new(0.1, Norm::L2);
//! let mut delta = [0.0f32; 3];
//! budget.apply(&[3.0, 4.0, 0.0], &mut delta); // direction outside the unit ball
//! assert!((delta[0] - 0.06).abs() < 1e-7 && (delta[1] - 0.08).abs() < 1e-7);
//! assert!(budget.contains(&delta, 1e-6));
//! ```
//!
//! [RAT]: https://arxiv.org/abs/2412.10713
#![doc = include_str!("../README.md")]
#![warn(missing_docs)]

mod actor;
mod baselines;
mod battle_attack;
mod bilevel;
mod budget;
mod dt_victim;
mod error;
mod inner_loss;
mod interface;
pub mod memory;
mod outer_loss;
mod perturbed_env;
mod random;
mod weighting;

pub use actor::{Intention, IntentionPolicy, Victim};
pub use baselines::{
    PaAdActor, PaAdActorConfig, PaAdAttack, PaAdConfig, PaAdSign, PolicyOutput, PpoAttackConfig,
    RandomStart, SaRlAttack, SaRlConfig,
};
pub use battle_attack::{BattleAttack, BattleConfig, InnerStats, LookAhead};
pub use bilevel::{Bilevel, MetaGradient, OuterGradient};
pub use budget::{Budget, BudgetError, Mapping, Norm};
pub use dt_victim::{DtVictim, DtVictimConfig};
pub use error::AdversaryError;
pub use inner_loss::{InnerConfig, KlForm, PerturbationForm, inner_kl, inner_loss, kl_per_sample};
pub use interface::{Attack, AttackLosses, AttackStep, UpdateContext};
pub use memory::{EpisodeHistory, HistoryBatch, VictimLog};
pub use outer_loss::outer_loss;
pub use perturbed_env::Perturbed;
pub use random::RandomAttack;
pub use rl_core::{ActScratch, GaussianActor};
pub use weighting::{WEIGHTING_HIDDEN, WEIGHTING_LR, WeightingNet};
