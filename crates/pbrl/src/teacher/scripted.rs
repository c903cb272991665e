//! The B-Pref simulated teacher, scripted (perfectly rational) with the default config.

use super::{Teacher, TeacherConfig, TeacherContext};
use crate::error::Result;
use crate::preference::{Answer, QueryBatch};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

/// The B-Pref simulated teacher (scripted when its config is the default).
#[derive(Clone, Debug, PartialEq)]
pub struct ScriptedTeacher {
    config: TeacherConfig,
}

impl ScriptedTeacher {
    /// A teacher with `config` (validated).
    pub fn new(config: TeacherConfig) -> Result<ScriptedTeacher> {
        config.validate()?;
        Ok(ScriptedTeacher { config })
    }

    /// The configuration.
    pub fn config(&self) -> &TeacherConfig {
        &self.config
    }

    /// The myopic return Σ_t γ^(T−1−t)·r_t of a segment (γ = 1: the plain sum).
    pub fn discounted_return(&self, rewards: &[f64]) -> f64 {
        let t = rewards.len();
        rewards
            .iter()
            .enumerate()
            .map(|(i, r)| r * self.config.gamma.powi((t - 1 - i) as i32))
            .sum()
    }
}

impl Teacher for ScriptedTeacher {
    fn answer(
        &mut self,
        batch: &QueryBatch,
        ctx: &TeacherContext,
        rng: &mut ChaCha8Rng,
    ) -> Result<Vec<Answer>> {
        let c = &self.config;
        let (thres_skip, thres_equal) = c.thresholds(ctx);
        let mut out = Vec::with_capacity(batch.len());
        for i in 0..batch.len() {
            let q = batch.query(i);
            let [r0, r1] = batch.returns(i);
            // 1. skip: only pairs where some segment is good enough get a label.
            // As coded, the filter runs only when the threshold is positive (`if thres_skip > 0`).
            if thres_skip > 0.0 && r0.max(r1) <= thres_skip {
                out.push(Answer::Skip);
                continue;
            }
            // 2. equal, on the undiscounted sums.
            let equal = (r0 - r1).abs() < thres_equal;
            // 3. myopia.
            let (d0, d1) = (
                self.discounted_return(q.reward[0]),
                self.discounted_return(q.reward[1]),
            );
            // 4.-5. rational label y = 1[R̃⁰ < R̃¹] (ties → σ⁰), or Boltzmann-rational.
            let mut prefer1 = if c.beta > 0.0 {
                let p1 = 1.0 / (1.0 + (-c.beta * (d1 - d0)).exp());
                rng.random::<f64>() < p1
            } else {
                d0 < d1
            };
            // 6. mistake: flip with probability ε (`rand <= eps`).
            if c.eps_mistake > 0.0 && rng.random::<f64>() <= c.eps_mistake {
                prefer1 = !prefer1;
            }
            // 7. equal overrides.
            out.push(if equal {
                Answer::Equal
            } else if prefer1 {
                Answer::Prefer1
            } else {
                Answer::Prefer0
            });
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::super::ThresholdSchedule;
    use super::super::test_util::batch_from_returns;
    use super::*;
    use rand::SeedableRng;

    fn run(config: TeacherConfig, b: &QueryBatch, ctx: TeacherContext, seed: u64) -> Vec<Answer> {
        let mut t = ScriptedTeacher::new(config).unwrap();
        t.answer(b, &ctx, &mut ChaCha8Rng::seed_from_u64(seed))
            .unwrap()
    }

    fn rational(b: &QueryBatch, i: usize) -> Answer {
        let [r0, r1] = b.returns(i);
        if r0 < r1 {
            Answer::Prefer1
        } else {
            Answer::Prefer0
        }
    }

    #[test]
    fn scripted_prefers_larger_return() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let b = batch_from_returns(&mut rng, 500, 10, 1.0);
        let a = run(TeacherConfig::scripted(), &b, TeacherContext::default(), 0);
        for (i, ai) in a.iter().enumerate() {
            assert_eq!(*ai, rational(&b, i));
        }
    }

    #[test]
    fn mistake_rate_is_eps_within_3_sigma() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let n = 20_000;
        let b = batch_from_returns(&mut rng, n, 5, 1.0);
        let eps = 0.1;
        let a = run(
            TeacherConfig {
                eps_mistake: eps,
                ..TeacherConfig::default()
            },
            &b,
            TeacherContext::default(),
            2,
        );
        let flips = (0..n).filter(|&i| a[i] != rational(&b, i)).count() as f64;
        let sigma = (n as f64 * eps * (1.0 - eps)).sqrt();
        assert!(
            (flips - n as f64 * eps).abs() < 3.0 * sigma,
            "flips {flips}"
        );
    }

