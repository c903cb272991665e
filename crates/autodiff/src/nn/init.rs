//! Parameter initialisers, following `torch.nn.init` and PyTorch's default `nn.Linear` init.
//!
//! Weights use PyTorch's layout `[out_features, in_features]`, so a weight row is one output unit.

use crate::float::Float;
use crate::tensor::Tensor;
use faer::Mat;
use rand::Rng;
use rand_distr::{Distribution, Normal, StandardNormal, Uniform};
use serde::{Deserialize, Serialize};

/// The `a` of `kaiming_uniform_(weight, a=math.sqrt(5))` in `nn.Linear.reset_parameters`.
pub const TORCH_LINEAR_KAIMING_A: f64 = 2.236_067_977_499_79; // √5

/// How the weight of a linear layer is initialised; each variant implies a [`BiasInit`]
/// ([`Init::bias_init`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum Init {
    /// `orthogonal_(weight, gain)` with a zero bias: pytorch_sac's `utils.weight_init`
    /// (`orthogonal_(m.weight.data); m.bias.data.fill_(0.0)`) with gain 1, CleanRL's `layer_init`
    /// with gain √2 or 0.01.
    Orthogonal {
        /// The factor every entry is scaled by.
        gain: f64,
    },
    /// PyTorch's `nn.Linear.reset_parameters`: weight and bias U(−1/√fan_in, 1/√fan_in).
    #[default]
    TorchDefault,
}

/// How the bias of a linear layer is initialised.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum BiasInit {
    /// All zeros.
    #[default]
    Zeros,
    /// Every entry the same value (CleanRL's `bias_const`).
    Constant {
        /// The value.
        value: f64,
    },
    /// PyTorch's `nn.Linear` default: U(−1/√fan_in, 1/√fan_in) (zeros when `fan_in` is 0).
    TorchDefault,
}

impl Init {
    /// The bias policy that goes with this weight init: zeros for [`Init::Orthogonal`], PyTorch's
    /// uniform for [`Init::TorchDefault`].
    pub fn bias_init(&self) -> BiasInit {
        match self {
            Init::Orthogonal { .. } => BiasInit::Zeros,
            Init::TorchDefault => BiasInit::TorchDefault,
        }
    }

    /// A weight `[out_features, in_features]` drawn from this init.
    pub fn weight<T: Float, R: Rng + ?Sized>(
        &self,
        out_features: usize,
        in_features: usize,
        rng: &mut R,
    ) -> Tensor<T> {
        match *self {
            Init::Orthogonal { gain } => orthogonal(out_features, in_features, gain, rng),
            Init::TorchDefault => torch_linear_weight(out_features, in_features, rng),
        }
    }
}

impl BiasInit {
    /// A bias `[out_features]` for a layer with `in_features` inputs.
    pub fn bias<T: Float, R: Rng + ?Sized>(
        &self,
        out_features: usize,
        in_features: usize,
        rng: &mut R,
    ) -> Tensor<T> {
        match *self {
            BiasInit::Zeros => zeros(&[out_features]),
            BiasInit::Constant { value } => constant(&[out_features], value),
            BiasInit::TorchDefault => torch_linear_bias(out_features, in_features, rng),
        }
    }
}

/// The weight `[out, in]` and bias `[out]` of a linear layer, drawn with `init` and its bias
/// policy [`Init::bias_init`]. The weight is drawn first, then the bias, as PyTorch does.
pub fn init_linear<T: Float, R: Rng + ?Sized>(
    init: Init,
    out_features: usize,
    in_features: usize,
    rng: &mut R,
) -> (Tensor<T>, Tensor<T>) {
    init_linear_with_bias(init, init.bias_init(), out_features, in_features, rng)
}

/// Like [`init_linear`] with an explicit bias policy (e.g. CleanRL's `layer_init(std, bias_const)`).
pub fn init_linear_with_bias<T: Float, R: Rng + ?Sized>(
    init: Init,
    bias: BiasInit,
    out_features: usize,
    in_features: usize,
    rng: &mut R,
) -> (Tensor<T>, Tensor<T>) {
    let w = init.weight(out_features, in_features, rng);
    let b = bias.bias(out_features, in_features, rng);
    (w, b)
}

