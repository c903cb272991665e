//! The Adam update kernel, compiled for the widest vector unit the CPU has, and the
//! flush-denormals guard it runs under.

use crate::float::Float;

/// The per-step scalars of one Adam update, computed once in f64 and cast to `T` (as PyTorch
/// passes Python floats to its kernels).
#[derive(Clone, Copy)]
pub(super) struct AdamScalars<T> {
    /// `1 − β₁`, the `lerp_` weight.
    pub(super) w1: T,
    /// `1 − (1 − β₁)`, the complement used for large lerp weights.
    pub(super) w1c: T,
    pub(super) beta2: T,
    pub(super) one_minus_beta2: T,
    /// `√(1 − β₂ᵗ)`.
    pub(super) bc2_sqrt: T,
    pub(super) eps: T,
    /// `−η / (1 − β₁ᵗ)`.
    pub(super) neg_step_size: T,
    /// λ for L2 decay.
    pub(super) l2: T,
    /// `1 − ηλ` for decoupled decay.
    pub(super) decay: T,
}

/// One Adam update of a parameter tensor, `torch.optim.adam._single_tensor_adam` element-wise:
/// `exp_avg.lerp_(g, 1−β₁)`, `exp_avg_sq.mul_(β₂).addcmul_(g, g, value=1−β₂)`,
/// `denom = sqrt(exp_avg_sq) / √bc₂ + ε`, `p.addcdiv_(exp_avg, denom, value=−step_size)`.
/// `WD`: 0 none, 1 L2 (`g + λp`), 2 decoupled (`p ← p(1 − ηλ)` first). `SMALL_W`: torch's lerp
/// branch for a weight below ½ (`m + w(g − m)`, else `g − (g − m)(1 − w)`).
#[inline(always)]
fn adam_kernel<T: Float, const WD: u8, const SMALL_W: bool>(
    p: &mut [T],
    g: &[T],
    m: &mut [T],
    v: &mut [T],
    s: AdamScalars<T>,
) {
    let n = p.len();
    let (g, m, v) = (&g[..n], &mut m[..n], &mut v[..n]);
    for i in 0..n {
        let mut pi = p[i];
        let mut gi = g[i];
        if WD == 1 {
            gi += s.l2 * pi;
        } else if WD == 2 {
            pi *= s.decay;
        }
        let mi = if SMALL_W {
            m[i] + s.w1 * (gi - m[i])
        } else {
            gi - (gi - m[i]) * s.w1c
        };
        let vi = v[i] * s.beta2 + s.one_minus_beta2 * gi * gi;
        let denom = vi.sqrt() / s.bc2_sqrt + s.eps;
        m[i] = mi;
        v[i] = vi;
        p[i] = pi + s.neg_step_size * mi / denom;
    }
}

/// [`adam_kernel`] compiled for the widest vector unit the CPU has. The kernel has no fused
/// operations, so every width computes the same bits.
#[inline(always)]
pub(super) fn adam_dispatch<T: Float, const WD: u8, const SMALL_W: bool>(
    p: &mut [T],
    g: &[T],
    m: &mut [T],
    v: &mut [T],
    s: AdamScalars<T>,
) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F.
            return unsafe { adam_kernel_avx512::<T, WD, SMALL_W>(p, g, m, v, s) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2.
            return unsafe { adam_kernel_avx2::<T, WD, SMALL_W>(p, g, m, v, s) };
        }
    }
    adam_kernel::<T, WD, SMALL_W>(p, g, m, v, s)
}

/// [`adam_kernel`] compiled with a target feature enabled (callers check the CPU has it).
macro_rules! adam_kernel_with {
    ($name:ident, $feature:literal) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $feature)]
        unsafe fn $name<T: Float, const WD: u8, const SMALL_W: bool>(
            p: &mut [T],
            g: &[T],
            m: &mut [T],
            v: &mut [T],
            s: AdamScalars<T>,
        ) {
            adam_kernel::<T, WD, SMALL_W>(p, g, m, v, s)
        }
    };
}
adam_kernel_with!(adam_kernel_avx512, "avx512f");
adam_kernel_with!(adam_kernel_avx2, "avx2");

/// While alive, the current thread's SSE/AVX unit flushes subnormal results to zero and reads
/// subnormal inputs as zero (MXCSR FTZ and DAZ); dropping it restores the previous mode.
///
/// Adam's moments decay geometrically, so a weight whose gradient has gone to zero spends about
/// 150 steps with subnormal `exp_avg` and `exp_avg_sq`, and each operation on a subnormal costs
/// a microcode assist (about 8× the whole update measured on the reference machine). Flushed,
/// those moments become exactly zero instead: the update they would have made is below
/// 1.2e-38 · lr / ε relative, far under one ulp of any weight. torch keeps subnormals.
pub(super) struct FlushDenormals {
    #[cfg(target_arch = "x86_64")]
    saved: u32,
}

impl FlushDenormals {
    #[inline]
    pub(super) fn new() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            const FTZ_DAZ: u32 = (1 << 15) | (1 << 6);
            let mut saved: u32 = 0;
            // SAFETY: stmxcsr/ldmxcsr read and write the calling thread's MXCSR from a valid,
            // aligned u32; only the FTZ and DAZ bits change.
            unsafe {
                std::arch::asm!("stmxcsr [{}]", in(reg) &mut saved, options(nostack));
                let flushed = saved | FTZ_DAZ;
                std::arch::asm!("ldmxcsr [{}]", in(reg) &flushed, options(nostack));
            }
            FlushDenormals { saved }
        }
        #[cfg(not(target_arch = "x86_64"))]
        FlushDenormals {}
    }
}

impl Drop for FlushDenormals {
    #[inline]
    fn drop(&mut self) {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: restores the MXCSR value read in `new` on this thread.
        unsafe {
            std::arch::asm!("ldmxcsr [{}]", in(reg) &self.saved, options(nostack));
        }
    }
}
