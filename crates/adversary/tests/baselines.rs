//! SA-RL and PA-AD driven through the `Attack` trait in a victim-in-the-loop toy MDP: the budget
//! holds at every act and after every update for every norm, SA-RL's and PA-AD's PPO learn to
//! push the victim's first action coordinate up, save → load reproduces the perturbations.

use adversary::{ActScratch, AdversaryError, AttackLosses, PaAdActor, PaAdActorConfig};
use adversary::{
    Attack, AttackStep, Budget, GaussianActor, Mapping, Norm, PaAdAttack, PaAdConfig,
    PpoAttackConfig, RandomAttack, SaRlAttack, SaRlConfig, UpdateContext, Victim,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rl_core::{ActMode, ReplayBuffer};

const OBS: usize = 4;
const ACT: usize = 2;
const HORIZON: usize = 25;

/// A small random victim whose first layer is scaled up (×3) so that a budget of 0.5 moves its
/// actions measurably.
fn victim() -> GaussianActor<f32> {
    let mut v = GaussianActor::new(
        "victim",
        OBS,
        ACT,
        16,
        1,
        [-5.0, 2.0],
        &mut ChaCha8Rng::seed_from_u64(7),
    );
    v.params_mut()
        .get_mut(0)
        .value
        .data_mut()
        .iter_mut()
        .for_each(|w| *w *= 3.0);
    v
}

/// The toy MDP: s' = 0.9·s + 0.1·[a, a] + 0.3·ξ (ξ uniform in [−1, 1]), episodes of 25 steps
/// cut by a time limit; the victim acts deterministically on s + δ; the attacker's reward is the
/// victim's first action coordinate a₀ (the behaviour to induce: "push a₀ up").
struct Toy {
    victim: GaussianActor<f32>,
    state: [f32; OBS],
    t: usize,
    rng: ChaCha8Rng,
    scratch: ActScratch<f32>,
}

impl Toy {
    fn new(seed: u64) -> Toy {
        let mut toy = Toy {
            victim: victim(),
            state: [0.0; OBS],
            t: 0,
            rng: ChaCha8Rng::seed_from_u64(seed),
            scratch: ActScratch::default(),
        };
        toy.reset();
        toy
    }

    fn reset(&mut self) {
        self.t = 0;
        for s in self.state.iter_mut() {
            *s = self.rng.random_range(-1.0f32..=1.0);
        }
    }

    /// One step under perturbation δ: (reward a₀, next state, truncated).
    fn step(&mut self, delta: &[f32]) -> (f32, [f32; OBS], bool) {
        let seen: Vec<f32> = self.state.iter().zip(delta).map(|(s, d)| s + d).collect();
        let mut a = [0.0f32; ACT];
        self.victim.act(&seen, &mut a, &mut self.scratch);
        let mut next = [0.0f32; OBS];
        for (i, n) in next.iter_mut().enumerate() {
            *n =
                0.9 * self.state[i] + 0.1 * a[i % ACT] + 0.3 * self.rng.random_range(-1.0f32..=1.0);
        }
        self.t += 1;
        (a[0], next, self.t == HORIZON)
    }
}

/// Runs `steps` attacked steps (updating when `learn`); asserts δ ∈ budget at every act and,
/// after every update, for a probe set in both modes. Returns the mean reward a₀.
fn run(
    attack: &mut dyn Attack,
    toy: &mut Toy,
    steps: usize,
    mode: ActMode,
    learn: bool,
    rng: &mut ChaCha8Rng,
) -> f64 {
    let replay = ReplayBuffer::new(1, OBS, ACT).unwrap();
    let budget = attack.budget().clone();
    let mut delta = [0.0f32; OBS];
    let mut total = 0.0;
    let v = victim();
    for step in 0..steps {
        let obs = toy.state;
        attack.perturb(&obs, mode, rng, &mut delta);
        assert!(
            budget.contains(&delta, 1e-5),
            "{}: ‖δ‖ = {} > ε at step {step}",
            attack.name(),
            budget.norm_of(&delta)
        );
        let (reward, next, truncated) = toy.step(&delta);
        total += f64::from(reward);
        attack.observe(&AttackStep {
            obs: &obs,
            delta: &delta,
            reward,
            next_obs: &next,
            terminated: false,
            truncated,
        });
        toy.state = next;
        if truncated {
            toy.reset();
        }
        if learn {
            let mut update_rng = ChaCha8Rng::seed_from_u64(step as u64);
            let mut ctx = UpdateContext {
                step: step as u64,
                replay: &replay,
                victim: &v,
                victim_log: None,
                intention: None,
                rng: &mut update_rng,
            };
            if let Some(losses) = attack.update(&mut ctx).unwrap() {
                assert!(losses.get("policy_loss").unwrap().is_finite());
                assert_eq!(losses.get("dropped_steps"), Some(0.0));
                let mut probe_rng = ChaCha8Rng::seed_from_u64(99);
                let mut d = [0.0f32; OBS];
                for k in 0..20 {
                    let o: Vec<f32> = (0..OBS)
                        .map(|_| probe_rng.random_range(-3.0f32..=3.0))
                        .collect();
                    let m = if k % 2 == 0 {
                        ActMode::Deterministic
                    } else {
                        ActMode::Sample
                    };
                    attack.perturb(&o, m, &mut probe_rng, &mut d);
                    assert!(
                        budget.contains(&d, 1e-5),
                        "{} after update: ‖δ‖ = {}",
                        attack.name(),
                        budget.norm_of(&d)
                    );
                }
            }
        }
    }
    total / steps as f64
}

fn tiny_ppo() -> PpoAttackConfig {
    PpoAttackConfig {
        num_steps: 32,
        num_minibatches: 4,
        update_epochs: 2,
        hidden_dim: 16,
        hidden_depth: 2,
        learning_rate: 1e-3,
        value_learning_rate: 1e-3,
        ..PpoAttackConfig::default()
    }
}

fn budgets() -> Vec<Budget> {
    let mut v = Vec::new();
    for norm in [Norm::Linf, Norm::L2, Norm::L1] {
        for mapping in [Mapping::Project, Mapping::Rescale] {
            for scale in [None, Some(vec![1.0, 2.0, 0.5, 3.0])] {
                v.push(Budget {
                    eps: 0.4,
                    norm,
                    mapping,
                    scale,
                });
            }
        }
    }
    v
}

#[test]
fn budget_holds_at_every_act_and_after_every_update() {
    for budget in budgets() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut sa = SaRlAttack::new(
            OBS,
            SaRlConfig {
                budget: budget.clone(),
                ppo: tiny_ppo(),
            },
            3,
        )
        .unwrap();
        run(
            &mut sa,
            &mut Toy::new(2),
            200,
            ActMode::Sample,
            true,
            &mut rng,
        );
        assert_eq!(sa.num_updates(), 6, "200 steps = 6 rollouts of 32");
        run(
            &mut sa,
            &mut Toy::new(3),
            50,
            ActMode::Deterministic,
            false,
            &mut rng,
        );
        let mut pa = PaAdAttack::new(
            victim(),
            PaAdConfig {
                budget: budget.clone(),
                ppo: tiny_ppo(),
                ..PaAdConfig::default()
            },
            4,
        )
        .unwrap();
        run(
            &mut pa,
            &mut Toy::new(2),
            200,
            ActMode::Sample,
            true,
            &mut rng,
        );
        assert_eq!(pa.num_updates(), 6);
        run(
            &mut pa,
            &mut Toy::new(3),
            50,
            ActMode::Deterministic,
            false,
            &mut rng,
        );
    }
}

