//! Dense kernels: faer products on row-major buffers with a per-product thread choice, and a
//! runtime-dispatched matrix–vector kernel for batch-1 inference (no tape, no allocation).

use crate::float::Float;
use crate::tape::Acc;
use faer::{MatMut, MatRef, Par};

/// Products below this many FLOPs run on one thread: splitting them costs more than it gains
/// (perf-anchors.md §4: two threads only pay on the 256×256 layers).
pub const PAR_MIN_FLOP: usize = 30_000_000;
/// Products with any dimension below this run on one thread (narrow layers lose with two).
pub const PAR_MIN_DIM: usize = 64;

/// The parallelism for an m×k by k×n product: faer's rayon split on the current pool's threads
/// only for large, wide products.
pub fn par_for(m: usize, n: usize, k: usize) -> Par {
    let threads = rayon::current_num_threads();
    if threads <= 1 || 2 * m * n * k < PAR_MIN_FLOP || m.min(n).min(k) < PAR_MIN_DIM {
        Par::Seq
    } else {
        Par::rayon(threads)
    }
}

/// A row-major `rows × cols` buffer as a faer view, transposed if `trans`.
#[inline]
pub(crate) fn view<T: Float>(data: &[T], rows: usize, cols: usize, trans: bool) -> MatRef<'_, T> {
    let m = MatRef::from_row_major_slice(data, rows, cols);
    if trans { m.transpose() } else { m }
}

/// A row-major `rows × cols` buffer as a mutable faer view.
#[inline]
pub(crate) fn view_mut<T: Float>(data: &mut [T], rows: usize, cols: usize) -> MatMut<'_, T> {
    MatMut::from_row_major_slice_mut(data, rows, cols)
}

/// dst (m×n, row-major) ← or += lhs · rhs, for views of any strides.
#[inline]
pub(crate) fn gemm<T: Float>(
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
    faer::linalg::matmul::matmul(
        view_mut(dst, m, n),
        acc.faer(),
        lhs,
        rhs,
        T::ONE,
        par_for(m, n, k),
    );
}

/// y\[o\] = Σᵢ W\[o, i\]·x\[i\] for a row-major `W` of shape [out, in] (y has `out` entries).
///
/// Dispatches at run time to an AVX-512 or AVX2+FMA build of the same loop where the CPU has it.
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
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU supports the features the function is compiled for.
            return unsafe { gemv_avx512(w, x, y) };
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: as above.
            return unsafe { gemv_avx2(w, x, y) };
        }
    }
    gemv_generic::<T, false>(w, x, y)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn gemv_avx512<T: Float>(w: &[T], x: &[T], y: &mut [T]) {
    gemv_generic::<T, true>(w, x, y)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn gemv_avx2<T: Float>(w: &[T], x: &[T], y: &mut [T]) {
    gemv_generic::<T, true>(w, x, y)
}

/// Lanes of independent accumulators: enough for the vectoriser to fill 512-bit registers.
const LANES: usize = 16;

#[inline(always)]
fn gemv_generic<T: Float, const FMA: bool>(w: &[T], x: &[T], y: &mut [T]) {
    let cols = x.len();
    let main = cols - cols % LANES;
    // Four rows at a time share each load of x.
    let mut rows = w.chunks_exact(cols);
    let mut out = y.iter_mut();
    let n_quads = rows.len() / 4;
    for _ in 0..n_quads {
        let r0 = rows.next().unwrap_or_default();
        let r1 = rows.next().unwrap_or_default();
        let r2 = rows.next().unwrap_or_default();
        let r3 = rows.next().unwrap_or_default();
        let mut a0 = [T::ZERO; LANES];
        let mut a1 = [T::ZERO; LANES];
        let mut a2 = [T::ZERO; LANES];
        let mut a3 = [T::ZERO; LANES];
        let mut i = 0;
        while i < main {
            let xs = &x[i..i + LANES];
            let (w0, w1, w2, w3) = (
                &r0[i..i + LANES],
                &r1[i..i + LANES],
                &r2[i..i + LANES],
                &r3[i..i + LANES],
            );
            for l in 0..LANES {
                if FMA {
                    a0[l] = w0[l].mul_add(xs[l], a0[l]);
                    a1[l] = w1[l].mul_add(xs[l], a1[l]);
                    a2[l] = w2[l].mul_add(xs[l], a2[l]);
                    a3[l] = w3[l].mul_add(xs[l], a3[l]);
                } else {
                    a0[l] += w0[l] * xs[l];
                    a1[l] += w1[l] * xs[l];
                    a2[l] += w2[l] * xs[l];
                    a3[l] += w3[l] * xs[l];
                }
            }
            i += LANES;
        }
        let mut s = [hsum(&a0), hsum(&a1), hsum(&a2), hsum(&a3)];
        for j in main..cols {
            s[0] += r0[j] * x[j];
            s[1] += r1[j] * x[j];
            s[2] += r2[j] * x[j];
            s[3] += r3[j] * x[j];
        }
        for v in s {
            if let Some(o) = out.next() {
                *o = v;
            }
        }
    }
    for (r, o) in rows.zip(out) {
        let mut a = [T::ZERO; LANES];
        let mut i = 0;
        while i < main {
            for l in 0..LANES {
                if FMA {
                    a[l] = r[i + l].mul_add(x[i + l], a[l]);
                } else {
                    a[l] += r[i + l] * x[i + l];
                }
            }
            i += LANES;
        }
        let mut s = hsum(&a);
        for j in main..cols {
            s += r[j] * x[j];
        }
        *o = s;
    }
}

#[inline(always)]
fn hsum<T: Float>(a: &[T; LANES]) -> T {
    // Pairwise, in a fixed order, so results do not depend on the code path's lane count.
    let mut b = *a;
    let mut w = LANES / 2;
    while w > 0 {
        for l in 0..w {
            b[l] = b[l] + b[l + w];
        }
        w /= 2;
    }
    b[0]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gemv_matches_naive() {
        for &(rows, cols) in &[(1, 1), (3, 5), (8, 39), (257, 256), (7, 33)] {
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
        }
    }
}
