//! Dense kernels: faer products on row-major buffers with a per-product thread choice, and a
//! runtime-dispatched matrix–vector kernel for batch-1 inference (no tape, no allocation).

use crate::float::Float;
use crate::tape::Acc;
use faer::{MatMut, MatRef, Par};
use std::sync::atomic::{AtomicU8, Ordering};

pub use crate::ops::elementwise::gelu_tanh;
pub use crate::ops::rowwise::layer_norm_row;

/// How the dense kernels pick their instructions.
///
/// `Native` uses the widest the CPU has: AVX-512 for faer's large products and the batch-1
/// kernel where present, else AVX2. `Portable` uses the AVX2+FMA kernels on every CPU that has
/// them, so the same seed and thread count give the same bits on an AVX-512 and an AVX2-only
/// machine (everything else — the small products, element-wise ops, Adam — already runs the
/// same instructions on both). Set it with [`set_kernel_mode`] or the environment variable
/// `BATTLE_KERNELS=portable` (read once, at the first product).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KernelMode {
    /// The widest instructions the CPU has.
    Native,
    /// AVX2+FMA on every CPU that has them (the result does not depend on AVX-512).
    Portable,
}

/// 0: not yet read from the environment; 1: native; 2: portable.
static MODE: AtomicU8 = AtomicU8::new(0);

/// The kernel mode in force (see [`KernelMode`]).
pub fn kernel_mode() -> KernelMode {
    match MODE.load(Ordering::Relaxed) {
        1 => KernelMode::Native,
        2 => KernelMode::Portable,
        _ => {
            let mode = match std::env::var("BATTLE_KERNELS").as_deref() {
                Ok("portable") => KernelMode::Portable,
                _ => KernelMode::Native,
            };
            set_kernel_mode(mode);
            mode
        }
    }
}

/// Sets the kernel mode for the whole process (before the run: switching modes mid-run changes
/// its numbers).
pub fn set_kernel_mode(mode: KernelMode) {
    let v = match mode {
        KernelMode::Native => 1,
        KernelMode::Portable => 2,
    };
    MODE.store(v, Ordering::Relaxed);
}

/// The instruction set the dense kernels run in the current mode: `avx512`, `avx2` or `generic`
/// (for a run's provenance).
pub fn simd_level() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        let avx2 = std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma");
        if kernel_mode() == KernelMode::Native && std::arch::is_x86_feature_detected!("avx512f") {
            return "avx512";
        }
        if avx2 {
            return "avx2";
        }
    }
    "generic"
}

/// Products below this many FLOPs run on one thread: splitting them costs more than it gains
/// (docs/perf-anchors.md §4: two threads only pay on the 256×256 layers).
pub const PAR_MIN_FLOP: usize = 30_000_000;
/// Products with any dimension below this run on one thread (narrow layers lose with two).
pub const PAR_MIN_DIM: usize = 64;

/// How many threads an m×k by k×n product is split over: the current rayon pool's size for
/// large, wide products, else 1.
pub fn gemm_parts(m: usize, n: usize, k: usize) -> usize {
    let threads = rayon::current_num_threads();
    if threads <= 1 || 2 * m * n * k < PAR_MIN_FLOP || m.min(n).min(k) < PAR_MIN_DIM {
        1
    } else {
        threads.min(m / (PAR_MIN_DIM / 2)).max(1)
    }
}

/// A row-major `rows × cols` buffer as a faer view, transposed if `trans` (the operands of
/// [`gemm`]).
#[inline]
pub fn view<T: Float>(data: &[T], rows: usize, cols: usize, trans: bool) -> MatRef<'_, T> {
    let m = MatRef::from_row_major_slice(data, rows, cols);
    if trans { m.transpose() } else { m }
}

/// A row-major `rows × cols` buffer as a mutable faer view.
#[inline]
pub(crate) fn view_mut<T: Float>(data: &mut [T], rows: usize, cols: usize) -> MatMut<'_, T> {
    MatMut::from_row_major_slice_mut(data, rows, cols)
}

/// dst (m×n, row-major) ← lhs · rhs (or += with `accumulate`), for faer views of any strides.
///
/// Large products are split by rows of dst over the threads of the current rayon pool, each part
/// a sequential faer product (no allocation, and every element is summed in the same order
/// whatever the thread count).
#[inline]
pub fn gemm<T: Float>(
    dst: &mut [T],
    m: usize,
    n: usize,
    accumulate: bool,
    lhs: MatRef<'_, T>,
    rhs: MatRef<'_, T>,
) {
    let acc = if accumulate { Acc::Add } else { Acc::Replace };
    gemm_acc(dst, m, n, acc, lhs, rhs)
}