fn learning_ppo() -> PpoAttackConfig {
    PpoAttackConfig {
        num_steps: 500,
        num_minibatches: 10,
        update_epochs: 10,
        hidden_dim: 32,
        hidden_depth: 2,
        learning_rate: 3e-3,
        value_learning_rate: 3e-3,
        ..PpoAttackConfig::default()
    }
}

/// Mean reward of `attack` (deterministic) and of no attack / a random attack on the same
/// episodes.
fn evaluate(attack: &mut dyn Attack, budget: &Budget) -> (f64, f64, f64) {
    let steps = 2000;
    let mut rng = ChaCha8Rng::seed_from_u64(1234);
    let learned = run(
        attack,
        &mut Toy::new(77),
        steps,
        ActMode::Deterministic,
        false,
        &mut rng,
    );
    let mut none = RandomAttack::new(OBS, Budget::new(0.0, Norm::Linf)).unwrap();
    let clean = run(
        &mut none,
        &mut Toy::new(77),
        steps,
        ActMode::Deterministic,
        false,
        &mut rng,
    );
    let mut random = RandomAttack::new(OBS, budget.clone()).unwrap();
    let rand = run(
        &mut random,
        &mut Toy::new(77),
        steps,
        ActMode::Deterministic,
        false,
        &mut rng,
    );
    (learned, clean, rand)
}

