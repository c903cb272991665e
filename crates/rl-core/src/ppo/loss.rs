//! The two PPO losses on the tape ([PPO] eq. (7) and the ATLA value loss), and the
//! minibatch statistics around them.

use autodiff::Var;

use super::ADV_NORM_EPS;

// ALGO LOGIC: the two PPO losses, on the tape.

/// \[PPO\] eq. (7), negated for minimisation: L^CLIP = mean_i max(−A_i·r_i, −A_i·clip(r_i, 1−ε,
/// 1+ε)) with r_i = π_θ(a_i|s_i)/π_θ_old(a_i|s_i) (CleanRL `pg_loss`). `ratio` and
/// `advantages` are `[n]`; the result is a scalar.
pub fn clipped_surrogate_loss<'t>(
    ratio: Var<'t, f32>,
    advantages: Var<'t, f32>,
    clip_coef: f32,
) -> Var<'t, f32> {
    let pg_loss1 = -(advantages * ratio);
    let pg_loss2 = -(advantages * ratio.clamp(1.0 - clip_coef, 1.0 + clip_coef));
    pg_loss1.maximum(pg_loss2).mean()
}

/// The value loss of the ATLA code (`steps.py::value_loss_gae`): with clipping,
/// mean_i m_i·max((V_i − R_i)², (V_old,i + clip(V_i − V_old,i, ±c) − R_i)²) / Σ m_i, else the
/// masked mean of (V_i − R_i)²; R = A + V_old is the GAE target, m the value mask (1 = used).
/// All inputs `[n]`, result scalar. (CleanRL multiplies by ½; see [`PpoConfig::vf_coef`](super::PpoConfig::vf_coef).)
pub fn clipped_value_loss<'t>(
    new_value: Var<'t, f32>,
    old_value: Var<'t, f32>,
    returns: Var<'t, f32>,
    mask: &[f32],
    clip: Option<f32>,
) -> Var<'t, f32> {
    let v_loss_unclipped = (new_value - returns).square();
    let per_sample = match clip {
        Some(c) => {
            let v_clipped = old_value + (new_value - old_value).clamp(-c, c);
            v_loss_unclipped.maximum((v_clipped - returns).square())
        }
        None => v_loss_unclipped,
    };
    let count = mask.iter().map(|&m| f64::from(m)).sum::<f64>().max(1.0);
    let tape = new_value.tape();
    let mask = tape.constant_slice(mask, &[mask.len()]);
    (per_sample * mask).sum().scale((1.0 / count) as f32)
}

/// Per-minibatch advantage normalisation (ATLA `steps.py`, CleanRL `norm_adv`):
/// `out = (A − mean)/(std + 1e-8)` with PyTorch's unbiased std (0 for one sample), or a copy.
pub(super) fn normalize_advantages(advantages: &[f32], normalize: bool, out: &mut Vec<f32>) {
    out.clear();
    out.extend_from_slice(advantages);
    let n = advantages.len();
    if !normalize || n == 0 {
        return;
    }
    let mean = advantages.iter().map(|&a| f64::from(a)).sum::<f64>() / n as f64;
    let var = if n > 1 {
        advantages
            .iter()
            .map(|&a| (f64::from(a) - mean).powi(2))
            .sum::<f64>()
            / (n - 1) as f64
    } else {
        0.0
    };
    let denom = var.sqrt() + ADV_NORM_EPS;
    out.iter_mut()
        .for_each(|a| *a = ((f64::from(*a) - mean) / denom) as f32);
}