    #[test]
    fn boltzmann_matches_sigmoid_of_beta_delta() {
        // Pairs in bins of ΔR; the empirical P[σ¹] in each bin must match σ(β·ΔR) within 3σ.
        let beta = 2.0;
        let n_per = 4000;
        let mut b = QueryBatch::new(1, 1, 1);
        let deltas = [-2.0, -0.5, 0.0, 0.3, 1.0, 2.5];
        for (k, &d) in deltas.iter().enumerate() {
            for j in 0..n_per {
                b.obs[0].push(0.0);
                b.obs[1].push(0.0);
                b.act[0].push(0.0);
                b.act[1].push(0.0);
                b.reward[0].push(0.1);
                b.reward[1].push(0.1 + d);
                b.ids.push((k * n_per + j) as u64);
            }
        }
        let a = run(
            TeacherConfig {
                beta,
                ..TeacherConfig::default()
            },
            &b,
            TeacherContext::default(),
            3,
        );
        for (k, &d) in deltas.iter().enumerate() {
            let p = 1.0 / (1.0 + (-beta * d).exp());
            let got = a[k * n_per..(k + 1) * n_per]
                .iter()
                .filter(|&&x| x == Answer::Prefer1)
                .count() as f64;
            let sigma = (n_per as f64 * p * (1.0 - p)).sqrt();
            assert!(
                (got - n_per as f64 * p).abs() < 3.0 * sigma + 1.0,
                "Δ={d}: {got} vs {}",
                n_per as f64 * p
            );
        }
    }

    #[test]
    fn myopic_weights_later_steps() {
        // σ⁰ is good early, σ¹ good late: equal sums, so γ < 1 must prefer σ¹ and γ = 1 σ⁰ (tie).
        let mut b = QueryBatch::new(4, 1, 1);
        b.obs = [vec![0.0; 4], vec![0.0; 4]];
        b.act = [vec![0.0; 4], vec![0.0; 4]];
        b.reward = [vec![1.0, 0.0, 0.0, 0.0], vec![0.0, 0.0, 0.0, 1.0]];
        b.ids = vec![0];
        let t = ScriptedTeacher::new(TeacherConfig {
            gamma: 0.9,
            ..TeacherConfig::default()
        })
        .unwrap();
        assert!((t.discounted_return(&b.reward[0]) - 0.9f64.powi(3)).abs() < 1e-12);
        assert_eq!(
            run(t.config().clone(), &b, TeacherContext::default(), 0),
            vec![Answer::Prefer1]
        );
        assert_eq!(
            run(TeacherConfig::default(), &b, TeacherContext::default(), 0),
            vec![Answer::Prefer0]
        );
    }

    #[test]
    fn skip_and_equal_thresholds() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let b = batch_from_returns(&mut rng, 2000, 4, 1.0);
        let ctx = TeacherContext {
            round: 0,
            margin: 10.0,
        };
        let (es, ee) = (0.1, 0.05);
        let config = TeacherConfig {
            eps_skip: es,
            eps_equal: ee,
            ..TeacherConfig::default()
        };
        let a = run(config.clone(), &b, ctx, 5);
        let (mut skipped, mut equal) = (0, 0);
        for (i, ai) in a.iter().enumerate() {
            let [r0, r1] = b.returns(i);
            let expect = if r0.max(r1) <= 10.0 * es {
                skipped += 1;
                Answer::Skip
            } else if (r0 - r1).abs() < 10.0 * ee {
                equal += 1;
                Answer::Equal
            } else {
                rational(&b, i)
            };
            assert_eq!(*ai, expect, "pair {i}");
        }
        assert!(skipped > 100 && equal > 20, "{skipped} {equal}");
        // As coded, later rounds square ε.
        let coded = TeacherConfig {
            threshold_schedule: ThresholdSchedule::AsCoded,
            ..config
        };
        assert_eq!(
            coded.thresholds(&TeacherContext {
                round: 1,
                margin: 10.0
            }),
            (10.0 * es * es, 10.0 * ee * ee)
        );
        assert_eq!(coded.thresholds(&ctx), (10.0 * es, 10.0 * ee));
    }
}