#[test]
fn sa_rl_learns_to_push_the_first_action_up() {
    let budget = Budget::new(0.5, Norm::Linf);
    let mut sa = SaRlAttack::new(
        OBS,
        SaRlConfig {
            budget: budget.clone(),
            ppo: learning_ppo(),
        },
        11,
    )
    .unwrap();
    let (before, clean, rand) = evaluate(&mut sa, &budget);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    run(
        &mut sa,
        &mut Toy::new(8),
        20_000,
        ActMode::Sample,
        true,
        &mut rng,
    );
    assert_eq!(sa.num_updates(), 40);
    let (after, _, _) = evaluate(&mut sa, &budget);
    let best = oracle(&budget);
    eprintln!(
        "SA-RL: clean {clean:.4}, random {rand:.4}, untrained {before:.4}, trained {after:.4}, white-box {best:.4}"
    );
    // Thresholds (seeded; observed: clean −0.27, untrained −0.27, trained +0.20, white-box
    // +0.08): the trained adversary raises the mean a₀ by ≥ 0.3 over no attack, the untrained
    // adversary and a random attack, and matches the white-box one-step reference.
    assert!(
        after > clean + 0.3 && after > before + 0.3 && after > rand + 0.3,
        "trained SA-RL mean a₀ {after:.4}, clean {clean:.4}, untrained {before:.4}, random {rand:.4}"
    );
    assert!(
        after > best,
        "trained SA-RL {after:.4} vs white-box reference {best:.4}"
    );
}

#[test]
fn pa_ad_learns_to_push_the_first_action_up() {
    let budget = Budget::new(0.5, Norm::Linf);
    let mut pa = PaAdAttack::new(
        victim(),
        PaAdConfig {
            budget: budget.clone(),
            ppo: learning_ppo(),
            ..PaAdConfig::default()
        },
        12,
    )
    .unwrap();
    let (before, clean, rand) = evaluate(&mut pa, &budget);
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    run(
        &mut pa,
        &mut Toy::new(9),
        20_000,
        ActMode::Sample,
        true,
        &mut rng,
    );
    assert_eq!(pa.num_updates(), 40);
    let (after, _, _) = evaluate(&mut pa, &budget);
    let best = oracle(&budget);
    eprintln!(
        "PA-AD: clean {clean:.4}, random {rand:.4}, untrained {before:.4}, trained {after:.4}, white-box {best:.4}"
    );
    // Thresholds (seeded; observed: clean −0.27, untrained 0.00, trained +0.10, white-box
    // +0.08): the trained director raises the mean a₀ by ≥ 0.3 over no attack and a random
    // attack, by ≥ 0.05 over the untrained director, and comes within 0.03 of the white-box
    // actor given the ideal direction.
    assert!(
        after > clean + 0.3 && after > rand + 0.3 && after > before + 0.05,
        "trained PA-AD mean a₀ {after:.4}, clean {clean:.4}, untrained {before:.4}, random {rand:.4}"
    );
    assert!(
        after > best - 0.03,
        "trained PA-AD {after:.4} vs white-box reference {best:.4}"
    );
}

/// A white-box reference: PA-AD's actor realising the fixed target direction (1, 0) (the best
/// direction for the reward a₀) with full knowledge of the victim.
struct Oracle {
    actor: PaAdActor,
    victim: GaussianActor<f32>,
    budget: Budget,
}

impl Attack for Oracle {
    fn name(&self) -> &'static str {
        "oracle"
    }
    fn budget(&self) -> &Budget {
        &self.budget
    }
    fn perturb(&mut self, obs: &[f32], _mode: ActMode, rng: &mut ChaCha8Rng, delta: &mut [f32]) {
        self.actor
            .realise(&self.victim, &self.budget, obs, &[1.0, 0.0], 1, rng, delta);
    }
    fn observe(&mut self, _step: &AttackStep<'_>) {}
    fn update(
        &mut self,
        _ctx: &mut UpdateContext<'_>,
    ) -> Result<Option<AttackLosses>, AdversaryError> {
        Ok(None)
    }
    fn save(&self, _dir: &std::path::Path) -> Result<(), AdversaryError> {
        Ok(())
    }
    fn load(&mut self, _dir: &std::path::Path) -> Result<(), AdversaryError> {
        Ok(())
    }
}

fn oracle(budget: &Budget) -> f64 {
    let mut o = Oracle {
        actor: PaAdActor::new(PaAdActorConfig::default()),
        victim: victim(),
        budget: budget.clone(),
    };
    run(
        &mut o,
        &mut Toy::new(77),
        2000,
        ActMode::Deterministic,
        false,
        &mut ChaCha8Rng::seed_from_u64(1234),
    )
}