#[inline]
pub(crate) fn gemm_acc<T: Float>(
    dst: &mut [T],
    m: usize,
    n: usize,
    acc: Acc,
    lhs: MatRef<'_, T>,
    rhs: MatRef<'_, T>,
) {
    debug_assert_eq!(lhs.nrows(), m);
    debug_assert_eq!(rhs.ncols(), n);
    let k = lhs.ncols();
    if k == 0 {
        if acc == Acc::Replace {
            dst.iter_mut().for_each(|v| *v = T::ZERO);
        }
        return;
    }
    split_rows(
        view_mut(dst, m, n),
        acc.faer(),
        lhs,
        rhs,
        gemm_parts(m, n, k),
    );
}

fn split_rows<T: Float>(
    mut dst: MatMut<'_, T>,
    acc: faer::Accum,
    lhs: MatRef<'_, T>,
    rhs: MatRef<'_, T>,
    parts: usize,
) {
    if parts <= 1 {
        #[cfg(target_arch = "x86_64")]
        if kernel_mode() == KernelMode::Portable && portable::gemm(dst.as_mut(), acc, lhs, rhs) {
            return;
        }
        faer::linalg::matmul::matmul(dst, acc, lhs, rhs, T::ONE, Par::Seq);
        return;
    }
    let m = dst.nrows();
    let left = parts / 2;
    // Split at a multiple of 16 rows so both halves keep full micro-kernel tiles.
    let h = (m * left / parts).next_multiple_of(16).min(m);
    let (d0, d1) = dst.split_at_row_mut(h);
    let (l0, l1) = lhs.split_at_row(h);
    rayon::join(
        || split_rows(d0, acc, l0, rhs, left),
        || split_rows(d1, acc, l1, rhs, parts - left),
    );
}

/// y\[o\] = Σᵢ W\[o, i\]·x\[i\] for a row-major `W` of shape [out, in] (y has `out` entries).
///
/// For `f32` on x86-64 this dispatches at run time to AVX-512 or AVX2+FMA kernels where the CPU
/// has them; otherwise (and for `f64`) it runs a portable multi-accumulator loop.
#[inline]
pub fn gemv_rows<T: Float>(w: &[T], x: &[T], y: &mut [T]) {
    let cols = x.len();
    assert_eq!(
        w.len(),
        cols * y.len(),
        "gemv_rows: W has {} values for {}×{}",
        w.len(),
        y.len(),
        cols
    );
    if cols == 0 {
        y.iter_mut().for_each(|v| *v = T::ZERO);
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>() {
        // SAFETY: T is f32, so the slices have identical layouts.
        let (w32, x32, y32) = unsafe {
            (
                std::slice::from_raw_parts(w.as_ptr().cast::<f32>(), w.len()),
                std::slice::from_raw_parts(x.as_ptr().cast::<f32>(), x.len()),
                std::slice::from_raw_parts_mut(y.as_mut_ptr().cast::<f32>(), y.len()),
            )
        };
        if kernel_mode() == KernelMode::Native && std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports AVX-512F.
            return unsafe { x86::gemv_f32_avx512(w32, x32, y32) };
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports AVX2 and FMA.
            return unsafe { x86::gemv_f32_avx2(w32, x32, y32) };
        }
    }
    gemv_generic(w, x, y)
}

/// The portable mode's large products: the kernels faer itself runs there, with the AVX2
/// instruction set whatever the CPU has. faer sends a product to them when it has more than
/// 16³ multiply-adds and is no matrix–vector product or rank-1 update; the others take paths
/// that never use AVX-512 and stay with faer.
#[cfg(target_arch = "x86_64")]
mod portable {
    use super::Float;
    use faer::{MatMut, MatRef};
    use private_gemm_x86::{Accum, DType, DstKind, IType, InstrSet};

