//! Meta-World v2's reward utilities (`reward_utils.py`, a copy of dm_control's): the `tolerance`
//! bump with its long-tail and Gaussian sigmoids, and the Hamacher product.

/// Shape of the fall-off of [`tolerance`] outside its bounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sigmoid {
    /// `1 / ((d·√(1/v − 1))² + 1)`: heavy tail, `1/(9d² + 1)` for `v = 0.1`.
    LongTail,
    /// `exp(−½ (d·√(−2 ln v))²)`: `10^(−d²)` for `v = 0.1`.
    Gaussian,
}

/// `value_at_margin` of every tolerance call in Meta-World v2.
pub const VALUE_AT_MARGIN: f64 = 0.1;

/// dm_control's `tolerance(x, bounds=(lo, hi), margin, sigmoid, value_at_margin=0.1)`:
/// `1` for `lo ≤ x ≤ hi`; outside, `0` if `margin == 0`, else the sigmoid of the distance to the
/// nearest bound divided by `margin`, so that it equals `0.1` at one margin from the bounds.
pub fn tolerance(x: f64, lo: f64, hi: f64, margin: f64, sigmoid: Sigmoid) -> f64 {
    if (lo..=hi).contains(&x) {
        return 1.0;
    }
    if margin <= 0.0 {
        return 0.0;
    }
    let d = if x < lo { lo - x } else { x - hi } / margin;
    let v = VALUE_AT_MARGIN;
    match sigmoid {
        Sigmoid::LongTail => {
            let s = d * (1.0 / v - 1.0).sqrt();
            1.0 / (s * s + 1.0)
        }
        Sigmoid::Gaussian => {
            let s = d * (-2.0 * v.ln()).sqrt();
            (-0.5 * s * s).exp()
        }
    }
}

/// The Hamacher t-norm `ab / (a + b − ab)` (`0` where the denominator is `0`), a soft AND of two
/// values in `[0, 1]`. Inputs are clamped into `[0, 1]` (Meta-World raises instead; every caller
/// here passes values already in range).
pub fn hamacher_product(a: f64, b: f64) -> f64 {
    let (a, b) = (a.clamp(0.0, 1.0), b.clamp(0.0, 1.0));
    let denom = a + b - a * b;
    if denom > 0.0 { a * b / denom } else { 0.0 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tolerance_inside_bounds_is_one() {
        for x in [0.0, 0.005, 0.01] {
            assert_eq!(tolerance(x, 0.0, 0.01, 0.3, Sigmoid::LongTail), 1.0);
            assert_eq!(tolerance(x, 0.0, 0.01, 0.3, Sigmoid::Gaussian), 1.0);
        }
        assert_eq!(tolerance(0.5, 0.0, 0.01, 0.0, Sigmoid::LongTail), 0.0);
    }

    #[test]
    fn tolerance_matches_hand_computed_values() {
        // Long tail: d = (0.31 − 0.01)/0.3 = 1 ⇒ 1/(9 + 1) = 0.1 at exactly one margin.
        assert!((tolerance(0.31, 0.0, 0.01, 0.3, Sigmoid::LongTail) - 0.1).abs() < 1e-12);
        // d = 0.5 ⇒ 1/(9/4 + 1) = 4/13.
        let v = tolerance(0.16, 0.0, 0.01, 0.3, Sigmoid::LongTail);
        assert!((v - 4.0 / 13.0).abs() < 1e-12, "{v}");
        // Below the lower bound: d = (0.2 − 0.1)/0.05 = 2 ⇒ 1/37.
        let v = tolerance(0.1, 0.2, 0.3, 0.05, Sigmoid::LongTail);
        assert!((v - 1.0 / 37.0).abs() < 1e-12, "{v}");
        // Gaussian: 10^(−d²); d = 1 ⇒ 0.1, d = 0.5 ⇒ 10^(−1/4), d = 2 ⇒ 1e−4.
        assert!((tolerance(0.31, 0.0, 0.01, 0.3, Sigmoid::Gaussian) - 0.1).abs() < 1e-12);
        let v = tolerance(0.16, 0.0, 0.01, 0.3, Sigmoid::Gaussian);
        assert!((v - 10f64.powf(-0.25)).abs() < 1e-12, "{v}");
        let v = tolerance(0.61, 0.0, 0.01, 0.3, Sigmoid::Gaussian);
        assert!((v - 1e-4).abs() < 1e-15, "{v}");
    }

    #[test]
    fn hamacher_matches_hand_computed_values() {
        assert_eq!(hamacher_product(0.0, 0.0), 0.0);
        assert_eq!(hamacher_product(1.0, 0.7), 0.7);
        assert_eq!(hamacher_product(0.0, 0.7), 0.0);
        // 0.25 / (1 − 0.25) = 1/3.
        assert!((hamacher_product(0.5, 0.5) - 1.0 / 3.0).abs() < 1e-15);
        // 0.08 / (0.2 + 0.4 − 0.08) = 0.08/0.52.
        assert!((hamacher_product(0.2, 0.4) - 0.08 / 0.52).abs() < 1e-15);
    }
}
