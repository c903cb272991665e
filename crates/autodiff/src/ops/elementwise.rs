//! Element-wise ops: unary functions, broadcasting binary ops and affine maps, each with its
//! forward pass, vector–Jacobian product (reverse) and Jacobian–vector product (forward).

use crate::float::Float;
use crate::op::{BinaryOp, Op, UnaryOp, sigmoid};
use crate::reverse::Grads;
use crate::shape::{MAX_RANK, Shape};
use crate::tape::{Acc, Node, Var};
use std::ops::{Add, Div, Mul, Neg, Sub};

// ---------------------------------------------------------------- unary

impl<T: Float> UnaryOp<T> {
    /// f(x).
    #[inline(always)]
    pub(crate) fn f(self, x: T) -> T {
        match self {
            UnaryOp::Exp => x.exp(),
            UnaryOp::Log => x.ln(),
            UnaryOp::Log1p => x.ln_1p(),
            UnaryOp::Sqrt => x.sqrt(),
            UnaryOp::Square => x * x,
            UnaryOp::Pow(p) => x.powf(p),
            UnaryOp::Tanh => x.tanh(),
            UnaryOp::Relu => x.max(T::ZERO),
            UnaryOp::LeakyRelu(s) => {
                if x > T::ZERO {
                    x
                } else {
                    s * x
                }
            }
            UnaryOp::Sigmoid => sigmoid(x),
            // softplus(x) = max(x, 0) + ln(1 + e^{−|x|}), exact and overflow-free.
            UnaryOp::Softplus => x.max(T::ZERO) + (-x.abs()).exp().ln_1p(),
            UnaryOp::Abs => x.abs(),
            UnaryOp::Clamp(lo, hi) => x.max(lo).min(hi),
            UnaryOp::GeluTanh => gelu_tanh(x),
        }
    }

    /// f'(x), given x and y = f(x).
    #[inline(always)]
    pub(crate) fn df(self, x: T, y: T) -> T {
        let half = T::from_f64(0.5);
        match self {
            UnaryOp::Exp => y,
            UnaryOp::Log => T::ONE / x,
            UnaryOp::Log1p => T::ONE / (T::ONE + x),
            UnaryOp::Sqrt => half / y,
            UnaryOp::Square => x + x,
            UnaryOp::Pow(p) => p * x.powf(p - T::ONE),
            UnaryOp::Tanh => T::ONE - y * y,
            UnaryOp::Relu => {
                if x > T::ZERO {
                    T::ONE
                } else {
                    T::ZERO
                }
            }
            UnaryOp::LeakyRelu(s) => {
                if x > T::ZERO {
                    T::ONE
                } else {
                    s
                }
            }
            UnaryOp::Sigmoid => y * (T::ONE - y),
            UnaryOp::Softplus => sigmoid(x),
            UnaryOp::Abs => {
                if x > T::ZERO {
                    T::ONE
                } else if x < T::ZERO {
                    -T::ONE
                } else {
                    T::ZERO
                }
            }
            // PyTorch passes the gradient where lo ≤ x ≤ hi.
            UnaryOp::Clamp(lo, hi) => {
                if x >= lo && x <= hi {
                    T::ONE
                } else {
                    T::ZERO
                }
            }
            // d/dx ½x(1 + tanh u) = ½(1 + tanh u) + ½x(1 − tanh²u)·u'(x).
            UnaryOp::GeluTanh => {
                let (c, a) = (T::from_f64(GELU_C), T::from_f64(GELU_A));
                let th = (c * (x + a * x * x * x)).tanh();
                let du = c * (T::ONE + T::from_f64(3.0) * a * x * x);
                half * (T::ONE + th) + half * x * (T::ONE - th * th) * du
            }
        }
    }
}

/// ½x(1 + tanh(√(2/π)(x + 0.044715x³))): GPT-2's `gelu_new`, the tape-free form of
/// [`Var::gelu_tanh`].
#[inline(always)]
pub fn gelu_tanh<T: Float>(x: T) -> T {
    let u = T::from_f64(GELU_C) * (x + T::from_f64(GELU_A) * x * x * x);
    T::from_f64(0.5) * x * (T::ONE + u.tanh())
}

/// √(2/π), the scale inside GPT-2's `gelu_new`.
const GELU_C: f64 = 0.797_884_560_802_865_4;
/// The cubic coefficient of `gelu_new`.
const GELU_A: f64 = 0.044_715;