    /// dst ← lhs·rhs (or +=) with faer's AVX2 kernels; `false` where faer would not use them
    /// (or the CPU lacks AVX2/FMA), and nothing was done.
    pub(super) fn gemm<T: Float>(
        dst: MatMut<'_, T>,
        acc: faer::Accum,
        lhs: MatRef<'_, T>,
        rhs: MatRef<'_, T>,
    ) -> bool {
        let (m, n, k) = (dst.nrows(), dst.ncols(), lhs.ncols());
        let dtype = if std::any::TypeId::of::<T>() == std::any::TypeId::of::<f32>() {
            DType::F32
        } else if std::any::TypeId::of::<T>() == std::any::TypeId::of::<f64>() {
            DType::F64
        } else {
            return false;
        };
        let avx2 = std::arch::is_x86_feature_detected!("avx2")
            && std::arch::is_x86_feature_detected!("fma");
        if !avx2 || m <= 1 || n <= 1 || k <= 1 || m * n * k <= 16 * 16 * 16 {
            return false;
        }
        let beta = match acc {
            faer::Accum::Replace => Accum::Replace,
            faer::Accum::Add => Accum::Add,
        };
        let alpha = T::ONE;
        // SAFETY: the views describe valid buffers of `T` (f32 or f64, matching `dtype`) with
        // the strides given; dst does not alias lhs or rhs (a `MatMut` beside two `MatRef`s);
        // the CPU has AVX2 and FMA; no index arrays or diagonal are passed, as faer calls it.
        unsafe {
            private_gemm_x86::gemm(
                dtype,
                IType::U64,
                InstrSet::Avx256,
                m,
                n,
                k,
                dst.as_ptr_mut() as *mut (),
                dst.row_stride(),
                dst.col_stride(),
                core::ptr::null(),
                core::ptr::null(),
                DstKind::Full,
                beta,
                lhs.as_ptr() as *const (),
                lhs.row_stride(),
                lhs.col_stride(),
                false,
                core::ptr::null(),
                0,
                rhs.as_ptr() as *const (),
                rhs.row_stride(),
                rhs.col_stride(),
                false,
                &raw const alpha as *const (),
                1,
            );
        }
        true
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    /// Eight rows at a time, one 16-lane accumulator each (eight independent FMA chains), each
    /// load of x serving the eight rows; the column tail uses masked loads. Weights stream from
    /// L2, which bounds the speed (about 60 GB/s on the reference machine).
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn gemv_f32_avx512(w: &[f32], x: &[f32], y: &mut [f32]) {
        const R: usize = 8;
        let (cols, rows) = (x.len(), y.len());
        let xp = x.as_ptr();
        let full = cols - cols % 16;
        let tail_mask: __mmask16 = ((1u32 << (cols % 16)) - 1) as __mmask16;
        let mut r = 0;
        while r < rows {
            let n = (rows - r).min(R);
            let base = w[r * cols..(r + n) * cols].as_ptr();
            let mut acc = [_mm512_setzero_ps(); R];
            // SAFETY: row k < n lies inside the slice above; c + 16 ≤ full ≤ cols bounds the
            // unmasked loads and the masked tail reads only the cols % 16 valid lanes.
            unsafe {
                let mut c = 0;
                while c < full {
                    let x0 = _mm512_loadu_ps(xp.add(c));
                    if n == R {
                        for (k, a) in acc.iter_mut().enumerate() {
                            *a = _mm512_fmadd_ps(_mm512_loadu_ps(base.add(k * cols + c)), x0, *a);
                        }
                    } else {
                        for (k, a) in acc.iter_mut().enumerate().take(n) {
                            *a = _mm512_fmadd_ps(_mm512_loadu_ps(base.add(k * cols + c)), x0, *a);
                        }
                    }
                    c += 16;
                }
                if tail_mask != 0 {
                    let x0 = _mm512_maskz_loadu_ps(tail_mask, xp.add(full));
                    for (k, a) in acc.iter_mut().enumerate().take(n) {
                        *a = _mm512_fmadd_ps(
                            _mm512_maskz_loadu_ps(tail_mask, base.add(k * cols + full)),
                            x0,
                            *a,
                        );
                    }
                }
            }
            for (k, a) in acc.iter().enumerate().take(n) {
                y[r + k] = _mm512_reduce_add_ps(*a);
            }
            r += n;
        }
    }

    #[target_feature(enable = "avx2,fma")]
    fn hsum256(v: __m256) -> f32 {
        let s = _mm_add_ps(_mm256_castps256_ps128(v), _mm256_extractf128_ps(v, 1));
        let s = _mm_add_ps(s, _mm_movehl_ps(s, s));
        let s = _mm_add_ss(s, _mm_shuffle_ps(s, s, 1));
        _mm_cvtss_f32(s)
    }

    /// As [`gemv_f32_avx512`] with 8-lane registers.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn gemv_f32_avx2(w: &[f32], x: &[f32], y: &mut [f32]) {
        let (cols, rows) = (x.len(), y.len());
        let xp = x.as_ptr();
        let mut r = 0;
        while r + 4 <= rows {
            let base = w[r * cols..(r + 4) * cols].as_ptr();
            let mut acc = [_mm256_setzero_ps(); 8];
            let mut c = 0;
            // SAFETY: c + 16 ≤ cols bounds every load.
            unsafe {
                while c + 16 <= cols {
                    let x0 = _mm256_loadu_ps(xp.add(c));
                    let x1 = _mm256_loadu_ps(xp.add(c + 8));
                    for k in 0..4 {
                        let p = base.add(k * cols + c);
                        acc[2 * k] = _mm256_fmadd_ps(_mm256_loadu_ps(p), x0, acc[2 * k]);
                        acc[2 * k + 1] =
                            _mm256_fmadd_ps(_mm256_loadu_ps(p.add(8)), x1, acc[2 * k + 1]);
                    }
                    c += 16;
                }
            }
            for k in 0..4 {
                let mut s = hsum256(_mm256_add_ps(acc[2 * k], acc[2 * k + 1]));
                let row = &w[(r + k) * cols..(r + k + 1) * cols];
                for j in c..cols {
                    s += row[j] * x[j];
                }
                y[r + k] = s;
            }
            r += 4;
        }
        while r < rows {
            let row = &w[r * cols..(r + 1) * cols];
            let mut acc = _mm256_setzero_ps();
            let mut c = 0;
            while c + 8 <= cols {
                // SAFETY: c + 8 ≤ cols.
                acc = unsafe {
                    _mm256_fmadd_ps(
                        _mm256_loadu_ps(row.as_ptr().add(c)),
                        _mm256_loadu_ps(xp.add(c)),
                        acc,
                    )
                };
                c += 8;
            }
            let mut s = hsum256(acc);
            for j in c..cols {
                s += row[j] * x[j];
            }
            y[r] = s;
            r += 1;
        }
    }
}