/// A `rows × cols` (semi-)orthogonal matrix scaled by `gain`, as `torch.nn.init.orthogonal_`:
/// draw a `rows × cols` standard-normal matrix (row-major), transpose it if `rows < cols`, take
/// its thin QR, multiply Q's columns by `sign(diag R)`, transpose back and scale.
///
/// Rows are orthonormal (`W Wᵀ = gain² I`) when `rows ≤ cols`, columns (`Wᵀ W = gain² I`) when
/// `rows ≥ cols`. The factorisation runs in f64 whatever `T` is.
pub fn orthogonal<T: Float, R: Rng + ?Sized>(
    rows: usize,
    cols: usize,
    gain: f64,
    rng: &mut R,
) -> Tensor<T> {
    if rows == 0 || cols == 0 {
        // torch returns an empty tensor untouched.
        return Tensor::zeros(&[rows, cols]);
    }
    let flat: Vec<f64> = (0..rows * cols)
        .map(|_| StandardNormal.sample(rng))
        .collect();
    let wide = rows < cols;
    // `a` is the matrix factored: m × n with m ≥ n.
    let (m, n) = if wide { (cols, rows) } else { (rows, cols) };
    let a = Mat::<f64>::from_fn(m, n, |i, j| {
        if wide {
            flat[j * cols + i] // flattened.t_()
        } else {
            flat[i * cols + j]
        }
    });
    let qr = a.qr();
    let q = qr.compute_thin_Q();
    let r = qr.thin_R();
    // `ph = d.sign()`, torch's sign (0 for 0).
    let signs: Vec<f64> = (0..n)
        .map(|j| {
            let d = r[(j, j)];
            if d > 0.0 {
                1.0
            } else if d < 0.0 {
                -1.0
            } else {
                0.0
            }
        })
        .collect();
    let mut out = Vec::with_capacity(rows * cols);
    for i in 0..rows {
        for j in 0..cols {
            // Entry (i, j) of the result: q[i, j] tall, q[j, i] wide (the transpose back).
            let (qi, qj) = if wide { (j, i) } else { (i, j) };
            out.push(T::from_f64(gain * q[(qi, qj)] * signs[qj]));
        }
    }
    Tensor::from_shape_vec([rows, cols].into(), out)
}

/// `torch.nn.init.kaiming_uniform_` with `mode="fan_in"`, `nonlinearity="leaky_relu"`: U(−b, b)
/// with `b = gain·√(3 / fan_in)`, `gain = √(2 / (1 + a²))`, for a weight `[out, in]`
/// (`fan_in = in_features`; zeros when it is 0).
pub fn kaiming_uniform<T: Float, R: Rng + ?Sized>(
    out_features: usize,
    in_features: usize,
    a: f64,
    rng: &mut R,
) -> Tensor<T> {
    if in_features == 0 {
        return zeros(&[out_features, in_features]);
    }
    let gain = (2.0 / (1.0 + a * a)).sqrt();
    let bound = gain * (3.0 / in_features as f64).sqrt();
    uniform(&[out_features, in_features], -bound, bound, rng)
}

/// PyTorch's default `nn.Linear` weight `[out, in]`: `kaiming_uniform_(w, a=√5)`, which is
/// U(−1/√fan_in, 1/√fan_in).
pub fn torch_linear_weight<T: Float, R: Rng + ?Sized>(
    out_features: usize,
    in_features: usize,
    rng: &mut R,
) -> Tensor<T> {
    kaiming_uniform(out_features, in_features, TORCH_LINEAR_KAIMING_A, rng)
}

/// PyTorch's default `nn.Linear` bias `[out]`: U(−1/√fan_in, 1/√fan_in), zeros when `fan_in` is 0.
pub fn torch_linear_bias<T: Float, R: Rng + ?Sized>(
    out_features: usize,
    in_features: usize,
    rng: &mut R,
) -> Tensor<T> {
    let bound = if in_features > 0 {
        1.0 / (in_features as f64).sqrt()
    } else {
        0.0
    };
    uniform(&[out_features], -bound, bound, rng)
}

/// All zeros.
#[track_caller]
pub fn zeros<T: Float>(dims: &[usize]) -> Tensor<T> {
    Tensor::zeros(dims)
}

/// Every entry `value`.
#[track_caller]
pub fn constant<T: Float>(dims: &[usize], value: f64) -> Tensor<T> {
    Tensor::full(dims, T::from_f64(value))
}