impl<'t, T: Float> Var<'t, T> {
    fn unary(self, f: UnaryOp<T>) -> Var<'t, T> {
        let shape = self.shape();
        let x = self.id;
        self.tape
            .record(Op::Unary { x, f }, shape, &[x], |inner, out| {
                let xs = &inner.nodes[x as usize].value;
                for (o, &v) in out.iter_mut().zip(xs) {
                    *o = f.f(v);
                }
            })
    }

    /// eˣ
    pub fn exp(self) -> Self {
        self.unary(UnaryOp::Exp)
    }
    /// ln x
    pub fn log(self) -> Self {
        self.unary(UnaryOp::Log)
    }
    /// ln(1 + x)
    pub fn log1p(self) -> Self {
        self.unary(UnaryOp::Log1p)
    }
    /// √x
    pub fn sqrt(self) -> Self {
        self.unary(UnaryOp::Sqrt)
    }
    /// x²
    pub fn square(self) -> Self {
        self.unary(UnaryOp::Square)
    }
    /// xᵖ for a constant exponent.
    pub fn powf(self, p: T) -> Self {
        self.unary(UnaryOp::Pow(p))
    }
    /// tanh x
    pub fn tanh(self) -> Self {
        self.unary(UnaryOp::Tanh)
    }
    /// max(x, 0)
    pub fn relu(self) -> Self {
        self.unary(UnaryOp::Relu)
    }
    /// x for x > 0, `slope`·x otherwise.
    pub fn leaky_relu(self, slope: T) -> Self {
        self.unary(UnaryOp::LeakyRelu(slope))
    }
    /// The logistic sigmoid.
    pub fn sigmoid(self) -> Self {
        self.unary(UnaryOp::Sigmoid)
    }
    /// ln(1 + eˣ), computed stably.
    pub fn softplus(self) -> Self {
        self.unary(UnaryOp::Softplus)
    }
    /// |x|
    pub fn abs(self) -> Self {
        self.unary(UnaryOp::Abs)
    }
    /// min(max(x, lo), hi)
    pub fn clamp(self, lo: T, hi: T) -> Self {
        self.unary(UnaryOp::Clamp(lo, hi))
    }
    /// GELU in the tanh approximation GPT-2 uses (Hugging Face's `gelu_new`, PyTorch's
    /// `gelu(approximate="tanh")`): ½x(1 + tanh(√(2/π)(x + 0.044715x³))).
    pub fn gelu_tanh(self) -> Self {
        self.unary(UnaryOp::GeluTanh)
    }
}

pub(crate) fn unary_vjp<T: Float>(
    ctx: &mut Grads<'_, T>,
    out: &Node<T>,
    g: &[T],
    x: u32,
    f: UnaryOp<T>,
) {
    let nodes = ctx.nodes;
    let xs = &nodes[x as usize].value;
    if let Some((gx, acc)) = ctx.slot(x) {
        for i in 0..g.len() {
            acc.put(&mut gx[i], g[i] * f.df(xs[i], out.value[i]));
        }
    }
}

pub(crate) fn unary_jvp<T: Float>(nodes: &[Node<T>], x: u32, f: UnaryOp<T>, y: &[T], t: &mut [T]) {
    let n = &nodes[x as usize];
    let tx = n.tangent.as_deref().unwrap_or_default();
    for i in 0..t.len() {
        t[i] = f.df(n.value[i], y[i]) * tx[i];
    }
}

// ---------------------------------------------------------------- broadcasting

/// Index mapping from a broadcast output to its two operands.
pub(crate) struct Bcast {
    dims: [usize; MAX_RANK],
    sa: [usize; MAX_RANK],
    sb: [usize; MAX_RANK],
}

impl Bcast {
    pub(crate) fn new(a: Shape, b: Shape, out: Shape) -> Bcast {
        Bcast {
            dims: out.padded(),
            sa: a.broadcast_strides(),
            sb: b.broadcast_strides(),
        }
    }

    /// Calls `f(out_index, a_index, b_index)` for every output element in row-major order.
    #[inline(always)]
    pub(crate) fn for_each(&self, mut f: impl FnMut(usize, usize, usize)) {
        let [d0, d1, d2, d3] = self.dims;
        let (sa, sb) = (self.sa, self.sb);
        let mut o = 0;
        for i0 in 0..d0 {
            for i1 in 0..d1 {
                for i2 in 0..d2 {
                    let ba = i0 * sa[0] + i1 * sa[1] + i2 * sa[2];
                    let bb = i0 * sb[0] + i1 * sb[1] + i2 * sb[2];
                    for i3 in 0..d3 {
                        f(o, ba + i3 * sa[3], bb + i3 * sb[3]);
                        o += 1;
                    }
                }
            }
        }
    }
}

// ---------------------------------------------------------------- binary