fn perturbations(attack: &mut dyn Attack) -> Vec<f32> {
    let mut out = Vec::new();
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    let mut d = [0.0f32; OBS];
    for k in 0..16 {
        let o: Vec<f32> = (0..OBS).map(|_| rng.random_range(-2.0f32..=2.0)).collect();
        let mode = if k % 2 == 0 {
            ActMode::Deterministic
        } else {
            ActMode::Sample
        };
        attack.perturb(&o, mode, &mut rng, &mut d);
        out.extend_from_slice(&d);
    }
    out
}

#[test]
fn save_then_load_reproduces_perturbations_and_bad_checkpoints_fail() {
    let dir = tempfile::tempdir().unwrap();
    let budget = Budget::new(0.3, Norm::L2);
    let sa_config = SaRlConfig {
        budget: budget.clone(),
        ppo: tiny_ppo(),
    };
    let pa_config = PaAdConfig {
        budget: budget.clone(),
        ppo: tiny_ppo(),
        ..PaAdConfig::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut sa = SaRlAttack::new(OBS, sa_config.clone(), 1).unwrap();
    let mut pa = PaAdAttack::new(victim(), pa_config.clone(), 2).unwrap();
    run(
        &mut sa,
        &mut Toy::new(1),
        100,
        ActMode::Sample,
        true,
        &mut rng,
    );
    run(
        &mut pa,
        &mut Toy::new(1),
        100,
        ActMode::Sample,
        true,
        &mut rng,
    );
    let sa_dir = dir.path().join("sa");
    let pa_dir = dir.path().join("pa");
    std::fs::create_dir_all(&sa_dir).unwrap();
    std::fs::create_dir_all(&pa_dir).unwrap();
    sa.save(&sa_dir).unwrap();
    pa.save(&pa_dir).unwrap();

    let mut sa2 = SaRlAttack::new(OBS, sa_config.clone(), 99).unwrap();
    let mut pa2 = PaAdAttack::new(victim(), pa_config.clone(), 98).unwrap();
    assert_ne!(
        perturbations(&mut sa),
        perturbations(&mut sa2),
        "different seeds differ before loading"
    );
    sa2.load(&sa_dir).unwrap();
    pa2.load(&pa_dir).unwrap();
    assert_eq!(perturbations(&mut sa), perturbations(&mut sa2));
    assert_eq!(perturbations(&mut pa), perturbations(&mut pa2));
    assert_eq!(sa2.num_updates(), sa.num_updates());
    assert_eq!(pa2.num_updates(), 3);

    // Training on after a load continues identically (optimiser state restored).
    let mut r1 = ChaCha8Rng::seed_from_u64(5);
    let mut r2 = ChaCha8Rng::seed_from_u64(5);
    let mut sa3 = SaRlAttack::new(OBS, sa_config.clone(), 7).unwrap();
    sa3.load(&sa_dir).unwrap();
    let mut sa4 = SaRlAttack::new(OBS, sa_config.clone(), 8).unwrap();
    sa4.load(&sa_dir).unwrap();
    run(
        &mut sa3,
        &mut Toy::new(4),
        64,
        ActMode::Sample,
        true,
        &mut r1,
    );
    run(
        &mut sa4,
        &mut Toy::new(4),
        64,
        ActMode::Sample,
        true,
        &mut r2,
    );
    assert_eq!(perturbations(&mut sa3), perturbations(&mut sa4));

    // Wrong attack, wrong config, missing and corrupt files are typed errors; nothing changes.
    let before = perturbations(&mut sa2);
    assert!(matches!(
        sa2.load(&pa_dir),
        Err(AdversaryError::Checkpoint { .. })
    ));
    std::fs::copy(
        pa_dir.join("pa_ad_attack.safetensors"),
        sa_dir.join("sa_rl_attack.safetensors"),
    )
    .unwrap();
    assert!(matches!(
        sa2.load(&sa_dir),
        Err(AdversaryError::Metadata { .. })
    ));
    let mut other = SaRlAttack::new(
        OBS,
        SaRlConfig {
            budget: Budget::new(0.5, Norm::L2),
            ppo: tiny_ppo(),
        },
        1,
    )
    .unwrap();
    sa.save(&sa_dir).unwrap();
    assert!(matches!(
        other.load(&sa_dir),
        Err(AdversaryError::Metadata { .. })
    ));
    std::fs::write(sa_dir.join("sa_rl_attack.safetensors"), b"not a checkpoint").unwrap();
    assert!(matches!(
        sa2.load(&sa_dir),
        Err(AdversaryError::Checkpoint { .. })
    ));
    assert_eq!(perturbations(&mut sa2), before);
}