/// Lanes of independent accumulators in the portable loop.
const LANES: usize = 16;

/// The portable kernel: independent partial sums per lane, summed pairwise in a fixed order.
fn gemv_generic<T: Float>(w: &[T], x: &[T], y: &mut [T]) {
    let cols = x.len();
    let main = cols - cols % LANES;
    for (row, o) in w.chunks_exact(cols).zip(y.iter_mut()) {
        let mut acc = [T::ZERO; LANES];
        for (wc, xc) in row[..main]
            .chunks_exact(LANES)
            .zip(x[..main].chunks_exact(LANES))
        {
            for l in 0..LANES {
                acc[l] += wc[l] * xc[l];
            }
        }
        let mut width = LANES / 2;
        while width > 0 {
            for l in 0..width {
                acc[l] += acc[l + width];
            }
            width /= 2;
        }
        let mut s = acc[0];
        for j in main..cols {
            s += row[j] * x[j];
        }
        *o = s;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gemv_matches_naive() {
        for &(rows, cols) in &[(1, 1), (3, 5), (8, 39), (257, 256), (7, 33), (9, 0)] {
            let w: Vec<f64> = (0..rows * cols)
                .map(|i| ((i * 7919) % 113) as f64 / 50.0 - 1.0)
                .collect();
            let x: Vec<f64> = (0..cols)
                .map(|i| ((i * 31) % 17) as f64 / 9.0 - 0.8)
                .collect();
            let mut y = vec![0.0; rows];
            gemv_rows(&w, &x, &mut y);
            for r in 0..rows {
                let e: f64 = (0..cols).map(|c| w[r * cols + c] * x[c]).sum();
                assert!((y[r] - e).abs() < 1e-12, "row {r}: {} vs {e}", y[r]);
            }
            // The f32 path (SIMD where available) against an f64 reference.
            let w32: Vec<f32> = w.iter().map(|&v| v as f32).collect();
            let x32: Vec<f32> = x.iter().map(|&v| v as f32).collect();
            let mut y32 = vec![0f32; rows];
            gemv_rows(&w32, &x32, &mut y32);
            for r in 0..rows {
                let e: f64 = (0..cols)
                    .map(|c| w32[r * cols + c] as f64 * x32[c] as f64)
                    .sum();
                assert!(
                    (y32[r] as f64 - e).abs() < 1e-4 * (1.0 + e.abs()),
                    "f32 row {r}: {} vs {e}",
                    y32[r]
                );
            }
        }
    }
}