impl BinaryOp {
    #[inline(always)]
    pub(crate) fn f<T: Float>(self, a: T, b: T) -> T {
        match self {
            BinaryOp::Add => a + b,
            BinaryOp::Sub => a - b,
            BinaryOp::Mul => a * b,
            BinaryOp::Div => a / b,
            BinaryOp::Minimum => a.min(b),
            BinaryOp::Maximum => a.max(b),
        }
    }

    /// (∂f/∂a, ∂f/∂b) at (a, b).
    #[inline(always)]
    pub(crate) fn partials<T: Float>(self, a: T, b: T) -> (T, T) {
        let half = T::from_f64(0.5);
        match self {
            BinaryOp::Add => (T::ONE, T::ONE),
            BinaryOp::Sub => (T::ONE, -T::ONE),
            BinaryOp::Mul => (b, a),
            BinaryOp::Div => (T::ONE / b, -a / (b * b)),
            BinaryOp::Minimum => {
                if a < b {
                    (T::ONE, T::ZERO)
                } else if a > b {
                    (T::ZERO, T::ONE)
                } else {
                    (half, half)
                }
            }
            BinaryOp::Maximum => {
                if a > b {
                    (T::ONE, T::ZERO)
                } else if a < b {
                    (T::ZERO, T::ONE)
                } else {
                    (half, half)
                }
            }
        }
    }
}

impl<'t, T: Float> Var<'t, T> {
    /// f(a, b) element-wise with NumPy broadcasting (panics on incompatible shapes).
    #[track_caller]
    fn binary(self, other: Var<'t, T>, f: BinaryOp) -> Var<'t, T> {
        assert!(
            std::ptr::eq(self.tape, other.tape),
            "{f:?}: vars from different tapes"
        );
        let (sa, sb) = (self.shape(), other.shape());
        let shape = Shape::broadcast(sa, sb)
            .unwrap_or_else(|| panic!("{f:?}: shapes {sa} and {sb} do not broadcast"));
        let (a, b) = (self.id, other.id);
        self.tape
            .record(Op::Binary { a, b, f }, shape, &[a, b], |inner, out| {
                let (av, bv) = (
                    &inner.nodes[a as usize].value,
                    &inner.nodes[b as usize].value,
                );
                if sa == sb {
                    for ((o, &x), &y) in out.iter_mut().zip(av).zip(bv) {
                        *o = f.f(x, y);
                    }
                } else {
                    Bcast::new(sa, sb, shape).for_each(|o, ia, ib| out[o] = f.f(av[ia], bv[ib]));
                }
            })
    }

    /// min(a, b) element-wise, broadcasting.
    #[track_caller]
    pub fn minimum(self, other: Var<'t, T>) -> Self {
        self.binary(other, BinaryOp::Minimum)
    }

    /// max(a, b) element-wise, broadcasting.
    #[track_caller]
    pub fn maximum(self, other: Var<'t, T>) -> Self {
        self.binary(other, BinaryOp::Maximum)
    }

    /// scale·x + shift.
    pub fn affine(self, scale: T, shift: T) -> Self {
        let shape = self.shape();
        let x = self.id;
        self.tape
            .record(Op::Affine { x, scale }, shape, &[x], |inner, out| {
                for (o, &v) in out.iter_mut().zip(&inner.nodes[x as usize].value) {
                    *o = scale * v + shift;
                }
            })
    }

    /// scale·x.
    pub fn scale(self, scale: T) -> Self {
        self.affine(scale, T::ZERO)
    }
}

pub(crate) fn binary_vjp<T: Float>(
    ctx: &mut Grads<'_, T>,
    out: &Node<T>,
    g: &[T],
    a: u32,
    b: u32,
    f: BinaryOp,
) {
    let nodes = ctx.nodes;
    let (na, nb) = (&nodes[a as usize], &nodes[b as usize]);
    let (av, bv) = (&na.value, &nb.value);
    let same = na.shape == nb.shape;
    let bc = Bcast::new(na.shape, nb.shape, out.shape);
    if let Some((ga, acc)) = ctx.slot(a) {
        if same {
            for i in 0..g.len() {
                acc.put(&mut ga[i], g[i] * f.partials(av[i], bv[i]).0);
            }
        } else {
            if acc == Acc::Replace {
                ga.iter_mut().for_each(|v| *v = T::ZERO);
            }
            bc.for_each(|o, ia, ib| ga[ia] += g[o] * f.partials(av[ia], bv[ib]).0);
        }
    }
    if let Some((gb, acc)) = ctx.slot(b) {
        if same {
            for i in 0..g.len() {
                acc.put(&mut gb[i], g[i] * f.partials(av[i], bv[i]).1);
            }
        } else {
            if acc == Acc::Replace {
                gb.iter_mut().for_each(|v| *v = T::ZERO);
            }
            bc.for_each(|o, ia, ib| gb[ib] += g[o] * f.partials(av[ia], bv[ib]).1);
        }
    }
}

pub(crate) fn binary_jvp<T: Float>(
    nodes: &[Node<T>],
    out_shape: Shape,
    a: u32,
    b: u32,
    f: BinaryOp,
    t: &mut [T],
) {
    let (na, nb) = (&nodes[a as usize], &nodes[b as usize]);
    let zero = T::ZERO;
    Bcast::new(na.shape, nb.shape, out_shape).for_each(|o, ia, ib| {
        let (da, db) = f.partials(na.value[ia], nb.value[ib]);
        let ta = na.tangent.as_ref().map_or(zero, |t| t[ia]);
        let tb = nb.tangent.as_ref().map_or(zero, |t| t[ib]);
        t[o] = da * ta + db * tb;
    });
}

pub(crate) fn affine_vjp<T: Float>(ctx: &mut Grads<'_, T>, g: &[T], x: u32, scale: T) {
    if let Some((gx, acc)) = ctx.slot(x) {
        for i in 0..g.len() {
            acc.put(&mut gx[i], scale * g[i]);
        }
    }
}

pub(crate) fn affine_jvp<T: Float>(nodes: &[Node<T>], x: u32, scale: T, t: &mut [T]) {
    let tx = nodes[x as usize].tangent.as_deref().unwrap_or_default();
    for i in 0..t.len() {
        t[i] = scale * tx[i];
    }
}

// ---------------------------------------------------------------- operators

macro_rules! var_binop {
    ($tr:ident, $m:ident, $op:expr) => {
        impl<'t, T: Float> $tr<Var<'t, T>> for Var<'t, T> {
            type Output = Var<'t, T>;
            #[track_caller]
            fn $m(self, rhs: Var<'t, T>) -> Var<'t, T> {
                self.binary(rhs, $op)
            }
        }
    };
}
var_binop!(Add, add, BinaryOp::Add);
var_binop!(Sub, sub, BinaryOp::Sub);
var_binop!(Mul, mul, BinaryOp::Mul);
var_binop!(Div, div, BinaryOp::Div);

impl<'t, T: Float> Neg for Var<'t, T> {
    type Output = Var<'t, T>;
    fn neg(self) -> Var<'t, T> {
        self.affine(-T::ONE, T::ZERO)
    }
}