/// Independent entries uniform in `[low, high)` (every entry `low` when `low == high`).
///
/// # Panics
/// If `low > high` or either bound is not finite.
#[track_caller]
pub fn uniform<T: Float, R: Rng + ?Sized>(
    dims: &[usize],
    low: f64,
    high: f64,
    rng: &mut R,
) -> Tensor<T> {
    assert!(
        low.is_finite() && high.is_finite() && low <= high,
        "uniform: bounds [{low}, {high}) must be finite with low <= high"
    );
    if low == high {
        return constant(dims, low);
    }
    let dist = Uniform::new(low, high).expect("checked bounds");
    let n: usize = dims.iter().product();
    let data = (0..n).map(|_| T::from_f64(dist.sample(rng))).collect();
    Tensor::from_shape_vec(dims.into(), data)
}

/// Independent entries from N(mean, std²).
///
/// # Panics
/// If `std` is negative or not finite, or `mean` is not finite.
#[track_caller]
pub fn normal<T: Float, R: Rng + ?Sized>(
    dims: &[usize],
    mean: f64,
    std: f64,
    rng: &mut R,
) -> Tensor<T> {
    assert!(
        mean.is_finite() && std.is_finite() && std >= 0.0,
        "normal: mean {mean} and std {std} must be finite with std >= 0"
    );
    let dist = Normal::new(mean, std).expect("checked parameters");
    let n: usize = dims.iter().product();
    let data = (0..n).map(|_| T::from_f64(dist.sample(rng))).collect();
    Tensor::from_shape_vec(dims.into(), data)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// max |(A Aᵀ)ᵢⱼ − c·δᵢⱼ| for a row-major `rows × cols` matrix (rows as vectors).
    fn row_gram_error(a: &[f64], rows: usize, cols: usize, c: f64) -> f64 {
        let mut err: f64 = 0.0;
        for i in 0..rows {
            for k in 0..rows {
                let dot: f64 = (0..cols).map(|j| a[i * cols + j] * a[k * cols + j]).sum();
                let target = if i == k { c } else { 0.0 };
                err = err.max((dot - target).abs());
            }
        }
        err
    }

    fn transpose(a: &[f64], rows: usize, cols: usize) -> Vec<f64> {
        let mut t = vec![0.0; a.len()];
        for i in 0..rows {
            for j in 0..cols {
                t[j * rows + i] = a[i * cols + j];
            }
        }
        t
    }

    #[test]
    fn orthogonal_tall_square_and_wide() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        for &(rows, cols) in &[(16, 5), (7, 7), (4, 39), (256, 39), (1, 8), (8, 1)] {
            let w = orthogonal::<f64, _>(rows, cols, 1.0, &mut rng);
            assert_eq!(w.dims(), &[rows, cols]);
            let d = w.data();
            if rows >= cols {
                // Wᵀ W = I: the columns are orthonormal.
                let wt = transpose(d, rows, cols);
                assert!(
                    row_gram_error(&wt, cols, rows, 1.0) < 1e-10,
                    "{rows}x{cols}"
                );
            }
            if rows <= cols {
                assert!(row_gram_error(d, rows, cols, 1.0) < 1e-10, "{rows}x{cols}");
            }
        }
    }

    #[test]
    fn orthogonal_gain_scales() {
        let w1 = orthogonal::<f64, _>(6, 10, 1.0, &mut ChaCha8Rng::seed_from_u64(3));
        let w2 = orthogonal::<f64, _>(6, 10, 2.5, &mut ChaCha8Rng::seed_from_u64(3));
        for (a, b) in w1.data().iter().zip(w2.data()) {
            assert!((2.5 * a - b).abs() < 1e-14);
        }
        assert!(row_gram_error(w2.data(), 6, 10, 6.25) < 1e-10);
        // f32 stays orthogonal to f32 precision.
        let w = orthogonal::<f32, _>(32, 8, 2f64.sqrt(), &mut ChaCha8Rng::seed_from_u64(4));
        let wt = transpose(&w.cast::<f64>().into_vec(), 32, 8);
        assert!(row_gram_error(&wt, 8, 32, 2.0) < 1e-5);
    }

    #[test]
    fn orthogonal_sign_convention_matches_torch() {
        // With Q's columns multiplied by sign(diag R), R' = diag(s) R has a positive diagonal,
        // so A = Q' R' with R'ᵢᵢ > 0: the first column of W is A's first column normalised.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let flat: Vec<f64> = (0..12).map(|_| StandardNormal.sample(&mut rng)).collect();
        let w = orthogonal::<f64, _>(4, 3, 1.0, &mut ChaCha8Rng::seed_from_u64(11));
        let norm: f64 = (0..4).map(|i| flat[i * 3].powi(2)).sum::<f64>().sqrt();
        for i in 0..4 {
            assert!((w.data()[i * 3] - flat[i * 3] / norm).abs() < 1e-12);
        }
    }

    #[test]
    fn torch_default_bounds() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let (w, b) = init_linear::<f64, _>(Init::TorchDefault, 64, 25, &mut rng);
        assert_eq!(w.dims(), &[64, 25]);
        assert_eq!(b.dims(), &[64]);
        let bound = 1.0 / 5.0;
        assert!(w.data().iter().all(|v| v.abs() <= bound));
        assert!(b.data().iter().all(|v| v.abs() <= bound));
        // The spread uses the whole interval (max of 1600 uniforms is near the bound).
        let max = w.data().iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(max > 0.95 * bound);
        let (w0, b0) = init_linear::<f32, _>(Init::TorchDefault, 3, 0, &mut rng);
        assert_eq!(w0.dims(), &[3, 0]);
        assert_eq!(b0.data(), &[0.0; 3]);
    }

    #[test]
    fn kaiming_bound_formula() {
        // a = √5 gives gain √(1/3) and bound 1/√fan_in.
        let a = TORCH_LINEAR_KAIMING_A;
        let gain = (2.0 / (1.0 + a * a)).sqrt();
        assert!((gain * (3.0f64 / 49.0).sqrt() - 1.0 / 7.0).abs() < 1e-15);
        let w = kaiming_uniform::<f64, _>(10, 49, 0.0, &mut ChaCha8Rng::seed_from_u64(2));
        let relu_bound = (6.0f64 / 49.0).sqrt();
        assert!(w.data().iter().all(|v| v.abs() <= relu_bound));
    }

    #[test]
    fn orthogonal_init_zero_bias_and_serde() {
        let init = Init::Orthogonal { gain: 1.0 };
        let (w, b) = init_linear::<f32, _>(init, 8, 4, &mut ChaCha8Rng::seed_from_u64(5));
        assert_eq!(w.dims(), &[8, 4]);
        assert_eq!(b.data(), &[0.0; 8]);
        let (_, b) = init_linear_with_bias::<f32, _>(
            init,
            BiasInit::Constant { value: 0.5 },
            2,
            4,
            &mut ChaCha8Rng::seed_from_u64(5),
        );
        assert_eq!(b.data(), &[0.5, 0.5]);
        assert_eq!(
            serde_json::to_string(&init).unwrap(),
            r#"{"orthogonal":{"gain":1.0}}"#
        );
        assert_eq!(
            serde_json::to_string(&Init::TorchDefault).unwrap(),
            r#""torch_default""#
        );
        let back: Init = serde_json::from_str(r#"{"orthogonal":{"gain":0.01}}"#).unwrap();
        assert_eq!(back, Init::Orthogonal { gain: 0.01 });
        assert!(serde_json::from_str::<Init>(r#"{"orthogonal":{"gain":1,"x":2}}"#).is_err());
    }

    #[test]
    fn helpers() {
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        assert_eq!(constant::<f64>(&[2], 3.0).data(), &[3.0, 3.0]);
        assert_eq!(zeros::<f32>(&[2, 2]).data(), &[0.0; 4]);
        assert_eq!(
            uniform::<f64, _>(&[2], 1.0, 1.0, &mut rng).data(),
            &[1.0, 1.0]
        );
        let u = uniform::<f64, _>(&[1000], -2.0, 3.0, &mut rng);
        assert!(u.data().iter().all(|&v| (-2.0..3.0).contains(&v)));
        let n = normal::<f64, _>(&[4000], 1.0, 0.5, &mut rng);
        let mean = n.data().iter().sum::<f64>() / 4000.0;
        let var = n.data().iter().map(|v| (v - mean).powi(2)).sum::<f64>() / 4000.0;
        assert!((mean - 1.0).abs() < 0.05 && (var.sqrt() - 0.5).abs() < 0.05);
    }
}
