//! Suite `adversary`: one inner Adam step of π_α and one outer (meta-gradient) step of h_ω at
//! the official batch of 2048 observations, exact (per-sample f(s) by a forward-mode pass) and as
//! coded (batch mean), with the official network sizes (obs 39, action 4, 3×256 networks).

use super::{Record, Sampling, median_ms, with_threads};
use adversary::{BattleAttack, BattleConfig, GaussianActor, Intention, LookAhead, OuterGradient};
use anyhow::Result;
use autodiff::{Init, Mlp, MlpConfig, Tensor};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

const SUITE: &str = "adversary";
const OBS: usize = 39;
const ACT: usize = 4;
const BATCH: usize = 2048;

struct Setup {
    victim: GaussianActor<f32>,
    intention_actor: GaussianActor<f32>,
    critics: [Mlp<f32>; 2],
    obs: Tensor<f32>,
    noise: Vec<f32>,
}

fn setup() -> Setup {
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut q = MlpConfig::relu(OBS + ACT, 256, 3, 1);
    q.init = Init::Orthogonal { gain: 1.0 };
    Setup {
        victim: GaussianActor::new("victim", OBS, ACT, 256, 3, [-5.0, 2.0], &mut rng),
        intention_actor: GaussianActor::new("intention", OBS, ACT, 256, 3, [-5.0, 2.0], &mut rng),
        critics: [
            Mlp::new("q1", q.clone(), &mut rng),
            Mlp::new("q2", q, &mut rng),
        ],
        obs: Tensor::randn(&[BATCH, OBS], &mut rng),
        noise: Tensor::<f32>::randn(&[BATCH * OBS], &mut rng).into_vec(),
    }
}

pub fn run(threads: &[usize], s: Sampling) -> Result<Vec<Record>> {
    let mut out = Vec::new();
    let few = Sampling {
        warmup: s.warmup.min(3),
        samples: s.samples.min(11),
    };
    for &t in threads {
        let (inner, exact, official) = with_threads(t, || -> Result<(f64, f64, f64)> {
            let st = setup();
            let intention = Intention {
                actor: &st.intention_actor,
                critics: [&st.critics[0], &st.critics[1]],
                temp: 0.1,
            };
            let mut attack = BattleAttack::new(OBS, BattleConfig::default(), 1)?;
            let mut err = None;
            let inner = median_ms(few, 1, || {
                if let Err(e) = attack.inner_step(&st.victim, intention, &st.obs, 0) {
                    err = Some(e);
                }
            });
            let exact = median_ms(few, 1, || {
                if let Err(e) =
                    attack.outer_step(&st.victim, intention, &st.obs, &st.noise, None, 0)
                {
                    err = Some(e);
                }
            });
            let official_config = BattleConfig {
                outer_gradient: OuterGradient::BatchMean,
                look_ahead: LookAhead::InnerSteps,
                ..BattleConfig::default()
            };
            let mut official_attack = BattleAttack::new(OBS, official_config, 1)?;
            let old = official_attack.attacker().params().clone();
            let official = median_ms(few, 1, || {
                if let Err(e) = official_attack.outer_step(
                    &st.victim,
                    intention,
                    &st.obs,
                    &st.noise,
                    Some(&old),
                    0,
                ) {
                    err = Some(e);
                }
            });
            if let Some(e) = err {
                return Err(e.into());
            }
            Ok((inner, exact, official))
        })??;
        out.push(Record::timing(SUITE, "inner_step_b2048", t, inner, None));
        out.push(Record::timing(SUITE, "outer_step_b2048", t, exact, None));
        out.push(Record::timing(
            SUITE,
            "outer_step_b2048_official",
            t,
            official,
            None,
        ));
        out.push(Record::value(
            SUITE,
            "outer_step_exact_over_official",
            t,
            exact / official,
            "ratio",
        ));
    }
    Ok(out)
}