impl<'t, T: Float> Add<T> for Var<'t, T> {
    type Output = Var<'t, T>;
    fn add(self, c: T) -> Var<'t, T> {
        self.affine(T::ONE, c)
    }
}

impl<'t, T: Float> Sub<T> for Var<'t, T> {
    type Output = Var<'t, T>;
    fn sub(self, c: T) -> Var<'t, T> {
        self.affine(T::ONE, -c)
    }
}

impl<'t, T: Float> Mul<T> for Var<'t, T> {
    type Output = Var<'t, T>;
    fn mul(self, c: T) -> Var<'t, T> {
        self.affine(c, T::ZERO)
    }
}

impl<'t, T: Float> Div<T> for Var<'t, T> {
    type Output = Var<'t, T>;
    fn div(self, c: T) -> Var<'t, T> {
        self.affine(T::ONE / c, T::ZERO)
    }
}

macro_rules! scalar_lhs {
    ($t:ty) => {
        impl<'t> Add<Var<'t, $t>> for $t {
            type Output = Var<'t, $t>;
            fn add(self, v: Var<'t, $t>) -> Var<'t, $t> {
                v.affine(1.0, self)
            }
        }
        impl<'t> Sub<Var<'t, $t>> for $t {
            type Output = Var<'t, $t>;
            fn sub(self, v: Var<'t, $t>) -> Var<'t, $t> {
                v.affine(-1.0, self)
            }
        }
        impl<'t> Mul<Var<'t, $t>> for $t {
            type Output = Var<'t, $t>;
            fn mul(self, v: Var<'t, $t>) -> Var<'t, $t> {
                v.affine(self, 0.0)
            }
        }
        impl<'t> Div<Var<'t, $t>> for $t {
            type Output = Var<'t, $t>;
            fn div(self, v: Var<'t, $t>) -> Var<'t, $t> {
                v.powf(-1.0).affine(self, 0.0)
            }
        }
    };
}
scalar_lhs!(f32);
scalar_lhs!(f64);