/// 1 − Var(y − ŷ)/Var(y) (NaN if Var(y) = 0), CleanRL's `explained_var`; two passes in f64,
/// no allocation.
pub(super) fn explained_variance(pred: &[f32], target: &[f32]) -> f64 {
    let n = target.len() as f64;
    let pairs = || {
        target
            .iter()
            .zip(pred)
            .map(|(&y, &p)| (f64::from(y), f64::from(p)))
    };
    let (mean_y, mean_d) = pairs().fold((0.0, 0.0), |(a, b), (y, p)| (a + y / n, b + (y - p) / n));
    let (var_y, var_d) = pairs().fold((0.0, 0.0), |(a, b), (y, p)| {
        (
            a + (y - mean_y).powi(2) / n,
            b + (y - p - mean_d).powi(2) / n,
        )
    });
    if var_y == 0.0 {
        f64::NAN
    } else {
        1.0 - var_d / var_y
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ppo::test_util::assert_close;
    use autodiff::{Tape, Tensor};

    #[test]
    fn clipped_surrogate_matches_hand_computation() {
        // ε = 0.2, n = 5; per sample max(−A·r, −A·clip(r, 0.8, 1.2)) and ∂/∂r (then ÷ 5):
        // r=0.5, A= 1: max(−0.5, −0.8) = −0.5 (unclipped)  ∂ = −A = −1
        // r=1.0, A=−1: max( 1.0,  1.0) =  1.0              ∂ = −A =  1
        // r=1.5, A= 2: max(−3.0, −2.4) = −2.4 (clipped)    ∂ = 0
        // r=1.1, A=−2: max( 2.2,  2.2) =  2.2 (inside)     ∂ = −A =  2
        // r=0.5, A=−1: max( 0.5,  0.8) =  0.8 (clipped)    ∂ = 0
        // mean = (−0.5 + 1 − 2.4 + 2.2 + 0.8)/5 = 0.22
        let tape = Tape::<f32>::new();
        let ratio = tape.variable(&Tensor::from_vec(vec![0.5, 1.0, 1.5, 1.1, 0.5], &[5]).unwrap());
        let adv = tape.constant_slice(&[1.0, -1.0, 2.0, -2.0, -1.0], &[5]);
        let loss = clipped_surrogate_loss(ratio, adv, 0.2);
        assert_close(loss.item(), 0.22, "loss");
        loss.backward();
        let g = ratio.grad().unwrap();
        for (i, (&g, w)) in g.data().iter().zip([-0.2, 0.2, 0.0, 0.4, 0.0]).enumerate() {
            assert_close(g, w, &format!("grad {i}"));
        }
    }

    #[test]
    fn clipped_value_loss_matches_hand_computation() {
        // V = (1, 2, 0), V_old = (0.5, 1, 0.1), R = (1.5, 1.5, 1), c = 0.2:
        // i0: (1 − 1.5)² = 0.25 vs (0.5 + 0.2 − 1.5)² = 0.64 → 0.64 (clipped, ∂ = 0)
        // i1: (2 − 1.5)² = 0.25 vs (1 + 0.2 − 1.5)² = 0.09 → 0.25 (∂ = 2·0.5 = 1)
        // i2: (0 − 1)² = 1 vs (0.1 − 0.1 − 1)² = 1 → 1 (inside the clip, ∂ = 2·(−1) = −2)
        let new_v = [1.0, 2.0, 0.0];
        let run = |mask: &[f32], clip: Option<f32>| {
            let tape = Tape::<f32>::new();
            let v = tape.variable(&Tensor::from_vec(new_v.to_vec(), &[3]).unwrap());
            let old = tape.constant_slice(&[0.5, 1.0, 0.1], &[3]);
            let ret = tape.constant_slice(&[1.5, 1.5, 1.0], &[3]);
            let loss = clipped_value_loss(v, old, ret, mask, clip);
            loss.backward();
            (loss.item(), v.grad().unwrap().into_vec())
        };
        let (loss, grad) = run(&[1.0; 3], Some(0.2));
        assert_close(loss, (0.64 + 0.25 + 1.0) / 3.0, "clipped");
        for (g, w) in grad.iter().zip([0.0, 1.0 / 3.0, -2.0 / 3.0]) {
            assert_close(*g, w, "clipped grad");
        }
        // The ATLA mask drops sample 1 and averages over the two others.
        let (loss, grad) = run(&[1.0, 0.0, 1.0], Some(0.2));
        assert_close(loss, (0.64 + 1.0) / 2.0, "masked");
        assert_close(grad[1], 0.0, "masked grad");
        let (loss, _) = run(&[1.0; 3], None);
        assert_close(loss, (0.25 + 0.25 + 1.0) / 3.0, "unclipped");
    }

    #[test]
    fn advantages_are_normalised_with_the_unbiased_std() {
        let mut out = Vec::new();
        // mean 2, unbiased var ((1 + 0 + 1)/2) = 1
        normalize_advantages(&[1.0, 2.0, 3.0], true, &mut out);
        for (g, w) in out.iter().zip([-1.0, 0.0, 1.0]) {
            assert_close(*g, w, "normalised");
        }
        normalize_advantages(&[1.0, 2.0, 3.0], false, &mut out);
        assert_eq!(out, [1.0, 2.0, 3.0]);
        normalize_advantages(&[5.0], true, &mut out);
        assert_eq!(out, [0.0]);
    }

    #[test]
    fn explained_variance_is_one_for_perfect_and_zero_for_mean_predictions() {
        assert!((explained_variance(&[1.0, 2.0, 3.0], &[1.0, 2.0, 3.0]) - 1.0).abs() < 1e-12);
        assert!(explained_variance(&[2.0, 2.0, 2.0], &[1.0, 2.0, 3.0]).abs() < 1e-12);
        assert!(explained_variance(&[0.0, 1.0], &[1.0, 1.0]).is_nan());
    }
}
